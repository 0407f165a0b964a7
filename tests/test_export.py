"""Servo export: formats agree, the C header compiles, limits are never clipped silently,
calibrations are exact, and the open-loop re-simulation verifies the frames."""
import csv
import json
import shutil
import subprocess

import numpy as np
import pytest

from conftest import paper_circle, write_problem
from fishocp.errors import ProblemError
from fishocp.results.export import export_servo, pulse_map

PROBLEM = paper_circle(6)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    from fishocp.cli.main import main

    d = tmp_path_factory.mktemp("solve")
    f = write_problem(d, PROBLEM)
    assert main(["solve", str(f), "--out", str(d / "res"), "--no-plots"]) == 0
    return d / "res"


def fresh(solved, tmp_path):
    dst = tmp_path / "res"
    shutil.copytree(solved, dst)
    return dst


def read_servo_csv(path):
    rows = list(csv.reader(path.open()))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


def test_solve_leaves_a_verified_servo_csv(solved):
    head, data = read_servo_csv(solved / "servo.csv")
    assert head == ["t", "theta_deg"]
    assert data[0, 0] == 0 and data[-1, 0] == pytest.approx(6.0) and len(data) == 301
    s = json.loads((solved / "summary.json").read_text())
    assert s["export_resimulation_error_m"] < s["tolerance_m"]
    meta = json.loads((solved / "servo_meta.json").read_text())
    assert meta["rate_hz"] == 50 and "sign_convention" in meta and meta["within_tolerance"]


def test_formats_hold_the_same_samples_and_the_header_compiles(solved, tmp_path):
    res = fresh(solved, tmp_path)
    export_servo(res, rate_hz=50, formats=["csv", "json", "c"])
    _, data = read_servo_csv(res / "servo.csv")
    js = json.loads((res / "servo.json").read_text())
    assert np.array_equal(np.array(js["t"]), data[:, 0])
    assert np.abs(np.array(js["theta_deg"]) - data[:, 1]).max() < 1e-9
    prog = tmp_path / "p.c"
    prog.write_text('#include <stdio.h>\n#include "servo.h"\nint main(void){'
                    'printf("%d %d\\n", FISH_SERVO_FRAMES, (int)FISH_SERVO_RATE_HZ);'
                    'for(int i=0;i<FISH_SERVO_FRAMES;i++) printf("%d\\n", FISH_SERVO_CENTIDEG[i]);'
                    'return 0;}\n')
    exe = tmp_path / "p"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-I", str(res), str(prog), "-o",
                    str(exe)], check=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    assert int(out[0]) == len(data) and int(out[1]) == 50
    assert np.array_equal(np.array(out[2:], int), np.rint(data[:, 1] * 100).astype(int))


def test_coarse_rate_is_flagged_with_a_recommendation(solved, tmp_path):
    meta = export_servo(fresh(solved, tmp_path), rate_hz=5)
    assert not meta["within_tolerance"] and "warning" in meta
    assert meta["recommended_rate_hz"] and meta["recommended_rate_hz"] > 5


def test_linear_calibration_is_applied_exactly(solved, tmp_path):
    res = fresh(solved, tmp_path)
    cal = {"type": "linear", "center_us": 1500.0, "us_per_deg": 10.0, "min_us": 1000.0,
           "max_us": 2000.0, "trim_deg": 2.0}
    export_servo(res, rate_hz=50, calibration=cal)
    head, data = read_servo_csv(res / "servo.csv")
    assert head == ["t", "theta_deg", "pulse_us"]
    assert np.array_equal(data[:, 2], np.rint(1500 + 10 * (data[:, 1] + 2.0)))


def test_table_calibration_passes_through_its_points():
    cal = {"type": "table", "theta_deg": [-30, 0, 30], "pulse_us": [1100, 1480, 1900],
           "min_us": 1100, "max_us": 1900}
    f = pulse_map(cal)
    assert np.allclose(f([-30, 0, 30]), [1100, 1480, 1900])
    v = f(np.linspace(-30, 30, 61))
    assert np.all(np.diff(v) > 0)          # monotone between the points


