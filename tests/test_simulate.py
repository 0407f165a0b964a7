"""Direct dynamics against analytic special cases, symmetry and tighter tolerances."""
import math

import numpy as np

from conftest import FIG3_LAW
from fishocp.model.fish import FishModel
from fishocp.model.params import FishParams
from fishocp.sim.simulate import output_grid, simulate
from fishocp.model.tail import PiecewiseCubic, Sinusoid

MODEL = FishModel()
STILL = Sinusoid(math.radians(5.0), 0.0, 1.0)   # theta_ddot = 0
# CVODES runs at rtol 1e-10; a global relative error below 1e-7 over the runs below allows for
# three decades of error accumulation.
REL = 1e-7


def test_surge_decay_matches_analytic():
    v0 = 0.05
    t = np.linspace(0, 20, 201)
    r = simulate(MODEL, STILL, [0, 0, 0, v0, 0, 0], t)
    k = MODEL.coef
    exact = v0 / (1 + k.c1 * v0 * t / k.m1)
    e = np.abs(r.column("v_cx") - exact) / (REL * exact)
    assert r.success and e.max() < 1
    # straight line along X: the distance is the integral of v
    X_exact = k.m1 / k.c1 * np.log1p(k.c1 * v0 * t / k.m1)
    assert np.abs(r.column("X") - X_exact).max() < REL * X_exact[-1]
    assert np.abs(r.column("Y")).max() < 1e-12


def test_yaw_decay_matches_analytic():
    w0 = 2.0
    t = np.linspace(0, 10, 101)
    r = simulate(MODEL, STILL, [0, 0, 0, 0, 0, w0], t)
    exact = w0 / (1 + MODEL.coef.c4 * w0 * t)
    assert np.abs(r.column("omega_z") - exact).max() < REL * w0
    psi_exact = np.log1p(MODEL.coef.c4 * w0 * t) / MODEL.coef.c4
    assert np.abs(r.column("psi") - psi_exact).max() < REL * psi_exact[-1]


def test_mirror_symmetry():
    """theta -> -theta mirrors the path: (X, Y, psi) -> (X, -Y, -psi)."""
    t = output_grid(20, 20)
    a = Sinusoid(**FIG3_LAW)
    b = Sinusoid(-FIG3_LAW["offset"], FIG3_LAW["amplitude"], 1.0, math.pi)   # = -theta_a(t)
    assert np.allclose(b.theta(t), -a.theta(t), atol=1e-12)
    ra, rb = simulate(MODEL, a, np.zeros(6), t), simulate(MODEL, b, np.zeros(6), t)
    mirror = np.array([1, -1, -1, 1, -1, -1])
    assert np.abs(rb.x - ra.x * mirror).max() < 1e-7


def test_yaw_independent_of_drag_and_lift_when_m1_equals_m2():
    t = output_grid(20, 20)
    law = Sinusoid(**FIG3_LAW)
    base = simulate(MODEL, law, np.zeros(6), t)
    other = simulate(FishModel(FishParams(C_D=1.0, C_L=0.5, S_A=0.03)), law, np.zeros(6), t)
    assert np.abs(base.x[-1, :2] - other.x[-1, :2]).max() > 0.01       # the paths differ ...
    assert np.abs(base.x[:, [2, 5]] - other.x[:, [2, 5]]).max() < 1e-8  # ... the yaw does not


def test_yaw_depends_on_drag_when_added_masses_differ():
    t = output_grid(10, 20)
    law = Sinusoid(**FIG3_LAW)
    p = dict(added_mass_ratio_x=0.1, added_mass_ratio_y=0.6)
    a = simulate(FishModel(FishParams(**p)), law, np.zeros(6), t)
    b = simulate(FishModel(FishParams(C_D=1.0, **p)), law, np.zeros(6), t)
    assert np.abs(a.x[:, 2] - b.x[:, 2]).max() > 1e-4


def test_tightening_tolerances_changes_little():
    """Reported accuracy: positions to 1e-6 m over 60 s.  Tenfold tighter tolerances change the
    trajectory by less than a tenth of that (measured 8.6e-9 m)."""
    t = output_grid(60, 10)
    law = Sinusoid(**FIG3_LAW)
    a = simulate(MODEL, law, np.zeros(6), t)
    b = simulate(MODEL, law, np.zeros(6), t, rtol=1e-11, atol=1e-13)
    assert np.abs(a.x[:, :2] - b.x[:, :2]).max() < 1e-7


def test_bdf_and_adams_agree():
    t = output_grid(30, 10)
    law = Sinusoid(**FIG3_LAW)
    a = simulate(MODEL, law, np.zeros(6), t)
    b = simulate(MODEL, law, np.zeros(6), t, method="adams")
    assert np.abs(a.x[:, :2] - b.x[:, :2]).max() < 1e-7


def test_table_law_follows_the_sampled_sinusoid():
    """A cubic spline through 200 Hz samples of the sinusoid: theta_ddot error ~ h^2 theta''''/12
    = 2.5e-5 * 0.27 * (2 pi)^4 / 12 = 9e-4 rad/s^2 (1e-4 of the amplitude of theta_ddot).  The
    error oscillates at the tail frequency and averages out of the thrust: the paths agree to
    1.6e-8 m (measured); 2e-7 m leaves a decade for other sample rates and platforms."""
    law = Sinusoid(**FIG3_LAW)
    tk = np.arange(0, 10.0 + 1e-9, 1 / 200)
    table = PiecewiseCubic(tk, law.theta(tk))
    t = output_grid(10, 20)
    a = simulate(MODEL, law, np.zeros(6), t)
    b = simulate(MODEL, table, np.zeros(6), t)
    assert np.abs(table.theta_ddot(t) - law.theta_ddot(t)).max() < 2e-3
    assert np.abs(a.x[:, :2] - b.x[:, :2]).max() < 2e-7


def test_piecewise_cubic_from_derivatives_is_exact():
    """Nodes of a cubic with constant jerk reproduce it exactly."""
    t = np.linspace(0, 2, 9)
    th = 0.1 + 0.2 * t - 0.3 * t ** 2 + 0.05 * t ** 3
    law = PiecewiseCubic.from_derivatives(t, th, 0.2 - 0.6 * t + 0.15 * t ** 2, -0.6 + 0.3 * t,
                                          source="test")
    s = np.linspace(0, 2, 57)
    assert np.abs(law.theta(s) - (0.1 + 0.2 * s - 0.3 * s ** 2 + 0.05 * s ** 3)).max() < 1e-14


def test_integrator_failure_is_a_result():
    r = simulate(MODEL, Sinusoid(**FIG3_LAW), np.zeros(6), np.array([0.0, 10.0]), max_steps=5)
    assert r.status == -1 and not r.success
    assert "integrator failed" in r.message and np.isnan(r.x).all()
