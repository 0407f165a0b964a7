"""Bad input, section by section: every way a problem file can be wrong ends in one line on
stderr naming the file and the key, exit 2, no traceback, nothing written.

Each section of the format has cases of four kinds — wrong type, out of range, missing required
key, unknown key — and the CSV inputs (path and tail table) the defects of files from outside.
A second test proves that every key of the reference (SCHEMA) is accepted when valid, so the
reference and the loader cannot drift apart.
"""
from __future__ import annotations

import pytest

from conftest import write_problem
from fishocp.errors import ProblemError
from fishocp.spec.problem import load_problem
from fishocp.spec.schema import SCHEMA

BASE = "horizon_s: 4\n"
SIN = "law: {type: sinusoid, offset_deg: -9.5, amplitude_deg: 15.5, frequency_hz: 1}"
CIRCLE = "path: {type: circle, radius: 0.3, speed: 0.02}\n"

# section -> [(kind, YAML after BASE, key named in the error)]
CASES: dict[str, list[tuple[str, str, str]]] = {
    "top level": [
        ("type", "tolerance_m: one\n", "tolerance_m"),
        ("range", "tolerance_m: 0\n", "tolerance_m"),
        ("type", "forward_only: maybe\n", "forward_only"),
        ("type", "name: [a, b]\n", "name"),
        ("unknown", "horizon: 4\n", "horizon"),
    ],
    "horizon": [
        ("type", "horizon_s: four\n", "horizon_s"),
        ("range", "horizon_s: -3\n", "horizon_s"),
        ("range", "horizon_s: .inf\n", "horizon_s"),
        ("missing", "tail: {" + SIN + "}\n", "horizon_s"),
    ],
    "fish": [
        ("type", "fish: {C_D: high}\n", "fish.C_D"),
        ("type", "fish: 3\n", "fish"),
        ("range", "fish: {m_b: 0}\n", "fish.m_b"),
        ("range", "fish: {added_mass_ratio: 12}\n", "fish.added_mass_ratio"),
        ("range", "fish: {rho: .nan}\n", "fish.rho"),
        ("unknown", "fish: {C_DD: 2}\n", "fish.C_DD"),
    ],
    "initial state": [
        ("type", "initial_state: 5\n", "initial_state"),
        ("type", "initial_state: {X: zero}\n", "initial_state.X"),
        ("range", "initial_state: {v_cx: .inf}\n", "initial_state.v_cx"),
        ("unknown", "initial_state: {X: 0, q: 1}\n", "initial_state.q"),
        ("unknown", "initial_state: moving\n", "initial_state"),
    ],
    "tail limits": [
        ("type", "tail: {stall_deg: wide}\n", "tail.stall_deg"),
        ("range", "tail: {stall_deg: 95}\n", "tail.stall_deg"),
        ("range", "tail: {stall_deg: [10, -10]}\n", "tail.stall_deg"),
        ("range", "tail: {max_rate_deg_s: -1}\n", "tail.max_rate_deg_s"),
        ("type", "tail: {max_accel_deg_s2: fast}\n", "tail.max_accel_deg_s2"),
        ("unknown", "tail: {stal_deg: 30}\n", "tail.stal_deg"),
        ("range", "tail: {bandwidth_hz: 0}\n", "tail.bandwidth_hz"),
    ],
    "tail law sinusoid": [
        ("type", "tail: {law: {type: sinusoid, amplitude_deg: big, frequency_hz: 1}}\n",
         "tail.law.amplitude_deg"),
        ("range", "tail: {law: {type: sinusoid, amplitude_deg: -5, frequency_hz: 1}}\n",
         "tail.law.amplitude_deg"),
        ("range", "tail: {law: {type: sinusoid, amplitude_deg: 25, offset_deg: 10, "
                  "frequency_hz: 1}}\n", "tail.law"),
        ("range", "tail: {law: {type: sinusoid, amplitude_deg: 5, frequency_hz: 0}}\n",
         "tail.law.frequency_hz"),
        ("missing", "tail: {law: {type: sinusoid, amplitude_deg: 5}}\n", "tail.law.frequency_hz"),
        ("range", "tail: {bandwidth_hz: 2, law: {type: sinusoid, amplitude_deg: 5, "
                  "frequency_hz: 3}}\n", "tail.law.frequency_hz"),
        ("missing", "tail: {law: {amplitude_deg: 5, frequency_hz: 1}}\n", "tail.law.type"),
        ("unknown", "tail: {law: {type: sinusoid, amplitude_deg: 5, frequency_hz: 1, "
                    "ofset_deg: 1}}\n", "tail.law.ofset_deg"),
        ("range", "tail: {law: {type: free, knot_spacing_s: 0.001}}\n",
         "tail.law.knot_spacing_s"),
        ("type", "tail: {law: {type: free, knot_spacing_s: fine}}\n", "tail.law.knot_spacing_s"),
        ("type", "tail: {law: {type: sine, amplitude_deg: 5, frequency_hz: 1}}\n", "tail.law.type"),
        ("type", "tail: {law: {type: sinusoid, amplitude_deg: 5, frequency_hz: varying}}\n",
         "tail.law.frequency_hz"),
        ("unknown", "tail: {law: {type: sinusoid, amplitude_deg: 5, frequency_hz: 1, "
                    "knot_spacing_s: 2}}\n", "tail.law.knot_spacing_s"),
        ("range", "tail: {law: {type: sinusoid, offset_deg: varying, amplitude_deg: 5, "
                  "frequency_hz: 1, knot_spacing_s: 0}}\n", "tail.law.knot_spacing_s"),
    ],
    "tail law table": [
        ("missing", "tail: {law: {type: table}}\n", "tail.law.file"),
        ("type", "tail: {law: {type: table, file: [a]}}\n", "tail.law.file"),
        ("missing", "tail: {law: {type: table, file: nope.csv}}\n", "tail.law.file"),
        ("unknown", "tail: {law: {type: table, file: tail.csv, rate: 2}}\n", "tail.law.rate"),
    ],
    "tail law free": [
        ("unknown", "tail: {law: {type: free, amplitude_deg: 5}}\n", "tail.law.amplitude_deg"),
    ],
    "path circle": [
        ("type", "path: {type: circle, radius: big, speed: 0.02}\n", "path.radius"),
        ("range", "path: {type: circle, radius: -1, speed: 0.02}\n", "path.radius"),
        ("missing", "path: {type: circle, radius: 0.3}\n", "path.speed"),
        ("unknown", "path: {type: circle, radius: 0.3, speed: 0.02, colour: red}\n",
         "path.colour"),
        ("type", "path: {type: circle, radius: 0.3, speed: 0.02, direction: up}\n",
         "path.direction"),
        ("type", "path: {type: circle, radius: 0.3, speed: 0.02, center: 1}\n", "path.center"),
    ],
    "path line": [
        ("type", "path: {type: line, speed: 0.02, heading_deg: north}\n", "path.heading_deg"),
        ("range", "path: {type: line, speed: 0}\n", "path.speed"),
        ("missing", "path: {type: line}\n", "path.speed"),
        ("unknown", "path: {type: line, speed: 0.02, end: [1, 1]}\n", "path.end"),
    ],
    "path lemniscate": [
        ("type", "path: {type: lemniscate, size: s, period_s: 60}\n", "path.size"),
        ("range", "path: {type: lemniscate, size: 0.3, period_s: -60}\n", "path.period_s"),
        ("missing", "path: {type: lemniscate, size: 0.5}\n", "path.period_s"),
        ("unknown", "path: {type: lemniscate, size: 0.3, period_s: 60, lobes: 3}\n",
         "path.lobes"),
    ],
    "path figure_eight": [
        ("type", "path: {type: figure_eight, radius: r, speed: 0.02}\n", "path.radius"),
        ("range", "path: {type: figure_eight, radius: 0.3, speed: -0.02}\n", "path.speed"),
        ("missing", "path: {type: figure_eight, speed: 0.02}\n", "path.radius"),
        ("unknown", "path: {type: figure_eight, radius: 0.3, speed: 0.02, period_s: 60}\n",
         "path.period_s"),
    ],
    "path waypoints": [
        ("type", "path: {type: waypoints, points: 5}\n", "path.points"),
        ("range", "path: {type: waypoints, points: [[0, 0, 0], [1, 1, 0], [1, 2, 0], "
                  "[4, 3, 0]]}\n", "path.points[2]"),
        ("range", "path: {type: waypoints, points: [[0, 0, 0], [5, 1, 0], [2, 2, 0], "
                  "[4, 3, 0]]}\n", "path.points[2]"),
        ("range", "path: {type: waypoints, points: [[0, 0, 0], [1, 1, 0], [2, 2, 0]]}\n",
         "path.points"),
        ("range", "path: {type: waypoints, points: [[0, 0, 0], [1, .nan, 0], [2, 2, 0], "
                  "[4, 3, 0]]}\n", "path.points[1]"),
        ("range", "path: {type: waypoints, points: [[0, 0, 0], [0.5, 1, 0], [1, 2, 0], "
                  "[2, 3, 0]]}\n", "path"),
        ("missing", "path: {type: waypoints}\n", "path.points"),
        ("type", "path: {type: waypoints, fit: smooth, points: [[0, 0, 0], [4, 1, 0]]}\n",
         "path.fit"),
        ("unknown", "path: {type: waypoints, speed: 1, points: [[0, 0, 0], [1, 1, 0], "
                    "[2, 2, 0], [4, 3, 0]]}\n", "path.speed"),
    ],
    "path csv": [
        ("missing", "path: {type: csv}\n", "path.file"),
        ("missing", "path: {type: csv, file: nope.csv}\n", "path.file"),
        ("type", "path: {type: csv, file: path.csv, fit: cubic}\n", "path.fit"),
        ("unknown", "path: {type: csv, file: path.csv, units: mm}\n", "path.units"),
        ("missing", "path: {type: spiral}\n", "path.type"),
    ],
    "method": [
        ("type", CIRCLE + "method: {degree: 2.5}\n", "method.degree"),
        ("range", CIRCLE + "method: {degree: 12}\n", "method.degree"),
        ("range", CIRCLE + "method: {intervals_per_s: 0}\n", "method.intervals_per_s"),
        ("type", CIRCLE + "method: {scheme: gauss}\n", "method.scheme"),
        ("type", CIRCLE + "method: {refine: often}\n", "method.refine"),
        ("range", CIRCLE + "method: {max_refinements: 9}\n", "method.max_refinements"),
        ("range", CIRCLE + "method: {starts: 0}\n", "method.starts"),
        ("type", CIRCLE + "method: {starts: 2.5}\n", "method.starts"),
        ("range", CIRCLE + "method: {time_budget_s: 0}\n", "method.time_budget_s"),
        ("type", CIRCLE + "method: {time_budget_s: soon}\n", "method.time_budget_s"),
        ("unknown", CIRCLE + "method: {intervals: 100}\n", "method.intervals"),
    ],
    "solver": [
        ("type", CIRCLE + "solver: {max_iter: many}\n", "solver.max_iter"),
        ("range", CIRCLE + "solver: {tol: -1}\n", "solver.tol"),
        ("type", CIRCLE + "solver: {linear_solver: 3}\n", "solver.linear_solver"),
        ("unknown", CIRCLE + "solver: {max_itr: 10}\n", "solver.max_itr"),
    ],
    "export": [
        ("type", CIRCLE + "export: {rate_hz: fast}\n", "export.rate_hz"),
        ("range", CIRCLE + "export: {rate_hz: 0}\n", "export.rate_hz"),
        ("type", CIRCLE + "export: {format: xml}\n", "export.format"),
        ("type", CIRCLE + "export: {clip: sometimes}\n", "export.clip"),
        ("unknown", CIRCLE + "export: {rate: 50}\n", "export.rate"),
    ],
    "calibration": [
        ("type", CIRCLE + "export: {calibration: {center_us: mid}}\n",
         "export.calibration.center_us"),
        ("range", CIRCLE + "export: {calibration: {min_us: 2100, max_us: 2000}}\n",
         "export.calibration.min_us"),
        ("range", CIRCLE + "export: {calibration: {us_per_deg: 0}}\n",
         "export.calibration.us_per_deg"),
        ("range", CIRCLE + "export: {calibration: [[0, 1500], [0, 1600]]}\n",
         "export.calibration"),
        ("missing", CIRCLE + "export: {calibration: [[0, 1500]]}\n", "export.calibration"),
        ("unknown", CIRCLE + "export: {calibration: {centre_us: 1500}}\n",
         "export.calibration.centre_us"),
    ],
    "initial state, run-up": [
        ("missing", "initial_state: {X: 0}\nrunup_s: 1\npath: {type: circle, radius: 0.3}\n",
         "path.speed"),
        ("unknown", "runup: 2\n", "runup"),
        ("range", "runup_s: -1\n", "runup_s"),
        ("type", "runup_s: soon\n", "runup_s"),
        ("range", "runup_s: 601\n", "runup_s"),
        ("range", "initial_state: free\nrunup_s: 2\n", "runup_s"),
        ("range", "initial_state: {v_cx: 0.01}\nrunup_s: auto\n", "runup_s"),
    ],
    "free timing": [
        ("type", "path: {type: circle, radius: 0.05, timing: later}\n", "path.timing"),
        ("unknown", "path: {type: circle, radius: 0.05, timing: free, speed: 0.02}\n",
         "path.speed"),
        ("unknown", "path: {type: circle, radius: 0.3, speed: 0.02, laps: 2}\n", "path.laps"),
        ("range", "path: {type: figure_eight, radius: 0.3, timing: free}\n", "path.timing"),
        ("missing", "path: {type: line, timing: free}\n", "path.length_m"),
        ("range", "path: {type: line, timing: free, length_m: 0.1, speed_range: [0.05, 0.01]}\n",
         "path.speed_range"),
        ("range", "path: {type: line, timing: free, length_m: 5}\n", "path.speed_range"),
        ("type", "path: {type: waypoints, timing: free, points: [[0, 0, 0], [1, 0.1, 0], "
                 "[2, 0.2, 0], [3, 0.3, 0]]}\n", "path.points"),
        ("type", "path: {type: waypoints, points: [[0, 0], [0.1, 0], [0.2, 0], [0.3, 0]]}\n",
         "path.points"),
        ("range", "path: {type: waypoints, timing: free, points: [[0, 0], [0, 0], [0.2, 0], "
                  "[0.3, 0]]}\n", "path.points"),
        ("range", "path: {type: circle, radius: 0.3, speed: 0.02, time_scale: 0}\n",
         "path.time_scale"),
        ("unknown", "path: {type: circle, radius: 0.05, timing: free, time_scale: 2}\n",
         "path.time_scale"),
    ],
    "output": [
        ("type", "output: {rate_hz: high}\n", "output.rate_hz"),
        ("range", "output: {rate_hz: -5}\n", "output.rate_hz"),
        ("unknown", "output: {rate: 5}\n", "output.rate"),
    ],
    "yaml": [
        ("type", "horizon_s: [4\n", "YAML syntax error at line 2, column 1"),
        ("type", "- 1\n- 2\n", "<document>"),
    ],
}

