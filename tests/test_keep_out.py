"""Keep-out zones (tank.keep_out), a constraint added as one class and its schema entries: the
polygon's distance against the analytic one of a rectangle and a sampled boundary; its NLP row
never lets a point closer than the margin; a path past a zone with room is certified, and the
fish re-simulated by the reference model (tests/reference_model.py, nothing of fishocp)
keeps the margin; a path whose wiggle reaches into the margin is held off and names the zone
active; a path through a zone is infeasible by geometry; bad zones are refused by key."""
import json

import casadi as ca
import numpy as np
import pytest

import reference_model as ref
from conftest import write_problem
from fishocp.spec.constraints import KEEP_OUT_SMOOTHING_M, PolygonKeepOut

MARGIN = 0.12                        # the tank's default margin, the fish's l1 + l2 [m]
#: a rectangle (x0, x1, y0, y1) [m]
RECT = (0.55, 0.60, 0.25, 0.378)

PAST = """
horizon_s: 6
initial_state: free
tank:
  x: [0.0, 2.0]
  y: [0.0, 1.0]
  keep_out: [{{polygon: [[{x0}, {y0}], [{x1}, {y0}], [{x1}, {y1}], [{x0}, {y1}]]}}]
path: {{type: line, start: [0.5, 0.5], heading_deg: 0, speed: 0.02}}
tail:
  max_rate_deg_s: 200
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}}
method: {{starts: 2}}
"""


def rect_distance(X, Y, rect=RECT):
    """The signed distance [m] from an axis-aligned rectangle, analytically: outside the
    Euclidean distance, inside minus the distance to the nearest side."""
    x0, x1, y0, y1 = rect
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    dx = np.maximum.reduce([x0 - X, np.zeros_like(X), X - x1])
    dy = np.maximum.reduce([y0 - Y, np.zeros_like(Y), Y - y1])
    inside = (dx == 0) & (dy == 0)
    depth = np.minimum.reduce([X - x0, x1 - X, Y - y0, y1 - Y])
    return np.where(inside, -depth, np.hypot(dx, dy))


def _zone(rect=RECT, margin=MARGIN):
    x0, x1, y0, y1 = rect
    return PolygonKeepOut(((x0, y0), (x1, y0), (x1, y1), (x0, y1)), margin)


def test_the_distance_is_the_rectangles_and_a_sampled_triangles():
    """Against the analytic distance of a rectangle (to 1e-12 m), and against a triangle's
    boundary sampled every 1e-6 m (the sampled distance is at most half a step longer:
    5e-7 m)."""
    rng = np.random.default_rng(3)
    X, Y = rng.uniform(0.3, 0.9, 4000), rng.uniform(0.0, 0.7, 4000)
    assert np.allclose(_zone().signed_distance(X, Y), rect_distance(X, Y), atol=1e-12)
    tri = ((0.0, 0.0), (0.1, 0.02), (0.03, 0.09))
    V = np.array(tri + tri[:1])
    s = np.linspace(0.0, 1.0, 200_001)[:, None]
    edge = np.concatenate([V[i] + s * (V[i + 1] - V[i]) for i in range(3)])
    P = rng.uniform(-0.05, 0.15, (300, 2))
    sampled = np.min(np.hypot(P[:, None, 0] - edge[None, :, 0], P[:, None, 1] - edge[None, :, 1]),
                     axis=1)
    d = PolygonKeepOut(tri, 0.0).signed_distance(P[:, 0], P[:, 1])
    assert np.allclose(np.abs(d), sampled, atol=6e-7)
    # inside by the sign of the three cross products (counter-clockwise corners)
    cross = [(V[i + 1, 0] - V[i, 0]) * (P[:, 1] - V[i, 1]) -
             (V[i + 1, 1] - V[i, 1]) * (P[:, 0] - V[i, 0]) for i in range(3)]
    assert np.array_equal(d < 0, np.all(np.array(cross) > 0, axis=0))


