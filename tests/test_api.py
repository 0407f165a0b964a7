"""The Python API: the names of fishocp/__init__.py, result objects, and the CLI as a layer
over them (the same files from the same result)."""
import json
import math
import pickle
import subprocess
import sys

import numpy as np
import pytest

import fishocp
from conftest import PROBLEMS, ROOT, write_problem

SHORT = {
    "name": "api", "horizon_s": 4, "initial_state": "free",
    "path": {"type": "circle", "radius": 0.3413, "speed": 0.0206},
    "tail": {"stall_deg": 30, "max_rate_deg_s": 200,
             "law": {"type": "sinusoid", "offset_deg": "free", "amplitude_deg": "free",
                     "frequency_hz": 1.0, "phase_deg": "free"}},
}


@pytest.fixture(scope="module")
def solved():
    return fishocp.solve(fishocp.load_problem(SHORT))


def test_the_public_names():
    for name in ("load_problem", "solve", "simulate", "inverse", "servo_frames",
                 "write_results", "plot", "export_servo", "write_report", "keys", "SolveResult", "SimulationResult", "InverseResult",
                 "ProblemError"):
        assert hasattr(fishocp, name), name
    assert callable(fishocp.simulate) and callable(fishocp.inverse)


def test_import_and_solve_never_import_matplotlib():
    code = ("import sys, fishocp; r = fishocp.solve(fishocp.load_problem(%r)); "
            "print(r.status, 'matplotlib' in sys.modules)" % (SHORT,))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout.split()
    assert out == ["feasible", "False"]


def test_a_solve_result(solved):
    r = solved
    assert r.status == "feasible" and r.success and "certified" in r.message
    assert r.max_deviation_m <= 0.01
    # the tail law: radians, vectorised, and the sinusoid's parameters in degrees
    t = np.linspace(0, 4, 9)
    assert r.tail.theta(t).shape == (9,)
    assert r.tail.offset_deg == pytest.approx(math.degrees(r.tail.offset))
    assert -30 <= r.tail.offset_deg - r.tail.amplitude_deg
    s = r.sample(t)
    assert set(s) >= {"X", "Y", "X_desired", "Y_desired", "psi", "v_cx", "v_cy", "omega_z",
                      "theta", "theta_dot", "theta_ddot"}
    assert np.allclose(s["theta"], r.tail.theta(t))
    gap = np.hypot(s["X"] - s["X_desired"], s["Y"] - s["Y_desired"])
    assert gap.max() <= r.max_deviation_m + 1e-4     # 9 samples of the 100 Hz maximum
    summary = r.to_summary()
    json.dumps(summary, allow_nan=False)
    assert summary["status"] == "feasible" and summary["certificate"]["certified"]


def test_results_pickle(solved):
    r = pickle.loads(pickle.dumps(solved))
    t = np.linspace(0, 4, 50)
    a, b = r.sample(t), solved.sample(t)
    assert all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    assert r.status == solved.status and r.certificate.max_deviation_m == \
        solved.certificate.max_deviation_m


