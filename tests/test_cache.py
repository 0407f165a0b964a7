"""A search kept for the next command on the same problem (fishocp.runtime.cache): `check` then
`solve` runs the search once, and the solve that continues from it gives the result of a
solve that searched again; anything the search depends on is in the fingerprint."""
import json
import shutil

import numpy as np
import pytest

from conftest import PROBLEMS, write_problem
from fishocp.runtime import cache
from fishocp.spec.problem import load_problem


@pytest.fixture
def kept(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("FISHOCP_CACHE", str(folder))
    return folder


def test_the_fingerprint_follows_the_document_its_files_and_the_options(tmp_path, kept):
    track = tmp_path / "track.csv"
    rows = "".join(f"{k},{0.01 * k},0\n" for k in range(8))
    track.write_text("t,X,Y\n" + rows)
    doc = "horizon_s: 7\ninitial_state: free\npath: {type: csv, file: track.csv}\n" \
          "tail: {law: {type: free}}\n"
    f = write_problem(tmp_path, doc)
    key = cache.fingerprint(load_problem(f), suggestion=True)
    assert key == cache.fingerprint(load_problem(f), suggestion=True)
    assert key != cache.fingerprint(load_problem(f), suggestion=False)
    track.write_text("t,X,Y\n" + rows.replace("7,0.07,0", "7,0.071,0"))   # the file's contents
    assert key != cache.fingerprint(load_problem(f), suggestion=True)
    f.write_text(doc.replace("horizon_s: 7", "horizon_s: 6.5"))
    assert key != cache.fingerprint(load_problem(f), suggestion=True)


def test_an_entry_is_kept_read_back_and_an_unreadable_one_ignored(kept):
    w = np.linspace(0, 1, 7)
    cache.store("k1", {"status": "feasible", "x": float("inf")}, w)
    got = cache.load("k1")
    assert got["status"] == "feasible" and np.array_equal(got["w"], w)
    (kept / "k1.json").write_text("{not json")
    assert cache.load("k1") is None and cache.load("nothing") is None


def test_off_keeps_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("FISHOCP_CACHE", "off")
    assert cache.folder() is None
    cache.store("k", {}, np.zeros(2))
    assert cache.load("k") is None


def test_check_then_solve_searches_once_and_solves_as_a_fresh_solve(tmp_path, kept, run_cli):
    """envelope.yaml: `check`, then `solve` of the same problem continues from the check's
    search (its summary says so, and its progress), and its result is that of a `solve` that
    searched again (--no-cache): the same verdict, deviations and tail, to the last bit (the
    closest plan is found from the same certified plan by the same solves), its tightened/
    plan too."""
    f = tmp_path / "envelope.yaml"
    shutil.copy(PROBLEMS / "envelope.yaml", f)
    code, out, err = run_cli("check", f)
    assert code == 0 and list(kept.glob("*.json"))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "a", "--no-plots")
    assert code == 0 and "made before" in err
    code, out, err = run_cli("solve", f, "--out", tmp_path / "b", "--no-plots", "--no-cache")
    assert code == 0 and "made before" not in err
    run = json.loads((tmp_path / "a" / "run.json").read_text())["timings"]
    assert run["search.continued_from_kept_search"] is True        # a fact of the run
    assert "search.continued_from_kept_search" not in json.loads(
        (tmp_path / "b" / "run.json").read_text())["timings"]
    for name in ("summary.json", "servo.csv", "solution.csv"):     # the result: the same
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    # and the plan held inside for the closed loop, kept with the check's search
    for name in ("summary.json", "servo.csv"):
        a, b = tmp_path / "a" / "tightened" / name, tmp_path / "b" / "tightened" / name
        assert a.read_bytes() == b.read_bytes(), name


def test_check_then_solve_of_an_infeasible_path_writes_its_suggestion_without_searching(
        tmp_path, kept, run_cli):
    """A 4 s line faster than the fullest 1 Hz stroke swims (check: exit 1; solve: 0, its
    result written): `check` keeps its search and the plan certified at the suggested speed
    (under that variant's own fingerprint); the `solve` after it searches nothing (its
    progress has no solve line) and writes suggested/, the same files, to the last bit, as a
    solve that searched again (--no-cache)."""
    f = write_problem(tmp_path, "horizon_s: 4\ninitial_state: free\npath: {type: line, "
                      "speed: 0.05}\ntail:\n  max_rate_deg_s: 200\n  law: {type: sinusoid, "
                      "offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: "
                      "free}\nmethod: {starts: 1}\n")
    code, out, err = run_cli("check", f)
    assert code == 1 and "swimmable at path.speed" in out
    assert not (tmp_path / "a").exists()                 # check writes no result folder
    code, out, err = run_cli("solve", f, "--out", tmp_path / "a", "--no-plots")
    assert code == 0 and "made before" in err and "mean-square:" not in err, err
    code, out2, err2 = run_cli("solve", f, "--out", tmp_path / "b", "--no-plots", "--no-cache")
    assert code == 0 and "made before" not in err2 and "mean-square:" in err2
    for name in ("summary.json", "servo.csv"):
        for sub in ("", "suggested"):
            a, b = tmp_path / "a" / sub / name, tmp_path / "b" / sub / name
            assert a.read_bytes() == b.read_bytes(), (sub, name)
