"""Solver failure, interruption, oversize: every way a solve can fail ends in `undecided`
(exit 3) or `interrupted` (exit 130) — never a traceback, never `feasible` — and leaves the
previous results as they were.  Two runs of the same problem write identical files."""
from __future__ import annotations

import json
import signal
import subprocess
import sys

import casadi as ca
import pytest

from conftest import ROOT, write_problem
from fishocp.transcribe import ocp as OCP
from fishocp.transcribe.nlp import IPOPT_SUCCESS

SHORT = """
name: short
horizon_s: {horizon}
initial_state: free
path: {{type: circle, radius: 0.3413, speed: 0.0206}}
tail:
  stall_deg: 30
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0,
         phase_deg: free}}
{extra}
"""


def _previous_results(folder):
    folder.mkdir()
    (folder / "summary.json").write_text('{"fishocp_version": "0.1.0", "status": "feasible", '
                                           '"previous": true}\n')
    return (folder / "summary.json").read_bytes()


def test_nan_in_the_model_is_undecided_exit_3(tmp_path, run_cli, monkeypatch):
    """A model that evaluates to NaN (here: the deviation cost times sqrt(-1 - X^2)) makes
    Ipopt stop; the verdict is undecided with Ipopt's status, exit 3, no traceback."""
    real = OCP.Transcription._interval_function

    def poisoned(self):
        F = real(self)
        ins = [ca.SX.sym(n, F.size_in(i)) for i, n in enumerate(F.name_in())]
        outs = list(F(*ins))
        outs[2] = outs[2] * ca.sqrt(-1 - ins[0][0, 0] ** 2)    # the cost
        return ca.Function("interval", ins, outs, F.name_in(), F.name_out())

    monkeypatch.setattr(OCP.Transcription, "_interval_function", poisoned)
    f = write_problem(tmp_path, SHORT.format(horizon=2, extra=""))
    out = tmp_path / "out"
    code, stdout, err = run_cli("solve", f, "--out", out, "--no-plots")
    assert code == 3, (stdout, err)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "undecided" and s["feasible"] is False
    assert s["solver"]["status"] not in IPOPT_SUCCESS
    assert "Traceback" not in err
    assert not (out / "servo.csv").exists()        # nothing exported from an undecided solve
    code, stdout, _ = run_cli("check", f)
    assert code == 3 and "undecided" in stdout


def test_problem_too_large_for_the_machine_is_undecided_exit_3(tmp_path, run_cli):
    """3600 s at 1000 intervals/s is ~9e7 variables (~3.5 TB): refused before anything is
    built, undecided, exit 3; the previous results are replaced only by the summary (and its
    report) saying so (solve), or left alone (check)."""
    f = write_problem(tmp_path, SHORT.format(horizon=3600,
                                             extra="method: {intervals_per_s: 1000}"))
    code, stdout, err = run_cli("check", f)
    assert code == 3 and "undecided" in stdout and "GB" in stdout, (stdout, err)
    out = tmp_path / "out"
    code, stdout, err = run_cli("solve", f, "--out", out)
    assert code == 3
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "undecided" and s["solver"]["status"] == "Not_Run_Too_Large"
    assert sorted(p.name for p in out.iterdir()) == [".fishocp-result.json", "report.md",
                                                     "run.json", "summary.json"]


def test_ctrl_c_exits_130_and_keeps_previous_results(tmp_path):
    """SIGINT while Ipopt runs (sent once the solve's progress line is out): one line on
    stderr, exit 130, the previous results byte for byte, no staging folder left behind."""
    f = write_problem(tmp_path, SHORT.format(horizon=60, extra=""))
    out = tmp_path / "out"
    before = _previous_results(out)
    listing = sorted(p.name for p in tmp_path.iterdir())
    p = subprocess.Popen([sys.executable, "-m", "fishocp", "solve", str(f), "--out", str(out)],
                         stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    first = p.stderr.readline()          # "fishocp: N intervals x degree 3: ..." then Ipopt
    assert "intervals" in first, first
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130, (p.returncode, first, err)
    assert err.strip().splitlines() == ["fishocp: interrupted (SIGINT); previous results left "
                                        "unchanged"]
    assert (out / "summary.json").read_bytes() == before
    assert sorted(q.name for q in tmp_path.iterdir()) == listing


def test_two_solves_write_identical_files(tmp_path, run_cli):
    """Determinism: the same problem solved twice gives byte-identical solution and servo
    files (and summaries apart from the timings)."""
    f = write_problem(tmp_path, SHORT.format(horizon=4, extra=""))
    for d in ("a", "b"):
        assert run_cli("solve", f, "--out", tmp_path / d, "--no-plots")[0] == 0
    for name in ("solution.csv", "servo.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("a", "b"))
    for k in ("status", "max_deviation_m", "resimulation_error_m", "initial_state"):
        assert a[k] == b[k]
    assert a["solver"]["iterations"] == b["solver"]["iterations"]


@pytest.mark.parametrize("max_iter", [1, 3])
def test_unconverged_is_never_feasible(tmp_path, run_cli, max_iter):
    f = write_problem(tmp_path, SHORT.format(horizon=3, extra=f"solver: {{max_iter: {max_iter}}}"))
    code, stdout, _ = run_cli("check", f)
    assert code == 3 and "undecided" in stdout and "Maximum_Iterations_Exceeded" in stdout


@pytest.mark.slow
def test_running_out_of_memory_is_undecided_not_killed(tmp_path):
    """With the address space capped at 1.2 GB, a 600 s problem at 20 intervals/s (~290k
    variables, ~2 GB to solve) cannot be built and solved: the failed allocation is caught,
    the answer is undecided, exit 3, one line — not a crash and not the kernel's
    out-of-memory kill.  (A 200 s problem, ~100k variables, ran out of memory while the NLP
    was expanded to SX; unexpanded it is solved within the cap.)"""
    import resource
    f = write_problem(tmp_path, SHORT.format(horizon=600,
                                             extra="method: {intervals_per_s: 20, refine: false}"))
    cap = 1200 * 1024 * 1024

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    r = subprocess.run([sys.executable, "-m", "fishocp", "check", str(f)], capture_output=True,
                       text=True, cwd=ROOT, preexec_fn=limit, timeout=600)
    assert r.returncode == 3, (r.stdout, r.stderr[-2000:])
    assert "undecided" in r.stdout and "out of memory" in r.stdout
    assert "Traceback" not in r.stderr


def test_an_expanded_solver_that_runs_out_of_memory_is_built_unexpanded(tmp_path, monkeypatch):
    """The verdict search's further starts expand their solvers to SX (faster evaluations);
    if that allocation fails, the same NLP is solved unexpanded rather than the search
    ending undecided."""
    from fishocp.search import feasibility
    from fishocp.spec.problem import load_problem
    from fishocp.search.pipeline import build_ocp, grid_for
    from test_solve import search_for

    prob = load_problem(write_problem(tmp_path, SHORT.format(horizon=4, extra="")))
    ocp = build_ocp(prob)
    s = search_for(prob, ocp)
    real, calls = feasibility.build_solver, []

    def build(tr, opts, *, verbose=False, expand=False):
        calls.append(expand)
        if expand:
            raise MemoryError("building the NLP's derivatives ran out of memory")
        return real(tr, opts, verbose=verbose, expand=expand)

    monkeypatch.setattr(feasibility, "build_solver", build)
    c = s.solve_start(grid_for(ocp, prob.method))
    assert calls[:2] == [True, False] and c.sol.success
