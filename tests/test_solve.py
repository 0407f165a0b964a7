"""The collocation NLP (`fishocp solve` / `check`): the constraints are the direct model,
round trips recover tail laws, verdicts are honest, and the grid converges."""
import json
import math

import numpy as np
import pytest

from conftest import PROBLEMS, read_servo, write_problem
from fishocp.model.fish import FishModel
from fishocp.transcribe.ocp import Transcription
from fishocp.transcribe.grids import Grid
from fishocp.spec.problem import load_problem
from fishocp.sim.simulate import output_grid, simulate
from fishocp.search.pipeline import build_ocp, export_rate, fits_in_memory, grid_for, solve_problem
from fishocp.model.tail import PiecewiseCubic, Sinusoid

FIG3 = Sinusoid(math.radians(-9.5), math.radians(15.5), 1.0)
# a state on the Fig. 3 limit cycle (t = 30 s of the simulation from rest)
SWIMMING = None


def swimming_state():
    global SWIMMING
    if SWIMMING is None:
        r = simulate(FishModel(), FIG3, np.zeros(6), np.array([0.0, 30.0]))
        SWIMMING = r.x[-1].copy()
        SWIMMING[:3] = 0.0
    return SWIMMING


def simulated_problem(tmp_path, law_yaml, horizon=5.0, tail_law=FIG3, extra=""):
    """Simulate ``tail_law`` from a swimming state; write its path (exact derivatives) and a
    problem asking to follow it from that state."""
    model = FishModel()
    t = output_grid(horizon, 100)
    x0 = swimming_state()
    r = simulate(model, tail_law, x0, t)
    pd = np.array(model.path_derivs.map(len(t))(r.x.T, r.theta, r.theta_ddot))
    rows = ["t,X,Y,X_dot,Y_dot,X_ddot,Y_ddot"] + [
        ",".join(f"{v:.15g}" for v in row) for row in np.column_stack([t, r.x[:, :2], pd.T])]
    (tmp_path / "path.csv").write_text("\n".join(rows) + "\n")
    init = ", ".join(f"{k}: {v:.15g}" for k, v in zip(
        ("X", "Y", "psi_deg", "v_cx", "v_cy", "omega_z"),
        [x0[0], x0[1], math.degrees(x0[2]), x0[3], x0[4], x0[5]]))
    f = write_problem(tmp_path, f"""
horizon_s: {horizon}
initial_state: {{{init}}}
path: {{type: csv, file: path.csv}}
tail:
  stall_deg: 30
  frequency_hz: 1.0
  law: {law_yaml}
{extra}
""")
    return load_problem(f), r


def sinusoid_circle(tmp_path, radius):
    """A 6 s circle at 2 cm/s, swum with (6) at 1 Hz, offset, amplitude and phase free."""
    return write_problem(tmp_path, f"""
        horizon_s: 6
        initial_state: free
        path: {{type: circle, radius: {radius}, speed: 0.02}}
        tail:
          stall_deg: 30
          max_rate_deg_s: 200
          law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0,
                 phase_deg: free}}
    """)


# ----------------------------------------------------------------------------- the model inside
def test_nlp_constraint_expressions_are_the_direct_model():
    """(16), (17), (18) and (26) as the NLP states them vanish on a simulated trajectory with
    its exact derivatives, to rounding (the simulation is the direct model (13)-(16))."""
    model = FishModel()
    t = output_grid(5, 50)
    r = simulate(model, FIG3, swimming_state(), t)
    xdot = np.array(model.f.map(len(t))(r.x.T, r.theta, r.theta_ddot))
    vel = r.x[:, 3:6].T
    acc = xdot[3:6]
    g = np.array(model.g.map(len(t))(vel, acc))
    th, thdd = r.theta, r.theta_ddot
    assert np.abs(g[0] - thdd * np.sin(th)).max() < 1e-10      # (17), scale 10 rad/s^2
    assert np.abs(g[1] - thdd * np.cos(th)).max() < 1e-10      # (18)
    r26 = np.array(model.residual_26.map(len(t))(vel, acc, thdd)).ravel()
    assert np.abs(r26).max() < 1e-10                            # (26)


