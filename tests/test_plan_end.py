"""The plan's end is as sound as its middle (method.tail_out_s): scored a second past the
horizon along the path continued, the last stroke is chosen for what comes after it; the
servo frames of its last second swing no wider, and to no larger angle, than those of the
rest of the plan.  Measured on servo.csv (what the servo executes), each stroke's amplitude
as half the peak-to-peak angle over a one-second window (the 1 Hz stroke's period)."""
import json
import math

import numpy as np
import pytest

from conftest import PROBLEMS, read_servo, write_problem

S_CURVE = """
name: s_varying
horizon_s: 50
initial_state: free
path:
  type: waypoints
  timing: free
  points: [[0.0, 0.0], [0.15, 0.04], [0.3, 0.0], [0.45, -0.04], [0.6, 0.0]]
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: varying, amplitude_deg: varying, frequency_hz: 1.0,
        phase_deg: free}
"""


def last_second_against_the_rest(folder):
    """(largest |theta| of the last second, of the rest), (its amplitude, the rest's largest)
    [deg], from the servo frames after the run-up."""
    s = json.loads((folder / "summary.json").read_text())
    t, th = read_servo(folder)
    end, start = t[-1], s["runup_s"]
    last, rest = t >= end - 1.0, (t >= start) & (t < end - 1.0)
    windows = [0.5 * np.ptp(th[(t >= a) & (t <= a + 1.0)])
               for a in np.arange(start, end - 2.0 + 1e-9, 0.5)]
    return ((np.abs(th[last]).max(), np.abs(th[rest]).max()),
            (0.5 * np.ptp(th[last]), max(windows)))


@pytest.mark.slow
@pytest.mark.parametrize("case", ["tracked", "s_curve_varying"])
def test_the_last_second_swings_no_wider_than_the_rest(tmp_path, run_cli, case):
    if case == "tracked":
        f = PROBLEMS / "tracked.yaml"
    else:
        f = write_problem(tmp_path, S_CURVE)
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots", "--quiet")
    assert code == 0 and ": feasible" in out, out + err
    (peak_last, peak_rest), (amp_last, amp_rest) = last_second_against_the_rest(tmp_path / "r")
    print(f"{case}: last second |theta| {peak_last:.2f} deg (rest {peak_rest:.2f}), "
          f"amplitude {amp_last:.2f} deg (rest at most {amp_rest:.2f})")
    assert peak_last <= peak_rest + 1e-6 and amp_last <= amp_rest + 1e-6
    # the tail-out is scored, not planned for the servo: the frames end at the horizon
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    t, _ = read_servo(tmp_path / "r")
    assert math.isclose(t[-1], s["plan_s"], abs_tol=1e-9) and s["method"]["tail_out_s"] == 1.0


def test_the_tail_out_is_scored_where_the_last_stroke_is_free_and_the_path_goes_on(tmp_path):
    """A free or varying tail on an analytic path, a free timing's curve or time-stamped
    waypoints (which go on along their end tangent): scored past the horizon; a constant
    sinusoid (its last stroke is every stroke) or a run-up probe (the path's first seconds: no
    end): not; method.tail_out_s: 0 turns it off."""
    from fishocp.spec.problem import load_problem
    from fishocp.search.pipeline import build_ocp

    circle = "path: {type: circle, radius: 0.3, speed: 0.02}\n"
    free, sin = "tail: {law: {type: free}}\n", ("tail: {law: {type: sinusoid, amplitude_deg: "
                                                 "10, frequency_hz: 1}}\n")
    varying = ("tail: {law: {type: sinusoid, offset_deg: varying, amplitude_deg: 10, "
               "frequency_hz: 1}}\n")
    curve = ("path: {type: waypoints, timing: free, points: [[0, 0], [0.03, 0.01], [0.06, 0], "
             "[0.09, -0.01]]}\n")
    track = ("path: {type: waypoints, points: [[0, 0, 0], [2, 0.04, 0], [3, 0.06, 0.01], "
             "[4, 0.08, 0.02]]}\n")
    cases = [(circle + free, 1.0), (circle + varying, 1.0), (curve + varying, 1.0),
             (circle + sin, 0.0), (track + free, 1.0), (track + varying, 1.0),
             (circle + free + "method: {tail_out_s: 0}\n", 0.0)]
    for i, (text, want) in enumerate(cases):
        p = load_problem(write_problem(tmp_path, "horizon_s: 4\ninitial_state: free\n" + text,
                                       f"p{i}.yaml"))
        ocp = build_ocp(p, runup=0.0)
        assert ocp.tail_out == want and ocp.grid_end == ocp.horizon + want, (text, ocp.tail_out)
        assert build_ocp(p, runup=0.0, path_horizon=2.0).tail_out == 0.0   # a run-up probe


