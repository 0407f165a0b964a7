"""Verdicts a user can bet an experiment on.

``feasible`` is a certificate: the written servo.csv, interpolated as the servo model says and
integrated by an integrator that is not the tool's (scipy's DOP853 instead of CVODES, sampled
at 1 kHz instead of the output rate), stays within the tolerance of the desired path, which is
recomputed from the problem file.  ``infeasible`` is evidence from a search whose starts are
recorded.  The four cases are the ones that were reproduced wrong on the first version.
"""
import json
import math
import types

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from conftest import independent_run, read_servo, write_problem
from fishocp.spec.problem import load_problem

SMALL_CIRCLE = """
horizon_s: 5
initial_state: free
tolerance_m: 0.0075
path: {{type: circle, center: [0, 0], radius: 0.08, speed: 0.02}}
tail:
  max_rate_deg_s: 200
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, phase_deg: free, frequency_hz: 1}}
{method}
"""


def independent_deviation(folder, problem_file, fish=None) -> float:
    """Largest distance [m] from the desired path of the fish driven by the written servo
    frames (:func:`conftest.independent_run`: DOP853 at 1 kHz from summary.json's initial
    state) against the path recomputed from the problem file, from the run-up's end on;
    ``fish`` overrides summary.json's fish parameters."""
    s = json.loads((folder / "summary.json").read_text())
    runup = s.get("runup_s", 0.0)
    horizon = s["horizon_s"] + runup
    t = np.linspace(0.0, horizon, int(round(horizon * 1000)) + 1)
    x = independent_run(folder, s["initial_state"], t, fish)
    on = t >= runup - 1e-9
    path = load_problem(problem_file).path(t[on] - runup)
    return float(np.max(np.hypot(x[0][on] - path.X, x[1][on] - path.Y)))


def assert_frames_inside_limits(folder):
    """Every written frame, and the servo spline between them, inside the summary's limits."""
    s = json.loads((folder / "summary.json").read_text())
    lim = s["limits"]
    t_f, th = read_servo(folder)
    lo, hi = lim["stall_deg"]
    assert th.min() >= lo - 1e-9 and th.max() <= hi + 1e-9
    sp = CubicSpline(t_f, th, bc_type="not-a-knot")
    fine = np.linspace(t_f[0], t_f[-1], 50 * len(t_f))
    if lim["max_rate_deg_s"] is not None:
        assert np.max(np.abs(np.diff(th))) / (t_f[1] - t_f[0]) <= lim["max_rate_deg_s"] * (1 + 1e-9)
        assert np.max(np.abs(sp(fine, 1))) <= lim["max_rate_deg_s"] * (1 + 1e-9)
    assert sp(fine).min() >= lo - 1e-6 and sp(fine).max() <= hi + 1e-6


def solved(run_cli, tmp_path, text, *options):
    f = write_problem(tmp_path, text)
    out = tmp_path / "out"
    code, stdout, err = run_cli("solve", f, "--out", out, "--no-plots", *options)
    assert "Traceback" not in err
    return f, out, code, json.loads((out / "summary.json").read_text())


# ----------------------------------------------------------------------------- the four cases
@pytest.mark.parametrize("method", [
    "method: {intervals_per_s: 1, degree: 1}",
    "method: {refine: false, intervals_per_s: 2, degree: 2}",
    "method: {max_refinements: 0, intervals_per_s: 2, degree: 2}",
])
def test_a_coarse_grid_is_never_feasible_without_its_certificate(tmp_path, run_cli, method):
    """Case 1: the plan on these grids is within 7.5 mm but its servo frames re-simulated
    were 12 mm off and the first version said feasible.  Now feasible only if the written
    frames, re-simulated independently, stay within the tolerance."""
    f, out, code, s = solved(run_cli, tmp_path, SMALL_CIRCLE.format(method=method))
    assert s["feasible"] == (s["status"] == "feasible") == s["certificate"]["certified"]
    if s["status"] == "feasible":
        assert independent_deviation(out, f) <= s["tolerance_m"]
    else:
        assert s["status"] in ("undecided", "infeasible") and code in (0, 3)
        assert s["certificate"]["max_deviation_resimulated_m"] > s["tolerance_m"] or \
            not s["certificate"]["within_limits"]


