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