GOOD_PATH_CSV = "t,X,Y\n" + "".join(f"{k},{0.02 * k},0\n" for k in range(6))
GOOD_TAIL_CSV = "t,theta_deg\n" + "".join(f"{k},{(-1) ** k * 5}\n" for k in range(6))

# defects of files from outside (video tracking, servo tables): (content, text in the error)
CSV_DEFECTS = [
    ("t,X,Y\n0,0,0\n1,nan,0\n2,0.2,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n", "row 3"),
    ("t,X,Y\n0,0,0\n1,0.1,0\n2,inf,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n", "row 4"),
    ("", "empty"),
    ("t,X,Y\n", "0 data row"),
    ("t,X,Y\n0,0,0\n1,0.1,0\n1,0.2,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n", "row 4"),
    ("t,X,Y\n0,0,0\n2,0.1,0\n1,0.2,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n", "row 4"),
    ("t,X\n0,0\n1,1\n2,2\n3,3\n4,4\n5,5\n", "missing column"),
    ("t;X;Y\n0;0;0\n1;1;0\n2;2;0\n3;3;0\n4;4;0\n5;5;0\n", "comma"),
    ("t,X,Y\n0,0,0\n1,0.1\n2,0.2,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n", "row 3"),
]
TAIL_DEFECTS = [
    ("t,theta_deg\n0,0\n1,nan\n2,0\n3,0\n4,0\n", "row 3"),
    ("t,theta_deg\n0,0\n1,5\n1,0\n3,0\n4,0\n", "row 4"),
    ("t,theta_deg\n0,0\n1,45\n2,0\n3,0\n4,0\n", "row 3"),
    ("t,theta_deg\n0,0\n1,5\n", "row"),
    ("t,angle\n0,0\n1,5\n2,0\n3,0\n4,0\n", "missing column"),
]


