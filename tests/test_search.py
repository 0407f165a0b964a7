"""The search behind an `infeasible`: starts that span the tail's range, an early stop only on
evidence, the same verdict with the starts on workers, and honest identification (the clock,
nuisance directions)."""
import math
import types

import numpy as np
import pytest

import fishocp
from conftest import PROBLEMS, write_problem
from fishocp.search.feasibility import Search
from fishocp.search.candidates import strokes
from fishocp.search.defaults import AGREE_SPREAD, AGREE_STARTS, FAR_STARTS
from fishocp.model.fish import FishModel
from fishocp.model.params import FishParams
from fishocp.spec.problem import load_problem
from fishocp.sim.simulate import output_grid, simulate
from fishocp.search.pipeline import build_ocp, export_rate, fits_in_memory, grid_for


def search_of(f, **kw):
    prob = load_problem(f)
    ocp = build_ocp(prob, 0.0)
    t = output_grid(ocp.horizon, prob.rate_hz)
    return Search(ocp, t, method=prob.method, options=prob.solver, grid_for=grid_for,
                  fits=fits_in_memory, rate_hz=export_rate(prob), progress=False, **kw), ocp


def test_the_starts_of_a_free_tail_span_frequencies_and_the_fullest_strokes(tmp_path):
    """A free tail with a 200 deg/s servo: the plan of further starts (without solving)
    holds the fullest strokes the rate limit allows at other frequencies (A = 200 deg/s / 2 pi
    f: 15.9 deg at 2 Hz), the fullest stroke at 1 Hz (the stall range), strokes turning on the
    circle's curvature, the inverse's tail, and phases; the families interleave, so that the
    first seven starts hold five families."""
    f = write_problem(tmp_path, """
        horizon_s: 4
        initial_state: free
        path: {type: circle, radius: 0.1, speed: 0.03}
        tail: {stall_deg: 30, max_rate_deg_s: 200, law: {type: free}}
        method: {starts: 32}
    """)
    s, ocp = search_of(f)
    plan = s.start_plan(s.transcription(ocp, grid_for(ocp, s.method)), 31)
    fams = [p.family for p in plan]
    assert len(set(fams[:7])) >= 5 and len(plan) >= 15
    freq = {round(p.p[2], 3): math.degrees(p.p[1]) for p in plan if p.family == "frequency"}
    assert freq[2.0] == pytest.approx(200 / (2 * math.pi * 2), abs=1e-9)
    assert freq[4.0] == pytest.approx(200 / (2 * math.pi * 4), abs=1e-9) and max(freq) == 4.0
    full = [p for p in plan if p.family == "full stroke"]
    assert full and math.degrees(full[0].p[1]) == pytest.approx(30.0)
    assert all(p.direct for p in plan if p.family in ("frequency", "full stroke", "turning"))
    turning = [p for p in plan if p.family == "turning"]
    assert turning and all(p.p[0] < 0 for p in turning)   # a left turn: a negative offset,
    assert any(p.inverse for p in plan)                    # as the paper's -9.5 deg circle


def test_a_fixed_frequency_has_no_frequency_family(tmp_path):
    f = write_problem(tmp_path, """
        horizon_s: 4
        initial_state: free
        path: {type: circle, radius: 0.3413, speed: 0.0206}
        tail: {law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1,
                     phase_deg: free}}
    """)
    s, ocp = search_of(f)
    plan = s.start_plan(s.transcription(ocp, grid_for(ocp, s.method)), 31)
    assert {p.family for p in plan} >= {"coarse grid", "turning", "full stroke", "phase",
                                        "offset", "amplitude", "inverse"}
    assert "frequency" not in {p.family for p in plan}
    assert all(p.p is None or p.p[2] == 1.0 for p in plan)


