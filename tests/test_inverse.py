"""The closed-form inverse (23)-(29): round trips, sign rules, a geometric circle, bad paths."""
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import write_problem
from fishocp.sim.inverse import closed_form_inverse
from fishocp.model.fish import FishModel
from fishocp.model.params import FishParams
from fishocp.model.paths import Circle, SplinePath
from fishocp.sim.simulate import output_grid, simulate
from fishocp.model.tail import Sinusoid

HORIZON, RATE = 4.0, 100.0
WIDE = (-math.radians(80), math.radians(80))

# Tolerances.  The inverse integrates (27) forward; an error e in the path's accelerations
# changes theta by about m1/(c3 |theta_ddot|) e ~ 6 rad per m/s^2 and is amplified by the
# psi-sensitivity growth, 3-20 over 4 s on these laws.  With exact derivatives the input error
# is the cubic interpolation of the derivative columns (~1e-8 m/s^2) and CVODES' 1e-10: 6 * 1e-8
# * 20 ~ 1e-6 rad (measured <= 7e-7 rad), so 1e-5 rad.  From positions only the quintic spline's
# acceleration error is ~2e-6 m/s^2 near the ends: 6 * 2e-6 * 20 = 2.4e-4 rad (measured <= 9.5e-5
# rad), so 5e-4 rad (0.03 deg).
TOL_EXACT, TOL_POSITIONS = 1e-5, 5e-4
#: per unit of the inverse's heading-error growth (see the round-trip test): 2 x the largest
#: measured ratio of error to growth
GROWTH_TOL_EXACT, GROWTH_TOL_POSITIONS = 3.2e-6, 8e-6
#: a heading-error growth below which the paper's method must call a swimmable path feasible
#: (its consistency test failed only at growth ~3000: 1.5 Hz, 20 deg, m_b 0.25 kg, |offset| 15)
WELL_CONDITIONED_GROWTH = 1000.0


def simulated_path(model, law, exact: bool):
    t = output_grid(HORIZON, RATE)
    r = simulate(model, law, np.zeros(6), t)
    assert r.success
    if exact:
        pd = np.array(model.path_derivs.map(len(t))(r.x.T, r.theta, r.theta_ddot))
        return t, r, SplinePath(t, r.x[:, 0], r.x[:, 1], derivs=list(pd), kind="csv")
    return t, r, SplinePath(t, r.x[:, 0], r.x[:, 1], fit="interpolate", kind="csv")


laws = st.builds(
    lambda off, amp, f, ph: Sinusoid(math.radians(off), math.radians(amp), f, math.radians(ph)),
    st.floats(-15, 15), st.floats(8, 20), st.floats(0.7, 1.5), st.floats(0, 360))
fish = st.builds(lambda cd, mb, ry: FishParams(C_D=cd, m_b=mb, added_mass_ratio_y=ry),
                 st.floats(1.5, 3.0), st.floats(0.25, 0.4), st.sampled_from([0.1, 0.3]))


