"""Studies on a Dask cluster (fishocp sweep, fishocp robust): the same verdicts as one case at a
time, rows that do not depend on the number of workers, resumption, and a scheduler and worker
started from the `dask` command line as a user with a cluster would."""
import csv
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

import fishocp
from conftest import ROOT, paper_circle, write_problem
from fishocp.studies.cases import Vary
from test_verdicts import independent_deviation

BASE = "name: ring\n" + paper_circle(3, "method: {starts: 1}")
#: a swimmable speed and one the fish cannot reach (its top speed is ~0.04 m/s)
SPEEDS = "path.speed=0.02,0.08"
VOLATILE = ("worker", "time_s")


def rows(folder, name="sweep"):
    """The study's table, each row with where and how long its case ran (cases/NNNNN.run.json,
    kept out of the tracked table)."""
    with open(folder / f"{name}.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    for r in table:
        run = folder / "cases" / f"{int(r['case']):05d}.run.json"
        r.update({k: str(v) for k, v in json.loads(run.read_text()).items()})
    return table


def stable(rs):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rs]


def test_values_of_a_varied_key():
    assert Vary.parse("path.radius=0.2:0.6:5").values == (0.2, 0.3, 0.4, 0.5, 0.6)
    assert Vary.parse("path.radius=0.05:0.55:11").values[2] == 0.15
    assert Vary.parse("tail.law.amplitude_deg=free,10").values == ("free", 10)
    for bad in ("path.radius", "path.radius=", "=1,2", "path.radius=1:2:x", "path.radius=1,1",
                "path..radius=1"):
        with pytest.raises(fishocp.ProblemError, match="--vary"):
            Vary.parse(bad)


@pytest.mark.parametrize("vary, key, words", [
    ("path.radus=0.2", "path.radus", "did you mean 'radius'"),
    ("path.radius=-1,0.2", "path.radius", "must be > 0"),
])
def test_every_case_is_validated_before_anything_runs(tmp_path, run_cli, vary, key, words):
    f = write_problem(tmp_path, BASE)
    out = tmp_path / "sweep"
    code, _, err = run_cli("sweep", f, "--vary", vary, "--out", out)
    line = err.strip()
    assert code == 2 and "\n" not in line and key in line and words in line
    assert "Traceback" not in err and not out.exists()


@pytest.mark.slow
def test_a_sweep_gives_the_verdicts_of_one_case_at_a_time(tmp_path):
    """Two local workers (three cases: more than the workers, so a cluster); each row's
    verdict and deviation are those of fishocp.solve run in this process on the same case as
    the sweep runs it (without the suggestion and its continuation: the sweep is the search
    over speeds); the figure is drawn."""
    f = write_problem(tmp_path, BASE)
    three = SPEEDS.replace("0.02,", "0.02,0.03,")
    r = fishocp.sweep(f, [three], out=tmp_path / "two", workers=2)
    assert r.success and r.summary["cases"] == 3 and len(r.summary["workers"]) == 2
    got = rows(tmp_path / "two")
    assert [g["path.speed"] for g in got] == ["0.02", "0.03", "0.08"]
    for g, speed in zip(got, (0.02, 0.03, 0.08)):
        one = fishocp.solve(fishocp.load_problem({**_doc(f), "path": {
            "type": "circle", "radius": 0.3413, "speed": speed}}), crosscheck=False,
            suggest=False)
        assert g["status"] == one.status
        assert float(g["max_deviation_m"]) == pytest.approx(one.max_deviation_m, rel=1e-9)
        assert g["worker"] in {w["name"] for w in r.summary["workers"].values()}
    assert [g["status"] for g in got][::2] == ["feasible", "infeasible"]
    assert (tmp_path / "two" / "sweep.png").stat().st_size > 10_000
    # the rows do not depend on the number of workers (one: in process)
    one_worker = fishocp.sweep(f, [three], out=tmp_path / "one", workers=1, plots=False)
    assert one_worker.summary["scheduler"] == "in-process"
    assert stable(rows(tmp_path / "one")) == stable(got) and one_worker.success


