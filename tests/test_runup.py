"""Putting the fish in the tank: a run-up from rest, free timing along a drawn path, and what to
change when a path is not swimmable (the parts; the whole runs are in test_tank_start.py)."""
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.interpolate import CubicSpline

from conftest import write_problem
from fishocp.model.paths import CircleGeometry, Delayed, DrawnGeometry, LineGeometry, TimedGeometry
from fishocp.model.paths import Circle
from fishocp.spec.problem import ProblemError, load_problem
from fishocp.sim.simulate import simulate
from fishocp.model.fish import FishModel
from fishocp.model.tail import (Joined, PiecewiseCubic, Sinusoid, bspline_derivative_matrix,
                          bspline_design, fade_in)


def test_a_delayed_path_starts_after_the_runup_and_continues_its_tangent_before():
    c = Circle((0.0, 0.0), 0.3, 0.02, 1, -math.pi / 2)
    d = Delayed(c, 2.5)
    t = np.array([3.0, 7.5])
    assert np.allclose(d(t).X, c(t - 2.5).X) and np.allclose(d(t).Y_dot, c(t - 2.5).Y_dot)
    before = d(np.array([1.5]))             # 1 s before the start: 2 cm back along +X
    assert before.X[0] == pytest.approx(-0.02) and before.Y[0] == pytest.approx(-0.3)


def test_a_circle_and_a_line_by_arc_length():
    g = CircleGeometry((0.1, 0.2), 0.3, -1, 0.0, laps=0.5)
    assert g.length == pytest.approx(math.pi * 0.3)
    x, y = g.point([0.0, g.length])
    assert (x[0], y[0]) == pytest.approx((0.4, 0.2)) and (x[1], y[1]) == pytest.approx((-0.2, 0.2))
    x, y = g.point([0.5 * math.pi * 0.3])   # a quarter lap clockwise from angle 0: angle -90
    assert (x[0], y[0]) == pytest.approx((0.1, -0.1))
    ln = LineGeometry((0.0, 0.0), math.radians(30), 0.5)
    x, y = ln.point([0.5])
    assert (x[0], y[0]) == pytest.approx((0.5 * math.cos(math.radians(30)), 0.25))


def test_a_drawn_curve_is_tabulated_by_its_true_arc_length():
    """The arc length of the interpolating cubic through the points (chord-length
    parametrised), computed here by adaptive quadrature, against the tool's table: the
    points are passed at the arc length quad gives, to 1e-6 m."""
    pts = np.array([[0, 0], [0.2, 0.05], [0.4, 0.0], [0.6, -0.05], [0.8, 0.0]])
    g = DrawnGeometry(pts[:, 0], pts[:, 1])
    chord = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    sx, sy = CubicSpline(chord, pts[:, 0]), CubicSpline(chord, pts[:, 1])
    arc = [quad(lambda u: math.hypot(sx(u, 1), sy(u, 1)), 0, c, epsabs=1e-12)[0] for c in chord]
    assert g.length == pytest.approx(arc[-1], abs=1e-6)
    x, y = g.point(arc)
    assert np.max(np.hypot(x - pts[:, 0], y - pts[:, 1])) < 1e-6
    # beyond the end: the end tangent (straight on)
    x, y = g.point([g.length + 0.1])
    t1 = np.array([sx(chord[-1], 1), sy(chord[-1], 1)])
    t1 /= np.hypot(*t1)
    assert np.hypot(x[0] - (0.8 + 0.1 * t1[0]), y[0] - 0.1 * t1[1]) < 1e-4


def test_a_nominal_timing_of_a_curve_has_its_speed():
    g = LineGeometry((0.0, 0.0), 0.0, 1.0)
    p = TimedGeometry(g, 0.03, 2.0)(np.array([2.0, 4.0]))
    assert p.X == pytest.approx([0.0, 0.06]) and p.X_dot == pytest.approx([0.03, 0.03])


def test_fade_in_is_a_c2_step_with_its_derivatives():
    t = np.linspace(-0.5, 3.5, 4001)
    b = fade_in(t, 3.0)
    assert b[0] == 0 and b[-1] == 1 and np.all(np.diff(b) >= 0)
    inner = np.linspace(0.05, 2.95, 59)         # central differences away from the ends
    h = 1e-5
    for nu in (1, 2):
        fd = (fade_in(inner + h, 3.0, nu - 1) - fade_in(inner - h, 3.0, nu - 1)) / (2 * h)
        assert np.max(np.abs(fd - fade_in(inner, 3.0, nu))) < 1e-7     # O(h^2) ~ 1e-10
    for nu in (1, 2):                            # C2: value, slope, curvature continuous
        assert fade_in(np.array([0.0, 3.0]), 3.0, nu) == pytest.approx([0, 0], abs=1e-12)


