"""The tank: the closest path and the fish stay inside its walls (the NLP's bounds and the
certificate), a wall that is touched is named, a desired path through a wall is answered with
the closest path inside, simulate warns, and bad tank keys are refused."""
import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from conftest import write_problem
from fishocp.model.fish import FishModel
from fishocp.model.params import FishParams
from test_verdicts import read_servo

ALONG_WALL = """
horizon_s: 6
initial_state: free
tank: {{x: [0.0, 5.0], y: [0.0, 1.0]}}
path: {{type: line, start: [0.5, {y}], heading_deg: 0, speed: 0.02}}
tail:
  max_rate_deg_s: 200
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}}
method: {{starts: 2}}
"""
MARGIN = 0.12          # the default: l1 + l2 of Table I


def resimulated_path(folder):
    """The fish driven by the written servo.csv (not-a-knot spline, DOP853 at 1 kHz), from
    summary.json's initial state: (X, Y) — a second integrator, not the certificate's."""
    s = json.loads((folder / "summary.json").read_text())
    t_f, th = read_servo(folder)
    sp = CubicSpline(t_f, np.radians(th), bc_type="not-a-knot")
    f = FishModel(FishParams(**s["fish"])).f
    t = np.linspace(0.0, s["horizon_s"], int(s["horizon_s"] * 1000) + 1)
    sol = solve_ivp(lambda tt, x: np.array(f(x, sp(tt), sp(tt, 2))).ravel(),
                    (0.0, s["horizon_s"]), s["initial_state"], method="DOP853", t_eval=t,
                    rtol=1e-10, atol=1e-12, max_step=t_f[1] - t_f[0])
    assert sol.success
    return sol.y[0], sol.y[1]


def test_a_path_along_a_wall_stays_inside_and_names_the_wall(tmp_path, run_cli):
    """A line 5 mm outside the margin of the wall y = 0: the stroke's sideways wiggle would
    take the fish over it; the closest path keeps the margin at every instant (re-simulated
    by DOP853 from servo.csv) and tank.y (min wall) is active."""
    f = write_problem(tmp_path, ALONG_WALL.format(y=MARGIN + 0.005))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots")
    assert code == 0, err
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "feasible"
    assert "tank.y (min wall)" in s["active_constraints"]
    assert s["tank"]["closest_path_outside"] == [] and s["tank"]["desired_path_outside"] == []
    X, Y = resimulated_path(tmp_path / "r")
    # the NLP keeps 1 mm inside (WALL_BACKOFF_M); between its points and in the servo's
    # interpolation the fish may lose a fraction of that, never the margin
    assert Y.min() >= MARGIN - 1e-6
    plan = np.loadtxt(tmp_path / "r" / "solution.csv", delimiter=",", skiprows=1)
    assert plan[:, 2].min() >= MARGIN                    # the plan's Y column


@pytest.mark.slow
def test_a_desired_path_through_the_margin_gets_the_closest_path_inside(tmp_path, run_cli):
    """A line at y = 0.05 m, inside the 0.12 m margin: answered infeasible (it is 70 mm from
    the allowed region), the message says where the desired path leaves it, and the closest
    path stays inside."""
    f = write_problem(tmp_path, ALONG_WALL.format(y=0.05))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots")
    assert code == 0, err
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "infeasible" and "tank.y (min wall)" in s["active_constraints"]
    assert "leaves the tank's allowed region (tank.y (min wall), by 70 mm" in s["message"]
    left = s["tank"]["desired_path_outside"]
    assert left and left[0]["wall"] == "tank.y (min wall)" and left[0]["first_s"] == 0.0
    plan = np.loadtxt(tmp_path / "r" / "solution.csv", delimiter=",", skiprows=1)
    assert plan[:, 2].min() >= MARGIN
    assert s["max_deviation_m"] >= 0.07 - 0.005


def test_simulate_warns_when_the_fish_would_reach_a_wall(tmp_path, run_cli):
    """Fig. 3's tail law in a tank whose wall x = -0.5 the steady circle (R = 0.34 m about
    (0, 0.34)) drifts through within the minute."""
    f = write_problem(tmp_path, """
horizon_s: 60
tank: {x: [-0.5, 4.5], y: [-0.2, 0.8]}
tail: {law: {type: sinusoid, offset_deg: -9.5, amplitude_deg: 15.5, frequency_hz: 1.0}}
""")
    code, out, err = run_cli("simulate", f, "--out", tmp_path / "r", "--no-plots")
    assert code == 0
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    hits = s["tank"]["outside"]
    assert [h["wall"] for h in hits] == ["tank.x (min wall)"]
    traj = np.loadtxt(tmp_path / "r" / "trajectory.csv", delimiter=",", skiprows=1)
    first = traj[np.argmax(traj[:, 1] < -0.5 + MARGIN), 0]
    assert hits[0]["first_s"] == pytest.approx(first)
    assert f"tank.x (min wall) than the margin first at t = {first:.2f} s" in err