def _stub(dev, theta_span, start_index):
    c = types.SimpleNamespace(executed_deviation=dev, max_deviation=dev, start_index=start_index,
                              sol=types.SimpleNamespace(success=True), certified=False)
    t = np.linspace(0, 1, 101)
    c.sample = {"theta": 0.5 * theta_span * np.sin(2 * math.pi * 2 * t),
                "theta_dot": 0.5 * theta_span * 4 * math.pi * np.cos(2 * math.pi * 2 * t)}
    c.desired = types.SimpleNamespace(X=np.zeros_like(t))
    c.tr = types.SimpleNamespace(ocp=types.SimpleNamespace(stall=(-0.52, 0.52), max_rate=3.49))
    return c


def test_far_outside_the_tolerance_the_search_stops_only_on_evidence(tmp_path):
    """11 x the tolerance with a tail that barely moves (the audit's 6 cm circle: 107 mm): the
    search goes on; with a full stroke that the last starts did not improve: it stops."""
    f = write_problem(tmp_path, "horizon_s: 2\ninitial_state: free\npath: {type: line, "
                      "speed: 0.02}\nmethod: {starts: 8}\ntail: {law: {type: free}}\n")
    s, _ = search_of(f)
    s.starts = FAR_STARTS
    s.candidates = [_stub(0.107, math.radians(4), k) for k in range(1, FAR_STARTS + 1)]
    assert not strokes(s.candidates[0]) and not s._stop()
    s.candidates = [_stub(0.107, math.radians(55), k) for k in range(1, FAR_STARTS + 1)]
    assert strokes(s.candidates[0]) and s._stop() and s.far == pytest.approx(10.7)
    s.far = None                           # a recent start that came 20 % closer: go on
    s.candidates[-1] = _stub(0.08, math.radians(55), FAR_STARTS)
    assert not s._stop()


def test_a_start_without_a_plan_neither_agrees_nor_disagrees(tmp_path):
    """Near the tolerance the starts end once the last AGREE_STARTS that found a plan agree
    (corner.yaml: the inverse method's tail, its fifth start, converges to no plan).  A start
    with no converged plan between them is skipped, not counted as disagreeing; a plan
    outside the spread, or fewer plans than AGREE_STARTS, keeps the search going."""
    f = write_problem(tmp_path, "horizon_s: 2\ninitial_state: free\npath: {type: line, "
                      "speed: 0.02}\nmethod: {starts: 8}\ntail: {law: {type: free}}\n")
    s, _ = search_of(f)
    n = AGREE_STARTS + 1
    s.starts = n
    s.candidates = [_stub(0.012, math.radians(55), k) for k in range(1, n + 1)]
    s.candidates[2].sol = types.SimpleNamespace(success=False)      # start 3: no plan
    assert s._agreed(s.candidates[0]) and s.agreed == (0.012, 0.012)
    s.candidates[0] = _stub(0.012 * (1 + 2 * AGREE_SPREAD), math.radians(55), 1)
    assert not s._agreed(s.candidates[1])       # the fourth plan back lies outside the spread
    s.starts = AGREE_STARTS
    s.candidates = s.candidates[1:AGREE_STARTS]            # starts 2-4, one of them no plan
    assert not s._agreed(s.candidates[0])


@pytest.mark.slow
def test_the_starts_on_two_workers_give_the_verdict_and_tail_of_the_search_in_process(
        tmp_path):
    """A search of four starts, in process and on a LocalCluster of 2 workers: the same
    verdict, starts, deviations and tail (the results taken in the starts' order)."""
    from fishocp.studies.cluster import client
    f = write_problem(tmp_path, """
        horizon_s: 4
        initial_state: free
        path: {type: circle, radius: 0.03, speed: 0.02}
        tail: {max_rate_deg_s: 200, law: {type: sinusoid, offset_deg: free,
               amplitude_deg: free, frequency_hz: 1, phase_deg: free}}
        method: {starts: 4}
    """)
    here = fishocp.solve(load_problem(f), crosscheck=False, suggest=False)
    with client(workers=2) as c:
        there = fishocp.solve(load_problem(f), crosscheck=False, suggest=False, executor=c)
    a, b = here.summary["search"], there.summary["search"]
    assert there.summary["search"]["workers"] == 2 and here.summary["search"]["workers"] == 1
    assert here.status == there.status == "infeasible" and a["starts"] == b["starts"] == 4
    assert [r["start"] for r in a["candidates"]] == [r["start"] for r in b["candidates"]]
    assert here.max_deviation_m == pytest.approx(there.max_deviation_m, abs=1e-12)
    t = np.linspace(0, 4, 41)
    assert np.max(np.abs(here.tail.theta(t) - there.tail.theta(t))) < 1e-12
    assert a["families"].keys() == b["families"].keys()


