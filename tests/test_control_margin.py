"""``control.margin``: a plan held inside the problem's own constraints, so the closed loop has
room for feedback.  The tightened limits are checked on the servo file itself (its frames'
angles and their finite-difference rates, which can only understate the spline's rate), the
certificate by the reference model (tests/reference_model.py, nothing of fishocp), and the
closed loop against the problem's own limits; bad margins are refused by key before any work."""
import json
import math

import numpy as np
import pytest

import reference_model as ref
from conftest import write_problem
from fishocp.cli.main import main
from fishocp.errors import ProblemError
from fishocp.spec.problem import parse_problem

#: a 6 s line swum already swimming; its sinusoid's amplitude is free.  Without a margin the
#: plan's stroke reaches 14.9 deg (measured: `fishocp solve` of LINE with no control key)
LINE = """
horizon_s: 6
initial_state: free
path: {{type: line, start: [0.5, 0.5], heading_deg: 0, speed: 0.02}}
{control}
tail:
  max_rate_deg_s: 200
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}}
"""
TANK = "tank: {x: [0, 1], y: [0, 1], margin_m: 0.05}\n"


def servo(folder):
    d = np.genfromtxt(folder / "servo.csv", delimiter=",", names=True)
    return d["t"], d["theta_deg"]


@pytest.fixture(scope="module")
def plain_and_held(tmp_path_factory):
    """The line solved without a margin and with 16.5 deg off each stall bound (30 -> 13.5)
    and 100 deg/s off the rate limit (200 -> 100)."""
    d = tmp_path_factory.mktemp("margin")
    out = {}
    with pytest.MonkeyPatch.context() as mp:            # a cache of its own, never the user's
        mp.setenv("FISHOCP_CACHE", str(d / "cache"))
        for name, control in (("plain", ""),
                              ("held", "control: {margin: {tail_deg: 16.5, rate_deg_s: 100}}")):
            f = write_problem(d, LINE.format(control=control), f"{name}.yaml")
            code = main(["solve", str(f), "--out", str(d / name), "--no-plots",
                         "--no-suggest"])
            out[name] = (code, d / name, json.loads((d / name / "summary.json").read_text()))
    return out


def test_a_held_plan_keeps_the_tightened_limits_and_is_certified(plain_and_held):
    """The plain plan's stroke goes past 13.5 deg, so the margin binds; the held plan's servo
    frames stay inside 13.5 deg (to 1e-6 deg, the frames' print precision) and their rate
    under 100 deg/s, the reference fish of servo.csv stays within the tolerance of the line
    (to 1e-6 m, the reference's agreement with the certificate), and the verdict says so."""
    code, _, _ = plain_and_held["plain"]
    _, plain = servo(plain_and_held["plain"][1])
    assert code == 0 and np.abs(plain).max() > 13.5 + 0.5
    code, folder, s = plain_and_held["held"]
    assert code == 0 and s["status"] == "feasible", s["message"]
    t, th = servo(folder)
    assert np.abs(th).max() <= 13.5 + 1e-6
    assert np.abs(np.diff(th) / np.diff(t)).max() <= 100.0
    assert s["control_margin"] == {"source": "set", "walls_m": 0.0, "tail_deg": 16.5,
                                   "rate_deg_s": 100.0}
    assert "feasible with the closed loop's margin" in s["message"]
    assert "tail 16.5 deg, rate 100 deg/s" in s["message"]
    tt = np.linspace(0.0, 6.0, 3001)
    x = ref.result_run(folder, tt)
    dev = np.hypot(x[0] - (0.5 + 0.02 * tt), x[1] - 0.5)
    assert dev.max() <= s["tolerance_m"] + 1e-6