def test_write_results_is_what_the_cli_writes(solved, tmp_path, run_cli):
    """The same problem solved by the CLI and by the API: solution.csv and servo.csv byte for
    byte (the solve is deterministic), and servo_frames() are those frames."""
    f = write_problem(tmp_path, json.dumps(SHORT))
    code, _, err = run_cli("solve", f, "--out", tmp_path / "cli", "--no-plots")
    assert code == 0, err
    fishocp.write_results(solved, tmp_path / "api", plots=False)
    for name in ("solution.csv", "servo.csv"):
        assert (tmp_path / "api" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    t, th = fishocp.servo_frames(solved)
    data = np.loadtxt(tmp_path / "cli" / "servo.csv", delimiter=",", skiprows=1)
    assert np.array_equal(data[:, 0], t) and np.abs(data[:, 1] - th).max() < 1e-9


def test_each_command_is_an_api_call(solved, tmp_path, run_cli):
    """export, report and keys from Python give what the CLI gives: the same servo file at a
    rate from the same result folder, a report.md, the key table; bad arguments are a
    ProblemError naming them, and nothing is written."""
    res = tmp_path / "res"
    fishocp.write_results(solved, res, plots=False)
    meta = fishocp.export_servo(res, rate_hz=25, formats="json", out=tmp_path / "py")
    code, _, err = run_cli("export", res, "--rate", "25", "--format", "json", "--out",
                           tmp_path / "cli")
    assert code == 0, err
    assert meta["rate_hz"] == 25
    a = json.loads((tmp_path / "py" / "servo.json").read_text())
    b = json.loads((tmp_path / "cli" / "servo.json").read_text())
    assert a["theta_deg"] == b["theta_deg"] and len(a["theta_deg"]) == 101   # 4 s at 25 Hz
    for bad in ({"rate_hz": 0.5}, {"rate_hz": "50"}, {"formats": ["csv", "xml"]}):
        with pytest.raises(fishocp.ProblemError, match=next(iter(bad))):
            fishocp.export_servo(res, out=tmp_path / "never", **bad)
    assert not (tmp_path / "never").exists()
    report = fishocp.write_report(res)
    assert report == res / "report.md" and "feasible" in report.read_text()
    with pytest.raises(fishocp.ProblemError, match="not a fishocp result folder"):
        fishocp.write_report(tmp_path)
    code, out, _ = run_cli("keys")
    assert code == 0 and out == fishocp.keys() and "`path.radius`" in out


def test_servo_frames_with_a_calibration(solved):
    cal = {"type": "linear", "center_us": 1500.0, "us_per_deg": 10.0, "min_us": 1000.0,
           "max_us": 2000.0, "trim_deg": 0.0}
    fr = fishocp.servo_frames(solved, rate_hz=20, calibration=cal)
    t, th = fr                            # two values, calibrated or not
    us = fr.pulse_us
    assert fr.rate_hz == 20 and len(t) == 81 and t[-1] == pytest.approx(4.0)
    assert np.array_equal(us, np.rint(1500 + 10 * th).astype(int))


def test_a_failed_solve_is_a_status_not_an_exception():
    r = fishocp.solve({**SHORT, "solver": {"max_iter": 1}, "method": {"starts": 1}})
    assert r.status == "undecided" and not r.success and "Ipopt did not converge" in r.message


def test_bad_input_is_a_problem_error_naming_the_key():
    with pytest.raises(fishocp.ProblemError, match="horizon_s"):
        fishocp.load_problem({**SHORT, "horizon_s": -1})
    with pytest.raises(fishocp.ProblemError, match="unknown key"):
        fishocp.load_problem({**SHORT, "horizn_s": 3})
    with pytest.raises(ValueError):                 # a ProblemError is a ValueError
        fishocp.load_problem(42)


def test_simulate_and_inverse_results():
    sim = fishocp.simulate(PROBLEMS / "paper_fig3.yaml")
    assert sim.status == "done" and sim.success
    t = sim.t[::7][:50]                        # times on the grid: the stored samples
    assert np.array_equal(sim.sample(t)["X"], sim.x[::7][:50, 0])
    mid = t[1:] - 0.005                        # between them: integrated again, same motion
    again = sim.sample(mid)
    ref = np.interp(mid, sim.t, sim.x[:, 0])
    assert np.abs(again["X"] - ref).max() < 1e-4     # linear interpolation of 100 Hz samples
    inv = fishocp.inverse(PROBLEMS / "paper_inverse.yaml")
    assert inv.status == "done" and inv.success
    assert set(inv.sample([1.0, 2.0])) >= {"theta", "theta_ddot", "psi"}
    assert pickle.loads(pickle.dumps(inv)).summary == inv.summary


def test_the_example_runs(tmp_path):
    r = subprocess.run([sys.executable, "examples/quickstart.py", str(tmp_path / "qs")],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("feasible") and (tmp_path / "qs" / "servo.csv").is_file()
    assert (tmp_path / "qs" / "path.png").is_file()


def test_load_result_gives_back_the_result_a_solve_wrote(tmp_path, solved):
    """The folder is the data: load_result rebuilds the result object (status, message,
    deviations, the tail law to 1e-12, the plan at its samples) from what write_results
    wrote."""
    folder = fishocp.write_results(solved, tmp_path / "r", plots=False)
    back = fishocp.load_result(folder)
    assert isinstance(back, fishocp.SolveResult)
    assert (back.status, back.message, back.feasible) == (solved.status, solved.message, True)
    assert back.max_deviation_m == solved.max_deviation_m
    t = np.linspace(0, solved.plan_s, 401)
    assert np.max(np.abs(back.tail.theta(t) - solved.tail.theta(t))) < 1e-12
    grid = np.linspace(0, solved.plan_s, 101)          # solution.csv's samples (100 Hz)
    a, b = back.sample(grid), solved.sample(grid)
    assert np.max(np.abs(a["X"] - b["X"])) < 1e-9 and np.max(np.abs(a["psi"] - b["psi"])) < 1e-9
    assert back.problem.name == solved.problem.name
    with pytest.raises(fishocp.ProblemError, match="load_result reads a `fishocp solve`"):
        sim = fishocp.write_results(fishocp.simulate(PROBLEMS / "paper_fig3.yaml"),
                                    tmp_path / "s", plots=False)
        fishocp.load_result(sim)


def test_feasible_is_the_verdict_and_success_is_a_decided_one(solved):
    assert solved.feasible and solved.success
    sim = fishocp.simulate(PROBLEMS / "paper_fig3.yaml")
    assert sim.success and not sim.feasible


def test_modules_are_not_shadowed_and_import_changes_no_environment():
    code = ("import importlib, os, sys, types; env = dict(os.environ); import fishocp; "
            "light = 'casadi' not in sys.modules; "
            "m = importlib.import_module('fishocp.sim.simulate'); "
            "print(isinstance(m, types.ModuleType), fishocp.sim.simulate is m, "
            "dict(os.environ) == env, light, isinstance(fishocp.simulate, types.FunctionType),"
            " fishocp.simulate is importlib.import_module('fishocp.api').simulate)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True, env={k: v for k, v in __import__("os").environ.items()
                                                   if k not in ("OMP_NUM_THREADS",
                                                                "OPENBLAS_NUM_THREADS")})
    assert out.stdout.split() == ["True"] * 6


def test_the_api_checks_its_arguments():
    """A scalar time is one sample (the same as the array of it); a boolean is not a rate;
    a missing result is a ProblemError naming it, not an AttributeError or KeyError."""
    import numpy as np

    r = fishocp.load_result(ROOT / "results" / "circle")
    one, arr = r.sample(1.234), r.sample(np.array([1.234]))
    assert one["X"].shape == (1,) and one["X"][0] == arr["X"][0]
    with pytest.raises(fishocp.ProblemError, match="rate_hz"):
        fishocp.servo_frames(r, rate_hz=True)
    # outside the plan: refused, unless asked to hold its ends
    end = r.plan_s
    for t in (-0.5, end + 0.5, [0.0, end + 1.0], float("nan")):
        with pytest.raises(fishocp.ProblemError, match="t:"):
            r.sample(t)
    held = r.sample(end + 0.5, extrapolate=True)
    assert held["X"][0] == pytest.approx(r.sample(end)["X"][0], abs=1e-12)
    for call in (lambda: fishocp.write_results(None, "nowhere"), lambda: fishocp.plot(None),
                 lambda: fishocp.servo_frames(None)):
        with pytest.raises(fishocp.ProblemError, match="takes a"):
            call()


def _inverse(rate_hz):
    """The paper's inverse over its first 3 s at an output rate [Hz] (its path file read from
    the problems folder)."""
    from fishocp.spec.problem import problem_from_document

    doc = __import__("yaml").safe_load((PROBLEMS / "paper_inverse.yaml").read_text())
    doc.update(horizon_s=3, output={"rate_hz": rate_hz})
    return fishocp.inverse(problem_from_document(doc, PROBLEMS / "paper_inverse.yaml"))


def test_every_result_samples_the_same_state_names_on_its_own_grid(solved):
    """sample(names, grid=) on every result (rockit's form): the state and the tail's three
    quantities everywhere, the result's own grid ``t`` by default, ``sample(t)`` the same as
    ``sample(grid=t)``, a name it does not have a ProblemError listing those it has."""
    from fishocp.results.records import STATE_SAMPLES

    sim = fishocp.simulate(PROBLEMS / "paper_fig3.yaml")
    inv = _inverse(100)
    for r in (solved, sim, inv):
        assert set(STATE_SAMPLES) <= set(r.names), type(r).__name__
        whole = r.sample()
        assert set(whole) == {"t", *r.names} and np.array_equal(whole["t"], r.t)
        assert all(whole[n].shape == r.t.shape for n in r.names)
        g = np.linspace(0.0, float(r.t[-1]), 37)
        two = r.sample(["X", "theta"], grid=g)
        assert set(two) == {"t", "X", "theta"}
        assert np.array_equal(two["X"], r.sample(g)["X"], equal_nan=True)
        assert set(r.sample("psi", grid=1.0)) == {"t", "psi"}
        with pytest.raises(fishocp.ProblemError, match="it has X, Y, psi"):
            r.sample(["X", "velocity"])
        with pytest.raises(fishocp.ProblemError, match="grid"):
            r.sample(grid="control")
    # the simulation's grid is its output grid; the solve's that of solution.csv
    assert np.array_equal(sim.t, sim.sample()["t"])
    assert solved.t[-1] == pytest.approx(solved.plan_s, abs=1e-12)


def test_the_inverse_samples_between_its_grid_as_a_refined_inverse_does():
    """Between its output samples the inverse is a cubic through them, not a straight line:
    sampled at the 400 Hz grid's times, the 50 Hz inverse is within a 100th of the linear
    interpolation's error of the 400 Hz inverse (ψ, θ: O(h⁴) against O(h²), h = 20 ms, 8×
    finer; the grids' own integration differences, at the tolerances of (27)'s integrator,
    are far below either)."""
    coarse, fine = _inverse(50), _inverse(400)
    inside = (fine.t > 0.5) & (fine.t < 2.5)       # away from the start's transient
    g = fine.t[inside]
    ref = fine.sample(["psi", "theta"], grid=g)
    got = coarse.sample(["psi", "theta"], grid=g)
    for n in ("psi", "theta"):
        cubic = np.abs(got[n] - ref[n]).max()
        linear = np.abs(np.interp(g, coarse.t, getattr(coarse.solution, n)) - ref[n]).max()
        assert cubic < linear / 100, (n, cubic, linear)
    # X, Y are the desired path's own, at any time
    p = coarse.problem.path(g)
    assert np.array_equal(coarse.sample("X", grid=g)["X"], p.X)


def test_every_result_round_trips_through_its_dict_as_strict_json(solved):
    """to_dict()/from_dict(): strict JSON, the same class, status, message, summary, and the
    same samples at the grid's times; a solve's tail law to 1e-12 anywhere; the wrong class or
    a dict that is not a result's is a ProblemError."""
    from fishocp.results.records import Result

    sim = fishocp.simulate(PROBLEMS / "paper_fig3.yaml")
    inv = _inverse(100)
    loaded = fishocp.load_result(ROOT / "results" / "circle")
    for r in (solved, loaded, sim, inv):
        text = json.dumps(r.to_dict(), allow_nan=False)
        back = Result.from_dict(json.loads(text))
        assert type(back) is type(r)
        assert (back.status, back.message, back.feasible) == (r.status, r.message, r.feasible)
        assert back.to_summary() == r.to_summary()
        a, b = r.sample(), back.sample()
        for n in r.names:
            if n == "residual_26" and r is solved:
                # (26)'s residual takes the states' derivatives: a dict holds the states at
                # the samples, and their spline's slope is not the collocation polynomials'
                # (one-sided at the intervals' joins); a loaded result's is the spline's both
                # times, and round-trips exactly
                continue
            assert np.allclose(a[n], b[n], rtol=0, atol=1e-12, equal_nan=True), (n, type(r))
    t = np.linspace(0, solved.plan_s, 1001)
    back = fishocp.SolveResult.from_dict(json.loads(json.dumps(solved.to_dict())))
    assert np.max(np.abs(back.tail.theta(t) - solved.tail.theta(t))) < 1e-12
    assert back.max_deviation_m == solved.max_deviation_m
    with pytest.raises(fishocp.ProblemError, match="holds a SimulationResult"):
        fishocp.SolveResult.from_dict(sim.to_dict())
    with pytest.raises(fishocp.ProblemError, match="result"):
        Result.from_dict({"status": "done"})


def test_export_report_and_robust_take_a_result_object_or_its_folder(tmp_path, solved):
    """A result object is as good as its folder: export_servo, write_report and robust of the
    in-memory result (written into ``out``) give the files and rows that the same calls on
    the folder write_results wrote give; one only in memory without ``out`` is refused with
    a ProblemError naming ``out``, before anything is written."""
    import copy

    mem = copy.copy(solved)
    mem.folder = None
    for call in (lambda: fishocp.export_servo(mem), lambda: fishocp.write_report(mem),
                 lambda: fishocp.robust(mem, vary=["fish.C_D=2.2"])):
        with pytest.raises(fishocp.ProblemError, match="out"):
            call()
    assert not any(tmp_path.iterdir())
    folder = fishocp.write_results(copy.copy(solved), tmp_path / "folder", plots=False)
    on_folder = fishocp.export_servo(folder, rate_hz=25, out=tmp_path / "e1")
    on_result = fishocp.export_servo(copy.copy(mem), rate_hz=25, out=tmp_path / "e2")
    assert (tmp_path / "e1" / "servo.csv").read_text() == (tmp_path / "e2" / "servo.csv").read_text()
    assert on_folder["max_deviation_from_path_m"] == on_result["max_deviation_from_path_m"]
    assert on_folder["certified"] == on_result["certified"]
    loaded = fishocp.load_result(folder)           # a loaded result works on its own folder
    assert fishocp.write_report(loaded) == folder / "report.md"
    assert fishocp.write_report(copy.copy(mem), out=tmp_path / "rep").is_file()
    a = fishocp.robust(folder, vary=["fish.C_D=2.074,2.44"], out=tmp_path / "r1", workers=1,
                       plots=False)
    b = fishocp.robust(copy.copy(mem), vary=["fish.C_D=2.074,2.44"], out=tmp_path / "r2",
                       workers=1, plots=False)
    # the folder's study reads servo.csv (angles to 15 digits), the in-memory one takes the
    # frames unrounded; the adaptive integrator's steps then differ, which moves the
    # deviation by its tolerances (rtol 1e-10, atol 1e-12: 7e-9 relative seen): rel 1e-6 is that
    # with room, and far below any deviation a study reports (0.1 mm in 8 mm is 1e-2)
    assert a.summary["worst_case"]["max_deviation_m"] == pytest.approx(
        b.summary["worst_case"]["max_deviation_m"], rel=1e-6)
    import csv
    ta, tb = (list(csv.DictReader(open(tmp_path / r / "robust.csv"))) for r in ("r1", "r2"))
    assert len(ta) == len(tb) == 2
    for x, y in zip(ta, tb):
        assert float(x["max_deviation_m"]) == pytest.approx(float(y["max_deviation_m"]),
                                                            rel=1e-6)