def clock_track(folder, delta, seconds=20.0):
    """The Fig. 3 fish (K_D 0.0008) from rest seen by a camera whose clock is ``delta`` [s]
    behind the tail's (a sample at track time t was taken at tail time t + delta), at 30 Hz
    with 1 mm of noise."""
    law = fishocp.load_problem(PROBLEMS / "paper_fig3.yaml").fixed_law()
    t = np.arange(0.0, seconds + 1e-9, 1 / 30)
    grid = np.union1d([0.0], t + delta)          # from rest at the tail's t = 0
    sim = simulate(FishModel(FishParams(K_D=0.0008)), law, np.zeros(6), grid)
    at = np.searchsorted(grid, t + delta)
    rng = np.random.default_rng(4)
    X = sim.x[at, 0] + rng.normal(0, 1e-3, t.size)
    Y = sim.x[at, 1] + rng.normal(0, 1e-3, t.size)
    path = folder / "track.csv"
    path.write_text("t,X,Y\n" + "".join(f"{a:.4f},{b:.5f},{c:.5f}\n" for a, b, c in
                                         zip(t, X, Y)))
    return path


@pytest.mark.slow
def test_a_clock_offset_is_flagged_and_estimated_and_k_d_stays_identified(tmp_path):
    """The camera's clock 50 ms behind: K_D is still identified within its interval; the
    offset is flagged with the residual it explains; asked for, it is estimated with an
    interval that covers the truth (the Gauss-Newton covariance of the re-simulation)."""
    track = clock_track(tmp_path, 0.05)
    r = fishocp.identify(track, problem=PROBLEMS / "paper_fig3.yaml", estimate=["K_D"])
    assert r.status == "identified", r.message
    assert r.ci95["K_D"][0] <= 0.0008 <= r.ci95["K_D"][1]
    assert r.clock["flagged"] and abs(r.clock["offset_s"] - 0.05) < 3 * r.clock["std_s"] + 1e-3
    assert "clock appears offset" in r.message and "--estimate clock_offset_s" in r.message
    r2 = fishocp.identify(track, problem=PROBLEMS / "paper_fig3.yaml",
                          estimate=["K_D", "clock_offset_s"])
    assert r2.status == "identified", r2.message
    est, sd = r2.values["clock_offset_s"], r2.std["clock_offset_s"]
    assert abs(est - 0.05) <= 3 * sd and 1.96 * sd < 0.01    # within 3 sigma; sigma ~ 2 ms
    assert r2.residual_rms_m < r.residual_rms_m and not r2.clock["flagged"]
    assert r2.to_summary()["estimates"]["clock_offset_s"]["unit"] == "s"


def test_no_clock_offset_is_not_flagged(tmp_path):
    r = fishocp.identify(clock_track(tmp_path, 0.0, seconds=10.0),
                         problem=PROBLEMS / "paper_fig3.yaml", estimate=["K_D"])
    assert r.status == "identified" and not r.clock["flagged"]
    assert abs(r.clock["offset_s"]) < 3 * r.clock["std_s"] + 1e-3


AUDIT_C08 = """
name: c08
horizon_s: 10
initial_state: rest
runup_s: 0
tolerance_m: 0.01
path: {type: circle, center: [0.0, 0.08], radius: 0.08, speed: 0.04, direction: ccw,
       start_angle_deg: -90}
tail: {stall_deg: 30, max_rate_deg_s: 200, law: {type: free}}
"""