def _write(tmp_path, text):
    (tmp_path / "path.csv").write_text(GOOD_PATH_CSV)
    (tmp_path / "tail.csv").write_text(GOOD_TAIL_CSV)
    (tmp_path / "curve.csv").write_text("X,Y\n" + "".join(f"{0.01 * i},{0.001 * (i % 2)}\n"
                                                          for i in range(6)))
    return write_problem(tmp_path, text)


def _expect_one_line_error(run_cli, tmp_path, f, key, command=("solve",)):
    out = tmp_path / "out"
    before = sorted(p.name for p in tmp_path.iterdir())
    code, stdout, err = run_cli(*command, f, "--out", out)
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1 and key in lines[0] and str(f) in lines[0], err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before      # nothing written


ALL = [(sec, kind, text, key) for sec, rows in CASES.items() for kind, text, key in rows]


@pytest.mark.parametrize("section,kind,text,key", ALL,
                         ids=[f"{s}-{k}-{i}" for i, (s, k, _, _) in enumerate(ALL)])
def test_bad_input_names_file_and_key_exits_2(tmp_path, run_cli, section, kind, text, key):
    body = text if section in ("horizon", "yaml") else BASE + text
    _expect_one_line_error(run_cli, tmp_path, _write(tmp_path, body), key)