def test_limit_violations_are_errors_unless_clipping_is_asked(solved, tmp_path):
    res = fresh(solved, tmp_path)
    s = json.loads((res / "summary.json").read_text())
    s["limits"]["stall_deg"] = [-20.0, 20.0]      # the stroke reaches -25 deg
    (res / "summary.json").write_text(json.dumps(s))
    before = (res / "servo.csv").read_bytes()
    with pytest.raises(ProblemError, match="outside the stall bounds"):
        export_servo(res, rate_hz=50)
    assert (res / "servo.csv").read_bytes() == before          # nothing damaged
    meta = export_servo(res, rate_hz=50, clip=True)
    assert meta["clipped"] and all(c["limit"] == "stall bounds" for c in meta["clipped"])
    _, data = read_servo_csv(res / "servo.csv")
    assert data[:, 1].min() >= -20.0


def test_pulse_range_violation_is_an_error(solved, tmp_path):
    cal = {"type": "linear", "center_us": 1500.0, "us_per_deg": 30.0, "min_us": 1000.0,
           "max_us": 2000.0, "trim_deg": 0.0}
    with pytest.raises(ProblemError, match="outside"):
        export_servo(fresh(solved, tmp_path), rate_hz=50, calibration=cal)


def test_export_cli_bad_folder(tmp_path, run_cli):
    code, _, err = run_cli("export", tmp_path)
    assert code == 2 and "not a `fishocp solve` result folder" in err


def test_report_page(solved, tmp_path, run_cli):
    res = fresh(solved, tmp_path)
    code, out, _ = run_cli("report", res)
    text = (res / "report.md").read_text()
    assert code == 0 and "**feasible**" in text and "servo export" in text


def test_report_when_the_closed_form_cross_check_failed(tmp_path, run_cli):
    """corner.yaml's closed-form cross-check fails (its integration of (27) stops at the
    corner): the report says so instead of failing."""
    import shutil
    from conftest import ROOT
    d = tmp_path / "corner"
    shutil.copytree(ROOT / "results" / "corner", d)
    assert json.loads((d / "summary.json").read_text())["crosscheck"]["desired_path"][
        "status"] == "failed"
    code, _, err = run_cli("report", d)
    assert code == 0, err
    assert "the method failed" in (d / "report.md").read_text()


def test_a_table_calibration_is_inverted_within_a_micro_degree():
    from fishocp.model.servo import theta_of_pulses

    cal = {"type": "table", "theta_deg": [-30, -10, 0, 12, 30],
           "pulse_us": [2010, 1710, 1480, 1300, 1000], "min_us": 1000, "max_us": 2010}
    th = np.linspace(-30, 30, 1201)
    assert np.max(np.abs(theta_of_pulses(cal, pulse_map(cal)(th)) - th)) < 1e-6


def _calibrated(tmp_path, us_per_deg, resolution_us):
    """A 6 s paper circle exported through a linear calibration of ``us_per_deg`` whose
    firmware sends pulses in steps of ``resolution_us``: (exit code, result folder)."""
    from fishocp.cli.main import main

    extra = (f"export: {{calibration: {{center_us: 1500, us_per_deg: {us_per_deg}, "
             f"min_us: 500, max_us: 2500, resolution_us: {resolution_us}}}}}\n"
             "method: {starts: 1}")
    f = write_problem(tmp_path, paper_circle(6, extra))
    out = tmp_path / "res"
    return main(["solve", str(f), "--out", str(out), "--no-plots"]), out