@pytest.mark.slow
def test_a_tight_fast_circle_from_rest_with_no_runup_is_found_swimmable(tmp_path, run_cli):
    """The audit's first counterexample (an 8 cm circle at 0.04 m/s from rest, runup_s: 0,
    free tail, stall 30 deg, 200 deg/s; an independent search swam it at 9.69 mm): called
    infeasible at 10.4 mm with the default 0.1 s breakpoints, it is certified with finer ones.
    servo.csv, executed by the reference fish from rest (tests/reference_model.py), stays
    within the tolerance and the limits, and agrees with the certificate to 0.1 mm."""
    import reference_model as R

    f = write_problem(tmp_path, AUDIT_C08)
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots", "--no-cache")
    dev, s = _certificate_holds(tmp_path / "r", lambda t: R.circle_point(
        t, (0.0, 0.08), 0.08, 0.04))
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert s["tail"]["law"]["knot_spacing_s"] < 0.1
    assert dev <= 0.01 + 1e-5
    assert abs(dev - s["certificate"]["max_deviation_resimulated_m"]) < 1e-4


# ------------------------------------------------------------------ the search of issue 37
#: the tight, fast circles from rest that an independent search swam within the tolerance
#: (6 s, free tail, stall 30 deg, 200 deg/s, 10 mm): 8.48, 9.63 and 4.91 mm
TIGHT_FROM_REST = [(0.06, 0.04, 6), (0.12, 0.05, 6), (0.20, 0.05, 6), (0.08, 0.04, 10)]


def _circle_from_rest(folder, radius, speed, horizon, runup="", pose="rest"):
    return write_problem(folder, f"""
        name: tight
        horizon_s: {horizon}
        initial_state: {pose}
        {runup}
        tolerance_m: 0.01
        path: {{type: circle, center: [0.0, {radius}], radius: {radius}, speed: {speed},
                direction: ccw, start_angle_deg: -90}}
        tail: {{stall_deg: 30, max_rate_deg_s: 200, law: {{type: free}}}}
    """)


def _certificate_holds(folder, path_xy, tol=0.01):
    """A result folder's servo.csv executed by the reference fish (tests/reference_model.py,
    scipy and the paper only) from where the fish is put: (its largest deviation from the
    desired path over the scored part [m], the summary).  The executed profile keeps the
    stall and rate limits at every instant (sampled at 10 kHz: between samples a 200 deg/s
    profile moves 0.02 deg, below the 1e-6 relative slack asserted)."""
    import json

    import reference_model as R
    from conftest import read_servo

    s = json.loads((folder / "summary.json").read_text())
    T, H = s["runup_s"], s["horizon_s"]
    t = np.arange(0.0, T + H + 1e-9, 0.01)
    x = R.result_run(folder, t)
    on = t >= T - 1e-9
    px, py = path_xy(t[on] - T)
    dev = np.hypot(x[0, on] - px, x[1, on] - py)
    tf, th = read_servo(folder)
    sp = R.servo_spline(tf, th)
    tt = np.linspace(0.0, tf[-1], int(tf[-1] * 1e4) + 1)
    lim = s["limits"]
    assert np.degrees(np.abs(sp(tt))).max() <= lim["stall_deg"][1] * (1 + 1e-6)
    assert np.degrees(np.abs(sp(tt, 1))).max() <= lim["max_rate_deg_s"] * (1 + 1e-6)
    return float(dev.max()), s