def _transcription_on_simulation(ips, horizon=4.0):
    """The NLP's equality constraints evaluated on a simulated trajectory whose tail is the
    transcription's own B-spline (so the tail is exact).  Returns the
    95th percentile over intervals of the largest residual, and the overall largest."""
    prob = load_problem(PROBLEMS / "circle.yaml")
    ocp = build_ocp(prob)
    import dataclasses

    from fishocp.spec.problem import LawSpec
    ocp = dataclasses.replace(ocp, horizon=horizon, lead_in=0.0, initial="free",
                              law=LawSpec("free"), rest_start=False, score_from=0.0)
    tr = Transcription(ocp, Grid(int(horizon * ips)))
    coefs = tr.fit_theta(FIG3)         # the free tail's B-spline closest to the Fig. 3 stroke
    law = PiecewiseCubic.from_bspline(tr.knots, coefs, "test")
    # the NLP's model is smoothed (eps_v, eps_w); simulate that same model
    r = simulate(ocp.model, law, swimming_state(), tr.t_points)
    w = tr.join(r.x.T, np.zeros(4), {"theta": coefs})
    g = np.abs(np.array(tr.g_fun(w)).ravel()[: tr.n_eq])
    per_interval = g[: 9 * tr.d * tr.N].reshape(tr.N, -1).max(axis=1)
    return np.percentile(per_interval, 95), g.max()


def test_nlp_constraints_vanish_on_a_simulation_as_the_grid_is_refined():
    """On the trajectory of the direct model the NLP's equality constraints (scaled, O(1)) are
    zero up to the collocation's truncation error, which falls at order ~ degree (3) with h.
    Exception: the interval where omega_z crosses zero, where c4 omega |omega| (smoothed at
    eps_w = 0.01 rad/s) bends on a time scale of eps_w/|omega_dot| ~ 3 ms, unresolved by 25 ms
    intervals: there the residual of (26) stays ~1e-3 (0.01 rad/s^2)."""
    res = [_transcription_on_simulation(ips) for ips in (10, 20, 40)]
    p95 = np.array([r[0] for r in res])
    orders = np.log2(p95[:-1] / p95[1:])
    assert np.all(orders > 2.5) and p95[-1] < 2e-4, (p95, orders)
    assert max(r[1] for r in res) < 1e-2


# ----------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("law_yaml", [
    "{type: free}",
    "{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}",
])
def test_round_trip_recovers_the_tail_law(tmp_path, law_yaml):
    prob, sim = simulated_problem(tmp_path, law_yaml)
    rep = solve_problem(prob, progress=False)
    assert rep.status == "feasible", rep.message
    # deviation ~ 0: far below the 1 cm tolerance (0.1 mm)
    assert rep.deviation.max() < 1e-4
    # theta within 0.1 deg of the law: the collocated tail is a cubic spline on 0.1 s
    # intervals (sinusoid interpolation error A (2 pi h)^4 / 384 ~ 2e-4 rad) plus the fit
    assert np.degrees(np.abs(rep.sample["theta"] - FIG3.theta(rep.t)).max()) < 0.1
    if "sinusoid" in law_yaml:
        law = rep.summary["tail"]["law"]
        assert law["offset_deg"] == pytest.approx(-9.5, abs=0.05)
        assert law["amplitude_deg"] == pytest.approx(15.5, abs=0.05)
    # agreement with the closed-form method on this swimmable path, early on (before the
    # forward integration of (27) has amplified the heading error)
    cc = rep.crosscheck["closest_feasible_path"]
    assert cc["max_abs_theta_difference_first_half_deg"] < 0.5
    assert cc["median_abs_theta_difference_deg"] < 0.1


def search_for(prob, ocp):
    """The feasibility study of ``prob`` with the problem variant ``ocp``, silent."""
    from fishocp.search.feasibility import Search

    t = output_grid(prob.horizon_s, prob.rate_hz)
    return Search(ocp, t, ocp.path(t), method=prob.method, options=prob.solver,
                  grid_for=grid_for, fits=fits_in_memory, rate_hz=export_rate(prob),
                  progress=False)