def test_a_calibrated_export_is_certified_on_the_pulses_the_servo_receives(tmp_path):
    """The frames are quantised to whole pulse steps before they are certified: at 1 us per
    0.1 deg the plan is still feasible, and the angles the pulses command (mapped back by hand),
    re-simulated independently from the plan's start, stay within the tolerance and the rate
    limit.  The tolerance of the comparison: the independent integrator agrees with CVODES to
    ~1e-6 m (tests/test_verdicts.py), far below the 10 mm tolerance's margin."""
    from conftest import independent_run

    code, out = _calibrated(tmp_path, 10, 1)
    s = json.loads((out / "summary.json").read_text())
    assert code == 0 and s["status"] == "feasible", s["message"]
    assert s["certificate"]["max_quantisation_deg"] > 0.01       # the frames were quantised
    head, data = read_servo_csv(out / "servo.csv")
    assert head == ["t", "theta_deg", "pulse_us"]
    sent = (data[:, 2] - 1500) / 10                                 # what the pulses command
    assert np.max(np.abs(sent - data[:, 1])) < 1e-9                 # servo.csv says the same
    t = np.linspace(0, 6, 601)
    x = independent_run(out, s["initial_state"], t)
    head_sol = (out / "solution.csv").read_text().splitlines()[0].split(",")
    cols = np.loadtxt(out / "solution.csv", delimiter=",", skiprows=1, comments="#")
    xd, yd = (np.interp(t, cols[:, 0], cols[:, head_sol.index(k)])
              for k in ("X_desired", "Y_desired"))
    dev = np.hypot(x[0] - xd, x[1] - yd)
    assert dev.max() <= s["tolerance_m"]
    assert abs(dev.max() - s["certificate"]["max_deviation_resimulated_m"]) < 2e-4
    assert np.max(np.abs(np.diff(sent))) * 50 <= 200 * (1 + 1e-9)    # the rate limit


def test_pulses_too_coarse_for_the_plan_are_never_certified(tmp_path):
    """At 20 us steps of 2 deg the frames the servo receives jump; the plan cannot be
    certified on them: the verdict is not feasible and says the pulses are quantised."""
    code, out = _calibrated(tmp_path, 10, 20)
    s = json.loads((out / "summary.json").read_text())
    assert code != 0 and s["status"] != "feasible"
    assert "quantised" in s["message"] or "as the servo receives them" in s["message"]


def test_an_export_that_is_not_certified_exits_3(solved, tmp_path, run_cli):
    """The files are written (the user asked for them) but the exit code says they are not
    certified; a certified export exits 0."""
    res = fresh(solved, tmp_path)
    code, out, err = run_cli("export", res, "--rate", "5")
    meta = json.loads((res / "servo_meta.json").read_text())
    assert code == 3 and not meta["certified"] and "not certified" in out
    code, out, _ = run_cli("export", res, "--rate", "50")
    assert code == 0 and json.loads((res / "servo_meta.json").read_text())["certified"]


def test_report_md_puts_the_servo_export_in_its_table_with_each_distance_named(tmp_path):
    """The export's row is a row of the verdict's table (not stranded after the warnings),
    giving the re-simulated frames' distance from the desired path (summary.json's export)
    and, named as such, from the plan."""
    import json
    import shutil

    from conftest import ROOT
    from fishocp.results.report import write_report

    d = tmp_path / "circle"
    shutil.copytree(ROOT / "results" / "circle", d)
    text = write_report(d).read_text()
    e = json.loads((d / "summary.json").read_text())["export"]
    table = text.split("## Verdict")[1].split("\n\n")[2]        # the table after the verdict
    row = [ln for ln in table.splitlines() if ln.startswith("| servo export |")]
    assert len(row) == 1, table
    assert f"{e['max_deviation_from_path_m'] * 1000:.2f} mm from the desired path" in row[0]
    assert f"{e['export_resimulation_error_m'] * 1000:.3f} mm from the plan" in row[0]