@pytest.mark.slow
@pytest.mark.parametrize("radius,speed,horizon", TIGHT_FROM_REST)
def test_a_tight_fast_circle_from_rest_is_certified_and_its_servo_file_swims_it(
        tmp_path, run_cli, radius, speed, horizon):
    """Each tight, fast circle from rest (the fish at rest at its start, run-up auto) that an
    independent search swam is certified (the three of issue 37's table and the audit's 8 cm
    circle).  servo.csv executed by the reference fish from rest stays within the tolerance
    and the limits, and agrees with the certificate to 0.1 mm (DOP853 and CVODES at 1e-10
    agree to ~1e-8 m on these runs; 0.1 mm is a hundredth of the tolerance)."""
    import reference_model as R

    f = _circle_from_rest(tmp_path, radius, speed, horizon)
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots", "--no-cache")
    dev, s = _certificate_holds(tmp_path / "r", lambda t: R.circle_point(
        t, (0.0, radius), radius, speed))
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert dev <= 0.01 + 1e-5
    assert abs(dev - s["certificate"]["max_deviation_resimulated_m"]) < 1e-4


@pytest.mark.slow
def test_a_fish_put_beside_the_circle_and_turned_is_certified(tmp_path, run_cli):
    """A fish put 6 cm beside the start of the paper's circle (outside it) and turned 25 deg,
    free tail, 20 s, run-up auto: certified, the reference fish within the tolerance."""
    import reference_model as R

    f = write_problem(tmp_path, """
        name: turned
        horizon_s: 20
        initial_state: {X: 0.0, Y: -0.4013, psi_deg: 25}
        tolerance_m: 0.01
        path: {type: circle, center: [0.0, 0.0], radius: 0.3413, speed: 0.0206,
               direction: ccw, start_angle_deg: -90}
        tail: {stall_deg: 30, max_rate_deg_s: 200, law: {type: free}}
    """)
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots", "--no-cache")
    dev, s = _certificate_holds(tmp_path / "r", lambda t: R.circle_point(
        t, (0.0, 0.0), 0.3413, 0.0206))
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert dev <= 0.01 + 1e-5
    assert abs(dev - s["certificate"]["max_deviation_resimulated_m"]) < 1e-4


def test_a_plan_whose_servo_spline_oversteps_a_limit_is_solved_again_inside_it(tmp_path):
    """The NLP keeps its limits at its own points; the servo's spline through the frames may
    pass beyond them.  Made to happen here: the NLP's rate bound loosened by 2 % (102 deg/s
    for a 100 deg/s servo), so the plan rides past the limit the certificate holds.  Nothing
    else fails (the re-simulation is within the 50 mm tolerance), so the search solves it
    again, warm, with the rate tightened by twice the overshoot: certified, its executed rate
    inside 100 deg/s, and the first plan kept in the record, not certified."""
    from fishocp.transcribe import guess as G

    f = write_problem(tmp_path, """
        horizon_s: 4
        tolerance_m: 0.05
        initial_state: free
        path: {type: circle, radius: 0.1, speed: 0.04}
        tail: {stall_deg: 30, max_rate_deg_s: 100, law: {type: free}}
    """)
    s, ocp = search_of(f)
    tr = s.transcription(ocp, grid_for(ocp, s.method))
    rate = [sl for name, sl, _, _ in tr.limit_blocks if name == "tail.max_rate_deg_s"]
    assert rate
    for sl in rate:
        tr.lbg[sl] *= 1.02
        tr.ubg[sl] *= 1.02
    loosened = tr.ubg.copy()
    _, sol = s.nlp(ocp, tr.grid, lambda tr: G.path_following_guess(tr, None), warm=False)
    c = s.evaluate("loosened", tr, sol)
    first = s.candidates[0]
    assert not first.certified and first.cert.within_tolerance
    assert [v.split(":")[0] for v in first.cert.violations] == ["tail.max_rate_deg_s"]
    over = math.degrees(first.cert.extremes.max_abs_rate) - 100.0
    assert 0 < over <= 2.0 + 1e-6
    assert c is not first and c.certified and len(s.candidates) == 2
    assert math.degrees(c.cert.extremes.max_abs_rate) <= 100.0
    assert np.array_equal(tr.ubg, loosened)          # the transcription's own bounds restored
