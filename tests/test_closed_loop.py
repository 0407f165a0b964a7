"""The closed loop (fishocp.control.closed_loop): re-planning from the camera on a true fish that differs
from the model, checked against independent computations: the executed frames re-simulated by
scipy's DOP853 through a not-a-knot spline (not the tool's integrator), the same fish open
loop, the model fish (where the plan is exact), and the join conditions evaluated on the
corrections themselves."""
from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from fishocp.api import load_result
from fishocp.control.closed_loop import closed_loop
from fishocp.control.controller import Controller
from fishocp.control.record import write_closed_loop
from fishocp.control.plant import true_fish
from fishocp.control.camera import Camera
from tests.conftest import ROOT

PLAN = ROOT / "results" / "circle"          # the README's main job: from rest, 3 s run-up
#: the paper's fish (C_D identified again, 2.44 -> 2.074) and camera (30 Hz, 0.1 s, 1 mm)
PAPER_FISH = {"C_D": 2.074}


@pytest.fixture(scope="module")
def paper_case():
    return closed_loop(PLAN, fish=PAPER_FISH, camera=Camera())


def test_paper_case_stays_within_tolerance_where_open_loop_does_not(paper_case):
    s = paper_case.summary
    tol = s["tolerance_m"]
    assert s["within_tolerance"] and s["max_deviation_m"] <= tol
    # the same fish without the controller leaves the path by several tolerances
    assert s["open_loop_max_deviation_m"] > 3 * tol
    # a count with a margin, not a timing: re-plans take ~20 ms of a 180 ms budget here
    assert s["replans"] == pytest.approx(2 * s["plan_s"], abs=2)
    assert s["deadline_misses"] <= 0.1 * s["replans"]


def test_executed_tail_inside_the_limits(paper_case):
    e = paper_case.summary["executed_tail"]
    lim = e["limits"]
    assert e["max_abs_theta_deg"] <= max(abs(v) for v in lim["stall_deg"])
    assert e["max_abs_theta_dot_deg_s"] <= lim["max_rate_deg_s"]


@pytest.mark.slow
def test_servo_executed_reproduces_the_closed_loop(paper_case, tmp_path):
    """servo_executed.csv, executed by the true fish from rest at the pose in the reference
    model (tests/reference_model.py: the paper's equations in scipy alone, DOP853 at rtol
    1e-10, through scipy's not-a-knot spline of the frames), gives closed_loop.csv's path,
    which the tool's one simulated tank (fishocp.control.plant.Tank) wrote: within 1 mm (the
    issue's bar); the tank's RK4 at 2 ms is ~1e-9 m off, the servo spline's dependence on
    later frames ~1e-6 m, the reference's exact ‖v_c‖ at rest against the model's smoothed
    one far less than the bar."""
    import reference_model as ref

    out = write_closed_loop(paper_case, tmp_path / "cl", plots=False)
    frames = np.loadtxt(out / "servo_executed.csv", delimiter=",", skiprows=1)
    rec = np.genfromtxt(out / "closed_loop.csv", delimiter=",", names=True)
    s = json.loads((out / "closed_loop.json").read_text())
    # the re-plans' compute times are the machine's: in run.json (git-ignored), not the result
    run = json.loads((out / "run.json").read_text())
    assert "replan_time_s" not in s and run["timings"]["replan_time_s"]["median"] > 0
    assert "ms" not in s["message"] and "compute_s" not in (out / "replans.csv").read_text()
    assert len(run["replans_compute_s"]) == s["replans"]
    assert s["true_fish"]["C_D"] == 2.074
    true = true_fish(load_result(PLAN).problem.fish, PAPER_FISH).as_dict()
    x = ref.simulate(ref.servo_spline(frames[:, 0], frames[:, 1]),
                     load_result(PLAN).initial_state, rec["t"], true)
    err = np.hypot(x[0] - rec["X"], x[1] - rec["Y"])
    assert err.max() < 1e-3
    # the deviation column is the distance from the desired path where it is scored
    scored = np.isfinite(rec["X_desired"])
    dev = np.hypot(rec["X"] - rec["X_desired"], rec["Y"] - rec["Y_desired"])[scored]
    assert dev.max() == pytest.approx(s["max_deviation_m"], rel=1e-9)
    assert not scored[rec["t"] < s["runup_s"] - 1e-9].any()
    # the camera's file: every measurement, delivered latency_s after it was taken
    cam = np.loadtxt(out / "camera.csv", delimiter=",", skiprows=1)
    assert np.allclose(cam[:, 4] - cam[:, 0], 0.1)
    assert len(cam) == pytest.approx(30 * s["plan_s"], abs=31 * 0.1 + 1)