def test_a_joined_law_is_its_parts_and_the_simulator_follows_it():
    """Before the switch the run-up's spline, after it the law; integrated by the simulator
    (the symbolic form with its switch flag) it gives the motion of the equivalent piecewise
    cubic, sampled at 1 kHz and interpolated (a second representation of the same law)."""
    law = Sinusoid(math.radians(-9.5), math.radians(15.5), 1.0, 0.3)
    tk = np.linspace(0, 2.5, 251)               # the law itself as a spline: C2 at the switch
    first = PiecewiseCubic(tk, law.theta(tk) * fade_in(tk, 1.0))
    j = Joined(first, law, 2.0)
    tt = np.array([0.5, 1.99, 2.0, 3.0])
    assert j.theta(tt) == pytest.approx(np.where(tt < 2.0, first.theta(tt), law.theta(tt)))
    fine = np.linspace(0, 5, 5001)
    alt = PiecewiseCubic(fine, j.theta(fine))
    a = simulate(FishModel(), j, np.zeros(6), np.linspace(0, 5, 51))
    b = simulate(FishModel(), alt, np.zeros(6), np.linspace(0, 5, 51))
    assert a.success and b.success
    assert np.max(np.abs(a.x[:, :2] - b.x[:, :2])) < 1e-6    # 1 kHz spline: h^4 ~ 1e-9 rad


def test_the_derivative_coefficients_bound_a_bsplines_slope():
    k = np.linspace(0, 5, 6)
    rng = np.random.default_rng(3)
    c = np.cumsum(rng.uniform(0, 0.1, len(k) + 2))
    d = bspline_derivative_matrix(k) @ c
    t = np.linspace(0, 5, 2001)
    slope = bspline_design(k, t, 1) @ c
    assert slope.min() >= d.min() - 1e-12 and slope.max() <= d.max() + 1e-12
    assert d.min() >= 0                       # increasing coefficients: a rising spline


def test_time_scale_stretches_the_clock(tmp_path):
    a = load_problem(write_problem(tmp_path, "horizon_s: 5\npath: {type: circle, radius: 0.3, "
                                   "speed: 0.02, time_scale: 2}\n", "a.yaml"))
    b = load_problem(write_problem(tmp_path, "horizon_s: 5\npath: {type: circle, radius: 0.3, "
                                   "speed: 0.01}\n", "b.yaml"))
    t = np.linspace(0, 5, 11)
    assert np.allclose(a.path(t).X, b.path(t).X) and np.allclose(a.path(t).Y_dot, b.path(t).Y_dot)
    w = load_problem(write_problem(tmp_path, "horizon_s: 8\npath: {type: waypoints, time_scale: "
                                   "2, points: [[0, 0, 0], [1, 0.02, 0], [2, 0.04, 0.01], "
                                   "[4, 0.08, 0.02]]}\n", "w.yaml"))
    assert w.path(np.array([8.0])).X[0] == pytest.approx(0.08)
    with pytest.raises(ProblemError, match="covers t = 0...4 s"):
        load_problem(write_problem(tmp_path, "horizon_s: 5\npath: {type: waypoints, points: "
                                   "[[0, 0, 0], [1, 0.02, 0], [2, 0.04, 0.01], [4, 0.08, 0.02]]}\n",
                                   "x.yaml"))


def test_the_default_runup_is_auto_at_rest_and_zero_when_swimming(tmp_path):
    rest = load_problem(write_problem(tmp_path, "horizon_s: 5\n", "r.yaml"))
    pose = load_problem(write_problem(tmp_path, "horizon_s: 5\ninitial_state: {X: 0.1}\n",
                                      "p.yaml"))
    free = load_problem(write_problem(tmp_path, "horizon_s: 5\ninitial_state: free\n", "f.yaml"))
    moving = load_problem(write_problem(tmp_path, "horizon_s: 5\ninitial_state: {v_cx: 0.02}\n",
                                        "m.yaml"))
    assert rest.runup == "auto" and pose.runup == "auto"
    assert free.runup == 0.0 and moving.runup == 0.0
    assert rest.starts_at_rest and pose.starts_at_rest and not moving.starts_at_rest
