"""The plan held inside for the closed loop (fishocp.search.tightened): beside a certified plan,
the same problem again with control.margin auto, from it; a result folder of its own,
tightened/, which closed-loop, live and tank-sim run by default."""
import json
import math

import numpy as np
import pytest

from conftest import independent_run, paper_circle, read_servo, write_problem
from fishocp.model.parts import MARGIN_AUTO_RATE_FRACTION, MARGIN_AUTO_TAIL_FRACTION

#: the problem's limits [deg, deg/s] (paper_circle)
STALL_DEG, RATE_DEG_S = 30.0, 200.0


def test_a_certified_plan_gets_a_tightened_plan_that_keeps_the_tightened_limits(
        tmp_path, run_cli):
    """The paper's circle, 6 s, the fish already swimming: the verdict is the plan itself
    (summary.json as without it), and tightened/ holds a plan certified against the stall
    bounds and the rate limit less control.margin auto's 5 % each.  Checked from its servo
    file alone: the frames inside 28.5 deg; the rate of the not-a-knot spline through them (the
    servo's, sampled at 1 kHz) inside 190 deg/s; and an independent re-simulation of the
    frames (scipy's DOP853, conftest) within the tolerance of the path, to the deviation
    tightened/summary.json certifies (0.1 mm: the two integrators' agreement on such plans)."""
    from scipy.interpolate import CubicSpline

    f = write_problem(tmp_path, paper_circle(6))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots")
    assert code == 0, err
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "feasible"
    held = tmp_path / "r" / "tightened"
    assert str(held) in out and "the plan held inside for the closed loop" in out
    t_info = s["tightened_plan"]
    assert t_info["status"] == "feasible" and t_info["folder"] == "tightened"
    assert t_info["margin"]["tail_deg"] == pytest.approx(MARGIN_AUTO_TAIL_FRACTION * STALL_DEG)
    assert t_info["margin"]["rate_deg_s"] == pytest.approx(MARGIN_AUTO_RATE_FRACTION * RATE_DEG_S)
    h = json.loads((held / "summary.json").read_text())
    assert h["status"] == "feasible" and h["control_margin"]["source"] == "auto"
    stall = STALL_DEG - t_info["margin"]["tail_deg"]
    rate = RATE_DEG_S - t_info["margin"]["rate_deg_s"]
    t_f, th = read_servo(held)
    assert np.abs(th).max() <= stall + 1e-6
    sp = CubicSpline(t_f, th, bc_type="not-a-knot")
    tt = np.arange(t_f[0], t_f[-1], 1e-3)
    assert np.abs(sp(tt, 1)).max() <= rate * (1 + 1e-3)
    sol = np.genfromtxt(held / "solution.csv", delimiter=",", names=True)
    x = independent_run(held, h["initial_state"], sol["t"])
    on = np.isfinite(sol["X_desired"])
    dev = np.hypot(x[0][on] - sol["X_desired"][on], x[1][on] - sol["Y_desired"][on])
    assert dev.max() <= h["tolerance_m"]
    assert dev.max() == pytest.approx(h["max_deviation_resimulated_m"], abs=1e-4)
    assert t_info["max_deviation_resimulated_m"] == pytest.approx(
        h["max_deviation_resimulated_m"], abs=1e-9)


@pytest.mark.parametrize("extra, why", [
    ("control: {tightened_plan: false}", "switched off"),
    ("control: {margin: auto}", "the plan is held inside already"),
])
def test_no_tightened_plan_where_the_problem_says_so(tmp_path, run_cli, extra, why):
    f = write_problem(tmp_path, paper_circle(4, extra))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots")
    assert code == 0, err
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "feasible", why
    assert not (tmp_path / "r" / "tightened").exists() and "tightened_plan" not in s, why


def test_a_bad_tightened_plan_key_is_refused(tmp_path, run_cli):
    f = write_problem(tmp_path, paper_circle(4, "control: {tightened_plan: maybe}"))
    code, out, err = run_cli("check", f)
    assert code == 2 and "control.tightened_plan" in err and "Traceback" not in err


def test_the_closed_loop_runs_the_tightened_plan_unless_plain(tmp_path, run_cli):
    """closed-loop of a result folder with tightened/ runs that plan (and says so); --plain
    runs the plan itself: their executed tails differ, and the tightened one keeps the
    problem's own limits (the re-plan corrects within them)."""
    f = write_problem(tmp_path, paper_circle(4))
    assert run_cli("solve", f, "--out", tmp_path / "r", "--no-plots")[0] == 0
    code, out, err = run_cli("closed-loop", tmp_path / "r", "--fish", "fish.C_D=2.074",
                             "--no-plots", "--out", tmp_path / "a")
    assert code in (0, 1) and f"running {tmp_path / 'r' / 'tightened'}" in err, err
    code, out, err2 = run_cli("closed-loop", tmp_path / "r", "--fish", "fish.C_D=2.074",
                              "--no-plots", "--plain", "--out", tmp_path / "b")
    assert code in (0, 1) and "running" not in err2
    a = json.loads((tmp_path / "a" / "closed_loop.json").read_text())
    b = json.loads((tmp_path / "b" / "closed_loop.json").read_text())
    assert a["executed_tail"]["within_limits"] and b["executed_tail"]["within_limits"]
    assert not math.isclose(a["max_deviation_m"], b["max_deviation_m"], rel_tol=1e-9)