def _doc(f):
    import yaml
    return yaml.safe_load(f.read_text())


def test_an_interrupted_sweep_is_resumed_by_the_same_command(tmp_path):
    """What finished is kept and not run again; another sweep or a user's folder is never
    written into."""
    f = write_problem(tmp_path, BASE)
    out = tmp_path / "s"
    fishocp.sweep(f, ["path.radius=0.3,0.4"], out=out, workers=1, plots=False)
    before = rows(out)
    (out / "cases" / "00001.json").unlink()           # as if cut before its row arrived
    seen = []
    r = fishocp.sweep(f, ["path.radius=0.3,0.4"], out=out, workers=1, plots=False,
                      progress=lambda *a: seen.append(a))
    assert r.summary["resumed"] == 1 and len(seen) == 1 and seen[0][:2] == (2, 2)
    assert stable(rows(out)) == stable(before)
    kept = (out / "cases" / "00000.json").read_bytes()
    with pytest.raises(fishocp.ProblemError, match="holds a different sweep"):
        fishocp.sweep(f, ["path.radius=0.3,0.5"], out=out, workers=1)
    assert (out / "cases" / "00000.json").read_bytes() == kept
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(fishocp.ProblemError, match="not a fishocp result"):
        fishocp.sweep(f, ["path.radius=0.3"], out=mine, workers=1)
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_cases_and_the_same_command_resumes(tmp_path):
    """SIGINT to the whole process group (as Ctrl-C in a terminal) once a case has finished:
    exit 130, one line, no worker tracebacks, the finished case kept; the same command then
    runs only the others."""
    import signal

    f = write_problem(tmp_path, BASE)
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "fishocp", "sweep", str(f), "--vary",
           "path.radius=0.2,0.25,0.3,0.35,0.4,0.45", "--workers", "1", "--out", str(out),
           "--no-plots"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    for _ in range(1200):
        if (out / "cases" / "00000.json").exists() or p.poll() is not None:
            break
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "the same command resumes" in err
    kept = sorted(q.name for q in (out / "cases").iterdir()     # the case files, not
                  if not q.name.endswith(".run.json"))          # their timings beside them
    assert "00000.json" in kept and len(kept) < 6
    assert json.loads((out / "sweep.json").read_text())["status"] == "interrupted"
    first = (out / "cases" / "00000.json").read_bytes()
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert f"{len(kept)} of 6 cases already done" in run.stderr
    assert (out / "cases" / "00000.json").read_bytes() == first     # not run again
    assert [r["case"] for r in rows(out)] == [str(i) for i in range(6)]


def test_a_sweep_on_a_scheduler_and_worker_started_from_the_dask_command_line(tmp_path):
    """`dask scheduler` and `dask worker` as separate processes on 127.0.0.1; `fishocp sweep
    --scheduler ADDRESS` runs there, the worker named in each row."""
    f = write_problem(tmp_path, BASE)
    dask = shutil.which("dask", path=os.path.dirname(sys.executable))
    assert dask, "the dask command line is installed with distributed"
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        for _ in range(300):
            if sched_file.exists() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen([dask, "worker", address, "--nthreads", "1",
                                       "--nworkers", "1", "--name", "tank-pc",
                                       "--no-dashboard"], cwd=tmp_path,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      env=env))
        cmd = [sys.executable, "-m", "fishocp", "sweep", str(f), "--vary", SPEEDS, "--out",
               str(tmp_path / "cluster"), "--scheduler", address, "--no-plots"]
        run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env,
                             timeout=600)
        assert run.returncode == 0, run.stderr
        got = rows(tmp_path / "cluster")
        assert [g["status"] for g in got] == ["feasible", "infeasible"]
        assert {g["worker"] for g in got} == {"tank-pc"}
        meta = json.loads((tmp_path / "cluster" / "run.json").read_text())
        assert meta["scheduler"] == address
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(timeout=30)