def test_every_section_has_every_kind_of_case():
    """The matrix itself: each section of the format has its wrong-type/out-of-range/missing/
    unknown cases (where the kind exists for that section)."""
    no_missing = {"fish", "initial state", "tail limits", "output", "solver", "export", "top level",
                  "tail law free", "yaml", "method"}
    no_unknown = {"horizon", "yaml"}
    no_range = {"tail law table", "tail law free", "path csv", "yaml"}
    for sec, rows in CASES.items():
        kinds = {k for k, _, _ in rows}
        want = {"type", "range", "missing", "unknown"} - (
            {"missing"} if sec in no_missing else set()) - (
            {"unknown"} if sec in no_unknown else set()) - (
            {"range"} if sec in no_range else set())
        if sec == "tail law free":
            want = {"unknown"}
        assert want <= kinds, (sec, want - kinds)


@pytest.mark.parametrize("content,what", CSV_DEFECTS)
def test_bad_path_csv_names_the_row(tmp_path, run_cli, content, what):
    f = _write(tmp_path, BASE + "path: {type: csv, file: path.csv}\n")
    (tmp_path / "path.csv").write_text(content)
    _expect_one_line_error(run_cli, tmp_path, f, "path.file")
    assert what in run_cli("check", f)[2]


@pytest.mark.parametrize("content,what", TAIL_DEFECTS)
def test_bad_tail_table_names_the_row(tmp_path, run_cli, content, what):
    f = _write(tmp_path, BASE + "tail: {stall_deg: 30, law: {type: table, file: tail.csv}}\n")
    (tmp_path / "tail.csv").write_text(content)
    _expect_one_line_error(run_cli, tmp_path, f, "tail.law.file", command=("simulate",))
    assert what in run_cli("simulate", f, "--out", tmp_path / "o")[2]