def test_the_walls_and_obstacles_hold_over_the_plan_not_its_tail_out(tmp_path):
    """The tail-out asks nothing of the fish: the tank's walls and an obstacle bound the
    plan's points (as the certificate checks them), none after the horizon — a path that ends
    facing a wall is not made harder by where its continuation would go."""
    from fishocp.transcribe.ocp import NX, Transcription
    from fishocp.spec.problem import load_problem
    from fishocp.search.pipeline import build_ocp, grid_for

    p = load_problem(write_problem(tmp_path, """
        horizon_s: 4
        initial_state: {X: 0.5, Y: 0.5, psi_deg: 0}
        runup_s: 0
        path: {type: line, start: [0.5, 0.5], speed: 0.02}
        tail: {law: {type: free}}
        tank: {x: [0, 5], y: [0, 1], obstacles: [{center: [3, 0.5], radius: 0.05}]}
    """))
    ocp = build_ocp(p)
    assert ocp.tail_out == 1.0
    tr = Transcription(ocp, grid_for(ocp, p.method))
    lbx = tr.lbx[tr.slices["x"]].reshape(NX, -1, order="F")
    plan = tr.t_points <= ocp.horizon + 1e-9
    assert np.all(np.isfinite(lbx[0, plan][1:])) and np.all(np.isinf(lbx[0, ~plan]))
    (c, sl), = tr.constraint_blocks
    assert sl.stop - sl.start == plan.sum()


REST_LINE = """
name: rest_line
horizon_s: 8
initial_state: free
end: {end}
path: {{type: line, speed: 0.02}}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {{type: free}}
"""


@pytest.mark.slow
def test_end_rest_brings_the_tail_to_rest_and_the_servo_file_ends_there(tmp_path, run_cli):
    """``end: rest``: the servo file's last frame is at the horizon with the tail straight and
    still (the B-spline's theta, theta_dot and theta_ddot 0 there: to round-off); the plan is
    certified as any other (its frames re-simulated from the fish's start); the summary and the
    verdict line say so, with the fish's speed as it glides on.  The same problem with
    ``end: swim`` ends mid-stroke."""
    import fishocp
    from conftest import independent_run

    out = tmp_path / "rest"
    code, stdout, err = run_cli("solve", write_problem(tmp_path, REST_LINE.format(end="rest")),
                                "--out", out, "--no-plots")
    assert code == 0, err
    assert "the tail at rest at the end (0 deg), the fish gliding at" in stdout + err   # details
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "feasible" and s["end"]["mode"] == "rest"
    t, th = read_servo(out)
    assert t[-1] == pytest.approx(s["plan_s"]) and abs(th[-1]) < 1e-6
    res = fishocp.load_result(out)
    assert abs(math.degrees(res.tail.theta_dot(np.array([s["plan_s"]]))[0])) < 1e-6
    assert abs(math.degrees(res.tail.theta_ddot(np.array([s["plan_s"]]))[0])) < 1e-4
    # the fish glides on at the speed the summary gives (an independent integration)
    x = independent_run(out, s["initial_state"], np.array([0.0, s["plan_s"]]))
    assert np.hypot(x[3, -1], x[4, -1]) == pytest.approx(s["end"]["speed_m_s"], abs=5e-4)
    swim = tmp_path / "swim"
    code, _, err = run_cli("solve", write_problem(tmp_path, REST_LINE.format(end="swim"),
                                                  "swim.yaml"), "--out", swim, "--no-plots")
    assert code == 0, err
    assert abs(read_servo(swim)[1][-1]) > 1.0            # mid-stroke: degrees from straight


@pytest.mark.parametrize("law,why", [
    ("{type: sinusoid, offset_deg: 0, amplitude_deg: free, frequency_hz: 1}",
     "a sinusoid of constant amplitude never stops"),
    ("{type: sinusoid, offset_deg: -5, amplitude_deg: varying, frequency_hz: 1}",
     "a constant offset other than 0 holds the tail bent"),
])
def test_end_rest_with_a_law_that_cannot_stop_is_refused_by_name(tmp_path, run_cli, law, why):
    doc = REST_LINE.format(end="rest").replace("{type: free}", law)
    code, stdout, err = run_cli("check", write_problem(tmp_path, doc))
    assert code == 2 and stdout == ""
    assert "end: rest needs a tail the solver can bring to rest" in err and why in err


def test_end_rest_is_accepted_with_a_varying_amplitude_and_swim_is_the_default():
    from fishocp.spec.problem import load_problem

    base = {"horizon_s": 4, "path": {"type": "line", "speed": 0.02}}
    law = {"type": "sinusoid", "offset_deg": 0, "amplitude_deg": "varying", "frequency_hz": 1}
    assert load_problem({**base, "end": "rest", "tail": {"law": law}}).end == "rest"
    assert load_problem({**base, "tail": {"law": law}}).end == "swim"
