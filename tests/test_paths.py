"""The tracked-path fit (paths.gcv_lambda): the smoothing parameter of the cubic smoothing
spline by GCV through the DCT, checked against scipy's own GCV and against the truth."""
import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from fishocp.model.paths import EVEN_SPACING, SplinePath, gcv_lambda


def _swim(t):
    """A fish-like centre-of-mass coordinate [m]: drift plus the 1 Hz wiggle and a slow
    turn (the Fig. 3 fish's scales: cm/s, mm wiggle)."""
    return 0.02 * t + 0.002 * np.sin(2 * np.pi * t) + 0.05 * np.sin(0.2 * t)


@pytest.mark.parametrize("rate_hz, noise_m, seed", [(30, 1e-3, 0), (100, 1e-3, 1),
                                                    (200, 5e-4, 2), (60, 2e-4, 3)])
def test_the_fast_choice_is_as_close_to_the_truth_as_scipys_gcv(rate_hz, noise_m, seed):
    """Both choose λ by GCV, one exactly (scipy, a Python recursion: seconds), one by the
    DCT form of the equally spaced smoother (milliseconds).  The fit with the fast λ must be
    as close to the noise-free signal as scipy's: its RMS error at most 1.25 x scipy's (GCV
    is itself an estimate of the best λ; the two measured within 1.00-1.03 x on the Fig. 3
    tracks, and scipy's was 6 x worse on one 30 Hz track), and well below the noise."""
    rng = np.random.default_rng(seed)
    t = np.round(np.arange(0.0, 30.0 + 1e-9, 1.0 / rate_hz), 4)   # a tracker's 0.1 ms stamps
    y = _swim(t) + rng.normal(0.0, noise_m, t.size)
    lam = gcv_lambda(t, y)
    assert lam is not None and lam > 0
    fast, exact = make_smoothing_spline(t, y, lam=lam), make_smoothing_spline(t, y)
    tt = np.linspace(1.0, 29.0, 4000)                   # away from the ends
    err_fast = np.sqrt(np.mean((fast(tt) - _swim(tt)) ** 2))
    err_exact = np.sqrt(np.mean((exact(tt) - _swim(tt)) ** 2))
    assert err_fast <= 1.25 * err_exact, (err_fast, err_exact)
    assert err_fast < 0.5 * noise_m


def test_a_straight_track_is_reproduced_exactly():
    """A line has no second derivative: whatever λ is chosen, the smoothing spline is the line
    (to rounding)."""
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)
    p = SplinePath(t, 0.3 + 0.02 * t, -0.1 - 0.01 * t, fit="smooth", kind="csv")
    s = p(np.linspace(0.0, 10.0, 101))
    assert np.max(np.abs(s.X - (0.3 + 0.02 * s.t))) < 1e-12
    assert np.max(np.abs(s.Y_dot + 0.01)) < 1e-10


def test_unequal_spacing_falls_back_to_scipys_gcv():
    """A track with a gap (frames dropped) is not equally spaced: no DCT choice (None: scipy
    chooses), and the path is still built."""
    t = np.arange(0.0, 10.0 + 1e-9, 0.05)
    t = np.concatenate([t[t < 4.0], t[t > 5.0]])          # one second missing
    assert np.max(np.abs(np.diff(t) - np.ptp(t) / (t.size - 1))) > EVEN_SPACING * 0.05
    rng = np.random.default_rng(4)
    y = _swim(t) + rng.normal(0.0, 1e-3, t.size)
    assert gcv_lambda(t, y) is None
    p = SplinePath(t, y, y, fit="smooth", kind="csv")
    assert np.all(np.isfinite(p(np.linspace(0.0, 10.0, 50)).X))