def test_the_nlp_row_keeps_every_point_outside_the_margin_and_costs_little_room():
    """Any point whose row meets its bound keeps the margin plus the back-off (the exact
    distance, analytic); along a side, far from the corners, the row asks for at most the
    log-sum-exp's allowance more than that (KEEP_OUT_SMOOTHING_M × ln 4)."""
    c, backoff = _zone(), 1e-3
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    row, lo, hi = c.nlp_rows(x, y, backoff)
    f = ca.Function("f", [x, y], [row])
    rng = np.random.default_rng(5)
    X, Y = rng.uniform(0.2, 0.95, 20000), rng.uniform(-0.1, 0.75, 20000)
    kept = np.array(f(X, Y)).ravel() >= lo
    assert kept.any() and (~kept).any()
    assert rect_distance(X[kept], Y[kept]).min() >= MARGIN + backoff - 1e-12
    # above the top side's middle: the row's bound is met from this distance on
    xm = 0.5 * (RECT[0] + RECT[1])
    ys = RECT[3] + np.linspace(MARGIN, MARGIN + 0.01, 100001)
    first = ys[np.argmax(np.array(f(np.full_like(ys, xm), ys)).ravel() >= lo)] - RECT[3]
    extra = first - MARGIN - backoff
    assert 0.0 <= extra <= KEEP_OUT_SMOOTHING_M * np.log(4) + 1e-7


def _solve(tmp_path, run_cli, rect):
    x0, x1, y0, y1 = rect
    f = write_problem(tmp_path, PAST.format(x0=x0, x1=x1, y0=y0, y1=y1))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots")
    assert "Traceback" not in err, err
    return code, json.loads((tmp_path / "r" / "summary.json").read_text())


def _reference_run(folder):
    """The fish of the written servo.csv, run by the reference model at 1 kHz: (X, Y)."""
    s = json.loads((folder / "summary.json").read_text())
    t = np.linspace(0.0, s["horizon_s"], int(s["horizon_s"] * 1000) + 1)
    x = ref.result_run(folder, t)
    return x[0], x[1], s


def test_a_path_past_a_zone_with_room_is_certified_and_keeps_the_margin(tmp_path, run_cli):
    """The zone's margin 10 cm below the line: certified, the zone in summary.json's tank and
    not active; the reference fish keeps the margin (exactly: no point comes closer than
    the margin, to the reference's agreement with the certificate, 1e-6 m)."""
    rect = (0.55, 0.60, 0.20, 0.28)
    code, s = _solve(tmp_path, run_cli, rect)
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert s["tank"]["keep_out"][0]["key"] == "tank.keep_out[0]"
    assert "tank.keep_out[0]" not in s["active_constraints"]
    X, Y, s = _reference_run(tmp_path / "r")
    assert rect_distance(X, Y, rect).min() >= MARGIN - 1e-6
    dev = np.hypot(X - (0.5 + 0.02 * np.linspace(0, 6, X.size)), Y - 0.5)
    assert dev.max() <= s["tolerance_m"] + 1e-6


def test_a_wiggle_into_the_zones_margin_is_held_off_and_named(tmp_path, run_cli):
    """The margin 2 mm below the line: the stroke's sideways wiggle (about 4 mm) would reach
    into it; the plan is certified within the tolerance, the zone is named active, and the
    reference fish never comes inside the margin."""
    code, s = _solve(tmp_path, run_cli, RECT)
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert "tank.keep_out[0]" in s["active_constraints"]
    X, Y, s = _reference_run(tmp_path / "r")
    assert rect_distance(X, Y).min() >= MARGIN - 1e-6


def test_a_path_through_a_zone_is_infeasible_by_geometry_and_names_it(tmp_path, run_cli):
    """A line through a 5 cm square: the path passes 25 mm + the margin inside it (the
    geometry's figure: 145 mm at the square's middle), said before any solve."""
    f = write_problem(tmp_path, PAST.format(x0=0.55, x1=0.60, y0=0.45, y1=0.55))
    code, out, err = run_cli("check", f)
    assert code == 1 and "Traceback" not in err
    assert "passes 145 mm inside tank.keep_out[0]'s margin" in out
    assert "move the path, the keep-out zone" in out and "Ipopt" not in out