@pytest.mark.parametrize("tank, key, words", [
    ("{x: [0, 5]}", "tank.y", "missing"),
    ("{x: [5, 0], y: [0, 1]}", "tank.x", "[min, max] in m with min < max"),
    ("{x: [0, 5], y: [0, 1], margin_m: 0.5}", "tank.margin_m", "leaves no room"),
    ("{x: [0, 5], y: [0, 1], margin_m: 0.4995}", "tank.margin_m", "leaves no room"),
    ("{x: [0, 5], y: [0, 0.5], points: outline}", "tank.margin_m", "fish's reach"),
    ("{x: [0, 5], y: [0, 1], points: nose}", "tank.points", "center, outline"),
    ("{x: [0, 5], y: [0, 1], wall: 1}", "tank.wall", "unknown key"),
])
def test_bad_tank_keys_are_refused(tmp_path, run_cli, tank, key, words):
    f = write_problem(tmp_path, f"horizon_s: 5\ntank: {tank}\n"
                      "tail: {law: {type: sinusoid, amplitude_deg: 10, frequency_hz: 1}}\n")
    code, _, err = run_cli("simulate", f, "--out", tmp_path / "r")
    line = err.strip()
    assert code == 2 and "\n" not in line and key in line and words in line, line
    assert not (tmp_path / "r").exists()


def test_outline_keeps_the_centre_the_fish_s_reach_further_in():
    import fishocp
    base = {"horizon_s": 5, "tank": {"x": [0, 5], "y": [0, 1], "margin_m": 0.05}}
    c = fishocp.load_problem(base).tank
    o = fishocp.load_problem({**base, "tank": {**base["tank"], "points": "outline"}}).tank
    assert c.allowed == pytest.approx((0.05, 4.95, 0.05, 0.95))
    reach = max(0.13, 0.07 + 0.05)            # nose ahead; l1 + l2 behind (Table I)
    assert o.allowed == pytest.approx((0.05 + reach, 4.95 - reach, 0.05 + reach, 0.95 - reach))


def test_a_start_outside_the_tank_is_refused_before_any_work(tmp_path, run_cli):
    """The default start (rest at the origin) outside a tank whose walls are at x, y >= 1:
    exit 2 naming initial_state and the allowed region, instead of an undecided solve."""
    f = write_problem(tmp_path, "horizon_s: 3\ntank: {x: [1, 5], y: [1, 2]}\npath: {type: line, "
                      "start: [2, 1.5], speed: 0.02}\ntail: {law: {type: sinusoid, offset_deg: "
                      "free, amplitude_deg: free, frequency_hz: 1.0}}\n")
    code, _, err = run_cli("check", f)
    assert code == 2 and "initial_state: the fish starts at (0, 0) m, outside the tank" in err


def test_a_start_exactly_on_the_margin_is_not_refused_over_rounding():
    """0.1 + 0.02 is not 0.12 in floating point: a start exactly on the allowed region's edge
    (X = x_min + margin written as the user would) is inside, in every wall check (one slack,
    spec.TANK_EDGE_SLACK_M), while a start a micrometre outside is not."""
    from fishocp.spec.constraints import violations
    from fishocp.model.parts import TANK_EDGE_SLACK_M, TankSpec

    tank = TankSpec((0.1, 2.0), (0.1, 1.0), 0.02)
    assert tank.allowed[0] != 0.12                        # the rounding this is about
    assert violations(tank, [0.0], [0.12], [0.5]) == []
    assert violations(tank, [0.0], [0.12 - 1e-6], [0.5])[0]["wall"] == "tank.x (min wall)"
    assert TANK_EDGE_SLACK_M < 1e-6


def test_the_walls_are_constraints_stated_as_the_nlps_box_bounds():
    """The tank's four walls are constraints (fishocp.spec.constraints.Wall) like its obstacles:
    of_tank gives them first, each names its key, and the transcription's box bounds on X, Y
    at the plan's points are the allowed region less the back-off — what the walls' state
    bounds say, and nothing else bounds X, Y there (computed here from the tank itself)."""
    import math

    from fishocp.spec.constraints import CircularObstacle, Wall, of_tank
    from fishocp.model.fish import FishModel
    from fishocp.transcribe.ocp import Transcription
    from fishocp.transcribe.ocpproblem import WALL_BACKOFF_M, OcpProblem
    from fishocp.transcribe.grids import Grid
    from fishocp.model.paths import Line
    from fishocp.model.parts import FREE, LawSpec, TankSpec

    tank = TankSpec((0.0, 2.0), (0.0, 1.0), 0.1, obstacles=(((1.0, 0.5), 0.05),))
    cs = of_tank(tank)
    assert [type(c) for c in cs] == [Wall] * 4 + [CircularObstacle]
    assert [c.key for c in cs[:4]] == ["tank.x (min wall)", "tank.x (max wall)",
                                       "tank.y (min wall)", "tank.y (max wall)"]
    s = math.radians(30)
    ocp = OcpProblem(FishModel(), 3.0, Line((0.2, 0.3), 0.0, 0.02), 0.01, "free", (-s, s),
                     None, None, LawSpec("sinusoid", FREE, FREE, 1.0, FREE), tank=tank,
                     constraints=tuple(cs), lead_in=1.0)
    tr = Transcription(ocp, Grid(6))
    n = tr.npts
    lbx = (tr.lbx[tr.slices["x"]].reshape(6, n, order="F") * ocp.scales["x"][:, None])
    ubx = (tr.ubx[tr.slices["x"]].reshape(6, n, order="F") * ocp.scales["x"][:, None])
    pts = tr.in_plan
    b = WALL_BACKOFF_M
    assert np.allclose(lbx[0, pts], 0.1 + b) and np.allclose(ubx[0, pts], 1.9 - b)
    assert np.allclose(lbx[1, pts], 0.1 + b) and np.allclose(ubx[1, pts], 0.9 - b)
    # one row block per obstacle, none for a wall
    assert [c.key for c, _ in tr.constraint_blocks] == ["tank.obstacles[0]"]
