"""From where the fish is put to the path: whole runs of a run-up from rest, a free timing along
a drawn curve and a suggestion, each checked by an independent computation (scipy's DOP853 on
the written servo.csv, the path recomputed here)."""
import csv
import json
import math

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson
from scipy.interpolate import CubicSpline

from conftest import details, independent_run, read_servo, write_problem
from test_verdicts import assert_frames_inside_limits

#: the paper's circle (problems/circle.yaml's), a fish put at rest 0.1 m behind its start
#: facing along it, with a free tail; 8 s of the circle (the full 20 s is circle.yaml's run)
BEHIND_THE_CIRCLE = """
horizon_s: 8
initial_state: {X: -0.1, Y: -0.3413, psi_deg: 0}
path: {type: circle, center: [0, 0], radius: 0.3413, speed: 0.0206, direction: ccw,
       start_angle_deg: -90}
tail: {stall_deg: 30, max_rate_deg_s: 200, law: {type: free}}
"""


def read_solution(folder):
    with open(folder / "solution.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows])
            for k in rows[0]}


def circle_at(t, runup):
    """The paper's circle (R 0.3413 m, 0.0206 m/s, ccw from -90 deg) at the servo clock's
    times ``t``, its own clock starting at ``runup`` [s]."""
    a = -math.pi / 2 + 0.0206 / 0.3413 * (t - runup)
    return 0.3413 * np.cos(a), 0.3413 * np.sin(a)


@pytest.mark.slow
def test_a_fish_at_rest_behind_the_circle_is_certified_with_a_runup(tmp_path, run_cli):
    """The run-up takes the fish from rest at its pose onto the circle: feasible with a run-up
    of at most 5 s (the fish covers 0.1 m from rest in about 3 s with a full stroke); the
    servo file starts with the tail at rest; DOP853 on servo.csv from rest at the pose stays
    within the tolerance of the circle from runup_s on (the circle's clock starting there),
    within 0.1 mm of the certificate's own figure; every frame inside the limits."""
    f = write_problem(tmp_path, BEHIND_THE_CIRCLE)
    out = tmp_path / "o"
    code, stdout, err = run_cli("solve", f, "--out", out, "--no-plots")
    assert code == 0 and "Traceback" not in err, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "feasible", s["message"]
    T = s["runup_s"]
    assert 0 < T <= 5.0 and abs(T / 0.25 - round(T / 0.25)) < 1e-9
    assert s["starts_from_rest"] and s["tail_starts_at_rest"] and "run-up" in stdout
    meta = json.loads((out / "servo_meta.json").read_text())
    assert meta["starts_from_rest"] and meta["runup_s"] == T
    assert (meta["pose"]["X_m"], meta["pose"]["Y_m"], meta["pose"]["psi_deg"]) == (-0.1, -0.3413, 0)
    t_f, th = read_servo(out)
    assert t_f[0] == 0 and th[0] == 0 and abs(th[1]) < 1e-3    # at rest: 0 deg, and starting slowly
    assert t_f[-1] >= T + 8 - 1e-9
    t = np.linspace(0.0, T + 8, int(round((T + 8) * 1000)) + 1)
    x = independent_run(out, [-0.1, -0.3413, 0, 0, 0, 0], t)
    on = t >= T
    X, Y = circle_at(t[on], T)
    dev = np.hypot(x[0][on] - X, x[1][on] - Y)
    assert dev.max() <= s["tolerance_m"]
    assert abs(dev.max() - s["certificate"]["max_deviation_resimulated_m"]) < 1e-4
    assert_frames_inside_limits(out)
    sol = read_solution(out)
    assert sol["t"][0] == 0 and np.all(np.isnan(sol["X_desired"][sol["t"] < T - 1e-9]))
    assert np.all(np.isfinite(sol["X_desired"][sol["t"] >= T]))


def arc_length_curve(points):
    """The interpolating cubic (chord-length parametrised) through ``points`` by its arc
    length, computed here: Simpson's rule on 20,000 samples of |r'(u)|."""
    p = np.asarray(points, float)
    chord = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    sx, sy = CubicSpline(chord, p[:, 0]), CubicSpline(chord, p[:, 1])
    u = np.linspace(0, chord[-1], 20001)
    arc = cumulative_simpson(np.hypot(sx(u, 1), sy(u, 1)), x=u, initial=0.0)

    def at(s):
        uu = np.interp(s, arc, u)
        return sx(uu), sy(uu)
    return arc[-1], at