def test_the_nearest_point_of_a_circle_is_its_radial_projection():
    """Geometry.nearest on a circle of radius 0.2 m against the analytic nearest point, the
    radial projection: points 5-20 mm off the circle, searched around a planned arc length
    up to 40 mm wrong.  On a 0.5 mm grid the nearest grid point is at most 0.25 mm along
    the arc from the true one, which moves the distance by at most (0.25 mm)² / (2 · 5 mm)
    = 6.3e-6 m: 1e-5 m."""
    from fishocp.model.paths import CircleGeometry

    R, c = 0.2, (0.1, -0.3)
    g = CircleGeometry(c, R, 1, 0.0, 1.0)
    rng = np.random.default_rng(3)
    phi = rng.uniform(0.2, 2 * np.pi - 0.2, 50)
    off = rng.uniform(0.005, 0.02, 50) * rng.choice([-1, 1], 50)
    X, Y = c[0] + (R + off) * np.cos(phi), c[1] + (R + off) * np.sin(phi)
    s_near = R * phi + rng.uniform(-0.04, 0.04, 50)
    Xn, Yn = g.nearest(s_near, X, Y, 0.1)
    assert np.max(np.abs(np.hypot(X - Xn, Y - Yn) - np.abs(off))) < 1e-5
    assert np.max(np.abs(np.hypot(Xn - c[0], Yn - c[1]) - R)) < 1e-9


def test_a_curve_that_crosses_itself_is_matched_on_its_own_branch():
    """A path along y = 0 to x = 1, then back along the diagonal through (0.5, 0): a fish at
    (0.5, 0.004) planned on the second branch is 0.004 / sqrt(2) from it and 0.004 from the
    first; the window keeps it on its own."""
    from fishocp.model.paths import nearest_on_curve

    a = np.linspace(0.0, 1.0, 2001)
    px = np.concatenate([a, 1.0 - a[1:]])                # out along y = 0, back along ...
    py = np.concatenate([np.zeros(2001), 0.5 - a[1:]])   # ... the diagonal y = x - 0.5
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    k_first, k_second = 1000, 2001 + 1000                 # (0.5, 0) on each branch
    Xn, Yn = nearest_on_curve(s, px, py, [s[k_first], s[k_second]], [0.5, 0.5],
                              [0.004, 0.004], 0.1)
    # on the first branch: (0.5, 0); on the second: the foot on y = x - 0.5
    assert (Xn[0], Yn[0]) == pytest.approx((0.5, 0.0), abs=1e-9)
    assert Yn[1] == pytest.approx(Xn[1] - 0.5, abs=1e-9)
    assert np.hypot(0.5 - Xn[1], 0.004 - Yn[1]) == pytest.approx(0.004 / np.sqrt(2), abs=5e-4)


@pytest.mark.parametrize("fit", ["cubic", "linear", "smooth"])
def test_waypoints_go_on_along_their_end_tangent_at_their_end_speed(fit):
    """Past the last sample a path is its end point plus its end velocity times the time since
    (what a plan's tail-out is scored against): by the numeric form and by the NLP's symbolic
    form from the interval columns alike, and unchanged up to the last sample."""
    import casadi as ca

    rng = np.random.default_rng(3)
    t = np.linspace(0, 12, 13)
    X, Y = 0.02 * t + 0.002 * rng.standard_normal(13), 0.1 * np.sin(0.3 * t)
    p = SplinePath(t, X, Y, fit=fit)
    end = [float(q(12.0)) for q in p.polys[:4]]
    tq = np.array([12.5, 14.0, 20.0])
    s = p(tq)
    assert np.allclose(s.X, end[0] + end[2] * (tq - 12.0), atol=1e-14)
    assert np.allclose(s.Y, end[1] + end[3] * (tq - 12.0), atol=1e-14)
    assert np.allclose(s.X_dot, end[2]) and np.allclose(s.Y_ddot, 0.0)
    inside = np.linspace(0, 12, 37)
    assert np.allclose(p(inside).X, p.polys[0](inside), atol=0)
    grid = np.concatenate([inside, tq])
    U = p.u_columns(grid)
    tt = ca.SX.sym("t")
    uu = ca.SX.sym("u", p.n_u)
    f = ca.Function("f", [tt, uu], [p.symbolic(tt, uu)])
    for k, tk in enumerate(grid):            # column k: the interval that ends at grid[k]
        if np.any(np.isclose(tk, t)):
            continue                         # a waypoint: a corner of the linear fit
        num = p(tk)
        want = np.array([num.X[0], num.Y[0], num.X_dot[0], num.Y_dot[0], num.X_ddot[0],
                         num.Y_ddot[0]])
        col = U[:, k]
        assert np.allclose(np.array(f(tk, col)).ravel(), want, atol=1e-10), tk