def test_the_default_grid_finds_the_tail_the_mean_square_missed(tmp_path, run_cli):
    """Case 2: the mean-square optimum leaves the path by 7.97 mm > 7.5 mm, while a tail
    within 7.4 mm exists (the first version found it only on a coarser grid).  The minimax
    stage or another start finds it; its certificate holds independently (measured 7.35 mm,
    independent DOP853 at 1 kHz agreeing to < 10 µm)."""
    f, out, code, s = solved(run_cli, tmp_path, SMALL_CIRCLE.format(method=""))
    if s["status"] == "infeasible":        # acceptable only with the search spelled out
        assert s["search"]["starts"] >= 2 and "starts" in s["message"]
        return
    assert s["status"] == "feasible" and code == 0
    dev = independent_deviation(out, f)
    assert dev <= s["tolerance_m"]
    # the certificate and the independent integration agree (sampling 100 Hz vs 1 kHz)
    assert abs(dev - s["certificate"]["max_deviation_resimulated_m"]) < 1e-5


@pytest.mark.slow
def test_a_small_fast_circle_with_a_free_tail_is_feasible(tmp_path, run_cli):
    """Case 3: a 5 cm circle at 3 cm/s, free tail.  The first version found a 4.3 mm tail on
    its first grid, then lost it when the refinements hit Ipopt's iteration limit ("undecided"
    after 2 min 23 s).  With the tail's breakpoints independent of the grid the refinement
    converges (measured: 9 s, 3.4 mm)."""
    f, out, code, s = solved(run_cli, tmp_path, """
        horizon_s: 8
        initial_state: free
        path: {type: circle, center: [0, 0.05], radius: 0.05, speed: 0.03,
               start_angle_deg: -90}
        tail: {stall_deg: 30, law: {type: free}}
    """)
    assert s["status"] == "feasible" and code == 0, s["message"]
    assert independent_deviation(out, f) <= s["tolerance_m"]
    assert_frames_inside_limits(out)
    assert not s["search"]["budget_exhausted"]


@pytest.mark.slow
def test_a_line_too_fast_for_the_servo_is_decided_with_every_frame_inside_the_limits(
        tmp_path, run_cli):
    """Case 4: a line at 0.15 m/s from rest with a 200 deg/s servo (the fish tops out at
    ~0.04-0.07 m/s).  The first version found a frame at 30.091 deg between collocation points
    and exited 2 with nothing written.  Now: infeasible, files written, every frame and the
    servo spline between frames inside the limits."""
    f, out, code, s = solved(run_cli, tmp_path, """
        horizon_s: 6
        runup_s: 0
        path: {type: line, speed: 0.15}
        tail: {max_rate_deg_s: 200, law: {type: free}}
    """, "--no-suggest")
    assert s["status"] == "infeasible" and code == 0, s["message"]
    assert s["max_deviation_m"] > 10 * s["tolerance_m"]
    assert "starts" in s["message"] and s["search"]["starts"] >= 1
    assert_frames_inside_limits(out)
    assert run_cli("check", f, "--no-suggest")[0] == 1
    meta = json.loads((out / "servo_meta.json").read_text())
    assert meta["starts_from_rest"] and "already swimming" not in meta.get("warning", "")