# one valid use of every key of the reference: the loader accepts each
VALID = {
    "name": "name: demo\n", "description": "description: a demo\n", "horizon_s": "",
    "tolerance_m": "tolerance_m: 0.02\n", "forward_only": "forward_only: false\n",
    "end": "end: rest\ntail: {law: {type: free}}\n",
    **{f"fish.{k}": f"fish: {{{k}: 0.2}}\n" for k in (
        "m_b", "m_star", "l1", "l2", "J", "S_A", "C_D", "C_L", "K_D", "rho",
        "added_mass_ratio", "added_mass_ratio_x", "added_mass_ratio_y")},
    **{f"initial_state.{k}": f"initial_state: {{{k}: 0.01}}\n"
       for k in ("X", "Y", "psi_deg", "v_cx", "v_cy", "omega_z")},
    "tail.law.knot_spacing_s (free)": "tail: {law: {type: free, knot_spacing_s: 0.2}}\n",
    "tank.obstacles[].center": "tank: {x: [0, 5], y: [0, 1], obstacles: [{center: [1, 0.5], "
                               "radius: 0.05}]}\n",
    "tank.obstacles[].radius": "tank: {x: [0, 5], y: [0, 1], obstacles: [{center: [1, 0.5], "
                               "radius: 0.2}]}\n",
    "path.fit (csv)": "path: {type: csv, file: path.csv, fit: interpolate}\n",
    "path.fit (csv, timing free)": "path: {type: csv, file: curve.csv, timing: free, "
                                   "fit: smooth}\n",
    **{f"export.calibration.{k}": CIRCLE + f"export: {{calibration: {{{k}: {v}}}}}\n"
       for k, v in (("center_us", 1490), ("us_per_deg", -10), ("min_us", 900),
                    ("max_us", 2100), ("trim_deg", 1), ("resolution_us", 2))},
    **{f"solver.{k}": CIRCLE + f"solver: {{{k}: {v}}}\n" for k, v in (
        ("max_iter", 50), ("tol", 1e-6), ("acceptable_tol", 1e-4), ("acceptable_iter", 5),
        ("constr_viol_tol", 1e-6), ("max_cpu_time", 60), ("linear_solver", "mumps"),
        ("mu_strategy", "monotone"), ("print_level", 0), ("hessian_approximation", "exact"))},
    "initial_state": "initial_state: {X: 0.1, psi_deg: 10, v_cx: 0.01}\n",
    "tail.stall_deg": "tail: {stall_deg: [-25, 28]}\n",
    "tail.max_rate_deg_s": "tail: {max_rate_deg_s: 150}\n",
    "tail.max_accel_deg_s2": "tail: {max_accel_deg_s2: 3000}\n",
    "tail.frequency_hz": "tail: {frequency_hz: 1.2}\n",
    "tail.bandwidth_hz": "tail: {bandwidth_hz: 2}\n",
    "tail.phase_deg": "tail: {phase_deg: 30}\n",
    "tail.law.type": "tail: {law: {type: free}}\n",
    "tail.law.offset_deg": "tail: {law: {type: sinusoid, offset_deg: varying, "
                           "amplitude_deg: 10, frequency_hz: 1}}\n",
    "tail.law.amplitude_deg": "tail: {law: {type: sinusoid, amplitude_deg: varying, "
                              "frequency_hz: 1}}\n",
    "tail.law.frequency_hz": "tail: {law: {type: sinusoid, amplitude_deg: 10, "
                             "frequency_hz: free}}\n",
    "tail.law.phase_deg": "tail: {law: {type: sinusoid, amplitude_deg: 10, frequency_hz: 1, "
                          "phase_deg: free}}\n",
    "tail.law.knot_spacing_s": "tail: {law: {type: sinusoid, offset_deg: varying, "
                               "amplitude_deg: 10, frequency_hz: 1, knot_spacing_s: 1.5}}\n",
    "tail.law.file": "tail: {law: {type: table, file: tail.csv}}\n",
    "output.rate_hz": "output: {rate_hz: 20}\n",
    "path.type": CIRCLE,
    "path.center": "path: {type: lemniscate, center: [0.1, 0.2], size: 0.3, period_s: 60}\n",
    "path.radius": "path: {type: figure_eight, radius: 0.3, speed: 0.022}\n",
    "path.speed": CIRCLE,
    "path.direction": "path: {type: circle, radius: 0.3, speed: 0.02, direction: cw}\n",
    "path.start_angle_deg": "path: {type: circle, radius: 0.3, speed: 0.02, "
                            "start_angle_deg: 0}\n",
    "path.start": "path: {type: line, start: [0.1, 0], speed: 0.02}\n",
    "path.heading_deg": "path: {type: line, heading_deg: 45, speed: 0.02}\n",
    "path.size": "path: {type: lemniscate, size: 0.3, period_s: 60}\n",
    "path.period_s": "path: {type: lemniscate, size: 0.3, period_s: 60}\n",
    "path.points": "path: {type: waypoints, points: [[0, 0, 0], [2, 0.04, 0], [3, 0.06, 0.01], "
                   "[4, 0.08, 0.02]]}\n",
    "path.file": "path: {type: csv, file: path.csv}\n",
    "path.fit (waypoints)": "path: {type: waypoints, fit: linear, points: [[0, 0, 0], "
                            "[4, 0.08, 0]]}\n",
    "method.sign": CIRCLE + "method: {sign: frequency}\n",
    "method.consistency_rel_tol": CIRCLE + "method: {consistency_rel_tol: 0.1}\n",
    "method.scheme": CIRCLE + "method: {scheme: radau}\n",
    "method.degree": CIRCLE + "method: {degree: 4}\n",
    "method.intervals_per_s": CIRCLE + "method: {intervals_per_s: 20}\n",
    "method.refine": CIRCLE + "method: {refine: false}\n",
    "method.max_refinements": CIRCLE + "method: {max_refinements: 1}\n",
    "method.eps_v": CIRCLE + "method: {eps_v: 0.002}\n",
    "method.starts": CIRCLE + "method: {starts: 3}\n",
    "method.time_budget_s": CIRCLE + "method: {time_budget_s: 120}\n",
    "method.wall_budget_s": CIRCLE + "method: {wall_budget_s: 900}\n",
    "method.eps_w": CIRCLE + "method: {eps_w: 0.02}\n",
    "method.tail_out_s": CIRCLE + "method: {tail_out_s: 0.5}\n",
    "export.rate_hz": CIRCLE + "export: {rate_hz: 100}\n",
    "export.format": CIRCLE + "export: {format: [csv, c]}\n",
    "export.clip": CIRCLE + "export: {clip: true}\n",
    "export.calibration": CIRCLE + "export: {calibration: {center_us: 1500, us_per_deg: 11, "
                          "min_us: 900, max_us: 2100, trim_deg: 1}}\n",
    "tank.x": "tank: {x: [0, 5], y: [0, 1]}\n",
    "tank.y": "tank: {x: [0, 5], y: [-0.5, 0.5]}\n",
    "tank.margin_m": "tank: {x: [0, 5], y: [0, 1], margin_m: 0}\n",
    "tank.points": "tank: {x: [0, 5], y: [0, 1], points: outline}\n",
    "limits.max_speed_m_s": "limits: {max_speed_m_s: 0.05}\n",
    "control.margin": "control: {margin: auto}\n",
    "control.tightened_plan": "control: {tightened_plan: false}\n",
    "control.margin.walls_m": "tank: {x: [0, 5], y: [0, 1]}\ncontrol: {margin: {walls_m: 0.003}}\n",
    "control.margin.tail_deg": "control: {margin: {tail_deg: 1.5}}\n",
    "control.margin.rate_deg_s": "tail: {max_rate_deg_s: 200, law: {type: free}}\ncontrol: {margin: {rate_deg_s: 10}}\n",
    "tank.keep_out": "tank: {x: [0, 5], y: [0, 1], keep_out: [{polygon: [[1, 0.4], [1.2, 0.4], "
                     "[1.1, 0.6]]}, {polygon: [[2, 0.1], [2.1, 0.1], [2.1, 0.2], [2, 0.2]]}]}\n",
    "tank.keep_out[].polygon": "tank: {x: [0, 5], y: [0, 1], keep_out: [{polygon: [[1, 0.4], "
                               "[1.1, 0.6], [1.2, 0.4]]}]}\n",
    "tank.obstacles": "tank: {x: [0, 5], y: [0, 1], obstacles: [{center: [1, 0.5], "
                      "radius: 0.05}, {center: [2, 0.3], radius: 0.1}]}\n",
    "runup_s": "runup_s: 2.5\n",
    "path.timing": "path: {type: circle, radius: 0.05, timing: free}\n",
    "path.speed_range": "path: {type: line, length_m: 0.2, timing: free, "
                        "speed_range: [0.01, 0.05]}\n",
    "path.time_scale": "path: {type: waypoints, time_scale: 2, points: [[0, 0, 0], [2, 0.04, 0], "
                       "[3, 0.06, 0.01], [4, 0.08, 0.02]]}\n",
    "path.laps": "path: {type: circle, radius: 0.05, timing: free, laps: 0.5}\n",
    "path.length_m": "path: {type: line, length_m: 0.2, timing: free}\n",
}