@pytest.mark.parametrize("zones, key, words", [
    ("[{polygon: [[1, 0.4], [1.2, 0.4]]}]", "tank.keep_out[0].polygon", "3 to 64 corners"),
    ("[{polygon: [[1, 0.4], [1.2, 0.4], [1.1, 0.45], [1.2, 0.6], [1, 0.6]]}]",
     "tank.keep_out[0].polygon", "convex"),
    ("[{polygon: [[1, 0.4], [1.2, 0.4], [1.1, 0.4]]}]", "tank.keep_out[0].polygon", "convex"),
    ("[{polygon: [[1, 0.4], [9, 0.4], [1.1, 0.6]]}]", "tank.keep_out[0].polygon",
     "outside the tank"),
    ("[{polygon: [[1, 0.4], [1, 0.4], [1.1, 0.6]]}]", "tank.keep_out[0].polygon",
     "same point"),
    ("[{polygon: [[1, 0.4], [1.2, .nan], [1.1, 0.6]]}]", "tank.keep_out[0].polygon", "corners"),
    ("[{corners: [[1, 0.4], [1.2, 0.4], [1.1, 0.6]]}]", "tank.keep_out[0].polygon", "missing"),
    ("[{polygon: [[1, 0.4], [1.2, 0.4], [1.1, 0.6]], height: 1}]", "tank.keep_out[0]",
     "height"),
    ("{polygon: [[1, 0.4], [1.2, 0.4], [1.1, 0.6]]}", "tank.keep_out", "must be a list"),
])
def test_bad_zones_are_refused_by_key(tmp_path, run_cli, zones, key, words):
    f = write_problem(tmp_path, "horizon_s: 2\ninitial_state: free\n"
                      f"tank: {{x: [0, 2], y: [0, 1], keep_out: {zones}}}\n"
                      "path: {type: line, start: [0.2, 0.2], speed: 0.02}\n"
                      "tail: {law: {type: free}}\n")
    code, _, err = run_cli("check", f)
    assert code == 2 and key in err and words in err and "Traceback" not in err, err


def test_a_start_inside_a_zones_margin_is_refused(tmp_path, run_cli):
    f = write_problem(tmp_path, "horizon_s: 2\ninitial_state: {X: 0.5, Y: 0.55}\n"
                      "tank: {x: [0, 2], y: [0, 1], keep_out: [{polygon: [[0.45, 0.45], "
                      "[0.55, 0.45], [0.55, 0.5], [0.45, 0.5]]}]}\n"
                      "path: {type: line, start: [0.5, 0.55], speed: 0.02}\n"
                      "tail: {law: {type: free}}\n")
    code, _, err = run_cli("check", f)
    assert code == 2 and "tank.keep_out[0]" in err and "initial_state" in err


def test_the_closed_loop_keeps_the_zone(tmp_path):
    """The wiggle's plan (2 mm from the margin) closed loop on the paper's fish (C_D 2.074,
    the camera's noise, three seeds): the re-plan states the zone's rows (the controller's
    constraints name it) and the fish never comes inside the margin.  (On these seeds the
    correction does not push the fish toward the zone: the same runs without the zone's rows
    in the re-plan keep it too, so this checks the outcome, not that the rows bind.)"""
    import fishocp
    from fishocp.control.camera import Camera
    from fishocp.control.controller import Controller

    f = write_problem(tmp_path, PAST.format(x0=RECT[0], x1=RECT[1], y0=RECT[2], y1=RECT[3]))
    result = fishocp.solve(f, progress=False)
    assert result.feasible
    assert "tank.keep_out[0]" in [c.key for c in Controller(result)._constraints]
    for seed in (1, 2, 3):
        cl = fishocp.closed_loop(result, fish={"C_D": 2.074}, camera=Camera(seed=seed))
        assert rect_distance(cl.x[:, 0], cl.x[:, 1]).min() >= MARGIN - 1e-6, seed
        # the result's own figure is the record's largest distance from the desired path
        Xd, Yd = cl.desired
        assert cl.max_deviation_m == pytest.approx(
            np.nanmax(np.hypot(cl.x[:, 0] - Xd, cl.x[:, 1] - Yd)), rel=1e-9)
        assert cl.open_loop_max_deviation_m > 0
