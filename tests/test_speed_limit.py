"""A limit on the body's speed (limits.max_speed_m_s), a constraint of the state's velocities
added as one class and its schema entry: a limit the plan can keep is certified and the fish
re-simulated by the reference model (tests/reference_model.py, nothing of fishocp) keeps it;
a limit below what the path needs is infeasible by geometry, the figure it names checked
against the line's own arithmetic; the closed loop's re-plan states the limit's rows."""
import json

import numpy as np
import pytest

import reference_model as ref
from conftest import write_problem

LINE = """
horizon_s: 6
initial_state: free
limits: {{max_speed_m_s: {v}}}
path: {{type: line, start: [0.5, 0.5], heading_deg: 0, speed: 0.02}}
tail:
  max_rate_deg_s: 200
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}}
"""


def test_a_limit_the_plan_can_keep_is_certified_and_the_reference_fish_keeps_it(tmp_path,
                                                                              run_cli):
    """0.03 m/s, below the 0.034 m/s the stroke's sway reaches without it (the body's speed
    is the norm of its surge and sway): certified within the tolerance, the limit named
    active and in summary.json; the reference fish of servo.csv never swims faster than the
    limit (to 1e-6 m/s, the reference's agreement with the certificate) and stays within the
    tolerance of the line."""
    f = write_problem(tmp_path, LINE.format(v=0.03))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots", "--no-suggest")
    assert "Traceback" not in err, err
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert "limits.max_speed_m_s" in s["active_constraints"]
    assert s["limits"]["max_speed_m_s"] == 0.03
    assert "and limits.max_speed_m_s" in s["certificate"]["message"]
    t = np.linspace(0.0, 6.0, 6001)
    x = ref.result_run(tmp_path / "r", t)
    assert np.hypot(x[3], x[4]).max() <= 0.03 + 1e-6
    # summary.json's figure is the certificate's, at its output samples (100 Hz); the 1 kHz
    # reference finds the peak between them: the speed's ripple (twice the 1 Hz stroke, a few
    # mm/s) rises at most 2e-3 of it between samples 0.01 s apart, ~1e-5 m/s
    assert s["body_speed"]["executed_max_m_s"] == pytest.approx(np.hypot(x[3], x[4]).max(),
                                                                abs=2e-5)
    dev = np.hypot(x[0] - (0.5 + 0.02 * t), x[1] - 0.5)
    assert dev.max() <= s["tolerance_m"] + 1e-6


def test_a_limit_below_the_paths_speed_is_infeasible_by_geometry_and_named(tmp_path, run_cli):
    """0.015 m/s on a 0.02 m/s line of 6 s: the path's ends are 0.12 m apart, the fish can
    swim 0.09 m and be 10 mm off at each end, so it falls 10 mm short; the limit it would
    need is (0.12 - 0.02) / 6 = 0.0167 m/s.  Said before any solve, by key."""
    f = write_problem(tmp_path, LINE.format(v=0.015))
    code, out, err = run_cli("check", f)
    assert code == 1 and "Traceback" not in err
    assert "limits.max_speed_m_s (0.015 m/s)" in out and "by 10 mm" in out
    assert "at least 0.0167 m/s" in out and "Ipopt" not in out


def test_a_limit_just_above_what_the_path_needs_is_no_geometric_fact(tmp_path, run_cli):
    """0.0168 m/s, just above the 0.0167 m/s the line needs: no fact is claimed (the
    search decides), so the geometric test does not refuse what it cannot prove."""
    from fishocp import load_problem
    from fishocp.search.facts import geometric_facts

    f = write_problem(tmp_path, LINE.format(v=0.0168))
    assert geometric_facts(load_problem(f)) == ""


@pytest.mark.parametrize("text, key, words", [
    ("limits: {max_speed_m_s: 0}\n", "limits.max_speed_m_s", "> 0"),
    ("limits: {max_speed_m_s: fast}\n", "limits.max_speed_m_s", "number"),
    ("limits: {max_speed: 0.02}\n", "limits.max_speed", "unknown key"),
])
def test_bad_limits_are_refused_by_key(tmp_path, run_cli, text, key, words):
    f = write_problem(tmp_path, "horizon_s: 2\npath: {type: line, speed: 0.02}\n" + text)
    code, _, err = run_cli("check", f)
    assert code == 2 and key in err and words in err and "Traceback" not in err, err


def test_the_closed_loops_replan_states_the_limit(tmp_path):
    """The re-plan's constraints are the problem's one list: the limit is among them, as a
    row on the predicted velocities."""
    import fishocp
    from fishocp.control.controller import Controller
    from fishocp.spec.constraints import SpeedLimit

    f = write_problem(tmp_path, LINE.format(v=0.03))
    result = fishocp.solve(f, progress=False, suggest=False)
    assert result.feasible
    cons = Controller(result)._constraints
    assert [c for c in cons if isinstance(c, SpeedLimit)] == [SpeedLimit(0.03)]