def test_free_form_is_never_worse_than_the_sinusoid(tmp_path):
    prob = load_problem(sinusoid_circle(tmp_path, 0.25))
    ocp = build_ocp(prob)
    grid = grid_for(ocp, prob.method)
    c_s = search_for(prob, ocp).solve_start(grid)
    import dataclasses

    from fishocp.spec.problem import LawSpec
    c_f = search_for(prob, dataclasses.replace(ocp, law=LawSpec("free"))).solve_start(grid,
                                                                                      warm=c_s)
    assert c_s.sol.success and c_f.sol.success
    # regularisation is <= 1e-6 per unit of scaled jerk^2: well below the deviation costs
    assert c_f.sol.cost_deviation <= c_s.sol.cost_deviation * (1 + 1e-6) + 1e-6


@pytest.mark.slow
def test_circle_yaml_recovers_the_paper_stroke(run_cli, tmp_path):
    """The main job: the fish's own circle with the paper's sinusoid, offset/amplitude free,
    planned for a fish put at rest at the pose the problem names: the servo file is executed
    from rest, after a run-up, and the tail on the circle is still the paper's stroke."""
    out = tmp_path / "c"
    code, stdout, err = run_cli("solve", PROBLEMS / "circle.yaml", "--out", out, "--no-plots")
    assert code == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "feasible" and s["feasible"] is True
    assert s["tail"]["law"]["offset_deg"] == pytest.approx(-9.5, abs=0.5)
    assert s["tail"]["law"]["amplitude_deg"] == pytest.approx(15.5, abs=0.5)
    assert s["resimulation_error_m"] < 0.1 * s["tolerance_m"]
    # forwards, as the fish swims it (the plan's polynomials between the collocation points,
    # where v_cx >= 0 is held, dip by at most 0.1 mm/s as the fish starts from rest)
    assert s["min_v_cx_m_s"] > -1e-4
    meta = json.loads((out / "servo_meta.json").read_text())
    assert meta["starts_from_rest"] and meta["certified"] and s["tail_starts_at_rest"]
    assert 0 < s["runup_s"] <= 10 and "put the fish at rest at X = -0.100 m" in meta["pose"]["where"]
    assert s["tail"]["law"]["runup"]["t_end_s"] == s["runup_s"]
    assert read_servo(out)[1][0] == 0                          # the first frame: the rest angle
    head = (tmp_path / "c" / "solution.csv").read_text().splitlines()[0]
    assert head == ("t,X,Y,X_desired,Y_desired,psi,v_cx,v_cy,omega_z,theta,theta_dot,"
                    "theta_ddot,residual_26")
    # the closed-form method on the same geometric circle: reported, and it disagrees
    assert s["crosscheck"]["desired_path"]["feasible_by_paper_method"] is False


@pytest.mark.slow
def test_too_tight_circle_is_infeasible_with_a_closest_path_within_limits(tmp_path, run_cli):
    """A 5 cm circle at 2 cm/s: no sinusoid within 1 cm in any of the starts (13 mm at best).
    (An 8 cm circle was the example here until the minimax stage found a certified 8.9 mm.)"""
    f = sinusoid_circle(tmp_path, 0.05)
    rep = solve_problem(load_problem(f), progress=False, with_suggestion=False)
    assert rep.status == "infeasible", rep.message
    s = rep.sample
    assert np.abs(s["theta"]).max() <= math.radians(30) + 1e-6
    assert np.abs(s["theta_dot"]).max() <= math.radians(200) + 1e-6
    assert rep.resimulation_error < 1e-3
    assert any(c.startswith("tail.stall_deg") for c in rep.summary["active_constraints"])
    assert run_cli("check", f)[0] == 1


def test_ipopt_failure_is_undecided_exit_3(tmp_path, run_cli):
    f = write_problem(tmp_path, """
        horizon_s: 4
        initial_state: free
        path: {type: circle, radius: 0.34, speed: 0.02}
        tail:
          law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0}
        solver: {max_iter: 1}
    """)
    code, out, err = run_cli("check", f)
    assert code == 3 and "undecided" in out and "feasible:" not in out
    code, out, err = run_cli("solve", f, "--out", tmp_path / "o", "--no-plots")
    assert code == 3
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["status"] == "undecided" and s["feasible"] is False
    assert s["solver"]["status"] == "Maximum_Iterations_Exceeded"