# ----------------------------------------------------------------------------- the parts
@pytest.mark.slow
def test_refinement_keeps_the_tail_and_only_buys_accuracy(tmp_path):
    """The tail has its own breakpoints: refining the state grid (warm-started, as the study
    does) keeps its coefficients and moves it little, while the re-simulation error falls.
    Measured on the 5 cm circle from 200 to 400 intervals: max |d theta| 0.29 deg of a
    +-30 deg stroke, re-simulation error 0.40 -> 0.04 mm, max deviation 3.51 -> 3.52 mm.  (The
    first version's tail followed the grid: each refinement gave it a finer control space,
    and Ipopt hit its iteration limit.)  The optimum is flat in some tail directions (the
    body filters fast tail motion), so the tail is not asserted to converge to a point; the
    bounds below are 3x the measured values."""
    from test_solve import search_for
    from fishocp.search.pipeline import build_ocp, grid_for
    f = write_problem(tmp_path, """
        horizon_s: 8
        initial_state: free
        path: {type: circle, center: [0, 0.05], radius: 0.05, speed: 0.03,
               start_angle_deg: -90}
        tail: {stall_deg: 30, law: {type: free}}
    """)
    prob = load_problem(f)
    ocp = build_ocp(prob)
    s = search_for(prob, ocp)
    a = s.solve_start(grid_for(ocp, prob.method, 2))
    b = s.solve_start(grid_for(ocp, prob.method, 4), warm=a)
    assert a.sol.success and b.sol.success and b.tr.N == 2 * a.tr.N
    assert np.array_equal(a.tr.knots, b.tr.knots)
    t = np.linspace(0, 8, 4001)
    la, lb = a.tr.tail_law(a.sol.w), b.tr.tail_law(b.sol.w)
    assert np.degrees(np.abs(la.theta(t) - lb.theta(t)).max()) < 1.0
    assert b.resimulation_error < a.resimulation_error / 3
    assert abs(b.max_deviation - a.max_deviation) < 0.05 * ocp.tolerance
    # Search.grid_error (the plan against the NLP's own model driven by its tail law) is the
    # collocation's share of the error: it falls at least 4 x when the grid is doubled
    # (degree-3 Legendre collocation, O(h^4) or better)
    assert s.grid_error(b) <= s.grid_error(a) / 4, (s.grid_error(a), s.grid_error(b))


def test_a_refinement_that_cannot_help_is_not_made(tmp_path):
    """A plan whose inaccuracy is the NLP's smoothed model, not its grid (method.eps_v 4x the
    default on the 20 s line: plan and re-simulation 1.8 mm apart, the grid's share 0.04 mm):
    certified, not refined, and the reason recorded.  Refining it anyway (the doubled grid,
    warm-started, as the study would) leaves the error above a tenth of the tolerance: the
    study was right not to."""
    from test_solve import search_for
    from fishocp.search.defaults import REFINE_FRACTION
    from fishocp.search.pipeline import build_ocp, grid_for
    f = write_problem(tmp_path, """
        horizon_s: 20
        initial_state: free
        path: {type: line, start: [0.0, 0.0], heading_deg: 0, speed: 0.02}
        tail:
          stall_deg: 30
          max_rate_deg_s: 200
          law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0,
                phase_deg: free}
        method: {eps_v: 0.004}
    """)
    prob = load_problem(f)
    ocp = build_ocp(prob)
    s = search_for(prob, ocp)
    study = s.run()
    assert study.status == "feasible" and len(s.grids) == 1   # check: its first certificate
    assert s.accurate(study.chosen) is study.chosen         # solve: accurate, not refined
    assert "refinement_skipped" in s.grids[0]
    g = s.grids[0]
    assert g["resimulation_error_m"] > REFINE_FRACTION * ocp.tolerance
    assert g["grid_error_m"] <= REFINE_FRACTION * ocp.tolerance
    first = study.chosen
    refined = s.solve_start(grid_for(ocp, prob.method, 2), warm=first)
    assert refined.sol.success
    assert refined.resimulation_error > REFINE_FRACTION * ocp.tolerance
    assert refined.resimulation_error > 0.5 * first.resimulation_error


def test_tail_limits_hold_at_every_instant_of_a_plan(tmp_path):
    """The Bernstein bounds make the plan's limits hold between the collocation points: the
    exact extremes of the planned free tail (roots of its derivatives) on the fast line, where
    the stall and rate limits are active, are inside the limits (the first version exceeded
    the stall bound by 0.091 deg between points)."""
    from fishocp.model.servo import extremes
    from fishocp.search.pipeline import solve_problem
    f = write_problem(tmp_path, """
        horizon_s: 4
        runup_s: 0
        path: {type: line, speed: 0.15}
        tail: {max_rate_deg_s: 200, law: {type: free}}
        method: {starts: 1}
    """)
    rep = solve_problem(load_problem(f), progress=False, with_crosscheck=False,
                        with_suggestion=False)
    assert rep.nlp.success
    law = rep.tr.tail_law(rep.nlp.w)
    ex = extremes(law, rep.tr.knots[0], rep.tr.knots[-1])
    assert ex.theta_max <= math.radians(30) and ex.theta_min >= -math.radians(30)
    assert ex.max_abs_rate <= math.radians(200)
    # and the limits are really used: not a check that holds because nothing is near them
    assert ex.max_abs_rate > 0.99 * math.radians(200) or ex.theta_max > 0.99 * math.radians(30)