@pytest.mark.slow
def test_robust_reports_the_deviation_an_independent_resimulation_gives(tmp_path):
    """The circle plan's servo frames with the paper's identified C_D = 2.074 and the CFD
    2.44: robust.csv's deviations are those of DOP853 on the written servo.csv (sampled at
    1 kHz instead of 100 Hz: < 10 µm apart, see test_verdicts)."""
    f = write_problem(tmp_path, "name: ring\n" + paper_circle(8, "method: {starts: 1}"))
    res = tmp_path / "plan"
    fishocp.write_results(fishocp.solve(f, crosscheck=False), res, plots=False)
    r = fishocp.robust(res, vary=["fish.C_D=2.074,2.44"], workers=2)
    assert r.success and r.folder == tmp_path / "plan-robust"
    got = rows(r.folder, "robust")
    for g in got:
        cd = float(g["fish.C_D"])
        ref = independent_deviation(res, f, fish={"C_D": cd})
        assert float(g["max_deviation_m"]) == pytest.approx(ref, rel=1e-3, abs=1e-5)
    s = r.summary
    assert s["matters_most"]["key"] == "fish.C_D"
    assert s["worst_case"]["max_deviation_m"] == pytest.approx(max(float(g["max_deviation_m"])
                                                                  for g in got), rel=1e-9)
    assert (r.folder / "robust.png").is_file()
    with pytest.raises(fishocp.ProblemError, match="fish"):
        fishocp.robust(res, vary=["path.radius=0.2"], out=tmp_path / "x")
    with pytest.raises(fishocp.ProblemError, match="C_D"):
        fishocp.robust(res, vary=["fish.C_D=-1"], out=tmp_path / "x")
    lhs = fishocp.robust(res, sample=["fish.C_D=2.0:2.6"], samples=5, seed=3,
                         out=tmp_path / "lhs", workers=1, plots=False)
    c = sorted(float(g["fish.C_D"]) for g in rows(lhs.folder, "robust"))
    assert len(c) == 5 and 2.0 <= c[0] and c[-1] <= 2.6
    assert len({int((x - 2.0) / 0.12) for x in c}) == 5        # one per stratum of the LHS


def test_bad_scheduler_addresses_and_cases_check_would_refuse(tmp_path, run_cli):
    """Found by an adversarial pass: a malformed --scheduler is one line, exit 2, and nothing
    is written; so is a case `check` would refuse (a table law), before anything runs."""
    f = write_problem(tmp_path, BASE)
    for address in ("notanaddress", "localhost:abc", "http://127.0.0.1:8787"):
        code, _, err = run_cli("sweep", f, "--vary", "path.radius=0.2", "--out",
                               tmp_path / "s", "--scheduler", address)
        assert code == 2 and "--scheduler" in err and "Traceback" not in err, err
        assert not (tmp_path / "s").exists()
    (tmp_path / "tail.csv").write_text("t,theta_deg\n0,0\n1,1\n2,0\n3,-1\n4,0\n")
    tab = write_problem(tmp_path, "horizon_s: 3\npath: {type: line, speed: 0.02}\n"
                        "tail: {law: {type: table, file: tail.csv}}\n", "tab.yaml")
    code, _, err = run_cli("sweep", tab, "--vary", "tolerance_m=0.01,0.05", "--out",
                           tmp_path / "s")
    assert code == 2 and "a table law is for `fishocp simulate`" in err
    assert "tolerance_m=0.01" in err and not (tmp_path / "s").exists()