@pytest.mark.slow
def test_model_fish_is_left_on_its_plan():
    """On the model's own fish with a perfect camera the plan is exact: the controller keeps
    the fish within 0.5 mm of the plan's own open-loop deviation (what the correction's
    weight and the estimator's start at rest cost)."""
    cl = closed_loop(PLAN, camera=Camera(noise_m=0.0, noise_psi_rad=0.0))
    s = cl.summary
    assert abs(s["max_deviation_m"] - s["open_loop_max_deviation_m"]) < 5e-4
    shipped = json.loads((PLAN / "summary.json").read_text())
    assert s["open_loop_max_deviation_m"] == pytest.approx(shipped["max_deviation_m"],
                                                           abs=2e-4)


def _theta3(ctrl, corr, t):
    """θ, θ̇, θ̈ of the plan's tail with the correction ``corr`` at ``t`` [s]."""
    saved = ctrl._corr
    ctrl._corr = corr
    try:
        b = [ctrl._correction(t, nu)[0][0] for nu in range(3)]
        a = [ctrl._correction(t, nu)[1][0] for nu in range(3)]
    finally:
        ctrl._corr = saved
    p = ctrl._plan3(np.array([t]))[:, 0]
    return np.array([p[0] + b[0] + a[0] * p[0],
                     p[1] + b[1] + a[1] * p[0] + a[0] * p[1],
                     p[2] + b[2] + a[2] * p[0] + 2 * a[1] * p[1] + a[0] * p[2]])


def test_new_frames_join_the_running_ones_c2():
    """Each re-plan's tail continues the running one at its start: θ, θ̇ and θ̈ of the old and
    the new correction agree there (evaluated on the corrections, not on the frames); the
    frames before the join are untouched."""
    result = load_result(PLAN)
    true = true_fish(result.problem.fish, PAPER_FISH)
    from fishocp.model.fish import FishModel
    from fishocp.sim.simulate import simulate

    ctrl = Controller(result, camera=Camera(noise_m=0.0, noise_psi_rad=0.0))
    cmd0 = ctrl.initial_command()
    t_cam = np.arange(0.0, 4.0, 1 / 30)
    sim = simulate(FishModel(true), result.tail, result.initial_state, t_cam)
    joins = 0
    for t, x in zip(t_cam, sim.x):
        before, frames_before = ctrl._corr, ctrl.buffer.theta.copy()
        cmd = ctrl.update(t, x[0], x[1], x[2])
        if cmd is None:
            continue
        joins += 1
        old = _theta3(ctrl, before, cmd.t0)
        new = _theta3(ctrl, ctrl._corr, cmd.t0)
        scale = np.array([1.0, 10.0, 100.0])          # rad, rad/s, rad/s² of a 1 Hz stroke
        assert np.all(np.abs(new - old) / scale < 1e-9), (cmd.t0, old, new)
        k0 = int(round(cmd.t0 * ctrl.rate_hz))
        assert np.array_equal(ctrl.buffer.theta[:k0], frames_before[:k0])
        assert math.isclose(cmd.theta_deg[0], math.degrees(ctrl.buffer.theta[k0]))
    assert joins >= 6
    assert cmd0.seq == 0 and cmd0.t0 == 0.0 and cmd0.theta_deg[0] == 0.0