@settings(max_examples=6, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(law=laws, params=fish, exact=st.booleans())
def test_round_trip_recovers_the_tail_law(law, params, exact):
    """The inverse integrates the yaw ODE (27) forward, so an error in its input grows by the
    factor its own diagnostic reports (psi_sensitivity growth_at_end, the growth of a 1e-6 rad
    heading error): the tolerance is TOL (exact derivatives, or positions through a quintic
    spline) or GROWTH_TOL x that growth, whichever is larger.  Measured over the strategies'
    corners (f 0.7-1.5 Hz, A 8-20 deg, m_b 0.25-0.4 kg): error / growth <= 1.6e-6 rad with exact
    derivatives, <= 4e-6 rad from positions (e.g. 4.8e-3 rad at growth 2930, 1.5 Hz, 20 deg,
    0.25 kg; 4.7e-7 rad at growth 6.3, 1 Hz, 8 deg)."""
    model = FishModel(params)
    t, sim, path = simulated_path(model, law, exact)
    for sign in ("state", "frequency"):
        inv = closed_form_inverse(model, path, t, 0.0, 0.0, sign=sign, frequency=law.frequency,
                                  phase=law.phase, stall=WIDE)
        assert inv.success
        m = inv.trusted
        assert m.mean() > 0.8
        err = np.abs(inv.theta - law.theta(t))[m].max()
        growth = inv.diagnostics["psi_sensitivity"]["growth_at_end"]
        tol = max(TOL_EXACT if exact else TOL_POSITIONS,
                  (GROWTH_TOL_EXACT if exact else GROWTH_TOL_POSITIONS) * growth)
        assert err < tol, (sign, err, growth)
        fit = inv.diagnostics["theta_fit"]
        tol_deg = math.degrees(tol)
        assert fit["offset_deg"] == pytest.approx(math.degrees(law.offset), abs=tol_deg)
        assert fit["amplitude_deg"] == pytest.approx(math.degrees(law.amplitude), abs=tol_deg)
        # a θ error tol is a phase error of at most tol / A: over the horizon, a frequency
        # error of tol / (2π A HORIZON)
        f_tol = max(1e-4 * law.frequency, tol / (2 * math.pi * law.amplitude * HORIZON))
        assert fit["frequency_hz"] == pytest.approx(law.frequency, abs=f_tol)
        if growth < WELL_CONDITIONED_GROWTH:    # beyond, the consistency test may fail: right
            assert inv.diagnostics["feasible_by_paper_method"], \
                inv.diagnostics["failed_conditions"]
        assert inv.diagnostics["residual_26"]["max_abs_rad_s2"] < 1e-9


def test_both_sign_rules_agree_on_a_simulated_path():
    model = FishModel()
    law = Sinusoid(math.radians(-9.5), math.radians(15.5), 1.0)
    t, sim, path = simulated_path(model, law, exact=True)
    a = closed_form_inverse(model, path, t, 0.0, 0.0, sign="state")
    b = closed_form_inverse(model, path, t, 0.0, 0.0, sign="frequency", frequency=1.0)
    both = a.trusted & b.trusted
    assert np.abs(a.theta - b.theta)[both].max() < TOL_EXACT
    assert b.diagnostics["branch"]["samples_where_rules_disagree"] == 0
    # the reversals the state finds are the ones the frequency imposes
    ra = np.array(a.diagnostics["reversals"]["times_s"])
    rb = np.array(b.diagnostics["reversals"]["times_s"])
    assert len(ra) == len(rb) and np.abs(ra - rb).max() < 1e-3


def test_geometric_circle_is_reported_not_swimmable():
    """A geometric circle at the Fig. 3 radius and speed: the method's own diagnostics say
    what is wrong.  The assertions are on diagnostics, not on a verdict assumed in advance."""
    model = FishModel()
    circle = Circle((0.0, 0.0), 0.3413, 0.0206, 1, -math.pi / 2)
    t = output_grid(10, 100)
    p0 = circle(np.array([0.0]))
    inv = closed_form_inverse(model, circle, t, math.atan2(p0.Y_dot[0], p0.X_dot[0]),
                              0.0206 / 0.3413, sign="state")
    d = inv.diagnostics
    assert d["residual_26"]["max_abs_rad_s2"] < 1e-9                    # (26) by construction
    assert d["consistency"]["relative_rms"] > 1.0                        # θ of (23) ≠ ∫∫θ̈ of (24)
    assert d["feasible_by_paper_method"] is False
    assert any(c.startswith("consistency") for c in d["failed_conditions"])


def test_a_straight_line_at_constant_speed_puts_the_tail_at_90_degrees():
    """No lateral force (g2 = 0) and the drag to overcome (g1 < 0): (17)-(18) give cos θ = 0,
    θ = -90° and θ̈ = the drag 0.5 rho S_A C_D v^2 (by hand) over the coefficient c3,
    not the 0 of a 0/0; the stall check then says the line is not swimmable this way."""
    from fishocp.model.paths import Line

    params = FishParams()
    model = FishModel(params)
    v = 0.02
    t = output_grid(4, 100)
    inv = closed_form_inverse(model, Line((0.0, 0.0), 0.0, v), t, 0.0, 0.0, sign="state")
    drag = 0.5 * params.rho * params.S_A * params.C_D * v ** 2                 # N
    assert np.allclose(np.degrees(inv.theta), -90.0, atol=1e-9)
    assert np.allclose(inv.theta_ddot, drag / model.coef.c3, rtol=1e-9)
    assert inv.diagnostics["feasible_by_paper_method"] is False
    assert any(c.startswith("stall") for c in inv.diagnostics["failed_conditions"])


def test_inverse_cli_writes_files(tmp_path, run_cli):
    f = write_problem(tmp_path, """
        horizon_s: 3
        initial_state: free
        path: {type: circle, radius: 0.34, speed: 0.02}
        tail: {frequency_hz: 1.0}
        output: {rate_hz: 50}
    """)
    code, out, err = run_cli("inverse", f, "--out", tmp_path / "o")
    assert code == 0, err
    head = (tmp_path / "o" / "inverse.csv").read_text().splitlines()[0]
    assert head == "t,X,Y,psi,omega_z,theta,theta_ddot,consistency"
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert "psi_sensitivity" in s["diagnostics"] and "sign_rules_compared" in s
    assert (tmp_path / "o" / "inverse.png").exists()


def test_a_tail_that_is_no_sinusoid_is_said_to_be_none(tmp_path, run_cli):
    """The figure-eight's closed-form theta wraps round (|theta| in the thousands of degrees):
    its best sinusoid fit is off by tens of degrees RMS, and the line says the fit means
    nothing instead of printing its parameters (the Fig. 3 circle's fits: test_verdict_lines)."""
    f = write_problem(tmp_path, """
        horizon_s: 20
        initial_state: free
        path: {type: figure_eight, center: [0.0, 0.0], radius: 0.3, speed: 0.022}
        tail: {frequency_hz: 1.0}
    """)
    code, out, err = run_cli("inverse", f, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    fit = json.loads((tmp_path / "o" / "summary.json").read_text())["diagnostics"]["theta_fit"]
    assert fit["is_sinusoid"] is False and fit["rms_residual_deg"] > 0.2 * fit["amplitude_deg"]
    assert f"theta is not a sinusoid: the best fit of (6) is off by " \
           f"{fit['rms_residual_deg']:.2g} deg RMS" in out and "theta fits" not in out
    assert "not a sinusoid" in (tmp_path / "o" / "report.md").read_text()


BAD_PATHS = [
    ("path: {type: spiral}", "path.type"),
    ("path: {type: circle, radius: 0.3}", "path.speed"),
    ("path: {type: circle, radius: -1, speed: 0.02}", "path.radius"),
    ("path: {type: circle, radius: 0.3, speed: 0.02, colour: red}", "path.colour"),
    ("path: {type: waypoints, points: [[0, 0, 0], [1, 1, 0], [2, 2, 0]]}", "path.points"),
    ("path: {type: waypoints, points: [[0, 0, 0], [1, 1, 0], [1, 2, 0], [4, 3, 0]]}", "path.points[2]"),
    ("path: {type: waypoints, points: [[0, 0, 0], [1, .nan, 0], [2, 2, 0], [4, 3, 0]]}", "path.points[1]"),
    ("path: {type: waypoints, points: [[0, 0, 0], [0.5, 1, 0], [1, 2, 0], [2, 3, 0]]}", "path"),
    ("path: {type: csv, file: nope.csv}", "path.file"),
    ("path: {type: lemniscate, size: 0.5}", "path.period_s"),
]


@pytest.mark.parametrize("text,key", BAD_PATHS)
def test_bad_path_input(tmp_path, run_cli, text, key):
    f = write_problem(tmp_path, "horizon_s: 3\n" + text + "\n")
    code, _, err = run_cli("inverse", f, "--out", tmp_path / "o")
    assert code == 2 and f"{key}:" in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("rows,what", [
    ("t,X,Y\n0,0,0\n1,0.1,0\n1,0.2,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n", "row 4"),
    ("t,X,Y\n0,0,0\n1,nan,0\n2,0.2,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n", "row 3"),
    ("t;X;Y\n0;0;0\n", "comma"),
    ("t,X\n0,0\n1,1\n", "missing column"),
    ("t,X,Y\n", "0 data row"),
    ("", "empty"),
])
def test_bad_path_csv(tmp_path, run_cli, rows, what):
    (tmp_path / "p.csv").write_text(rows)
    f = write_problem(tmp_path, "horizon_s: 3\npath: {type: csv, file: p.csv}\n")
    code, _, err = run_cli("inverse", f, "--out", tmp_path / "o")
    assert code == 2 and "path.file" in err and what in err, err