def test_a_robust_study_of_a_plan_solved_again_replaces_the_earlier_one(tmp_path):
    """The README's `fishocp robust results/circle --vary ...` after the plan was solved again
    (its frames' last digits change): the complete earlier study of the same folder and
    variations is replaced once the new one is complete (a user's note in it travels with
    it); a different variation, or an unfinished study, is still refused."""
    import shutil

    from tests.conftest import ROOT

    plan = tmp_path / "circle"
    shutil.copytree(ROOT / "results" / "circle", plan)
    out = tmp_path / "circle-robust"
    fishocp.robust(plan, vary=["fish.C_D=2.074"], out=out, workers=1, plots=False)
    first = json.loads((out / "robust.json").read_text())
    (out / "note.txt").write_text("mine")
    servo = (plan / "servo.csv").read_text().splitlines()
    t, th = servo[5].split(",")[:2]
    servo[5] = f"{t},{float(th) + 1e-9:.12g}"          # as a new solve's last digits
    (plan / "servo.csv").write_text("\n".join(servo) + "\n")
    r = fishocp.robust(plan, vary=["fish.C_D=2.074"], out=out, workers=1, plots=False)
    assert r.status == "complete"
    second = json.loads((out / "robust.json").read_text())
    assert second["fingerprint"] != first["fingerprint"]
    assert second["identity"] == first["identity"]
    assert (out / "note.txt").read_text() == "mine"
    assert not [p for p in tmp_path.iterdir() if ".fishocp-" in p.name]
    with pytest.raises(fishocp.ProblemError, match="different robust"):
        fishocp.robust(plan, vary=["fish.C_D=2.2"], out=out, workers=1, plots=False)


def test_a_second_study_into_a_folder_being_written_is_refused(tmp_path):
    """Two studies into one folder at once mixed their rows; the second is now refused by the
    folder's lock before anything runs, and nothing of it is written."""
    from fishocp.io.folders import FolderLock

    f = write_problem(tmp_path, BASE)
    out = tmp_path / "s"
    held = FolderLock(out)                       # as a first sweep running into it holds it
    try:
        with pytest.raises(fishocp.ProblemError, match="another fishocp study is writing"):
            fishocp.sweep(f, [SPEEDS], out=out, workers=1, plots=False)
        assert not out.exists()
    finally:
        held.release()
    assert not (tmp_path / ".s.fishocp-lock").exists()


@pytest.mark.slow
def test_a_sweep_of_a_problem_whose_csv_was_edited_is_not_resumed(tmp_path):
    """The fingerprint covers the files the problem reads (path.file): after the track is
    edited, the finished sweep is "a different sweep" and is not mixed with the new one."""
    t = np.linspace(0, 2, 41)
    track = lambda r: "t,X,Y\n" + "".join(                             # noqa: E731
        f"{a:.4f},{r * np.sin(0.06 * a / r):.6f},{r * (1 - np.cos(0.06 * a / r)):.6f}\n"
        for a in t)
    (tmp_path / "track.csv").write_text(track(0.34))
    f = write_problem(tmp_path, "name: tr\nhorizon_s: 2\ninitial_state: free\n"
                      "path: {type: csv, file: track.csv}\n"
                      "tail: {stall_deg: 30, law: {type: sinusoid, offset_deg: free, "
                      "amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}}\n"
                      "method: {starts: 1}\n")
    out = tmp_path / "s"
    fishocp.sweep(f, ["tolerance_m=0.01"], out=out, workers=1, plots=False)
    kept = (out / "sweep.csv").read_bytes()
    (tmp_path / "track.csv").write_text(track(0.30))
    with pytest.raises(fishocp.ProblemError, match="holds a different sweep"):
        fishocp.sweep(f, ["tolerance_m=0.01"], out=out, workers=1, plots=False)
    assert (out / "sweep.csv").read_bytes() == kept