def test_the_closed_loop_corrects_within_the_problems_own_limits(plain_and_held):
    """The plan is held inside; the re-plan's corrections may use the margin, so the closed
    loop's limits are the problem's own (stall 30 deg, 200 deg/s), and the problem loaded
    from the folder carries the margin, not a tightened tail."""
    from fishocp.api import load_result

    res = load_result(plain_and_held["held"][1])
    assert math.degrees(res.problem.tail.stall_max) == pytest.approx(30.0)
    assert math.degrees(res.problem.tail.max_rate) == pytest.approx(200.0)
    assert math.degrees(res.problem.margin.tail) == pytest.approx(16.5)
    planned = res.problem.planned()
    assert math.degrees(planned.tail.stall_max) == pytest.approx(13.5)
    assert math.degrees(planned.tail.stall_min) == pytest.approx(-13.5)
    assert math.degrees(planned.tail.max_rate) == pytest.approx(100.0)
    assert planned.planned() is planned           # held once, not twice


def parse(tmp_path, text):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    return parse_problem(text, f)


def test_auto_is_sized_from_the_camera_and_the_limits(tmp_path):
    """auto, with a tank: 3 x the camera's 1 mm noise on the walls' margin (0.05 -> 0.053 m),
    5 % of the 30 deg stall half range (1.5 deg) and 5 % of 200 deg/s (10 deg/s); without a
    tank there are no walls to widen."""
    p = parse(tmp_path, LINE.format(control="control: {margin: auto}\n" + TANK))
    held = p.planned()
    assert math.degrees(held.tail.stall_max) == pytest.approx(28.5)
    assert math.degrees(held.tail.max_rate) == pytest.approx(190.0)
    assert held.tank.margin == pytest.approx(0.053)
    assert p.tank.margin == pytest.approx(0.05) and math.degrees(p.tail.stall_max) == pytest.approx(30)
    q = parse(tmp_path, LINE.format(control="control: {margin: auto}"))
    assert q.margin.walls == 0.0 and q.planned().tank is None
    assert parse(tmp_path, LINE.format(control="control: {margin: none}")).margin is None
    assert parse(tmp_path, LINE.format(control="")).margin is None


def test_an_asymmetric_stall_is_narrowed_each_side(tmp_path):
    text = LINE.format(control="control: {margin: {tail_deg: 2}}").replace(
        "max_rate_deg_s: 200", "max_rate_deg_s: 200\n  stall_deg: [-20, 30]")
    held = parse(tmp_path, text).planned()
    assert [math.degrees(held.tail.stall_min), math.degrees(held.tail.stall_max)] == \
        pytest.approx([-18.0, 28.0])


@pytest.mark.parametrize("control, key, phrase", [
    ("control: {margin: autoo}", "control.margin", "did you mean 'auto'"),
    ("control: {margin: 3}", "control.margin", "must be none, auto or a mapping"),
    ("control: {margin: {walls_m: 0.01}}", "control.margin.walls_m", "no tank"),
    ("control: {margin: {tail_deg: 30}}", "control.margin.tail_deg", "no stall range"),
    ("control: {margin: {rate_deg_s: 200}}", "control.margin.rate_deg_s", "leaves no rate"),
    ("control: {margin: {tail: 1}}", "control.margin.tail", ""),
    ("control: {margin: {walls_m: 0.5}}\n" + TANK, "control.margin.walls_m", "leaves no room"),
    ("control: {margn: auto}", "control.margn", ""),
])
def test_a_bad_margin_is_refused_by_key_before_any_work(tmp_path, run_cli, control, key,
                                                        phrase):
    f = write_problem(tmp_path, LINE.format(control=control))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r")
    assert code == 2 and "Traceback" not in err
    assert err.count("\n") == 1 and key in err and phrase in err, err
    assert not (tmp_path / "r").exists()


def test_a_rate_margin_needs_a_rate_limit(tmp_path):
    text = LINE.format(control="control: {margin: {rate_deg_s: 5}}").replace(
        "max_rate_deg_s: 200\n  ", "")
    with pytest.raises(ProblemError) as exc:
        parse(tmp_path, text)
    assert exc.value.key == "control.margin.rate_deg_s" and "not set" in exc.value.message