def test_every_registered_servo_format_is_the_schemas_the_clis_and_the_folders(tmp_path):
    """The output-format registry (fishocp.io.formats) is the one list: export.format's choices,
    --format's, the files a result folder may hold; an export in every format writes each
    format's file, and the C header's frames are servo.csv's."""
    import argparse
    import shutil

    import numpy as np

    from conftest import ROOT
    import fishocp
    from fishocp.cli.parser import build_parser
    from fishocp.io.folders import EXPORT_OUTPUTS
    from fishocp.io.formats import META_FILE, SERVO_FORMATS
    from fishocp.spec.schema import SCHEMA

    assert SCHEMA["export.format"].choices == tuple(SERVO_FORMATS)
    assert EXPORT_OUTPUTS == {f.filename for f in SERVO_FORMATS.values()} | {META_FILE}
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    fmt = next(a for a in sub.choices["export"]._actions if a.dest == "format")
    assert all(n in fmt.help for n in SERVO_FORMATS)       # the registry's names, in its help
    d = tmp_path / "circle"
    shutil.copytree(ROOT / "results" / "circle", d)
    fishocp.export_servo(d, out=tmp_path / "x", formats=list(SERVO_FORMATS))
    for f in SERVO_FORMATS.values():
        assert (tmp_path / "x" / f.filename).stat().st_size > 100, f.name
    th = np.loadtxt(tmp_path / "x" / "servo.csv", delimiter=",", skiprows=1)[:, 1]
    body = (tmp_path / "x" / "servo.h").read_text().split("{\n")[1].split("\n}")[0]
    centi = np.array([int(v) for v in body.replace("\n", "").split(",")])
    assert np.array_equal(centi, np.rint(th * 100).astype(int))


def test_export_formats_take_a_comma_separated_list_and_a_bad_one_is_named(tmp_path, run_cli):
    """`--format csv,json` as `--figures png,pdf` does (and the flag repeated); a name that is
    no format: exit 2 naming --format and the formats allowed, nothing written."""
    import shutil

    from conftest import ROOT

    d = tmp_path / "circle"
    shutil.copytree(ROOT / "results" / "circle", d)
    code, _, err = run_cli("export", d, "--format", "csv,json", "--format", "c", "--out",
                           tmp_path / "x")
    assert code == 0, err
    assert {"servo.csv", "servo.json", "servo.h"} <= {p.name for p in (tmp_path / "x").iterdir()}
    code, _, err = run_cli("export", d, "--format", "csv,hex", "--out", tmp_path / "y")
    assert code == 2 and "--format" in err and "'hex'" in err and "csv, json, c" in err
    assert not (tmp_path / "y").exists() and "Traceback" not in err


def test_an_infeasible_path_gets_the_plan_certified_at_the_suggested_speed(tmp_path, run_cli):
    """A 4 s line at 0.05 m/s, faster than the fullest 1 Hz stroke can swim: infeasible,
    swimmable at a slower speed.  The plan the search certified there is not thrown away: it
    is a result folder of its own, suggested/, with its servo file, which an independent
    re-simulation (scipy's DOP853 through the frames' not-a-knot spline, conftest) keeps
    within the tolerance of the slower line; load_result, export and the rest take it."""
    import json

    import numpy as np

    from conftest import independent_run, write_problem
    from fishocp.api import load_result

    prob = write_problem(tmp_path, "horizon_s: 4\ninitial_state: free\npath: {type: line, "
                         "speed: 0.05}\ntail:\n  max_rate_deg_s: 200\n  law: {type: sinusoid, "
                         "offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: "
                         "free}\nmethod: {starts: 1}\n")
    out = tmp_path / "r"
    code, stdout, err = run_cli("solve", prob, "--out", out, "--no-plots")
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "infeasible" and s["suggestion"]["confirmed"], stdout
    v = s["suggestion"]["value"]
    assert f"the plan certified at path.speed {v:g} m/s" in stdout and str(out / "suggested") \
        in stdout
    sub = out / "suggested"
    r = load_result(sub)
    assert r.status == "feasible" and r.problem.path.speed == pytest.approx(v)
    assert "suggested" in json.loads((out / ".fishocp-result.json").read_text())["files"]
    sol = np.genfromtxt(sub / "solution.csv", delimiter=",", names=True)
    x = independent_run(sub, r.initial_state, sol["t"])
    on = np.isfinite(sol["X_desired"])
    dev = np.hypot(x[0][on] - sol["X_desired"][on], x[1][on] - sol["Y_desired"][on])
    # the certificate's own figure, reproduced by the independent integrator to 0.1 mm
    assert dev.max() <= r.problem.tolerance_m
    assert dev.max() == pytest.approx(s["suggestion"]["certified_max_deviation_m"], abs=1e-4)
    assert run_cli("export", sub, "--out", tmp_path / "e")[0] == 0