def test_a_study_with_no_more_cases_than_workers_runs_in_process(tmp_path, monkeypatch):
    """Two cases on two workers, or any number on one: no cluster is started (starting one
    costs more than such cases); the rows are those a cluster's worker gives (the same
    function, deterministic), and the JSON says where they ran."""
    import distributed

    plan = tmp_path / "circle"
    shutil.copytree(ROOT / "results" / "circle", plan)

    def no_cluster(*a, **k):
        raise AssertionError("a LocalCluster was started")

    monkeypatch.setattr(distributed, "LocalCluster", no_cluster)
    r = fishocp.robust(plan, vary=["fish.C_D=2.074,2.44"], out=tmp_path / "a", workers=2,
                       plots=False)
    s = json.loads((tmp_path / "a" / "run.json").read_text())
    assert r.status == "complete" and s["scheduler"] == "in-process"
    got = {float(g["fish.C_D"]): float(g["max_deviation_m"]) for g in rows(r.folder, "robust")}
    assert set(got) == {2.074, 2.44} and all(g["worker"] == "local"
                                            for g in rows(r.folder, "robust"))
    # the plan's own fish reproduces the plan's certified re-simulation (4.70 mm)
    cert = json.loads((plan / "summary.json").read_text())["certificate"]
    assert abs(got[2.44] - cert["max_deviation_resimulated_m"]) < 1e-4
    monkeypatch.undo()


def test_a_two_key_boundary_is_the_outline_in_both_keys():
    """A region known in closed form — feasible where radius >= 10 x speed, with a hole at
    one case — gives, in either order of the keys, each key's feasible runs and the
    neighbouring values the verdict changes between, at every value of the other key."""
    from fishocp.studies.findings import _boundary

    radii = [0.05, 0.1, 0.15, 0.2, 0.25]
    speeds = [0.01, 0.015, 0.02]
    rows = [{"values": {"path.radius": r, "path.speed": v},
             "status": "feasible" if r >= 10 * v - 1e-12 and (r, v) != (0.25, 0.01)
             else "infeasible"} for r in radii for v in speeds]
    rows.append({"values": {"path.radius": 0.3, "path.speed": 0.01}, "status": "undecided"})
    for keys in (["path.radius", "path.speed"], ["path.speed", "path.radius"]):
        b = _boundary(keys, rows)
        assert b["keys"] == keys
        by_speed = {e["path.speed"]: e for e in b["path.radius"]}
        for v in speeds:
            first = min(r for r in radii if r >= 10 * v - 1e-12)
            want = [[first, 0.25]] if v != 0.01 else [[first, 0.2]]
            assert by_speed[v]["feasible"] == want
            changes = [c["between"] for c in by_speed[v]["changes"]]
            below = [r for r in radii if r < first]
            assert ([below[-1], first] in changes) == bool(below)
        assert [c["between"] for c in by_speed[0.01]["changes"]] == [[0.05, 0.1],
                                                                     [0.2, 0.25]]   # the hole
        by_radius = {e["path.radius"]: e for e in b["path.speed"]}
        for r in radii:
            ok = [v for v in speeds if r >= 10 * v - 1e-12 and (r, v) != (0.25, 0.01)]
            assert [x for run in by_radius[r]["feasible"] for x in run][:1] == ok[:1]
        assert by_radius[0.1]["changes"] == [{"between": [0.01, 0.015], "feasible_at": 0.01}]
        assert 0.3 not in by_radius                   # an undecided case decides nothing


def _square_case(item, offset):
    return {"status": "done", "value": item * item + offset}