def test_smoothing_has_negligible_effect(tmp_path):
    """eps_v, eps_w ten times smaller change the answer by far less than the tolerance
    (measured: 0.23 mm against the 10 mm tolerance; asserted below 5 % of it)."""
    base = """
        horizon_s: 6
        initial_state: free
        path: {type: circle, radius: 0.3413, speed: 0.0206}
        tail:
          law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0,
                phase_deg: free}
    """
    a = solve_problem(load_problem(write_problem(tmp_path, base, "a.yaml")), progress=False)
    b = solve_problem(load_problem(write_problem(
        tmp_path, base.rstrip(" ") + "        method: {eps_v: 1.0e-4, eps_w: 1.0e-3}\n", "b.yaml")),
        progress=False)
    assert a.nlp.success and b.nlp.success
    assert np.abs(a.sample["x"][:, :2] - b.sample["x"][:, :2]).max() < 0.05 * a.tr.ocp.tolerance
    la, lb = a.summary["tail"]["law"], b.summary["tail"]["law"]
    assert abs(la["offset_deg"] - lb["offset_deg"]) < 0.25   # measured 0.11 deg; circle.yaml asks 0.5


# ----------------------------------------------------------------------------- varying offset
def test_modulated_sinusoid_is_c2_and_its_symbolic_form_matches():
    """ModulatedSinusoid: θ̇, θ̈ are the derivatives of θ (central differences, step 1e-5 s:
    truncation ~ 1e-10 relative), and the piecewise form the simulator integrates gives the same
    θ, θ̈ to rounding; equal B-spline coefficients give (6) exactly."""
    import casadi as ca
    from fishocp.model.tail import ModulatedSinusoid
    knots = np.linspace(-2.0, 10.0, 5)
    off = np.radians([-12.0, -6.0, 3.0, 9.0, 1.0, -4.0, 0.0])
    amp = np.radians([14.0, 16.0, 15.0, 12.0, 17.0, 15.0, 15.0])
    law = ModulatedSinusoid(knots, off, amp, 1.1, 0.4)
    t = np.union1d(np.linspace(-1.5, 9.5, 777), knots[1:-1])   # the simulator steps onto knots
    e = 1e-5
    assert np.abs((law.theta(t + e) - law.theta(t - e)) / (2 * e) - law.theta_dot(t)).max() < 1e-7
    assert np.abs((law.theta_dot(t + e) - law.theta_dot(t - e)) / (2 * e)
                  - law.theta_ddot(t)).max() < 1e-6
    T, u = ca.SX.sym("t"), ca.SX.sym("u", law.n_u)
    F = ca.Function("F", [T, u], list(law.symbolic(T, u)))
    U = law.u_columns(t)
    sym = np.array([[float(v) for v in F(t[i], U[:, i])] for i in range(1, len(t))])
    assert np.abs(sym[:, 0] - law.theta(t[1:])).max() < 1e-12
    assert np.abs(sym[:, 1] - law.theta_ddot(t[1:])).max() < 1e-10
    const = ModulatedSinusoid(knots, np.full(7, FIG3.offset), np.full(7, FIG3.amplitude), 1.0)
    assert np.abs(const.theta_ddot(t) - FIG3.theta_ddot(t)).max() < 1e-12


def test_round_trip_recovers_a_varying_offset(tmp_path):
    """Simulate a stroke whose offset swings from -10 deg to +8 deg (a B-spline on 2 s knots,
    the fish turning one way and then the other); solving on that path with the offset
    'varying' on the same knots recovers the offset and the stroke, deviation ~ 0."""
    from fishocp.model.tail import ModulatedSinusoid
    horizon = 8.0
    knots = np.linspace(0.0, horizon, 5)
    off = np.radians([-10.0, -10.0, -6.0, 4.0, 8.0, 8.0, 8.0])
    law = ModulatedSinusoid(knots, off, np.full(7, FIG3.amplitude), 1.0, 0.0)
    prob, sim = simulated_problem(
        tmp_path, "{type: sinusoid, offset_deg: varying, amplitude_deg: free, frequency_hz: 1.0, "
        "phase_deg: 0, knot_spacing_s: 2}", horizon=horizon, tail_law=law)
    rep = solve_problem(prob, progress=False)
    assert rep.status == "feasible", rep.message
    assert rep.deviation.max() < 1e-4          # 0.1 mm: 1 % of the 1 cm tolerance
    got = rep.tr.tail_law(rep.nlp.w)
    # the offset along the horizon within 0.2 deg (the path is 1e-4 m sensitive to ~0.1 deg of
    # offset over a few seconds), and theta itself within 0.2 deg
    tt = rep.t[(rep.t > 0.5) & (rep.t < horizon - 0.5)]
    assert np.degrees(np.abs(got.envelope(tt)[0] - law.envelope(tt)[0]).max()) < 0.2
    assert np.degrees(np.abs(got.theta(tt) - law.theta(tt)).max()) < 0.2
    s = rep.summary["tail"]["law"]
    assert s["varying"] == ["offset"] and s["amplitude_deg"] == pytest.approx(15.5, abs=0.1)
    assert s["offset_range_deg"][0] == pytest.approx(-10.0, abs=0.3)
    assert s["offset_range_deg"][1] == pytest.approx(8.0, abs=0.3)


