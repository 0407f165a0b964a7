"""Obstacles (tank.obstacles), the constraint type's proof: a path that swims past a 5 cm
obstacle with room is certified and the fish, re-simulated independently from servo.csv,
keeps the margin; a path whose wiggle would take it inside the margin is kept out by the NLP
and names the obstacle as active; a path through the obstacle is never feasible and its
verdict names tank.obstacles[0]."""
import json

import numpy as np
import pytest

from conftest import write_problem
from test_tank import MARGIN, resimulated_path

PAST = """
horizon_s: 6
initial_state: free
tank:
  x: [0.0, 2.0]
  y: [0.0, 1.0]
  obstacles: [{{center: [0.56, {cy}], radius: 0.05}}]
path: {{type: line, start: [0.5, 0.5], heading_deg: 0, speed: 0.02}}
tail:
  max_rate_deg_s: 200
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}}
method: {{starts: 2}}
"""
CENTER = np.array([0.56, 0.0])
CLEARANCE = 0.05 + MARGIN            # the obstacle's radius plus the tank's margin


def _solve(tmp_path, run_cli, cy, *extra):
    f = write_problem(tmp_path, PAST.format(cy=cy))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots", *extra)
    assert "Traceback" not in err, err
    return code, json.loads((tmp_path / "r" / "summary.json").read_text())


def _distance(X, Y, cy):
    return np.hypot(X - CENTER[0], Y - cy)


def test_a_path_past_an_obstacle_with_room_is_certified_and_keeps_the_margin(tmp_path,
                                                                           run_cli):
    """The obstacle's margin 3 cm from the line: certified; the independent DOP853 run of
    servo.csv never comes inside the margin (by more than the re-simulation's agreement with
    the certificate, 1e-6 m); the obstacle is in summary.json's tank and not active."""
    cy = 0.5 - CLEARANCE - 0.03
    code, s = _solve(tmp_path, run_cli, cy)
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert s["tank"]["obstacles"][0]["key"] == "tank.obstacles[0]"
    assert "tank.obstacles[0]" not in s["active_constraints"]
    X, Y = resimulated_path(tmp_path / "r")
    assert _distance(X, Y, cy).min() >= CLEARANCE - 1e-6


def test_a_wiggle_into_the_obstacles_margin_is_kept_out_and_named(tmp_path, run_cli):
    """The margin 2 mm below the line: the stroke's sideways wiggle would take the fish
    inside it; the closest path keeps it at every instant (the plan's samples and the
    independent re-simulation), within the tolerance, and names tank.obstacles[0] active."""
    cy = 0.5 - CLEARANCE - 0.002
    code, s = _solve(tmp_path, run_cli, cy)
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert "tank.obstacles[0]" in s["active_constraints"]
    X, Y = resimulated_path(tmp_path / "r")
    assert _distance(X, Y, cy).min() >= CLEARANCE - 1e-6
    plan = np.loadtxt(tmp_path / "r" / "solution.csv", delimiter=",", skiprows=1)
    assert _distance(plan[:, 1], plan[:, 2], cy).min() >= CLEARANCE


@pytest.mark.slow
def test_a_path_through_an_obstacle_is_never_feasible_and_names_it(tmp_path, run_cli):
    """The line through the obstacle's centre: the closest path goes around it (at least the
    clearance, 170 mm, from the line there), the verdict is not feasible and names
    tank.obstacles[0], in the message and among the active constraints."""
    code, s = _solve(tmp_path, run_cli, 0.5, "--no-suggest")
    assert s["status"] != "feasible"
    assert "tank.obstacles[0]" in s["message"]
    left = s["tank"]["desired_path_outside"]
    assert left and left[0]["wall"] == "tank.obstacles[0]"
    if s["status"] == "infeasible":
        assert "tank.obstacles[0]" in s["active_constraints"]
        plan = np.loadtxt(tmp_path / "r" / "solution.csv", delimiter=",", skiprows=1)
        assert _distance(plan[:, 1], plan[:, 2], 0.5).min() >= CLEARANCE
        assert s["max_deviation_m"] >= CLEARANCE - 0.02


@pytest.mark.parametrize("obstacles, key, words", [
    ("[{center: [0.5, 0.5]}]", "tank.obstacles[0].radius", "missing"),
    ("[{center: [0.5, 0.5], radius: -1}]", "tank.obstacles[0].radius", "must be > 0"),
    ("[{center: [9, 0.5], radius: 0.05}]", "tank.obstacles[0].center", "outside the tank"),
    ("[{center: [0.5], radius: 0.05}]", "tank.obstacles[0].center", "[x, y]"),
    ("{center: [0.5, 0.5], radius: 0.05}", "tank.obstacles", "a list"),
    ("[{center: [0.5, 0.5], radius: 0.05, height: 1}]", "tank.obstacles[0]", "height"),
])
def test_bad_obstacles_are_refused_by_key(tmp_path, run_cli, obstacles, key, words):
    f = write_problem(tmp_path, "horizon_s: 2\ninitial_state: free\n"
                      f"tank: {{x: [0, 2], y: [0, 1], obstacles: {obstacles}}}\n"
                      "path: {type: line, start: [0.2, 0.2], speed: 0.02}\n"
                      "tail: {law: {type: free}}\n")
    code, _, err = run_cli("check", f)
    assert code == 2 and key in err and words in err and "Traceback" not in err


def test_a_start_inside_an_obstacles_margin_is_refused(tmp_path, run_cli):
    f = write_problem(tmp_path, "horizon_s: 2\ninitial_state: {X: 0.5, Y: 0.55}\n"
                      "tank: {x: [0, 2], y: [0, 1], obstacles: [{center: [0.5, 0.5], "
                      "radius: 0.05}]}\n"
                      "path: {type: line, start: [0.5, 0.55], speed: 0.02}\n"
                      "tail: {law: {type: free}}\n")
    code, _, err = run_cli("check", f)
    assert code == 2 and "tank.obstacles[0]" in err and "initial_state" in err


def test_a_path_through_an_obstacles_margin_is_infeasible_by_geometry_before_any_solve(
        tmp_path, run_cli):
    """A line straight through an obstacle (radius 0.03 m, the default margin 0.12 m): the
    desired path passes 150 mm inside the margin, which the fish's centre of mass must keep
    out of: `check` says so at once (no NLP is built: the solver's status says it was not
    run), names tank.obstacles[0] and the overlap, says what would fix it, and offers no
    speed.  The overlap is the geometry's: margin + radius - distance = 0.15 m."""
    import shutil

    from conftest import ROOT

    f = tmp_path / "p.yaml"
    shutil.copy(ROOT / "benchmarks" / "cases" / "line_through_obstacle.yaml", f)
    code, out, err = run_cli("check", f)
    assert code == 1
    assert "passes 150 mm inside tank.obstacles[0]'s margin" in out
    assert "move the path" in out and "swimmable at" not in out and "Ipopt" not in out