def test_a_missed_deadline_leaves_the_frames_running_and_is_counted():
    ctrl = Controller(PLAN)
    ctrl.initial_command()
    ctrl._solver.solve = lambda w, *a, **k: (w, "deadline", 0)
    before = ctrl.buffer.theta.copy()
    x0 = ctrl.result.initial_state
    cmds = [ctrl.update(t, x0[0], x0[1], x0[2]) for t in np.arange(0.0, 1.6, 1 / 30)]
    assert all(c is None for c in cmds)
    assert ctrl.deadline_misses == ctrl.replans == 3
    assert np.array_equal(ctrl.buffer.theta, before)


def test_re_plans_not_sent_are_counted_and_said():
    """A re-plan whose constraints cannot be kept is not sent: the frames already running
    stay (the true fish then swims the plan open loop, as the same fish beside it does), and
    the closed loop's line says how many were not sent."""
    class Failing(Controller):
        def _build(self):
            super()._build()
            self._solver.solve = lambda w, *a, **k: (w, "infeasible", 1)

    cl = closed_loop(PLAN, fish=PAPER_FISH, camera=Camera(), controller=Failing)
    s = cl.summary
    assert s["failures"] == s["replans"] == sum(r["status"] == "infeasible"
                                                for r in cl.replans) > 0
    assert f"{s['failures']} not sent" in s["message"]
    # nothing was sent: the closed loop is the open loop (RK4 at 2 ms against the simulation's
    # adaptive integrator: 7.7e-8 m apart as measured; 1e-6 m is that with room, and far below
    # the millimetres a single sent re-plan moves the fish)
    assert np.max(np.abs(cl.x[:, :2] - cl.x_open[:, :2])) < 1e-6


def test_out_of_order_measurement_is_ignored():
    ctrl = Controller(PLAN)
    ctrl.initial_command()
    x0 = ctrl.result.initial_state
    ctrl.update(0.2, x0[0], x0[1], x0[2])
    est = ctrl._x.copy()
    assert ctrl.update(0.1, x0[0] + 0.5, x0[1], x0[2]) is None
    assert np.array_equal(ctrl._x, est)


@pytest.mark.parametrize("args, key", [
    (["--fish", "fish.C_X=2"], "--fish"),
    (["--fish", "fish.C_D=-1"], "--fish"),
    (["--fish", "C_D"], "--fish"),
    (["--replan-hz", "0"], "--replan-hz"),
    (["--replan-hz", "60"], "--replan-hz"),
    (["--camera-hz", "nan"], "--camera-hz"),
    (["--latency-s", "-0.1"], "--latency-s"),
    (["--fish", "fish.C_D=2", "--sample", "fish.C_D=1:2"], "--sample"),
    (["--workers", "2"], "--workers"),
    (["--horizon-s", "0.3"], "--horizon-s"),
])
def test_bad_options_are_refused_before_any_work(run_cli, tmp_path, args, key):
    code, out, err = run_cli("closed-loop", PLAN, "--out", tmp_path / "cl", *args)
    assert code == 2
    assert err.count("\n") == 1 and key in err and "Traceback" not in err
    assert not (tmp_path / "cl").exists()