def test_figure_eight_path_derivatives_and_symbolic_form():
    """FigureEight: velocity and acceleration are the derivatives of the positions (central
    differences on a 1 ms grid, truncation ~1e-9 m/s, ~1e-7 m/s^2), away from the crossing where
    the curvature flips; the CasADi form gives the numpy values."""
    import casadi as ca
    from fishocp.model.paths import FigureEight
    p = FigureEight((0.1, -0.2), 0.3, 0.022)
    lap = 2 * math.pi * 0.3 / 0.022
    t = np.arange(0.0, 2 * lap, 1e-3)
    s = p(t)
    far = np.minimum(np.abs(t - lap), np.minimum(t, 2 * lap - t)) > 0.01
    d = lambda v: np.gradient(v, 1e-3)                           # noqa: E731
    assert np.abs(d(s.X) - s.X_dot)[far][1:-1].max() < 1e-8
    assert np.abs(d(s.Y_dot) - s.Y_ddot)[far][1:-1].max() < 1e-6
    assert np.hypot(s.X_dot, s.Y_dot) == pytest.approx(0.022, abs=1e-12)
    assert s.Y[np.argmin(np.abs(t - lap / 2))] == pytest.approx(-0.2 + 0.6, abs=1e-6)
    assert s.Y[np.argmin(np.abs(t - 1.5 * lap))] == pytest.approx(-0.2 - 0.6, abs=1e-6)
    T = ca.SX.sym("t")
    F = ca.Function("F", [T], [ca.vertcat(*p._eval(T, ca))])
    for ti in (3.0, lap + 5.0, 2 * lap + 7.0):
        ref = np.array([v[0] for v in p._eval(np.array([ti]), np)])
        assert np.abs(np.array(F(ti)).ravel() - ref).max() < 1e-12


@pytest.mark.slow
def test_a_corner_is_infeasible_and_its_closest_plan_keeps_the_limits(tmp_path, run_cli):
    """A polyline with a 45 deg corner at t = 20 s (0.4 m legs at 2 cm/s), the stroke steered by
    a varying offset: infeasible; the closest plan's tail is inside the stall bounds and the
    fish swims forwards."""
    f = write_problem(tmp_path, """
        horizon_s: 40
        initial_state: free
        path: {type: waypoints, fit: linear,
               points: [[0, 0, 0], [20, 0.4, 0], [40, 0.683, 0.283]]}
        tail:
          stall_deg: 30
          law: {type: sinusoid, offset_deg: varying, amplitude_deg: free, frequency_hz: 1.0,
                phase_deg: free, knot_spacing_s: 2}
        method: {starts: 2}     # what is asserted is the verdict, not how hard it looked
    """)
    out = tmp_path / "o"
    code, stdout, err = run_cli("solve", f, "--out", out, "--no-plots", "--no-suggest")
    assert code == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "infeasible" and s["resimulation_ok"] and s["suggestion"] is None
    # the verdict's plan is the smallest worst case (minimax), which spreads its deviation
    # along the path (spans of 10.3-11.0 mm from 0 to 40 s, the corner's among them): where it
    # fails is not asserted, only that its worst lies below the corner's mean-square miss
    # (14.9 mm at 20.19 s, measured before the verdict's plan became the minimax one)
    spans = s["outside_tolerance"]
    assert spans and max(sp["max_deviation_m"] for sp in spans) < 0.0149
    lo, hi = s["tail"]["range_deg"]
    assert -30.0 - 1e-3 <= lo and hi <= 30.0 + 1e-3
    assert s["min_v_cx_m_s"] >= -1e-9