def test_bernstein_coefficients_bound_a_cubic_spline_between_the_points():
    """The sufficient condition of the NLP's limits, on random splines: the Bernstein
    coefficients of every piece bound the spline sampled 200 times per piece."""
    from fishocp.model.tail import bernstein_points, bspline_design
    rng = np.random.default_rng(7)
    for _ in range(20):
        knots = np.cumsum(np.r_[0.0, rng.uniform(0.05, 0.5, 12)])
        c = rng.normal(size=len(knots) + 2)
        tb, H = bernstein_points(knots, 0.25)
        b = H @ (bspline_design(knots, tb) @ c)
        fine = np.linspace(knots[0], knots[-1], 200 * len(knots))
        v = bspline_design(knots, fine) @ c
        assert v.max() <= b.max() + 1e-12 and v.min() >= b.min() - 1e-12
        # tight: the hull exceeds the spline's range by a small fraction of it
        assert b.max() - v.max() < 0.1 * np.ptp(v)


def test_bspline_design_matrix_is_the_spline_and_its_derivatives():
    from scipy.interpolate import BSpline
    from fishocp.model.tail import bspline_design, clamped_knots
    knots = np.array([-2.0, -1.3, -0.2, 0.0, 0.7, 1.9])
    c = np.random.default_rng(3).normal(size=len(knots) + 2)
    sp = BSpline(clamped_knots(knots), c, 3)
    t = np.linspace(-2, 1.9, 777)
    for nu in range(4):
        ref = sp(t) if nu == 0 else sp.derivative(nu)(t)
        assert np.abs(bspline_design(knots, t, nu) @ c - ref).max() < 1e-10 * (1 + np.abs(ref).max())


def test_a_time_budget_returns_an_answer_not_a_crash(tmp_path, run_cli):
    """method.time_budget_s: the search stops, says so, and writes its summary.  A budget far
    below one solve leaves nothing converged: undecided, exit 3 (never feasible)."""
    f, out, code, s = solved(run_cli, tmp_path, SMALL_CIRCLE.format(
        method="method: {time_budget_s: 0.001}"))
    assert s["status"] == "undecided" and code == 3
    assert s["search"]["budget_exhausted"] and "method.time_budget_s" in s["message"]


def _stub_search(candidates, tol=0.01):
    return types.SimpleNamespace(ocp=types.SimpleNamespace(tolerance=tol),
                                 candidates=candidates, grids=[], t=np.linspace(0, 1, 11), starts=3,
                                 budget=600.0, t_start=__import__("time").monotonic(), far=None,
                                 deadline=__import__("time").monotonic() + 600.0,
                                 best_converged=lambda: min(
                                     (c for c in candidates if c.sol.success),
                                     key=lambda c: c.executed_deviation, default=None))


def _candidate(success, certified, dev, executed, objective="mean-square"):
    from fishocp.search.candidates import Candidate
    sol = types.SimpleNamespace(success=success, status="Solve_Succeeded" if success
                                else "Maximum_Iterations_Exceeded", iterations=5, time_s=0.1)
    cert = types.SimpleNamespace(ok=certified, max_deviation_m=executed, quantisation_deg=0.0,
                                 message="certified" if certified else "not certified")
    return Candidate("x", objective, None, sol, {}, np.full(11, dev), cert, 0.0)


def test_a_certified_answer_is_never_thrown_away_and_a_failed_solve_never_decides():
    from fishocp.search.feasibility import decide
    good = _candidate(True, True, 0.004, 0.0043)
    failed_refinement = _candidate(False, False, 0.02, 0.03)
    assert decide(_stub_search([good, failed_refinement])).status == "feasible"
    # a failed solve's iterate that happens to be certified does not make the verdict
    lucky = _candidate(False, True, 0.004, 0.004)
    assert decide(_stub_search([lucky])).status == "undecided"
    # a plan within tolerance whose frames are not: undecided, not feasible, not infeasible
    plan_only = _candidate(True, False, 0.008, 0.012)
    assert decide(_stub_search([plan_only])).status == "undecided"
    # both outside: infeasible, and the message names the search
    out = decide(_stub_search([_candidate(True, False, 0.02, 0.021),
                               _candidate(True, False, 0.015, 0.016, "minimax")]))
    assert out.status == "infeasible" and "3 starts" in out.message and "16 mm" in out.message