def test_a_new_kind_of_study_is_one_registered_studykind(tmp_path):
    """The study extension point: a StudyKind (its columns, case function, findings, figure
    and line), registered, runs through run_study like the shipped ones — its table in case
    order, its JSON with its findings, its figure, resumable by the same call."""
    import matplotlib.pyplot as plt

    from fishocp.studies.core import STUDIES, StudyCases, StudyKind, register_study, run_study
    from fishocp.studies.folder import StudyFolder, fingerprint

    def figure(keys, values, rows, tolerance, plan):
        fig, ax = plt.subplots()
        ax.plot([r["values"]["x"] for r in rows], [r["value"] for r in rows], "o")
        return fig

    kind = StudyKind("squares", ("status", "value"), _square_case,
                     lambda keys, values, rows, tol: {"total": sum(r["value"] for r in rows)},
                     figure, lambda s: f"squares {s['status']}: total {s['total']:g}")
    register_study(kind)
    try:
        with pytest.raises(ValueError, match="registered already"):
            register_study(kind)
        values = [{"x": x} for x in (1, 2, 3)]
        items = {i: v["x"] for i, v in enumerate(values)}
        folder = StudyFolder(tmp_path / "sq", "squares", fingerprint("squares", items),
                             kind.columns)
        r = run_study("squares", StudyCases(folder, {"command": "squares"}, ["x"], values,
                                            items, (10,)), workers=1)
        assert r.status == "complete" and r.message == "squares complete: total 44"
        got = rows(tmp_path / "sq", "squares")
        assert [int(g["value"]) for g in got] == [11, 14, 19]            # x² + 10, in order
        assert json.loads((tmp_path / "sq" / "squares.json").read_text())["total"] == 44
        assert (tmp_path / "sq" / "squares.png").stat().st_size > 1000
        again = StudyFolder(tmp_path / "sq", "squares", fingerprint("squares", items),
                            kind.columns)
        r = run_study("squares", StudyCases(again, {"command": "squares"}, ["x"], values,
                                            items, (10,)), workers=1)
        assert r.status == "complete" and r.summary["resumed"] == 3    # nothing recomputed
    finally:
        STUDIES.pop("squares", None)
        plt.close("all")


def test_a_studys_tracked_files_hold_no_timings_or_machine_facts(tmp_path):
    """Where and how long a study ran (the scheduler, the workers, the seconds, the library
    versions) are in run.json and cases/NNNNN.run.json, which git ignores; the table, the
    description and the case files are the same wherever and however fast it runs.  A copy
    without them (a clone) resumes all the same."""
    import shutil

    f = write_problem(tmp_path, BASE)
    r = fishocp.sweep(f, [SPEEDS], out=tmp_path / "a", workers=1, plots=False)
    assert r.success and r.summary["wall_time_s"] > 0 and "versions" in r.summary
    head = (tmp_path / "a" / "sweep.csv").read_text().splitlines()[0].split(",")
    assert not set(VOLATILE) & set(head)
    meta = json.loads((tmp_path / "a" / "sweep.json").read_text())
    run = json.loads((tmp_path / "a" / "run.json").read_text())
    for k in ("scheduler", "workers", "wall_time_s", "versions", "resumed"):
        assert k not in meta and k in run
    for case in (tmp_path / "a" / "cases").glob("0000?.json"):
        assert not set(VOLATILE) & set(json.loads(case.read_text()))
    ignored = (ROOT / ".gitignore").read_text()
    assert "results/**/run.json" in ignored and "results/**/cases/*.run.json" in ignored
    # the tracked files alone (a clone): resumed, nothing run again, the same table
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    for p in [tmp_path / "b" / "run.json", *(tmp_path / "b" / "cases").glob("*.run.json")]:
        p.unlink()
    before = (tmp_path / "b" / "sweep.csv").read_text()
    again = fishocp.sweep(f, [SPEEDS], out=tmp_path / "b", workers=1, plots=False)
    assert again.summary["resumed"] == 2 and (tmp_path / "b" / "sweep.csv").read_text() == before


def test_the_fraction_within_tolerance_has_its_exact_confidence_interval():
    """Clopper-Pearson against its closed forms at the ends: all n within, the lower bound
    is (α/2)^(1/n) (16 of 16: 0.794); none, the upper bound 1 - (α/2)^(1/n); and between,
    the interval holds the fraction and narrows as n grows."""
    from fishocp.studies.findings import clopper_pearson

    lo, hi = clopper_pearson(16, 16)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 16), rel=1e-9)
    lo, hi = clopper_pearson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 10), rel=1e-9)
    a = clopper_pearson(9, 10)
    b = clopper_pearson(90, 100)
    assert a[0] < 0.9 < a[1] and b[0] < 0.9 < b[1] and b[1] - b[0] < a[1] - a[0]
