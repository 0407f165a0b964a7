"""The committed results agree with a fresh run (the fast Fig. 3 simulation)."""
import json

import numpy as np

from conftest import PROBLEMS, ROOT


def test_committed_fig3_results_match_a_fresh_run(tmp_path, run_cli):
    code, _, _ = run_cli("simulate", PROBLEMS / "paper_fig3.yaml", "--out", tmp_path / "f",
                         "--no-plots")
    assert code == 0
    old = np.loadtxt(ROOT / "results" / "paper_fig3" / "trajectory.csv", delimiter=",",
                     skiprows=1)
    new = np.loadtxt(tmp_path / "f" / "trajectory.csv", delimiter=",", skiprows=1)
    assert old.shape == new.shape
    # positions agree to the integration accuracy claimed in the README (1e-6 m)
    assert np.abs(old[:, 1:3] - new[:, 1:3]).max() < 1e-6
    a = json.loads((ROOT / "results" / "paper_fig3" / "summary.json").read_text())
    b = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert abs(a["steady_circle"]["radius_m"] - b["steady_circle"]["radius_m"]) < 1e-6


def test_two_runs_give_identical_csv(tmp_path, run_cli):
    for d in ("a", "b"):
        assert run_cli("simulate", PROBLEMS / "paper_fig3.yaml", "--out", tmp_path / d,
                       "--no-plots")[0] == 0
    assert (tmp_path / "a" / "trajectory.csv").read_bytes() == \
        (tmp_path / "b" / "trajectory.csv").read_bytes()


def test_a_solve_run_again_writes_the_same_summary_and_report(tmp_path, run_cli):
    """Timings live in run.json (ignored by git), so re-running a problem leaves the tracked
    summary.json and report.md byte for byte as they were; the result read back has them."""
    from conftest import paper_circle, write_problem
    from fishocp.api import load_result
    from fishocp.io.folders import read_summary

    f = write_problem(tmp_path, paper_circle(2.0, "name: again\nmethod: {starts: 1}"))
    for d in ("a", "b"):
        assert run_cli("solve", f, "--out", tmp_path / d, "--no-plots")[0] == 0
        assert run_cli("report", tmp_path / d)[0] == 0
    for name in ("summary.json", "report.md", "solution.csv", "servo.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    kept = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert "elapsed_s" not in kept["search"] and "time_s" not in kept["solver"]
    run = json.loads((tmp_path / "a" / "run.json").read_text())["timings"]
    assert run["search.elapsed_s"] > 0 and run["solver.time_s"] > 0
    full = read_summary(tmp_path / "a")
    assert full["search"]["elapsed_s"] == run["search.elapsed_s"]
    assert full["search"]["candidates"][0]["time_s"] == run["search.candidates[0].time_s"]
    assert load_result(tmp_path / "a").summary["solver"]["time_s"] == run["solver.time_s"]
    assert "CPU s" in (tmp_path / "a" / "report.md").read_text()


def test_a_loaded_results_certificate_is_the_one_an_export_recomputes(tmp_path):
    """`load_result(folder).certificate` (summary.json's record, the README tour's
    `result.certificate.max_deviation_m`) against the export's own re-simulation of the
    folder's frames at the same rate (servo_meta.json): the same figure, since the frames and
    the integrator are the same (to 1e-9 m); the record holds no re-simulation (resim None)."""
    import json
    import shutil

    import fishocp
    from conftest import ROOT

    d = tmp_path / "circle"
    shutil.copytree(ROOT / "results" / "circle", d)
    cert = fishocp.load_result(d).certificate
    assert cert.ok and cert.within_tolerance and cert.within_limits and cert.resim is None
    assert cert.rate_hz == 50.0 and cert.frames > 0
    fishocp.export_servo(d, out=tmp_path / "x")
    meta = json.loads((tmp_path / "x" / "servo_meta.json").read_text())
    assert abs(cert.max_deviation_m - meta["max_deviation_from_path_m"]) <= 1e-9
    assert cert.max_deviation_m <= cert.tolerance_m