@pytest.mark.slow
def test_a_drawn_s_curve_with_free_timing_is_certified(tmp_path, run_cli):
    """Waypoints without times, timing free: the tool chooses the pace.  DOP853 on servo.csv
    stays within the tolerance of the curve's point at the reported progress s_m (the curve
    recomputed here by its arc length) while s_m is on the curve, and the fish comes within
    the tolerance of the curve's end by the horizon; the verdict line says how long it takes."""
    pts = [[0, 0], [0.1, 0.03], [0.2, 0.0], [0.3, -0.03], [0.4, 0.0]]
    f = write_problem(tmp_path, f"""
        horizon_s: 20
        initial_state: free
        path: {{type: waypoints, timing: free, points: {pts}}}
        tail: {{stall_deg: 30, max_rate_deg_s: 200, law: {{type: free}}}}
    """)
    out = tmp_path / "o"
    code, stdout, err = run_cli("solve", f, "--out", out, "--no-plots")
    assert code == 0 and "Traceback" not in err, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "feasible", s["message"]
    L, at = arc_length_curve(pts)
    timing = s["timing"]
    assert timing["length_m"] == pytest.approx(L, abs=1e-5)
    assert 0 < timing["duration_s"] <= 20 and timing["mean_speed_m_s"] == pytest.approx(
        L / timing["duration_s"])
    assert "the fish takes" in stdout and "m/s mean" in stdout
    sol = read_solution(out)
    assert np.all(np.diff(sol["s_m"]) >= -1e-9)                   # non-decreasing progress
    assert sol["speed_m_s"].min() >= -1e-9 and sol["speed_m_s"].max() <= 0.1 + 1e-9
    t = np.linspace(0.0, sol["t"][-1], int(round(sol["t"][-1] * 1000)) + 1)
    x = independent_run(out, s["initial_state"], t)
    s_m = CubicSpline(sol["t"], sol["s_m"])(t)
    on = s_m <= L
    X, Y = at(s_m[on])
    assert np.max(np.hypot(x[0][on] - X, x[1][on] - Y)) <= s["tolerance_m"]
    end = np.hypot(x[0] - pts[-1][0], x[1] - pts[-1][1])
    assert end.min() <= s["tolerance_m"]


@pytest.mark.slow
def test_a_circle_too_fast_is_infeasible_with_a_speed_that_check_confirms(tmp_path, run_cli):
    """The clockwise 0.25 m circle at 0.03 m/s with the 1 Hz sinusoid's offset and amplitude
    free: infeasible, and the line says what to change: the fastest certified speed, a
    slower one than asked, and not the next faster one tried; `fishocp check` with that speed
    is feasible, and with the one it was not certified at, not."""
    text = """
        horizon_s: 10
        initial_state: free
        path: {{type: circle, radius: 0.25, speed: {v}, direction: cw}}
        tail: {{law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1}}}}
    """
    code, out, err = run_cli("check", write_problem(tmp_path, text.format(v=0.03), "a.yaml"))
    assert code == 1 and "swimmable at path.speed " in out, out
    out = details(err)                   # the whole line: the speed not certified too
    v = float(out.split("swimmable at path.speed ")[1].split(" m/s")[0])
    bad = float(out.split("not at path.speed ")[1].split(" m/s")[0])
    assert 0.01 < v < bad <= 0.03 and bad / v <= 1.05 + 1e-9
    assert run_cli("check", write_problem(tmp_path, text.format(v=v), "b.yaml"))[0] == 0
    assert run_cli("check", write_problem(tmp_path, text.format(v=bad), "c.yaml"),
                   "--no-suggest")[0] == 1


def test_no_runup_keeps_the_law_from_the_first_frame_and_says_so(tmp_path, run_cli):
    """runup_s: 0 at rest: the tail law as it is from t = 0 (the old behaviour); the servo then
    starts the stroke with a step, and the solve's warning says so and how to avoid it."""
    out = tmp_path / "o"
    code, stdout, err = run_cli("solve", write_problem(tmp_path, """
        horizon_s: 4
        runup_s: 0
        initial_state: {X: 0.0, Y: -0.3413}
        path: {type: circle, radius: 0.3413, speed: 0.0206}
        tail: {law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1,
                     phase_deg: free}}
        method: {starts: 1}
    """), "--out", out, "--no-plots", "--no-suggest")
    s = json.loads((out / "summary.json").read_text())
    assert code == 0 and s["runup_s"] == 0 and s["starts_from_rest"]
    assert not s["tail_starts_at_rest"]
    t_f, th = read_servo(out)
    assert abs(th[0]) > 0.5
    assert (f"the servo file starts the tail at {th[0]:.3g} deg with the fish at rest "
            "(runup_s: 0)") in err