def test_a_users_folder_is_not_replaced(run_cli, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    code, _, err = run_cli("closed-loop", PLAN, "--out", mine)
    assert code == 2 and "--out" in err
    assert (mine / "notes.txt").read_text() == "mine"


def test_not_a_solve_folder(run_cli, tmp_path):
    code, _, err = run_cli("closed-loop", tmp_path, "--out", tmp_path / "cl")
    assert code == 2 and err.startswith("fishocp: error:")
    shutil.rmtree(tmp_path / "cl", ignore_errors=True)


def test_the_closed_loop_samples_and_round_trips_as_every_result(paper_case):
    """A closed loop is a result like the others: the state and the tail's names on its own
    grid (exactly the record there: closed_loop.csv's numbers), its largest deviation the
    summary's, and to_dict()/from_dict() through strict JSON giving back the same samples
    anywhere (between records too: the splines are rebuilt from the same record)."""
    from fishocp.control.record import ClosedLoopResult
    from fishocp.results.records import STATE_SAMPLES

    cl = paper_case
    assert set(STATE_SAMPLES) <= set(cl.names)
    s = cl.sample()
    assert np.array_equal(s["t"], cl.t) and np.array_equal(s["X"], cl.x[:, 0])
    assert np.max(np.abs(s["theta"] - cl.theta)) < 1e-12
    assert np.nanmax(s["deviation_m"]) == pytest.approx(cl.summary["max_deviation_m"],
                                                        rel=1e-12)
    back = ClosedLoopResult.from_dict(json.loads(json.dumps(cl.to_dict(), allow_nan=False)))
    g = np.linspace(cl.t[0], cl.t[-1], 1237)          # between the records
    a, b = cl.sample(grid=g), back.sample(grid=g)
    for n in cl.names:
        assert np.allclose(a[n], b[n], rtol=0, atol=1e-12, equal_nan=True), n
    assert (back.status, back.summary) == (cl.status, json.loads(json.dumps(cl.summary)))
    with pytest.raises(ValueError, match="it has X, Y"):
        cl.sample("speed")


def test_the_in_place_evaluator_gives_what_an_ordinary_call_gives():
    """The re-plan's functions are evaluated through CasADi's buffer interface
    (control._Evaluator); against CasADi's ordinary call of the same function, on a vector
    and a matrix output, to the last bit (the same arithmetic), twice (its buffers are
    reused), and a sparse output refused."""
    import casadi as ca

    from fishocp.control.replan import _Evaluator

    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y = ca.vertcat(ca.sin(x[0]) * p[0], x[1] ** 2 + p[1], x[2] * x[0])
    f = ca.Function("f", [x, p], [ca.densify(y), ca.densify(ca.jacobian(y, x))])
    ev = _Evaluator(f)
    rng = np.random.default_rng(1)
    for _ in range(2):
        a, b = rng.normal(size=3), rng.normal(size=2)
        v, J = ev(a, b)
        v0, J0 = (np.array(o) for o in f(a, b))
        assert v.shape == (3,) and J.shape == (3, 3)
        assert np.array_equal(v, v0.ravel()) and np.array_equal(J, J0)
    with pytest.raises(ValueError, match="not dense"):
        _Evaluator(ca.Function("g", [x], [ca.diag(x)]))


def test_a_plan_along_a_wall_holds_closed_loop_with_soft_margins():
    """results/tank_wall_margin (problems/tank_wall_margin.yaml: tank_wall planned with
    control.margin auto) rides the tank's margin line (the wall y = 0 plus 0.12 m) 3 mm
    inside.  With the camera's 1 mm noise the estimate is past that line at times; a re-plan
    with the margin as a hard row then finds no step and is not sent (before, on the C_D
    2.074 fish, camera seeds 0-9: 13.2, 96.8, 6.1, 68.3, 29.1, 73.8, 17.4, 5.0, 23.5 and 5.1
    mm, three within the tolerance; 5-46 of 47 re-plans not sent).  The margin is a soft row
    inside the wall itself: the re-plan steers back, and says by how much the estimate was
    past the line.

    Measured on seeds 0-9: nine within the tolerance (7.9 to 9.8 mm; seed 6: 10.06 mm), the
    true fish at most 3.3 mm past the margin line, no re-plan of 49 not sent.  The plain
    plan (results/tank_wall), which uses its whole rate limit, keeps the tolerance on three
    of these seeds (README, Closing the loop).  The bars: none more than 5 mm past the line
    (issue 39's bar); eight of ten within the tolerance and sending 95 % of their re-plans,
    one seed of room for another machine's last digits, which a closed loop amplifies (the
    hard margin gave three and two)."""
    from fishocp.api import load_result

    plan = load_result(ROOT / "results" / "tank_wall_margin")
    assert plan.problem.margin is not None and plan.status == "feasible"
    a0, a1, b0, b1 = plan.problem.tank.allowed          # the problem's own, not the held
    within = sent = 0
    for seed in range(10):
        cl = closed_loop(plan, fish=PAPER_FISH, camera=Camera(seed=seed))
        s = cl.summary
        past = max(float(np.max(b0 - cl.x[:, 1])), float(np.max(cl.x[:, 1] - b1)),
                   float(np.max(a0 - cl.x[:, 0])), float(np.max(cl.x[:, 0] - a1)))
        assert past <= 5e-3, (seed, past)
        # the closed loop's own check of the problem's constraints says the same
        from fishocp.spec.constraints import TANK_EDGE_SLACK_M

        if s["constraints_kept"]:
            assert past <= TANK_EDGE_SLACK_M
        else:
            assert max(v["by_m"] for v in s["constraint_breaches"]) == pytest.approx(past)
            assert "the true fish broke" in s["message"]
        assert s["executed_tail"]["within_limits"]
        within += s["within_tolerance"]
        sent += s["failures"] <= 0.05 * s["replans"]
        if s["breaches"]:
            assert "steered back across a margin" in s["message"]
            assert all(0 < v <= plan.problem.tank.margin
                       for v in s["largest_breach"].values())
    assert within >= 8 and sent >= 8, (within, sent)


def test_a_free_timing_is_scored_from_its_curve():
    """results/s_curve's timing is free: the closed loop cannot re-time the plan's s(t), so
    it is scored from the curve.  Checked against a brute-force nearest point of the curve
    (every 0.1 mm of it, no window: the S does not cross itself): the grid's 0.5 mm moves a
    distance by at most (0.25 mm)² / (2 · distance), 1e-5 m from 3 mm on; the timed
    deviation, which includes the along-track lag, is at least as large."""
    from fishocp.api import load_result

    plan = load_result(ROOT / "results" / "s_curve")
    cl = closed_loop(plan, fish=PAPER_FISH, camera=Camera(seed=0))
    s = cl.summary
    assert s["scored"] == "from the curve (free timing)" and "from the curve" in s["message"]
    g = plan.problem.geometry
    px, py = g.point(np.arange(0.0, g.length, 1e-4))
    Xd, _ = plan.desired(cl.t)
    scored = np.isfinite(Xd)
    X, Y = cl.x[scored, 0], cl.x[scored, 1]
    brute = np.sqrt(np.min((X[:, None] - px[None, :]) ** 2 + (Y[:, None] - py[None, :]) ** 2,
                           axis=1))
    dev = cl.sample(cl.t)["deviation_m"][scored]
    far = brute > 3e-3
    assert np.max(np.abs(dev[far] - brute[far])) < 1e-5
    assert s["max_deviation_m"] == pytest.approx(float(np.max(dev)), abs=1e-12)
    assert s["max_deviation_timed_m"] >= s["max_deviation_m"]


def test_a_robustness_study_scores_a_free_timing_from_its_curve():
    """The study's case on a free timing: the perturbed fish scored from the curve the plan's
    desired samples trace, checked against the brute-force nearest sample."""
    from fishocp.model.params import FishParams
    from fishocp.studies.cases import Plan, resimulate_case

    plan = Plan.from_folder(ROOT / "results" / "s_curve")
    assert plan.free_timing
    fish = {**plan.fish, "C_D": 2.074}
    row = resimulate_case(fish, plan, keep_path=False)
    from fishocp.model.fish import FishModel
    from fishocp.model.servo import servo_law
    from fishocp.sim.simulate import simulate

    sim = simulate(FishModel(FishParams(**fish)), servo_law(plan.t, np.radians(plan.theta_deg)),
                   plan.x0, plan.t_out)
    ok = np.isfinite(plan.X_desired)
    px, py = plan.X_desired[ok], plan.Y_desired[ok]
    X, Y = sim.x[ok, 0], sim.x[ok, 1]
    brute = np.sqrt(np.min((X[:, None] - px[None, :]) ** 2 + (Y[:, None] - py[None, :]) ** 2,
                           axis=1))
    # the window of arc length (0.1 m) holds the brute-force nearest sample unless the fish
    # lags more than that along the curve
    assert row["max_deviation_m"] == pytest.approx(float(np.max(brute)), abs=1e-9)
    timed = np.hypot(X - px, Y - py)
    assert row["max_deviation_m"] <= float(np.max(timed))