def test_every_key_of_the_reference_has_a_valid_case():
    assert set(VALID) == set(SCHEMA)


@pytest.mark.parametrize("key", sorted(VALID))
def test_every_key_of_the_reference_is_accepted(tmp_path, key):
    f = _write(tmp_path, BASE + VALID[key])
    try:
        load_problem(f)
    except ProblemError as e:        # pragma: no cover - the message is the failure
        pytest.fail(f"{key}: valid use rejected: {e}")


@pytest.mark.parametrize("text, key, typo", [
    ("horizon_s: 5\npath: {type: circle, radius: 0.3, sped: 0.02}\n", "path.speed", "sped"),
    ("horizn_s: 5\npath: {type: line, speed: 0.02}\n", "horizon_s", "horizn_s"),
    ("horizon_s: 5\npath: {typ: circle, radius: 0.3, speed: 0.02}\n", "path.type", "typ"),
])
def test_a_misspelt_required_key_is_named_with_its_misspelling(tmp_path, run_cli, text, key,
                                                               typo):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    code, _, err = run_cli("check", f)
    assert code == 2 and f"{key}: missing (required)" in err and f"found '{typo}'" in err


def test_version(capsys):
    from fishocp import __version__
    from fishocp.cli.main import main
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"fishocp {__version__}"
