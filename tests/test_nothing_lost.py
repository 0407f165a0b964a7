"""Nothing lost, nothing crashes: the fault matrix.

Each row is a fault a user can cause (an --out that points somewhere it should not, a signal at
some stage, a hostile input) with what the user must see (exit code, one line on stderr, no
traceback) and what must be kept (earlier results byte for byte, the user's files).  The
README's "Faults" table is this matrix in words.
"""
import json
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import ROOT, write_problem

SHORT = """
name: short
horizon_s: 2
initial_state: free
path: {type: circle, radius: 0.3413, speed: 0.0206}
tail: {stall_deg: 30, law: {type: sinusoid, offset_deg: free, amplitude_deg: free,
                            frequency_hz: 1.0, phase_deg: free}}
"""


def fishocp(*args, cwd=None, env=None, preexec_fn=None, timeout=600):
    r = subprocess.run([sys.executable, "-m", "fishocp", *map(str, args)], capture_output=True,
                       text=True, cwd=cwd or ROOT, env=env, preexec_fn=preexec_fn,
                       timeout=timeout)
    return r.returncode, r.stdout, r.stderr


def snapshot(folder):
    """Every file below ``folder`` with its bytes (folders as None)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        out[str(p.relative_to(folder))] = None if p.is_dir() else p.read_bytes()
    return out


def one_clean_line(err):
    """The one line that says what went wrong (progress lines may come before it)."""
    lines = [ln for ln in err.strip().splitlines()
             if ln.startswith(("fishocp: error", "fishocp: interrupted")) or
             not ln.startswith("fishocp: ")]
    assert len(lines) == 1 and "Traceback" not in err and "\x1b" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def earlier(tmp_path_factory):
    """A finished solve to be protected."""
    d = tmp_path_factory.mktemp("earlier")
    f = write_problem(d, SHORT)
    code, _, err = fishocp("solve", f, "--out", d / "res", "--no-plots")
    assert code == 0, err
    return f, d / "res"


# ----------------------------------------------------------------------------- --out
def test_out_at_a_folder_of_other_files_is_refused_and_untouched(tmp_path, earlier):
    f, _ = earlier
    thesis = tmp_path / "thesis"
    (thesis / "sub").mkdir(parents=True)
    (thesis / "thesis.tex").write_text("\\chapter{Fish}\n")
    (thesis / "sub" / "fig.pdf").write_bytes(b"%PDF")
    before = snapshot(tmp_path)
    code, _, err = fishocp("solve", f, "--out", thesis)
    assert code == 2 and "--out" in one_clean_line(err) and "thesis.tex" in err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("which", ["a file", "the problem file"])
def test_out_at_a_regular_file_is_refused_and_the_file_kept(tmp_path, earlier, which):
    f, _ = earlier
    g = write_problem(tmp_path, SHORT, "q.yaml")
    target = g if which == "the problem file" else tmp_path / "notes.txt"
    if which == "a file":
        target.write_text("mine\n")
    before = snapshot(tmp_path)
    code, _, err = fishocp("solve", g, "--out", target)
    assert code == 2 and "not a folder" in one_clean_line(err)
    assert snapshot(tmp_path) == before


def test_a_rerun_replaces_its_result_and_keeps_the_users_note(tmp_path, earlier):
    f, res = earlier
    import shutil
    d = tmp_path / "res"
    shutil.copytree(res, d)
    (d / "my_notes.md").write_text("tank run 3: good\n")
    code, _, err = fishocp("solve", f, "--out", d, "--no-plots")
    assert code == 0, err
    assert (d / "my_notes.md").read_text() == "tank run 3: good\n"
    assert json.loads((d / "summary.json").read_text())["status"] == "feasible"
    assert "my_notes.md" not in json.loads((d / ".fishocp-result.json").read_text())["files"]


def test_out_where_nothing_can_be_written_is_refused_before_any_work(tmp_path, earlier):
    f, _ = earlier
    code, out, err = fishocp("solve", f, "--out", "/proc/fishocp-x")
    assert code == 2 and "--out" in one_clean_line(err) and out == ""


def test_a_write_failure_after_the_solve_says_so_and_keeps_earlier_results(tmp_path, earlier):
    """ulimit -f: the solve finishes, writing its files fails.  One line naming the failure
    and where the partial files are, exit 4; the earlier result unchanged."""
    import resource
    import shutil
    f, res = earlier
    d = tmp_path / "res"
    shutil.copytree(res, d)
    before = snapshot(d)

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    code, _, err = fishocp("solve", f, "--out", d, "--no-plots", preexec_fn=small_files)
    line = one_clean_line(err)
    assert code == 4 and "writing" in line and ".res.fishocp-partial-" in line, err
    assert snapshot(d) == before


# ----------------------------------------------------------------------------- signals
RUNNER = textwrap.dedent("""
    import os, signal, sys
    stage, sig = sys.argv[1], getattr(signal, sys.argv[2])
    fire = lambda: os.kill(os.getpid(), sig)
    import fishocp.transcribe.ocp as O, fishocp.transcribe.nlp as N, fishocp.search.feasibility as F
    import fishocp.results.runs as R
    if stage == "building":
        real_tr = O.Transcription.__init__
        def tr(self, *a, **k):
            fire(); real_tr(self, *a, **k)
        O.Transcription.__init__ = tr
    elif stage == "ipopt":
        real_eval = N.Monitor.eval
        def ev(self, arg):
            if self.iterations == 3:
                fire()
            return real_eval(self, arg)
        N.Monitor.eval = ev
    elif stage == "resimulation":
        real_cert = F.certify
        def cert(*a, **k):
            fire(); return real_cert(*a, **k)
        F.certify = cert
    elif stage == "writing":
        real_csv = R.write_csv
        def wcsv(*a, **k):
            real_csv(*a, **k); fire()
        R.write_csv = wcsv
    elif stage == "minimax":               # inside Ipopt, 3 iterations into the minimax solve
        real_mm, real_eval = F.Search.minimax_from, N.Monitor.eval
        armed = {"on": False}
        def mm(self, c):
            armed["on"] = True
            return real_mm(self, c)
        def ev(self, arg):
            if armed["on"] and self.iterations == 3:
                fire()
            return real_eval(self, arg)
        F.Search.minimax_from, N.Monitor.eval = mm, ev
    elif stage == "export":                # inside the servo export (its re-simulation)
        import fishocp.results.export as E
        real_cert = E.certify
        def ecert(*a, **k):
            fire(); return real_cert(*a, **k)
        E.certify = ecert
    from fishocp.cli.main import main
    sys.exit(main(sys.argv[3:]))
""")


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
@pytest.mark.parametrize("stage", ["building", "ipopt", "resimulation", "writing"])
def test_a_signal_at_any_stage_keeps_earlier_results(tmp_path, earlier, stage, sig, code):
    """The signal is sent from inside the stage (deterministic: no sleeps); inside Ipopt it
    arrives at iteration 3, where CasADi used to turn it into NonIpopt_Exception_Thrown and
    the run replaced the earlier result with an 'undecided' one."""
    import shutil
    f, res = earlier
    d = tmp_path / "res"
    shutil.copytree(res, d)
    before = snapshot(tmp_path)
    runner = tmp_path.parent / f"runner-{stage}-{sig}.py"
    runner.write_text(RUNNER)
    r = subprocess.run([sys.executable, str(runner), stage, sig, "solve", str(f), "--out",
                        str(d), "--no-plots"], capture_output=True, text=True, cwd=ROOT,
                       timeout=600)
    assert r.returncode == code, (r.returncode, r.stderr[-2000:])
    assert one_clean_line(r.stderr) == (f"fishocp: interrupted ({sig}); previous results left "
                                        "unchanged")
    assert snapshot(tmp_path) == before          # no staging folder left either


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
@pytest.mark.parametrize("stage, command", [("minimax", "solve"), ("export", "export")])
def test_a_signal_in_the_minimax_stage_or_an_export_keeps_earlier_results(
        tmp_path, earlier, stage, command, sig, code):
    """Inside the minimax solve (a tolerance of 1 mm: the first solve is not certified, the
    search goes on to minimise the largest deviation) and inside `fishocp export`'s
    re-simulation at another rate: exit 130/143, one line, every file as it was."""
    import shutil
    f, res = earlier
    d = tmp_path / "res"
    shutil.copytree(res, d)
    tight = write_problem(tmp_path, SHORT + "tolerance_m: 0.001\nmethod: {starts: 1}\n",
                          "tight.yaml")
    before = snapshot(tmp_path)
    runner = tmp_path.parent / f"runner-{stage}-{sig}.py"
    runner.write_text(RUNNER)
    args = (["solve", str(tight), "--out", str(d), "--no-plots", "--no-suggest"]
            if command == "solve" else ["export", str(d), "--rate", "100"])
    r = subprocess.run([sys.executable, str(runner), stage, sig, *args], capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    assert r.returncode == code, (r.returncode, r.stderr[-2000:])
    assert one_clean_line(r.stderr) == (f"fishocp: interrupted ({sig}); previous results left "
                                        "unchanged")
    assert snapshot(tmp_path) == before


def test_the_staging_folder_of_a_killed_run_is_removed_next_time(tmp_path, earlier):
    """SIGKILL cannot be caught: the staging folder stays, and the next run into the same
    place removes it (its process is gone); a swap cut between its renames is completed."""
    f, res = earlier
    runner = tmp_path / "runner.py"
    runner.write_text(RUNNER)
    d = tmp_path / "res"
    r = subprocess.run([sys.executable, str(runner), "writing", "SIGKILL", "solve", str(f),
                        "--out", str(d), "--no-plots"], cwd=ROOT, capture_output=True)
    assert r.returncode == -signal.SIGKILL
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".res.fishocp-tmp-")]
    # an earlier result moved aside by a killed swap ("old"), with no result in place
    import shutil
    shutil.copytree(res, tmp_path / ".other.fishocp-old-999999999-ab12cd34")
    code, _, err = fishocp("solve", f, "--out", d, "--no-plots")
    assert code == 0, err
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["other", "res", "runner.py"], left
    assert json.loads((tmp_path / "other" / "summary.json").read_text())["status"] == "feasible"


# ----------------------------------------------------------------------------- hostile inputs
BIG = "9" * 300
HOSTILE = {
    "duplicate key": ("horizon_s: 5\nhorizon_s: 3000\n", "horizon_s"),
    "sexagesimal": ("horizon_s: 1:30\n", "horizon_s"),
    "hexadecimal": ("horizon_s: 0x10\n", "horizon_s"),
    "underscore": ("horizon_s: 1_0\n", "horizon_s"),
    "huge horizon": (f"horizon_s: {BIG}\n", "horizon_s"),
    "huge center": (f"horizon_s: 5\npath: {{type: circle, center: [{BIG}, 0], radius: 1, "
                    "speed: 0.1}\n", "path.center"),
    "huge max_iter": (f"horizon_s: 5\nsolver: {{max_iter: {BIG}}}\n", "solver.max_iter"),
    "bogus linear solver": ("horizon_s: 5\nsolver: {linear_solver: bogus}\n",
                            "solver.linear_solver"),
    "bogus mu strategy": ("horizon_s: 5\nsolver: {mu_strategy: bogus}\n", "solver.mu_strategy"),
    "print level 100": ("horizon_s: 5\nsolver: {print_level: 100}\n", "solver.print_level"),
    "name with NUL": ('horizon_s: 5\nname: "a\\0b"\n', "name"),
    "name with escape": ('horizon_s: 5\nname: "a\\e[31mred"\n', "name"),
    "name too long": ("horizon_s: 5\nname: " + "n" * 300 + "\n", "name"),
    "name hidden": ("horizon_s: 5\nname: .hidden\n", "name"),
    "output too large": ("horizon_s: 3600\noutput: {rate_hz: 10000}\n", "output.rate_hz"),
    "calibration out of range": ("horizon_s: 5\nexport: {calibration: {us_per_deg: 30}}\n",
                                 "export.calibration"),
    "horizon 1e-9": ("horizon_s: 1e-9\n", "horizon_s"),
    "horizon 1e-300": ("horizon_s: 1e-300\n", "horizon_s"),
    "no tail law": ("horizon_s: 5\ntail: {stall_deg: 30}\n", "tail.law"),
    "no tail at all": ("horizon_s: 5\n", "tail.law"),
    "YAML 1.1 boolean": ("horizon_s: 5\nforward_only: yes\n", "forward_only"),
    "YAML 1.1 boolean off": ("horizon_s: 5\nexport: {clip: off}\n", "export.clip"),
    "alias bomb": ("a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
                   "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
                   "e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\n"
                   "g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f]\nh: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g]\n"
                   "horizon_s: *h\n", "horizon_s"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_a_hostile_problem_is_one_line_exit_2_and_writes_nothing(tmp_path, run_cli, case):
    text, key = HOSTILE[case]
    f = tmp_path / "p.yaml"
    f.write_text(text + ("" if "path:" in text or "alias" in case else
                         "path: {type: line, speed: 0.02}\n"))
    before = snapshot(tmp_path)
    code, out, err = run_cli("solve", f, "--out", tmp_path / "out")
    line = one_clean_line(err)
    assert code == 2 and f"{key}:" in line, line
    assert snapshot(tmp_path) == before


def test_a_horizon_shorter_than_a_tail_period_is_solved(tmp_path, run_cli):
    """0.9 s (the guess's one-period averages used to index past the end)."""
    f = write_problem(tmp_path, SHORT.replace("horizon_s: 2", "horizon_s: 0.9"))
    code, out, err = run_cli("check", f)
    assert code in (0, 1, 3) and "Traceback" not in err and out.startswith("short: ")


@pytest.mark.parametrize("case, body, key", [
    ("duplicate column", "t,X,Y,X\n" + "".join(f"{i},{i * 0.01},0,0\n" for i in range(10)),
     "appear more than once"),
    ("oversize field", "t,X,Y\n0," + "1" * 200_000 + ",0\n", "row 2"),
])
def test_a_hostile_csv_is_one_line_exit_2(tmp_path, run_cli, case, body, key):
    (tmp_path / "track.csv").write_text(body)
    f = write_problem(tmp_path, "horizon_s: 5\npath: {type: csv, file: track.csv}\n")
    code, _, err = run_cli("check", f)
    assert code == 2 and key in one_clean_line(err) and "path.file" in err


def test_a_track_too_long_for_the_smoothing_fit_is_refused(tmp_path, run_cli):
    """10^6 rows with the default GCV smoothing fit (scipy called the fit ill-posed)."""
    n = 1_000_000
    t = np.arange(n) * 1e-3
    (tmp_path / "track.csv").write_text("t,X,Y\n" + "\n".join(
        f"{a:.3f},{0.02 * a:.6f},0" for a in t) + "\n")
    f = write_problem(tmp_path, "horizon_s: 5\npath: {type: csv, file: track.csv}\n")
    code, _, err = run_cli("check", f)
    assert code == 2 and "path.fit" in one_clean_line(err) and "1,000,000 rows" in err


def test_ipopt_opt_in_the_working_directory_is_never_read(tmp_path, earlier):
    """An ipopt.opt with max_iter 1 next to the user: the solve is the same as without it."""
    f, res = earlier
    (tmp_path / "ipopt.opt").write_text("max_iter 1\nprint_level 12\noutput_file leak.txt\n")
    code, out, err = fishocp("check", f.resolve(), cwd=tmp_path)
    assert code == 0 and out.startswith("short: feasible"), (out, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ipopt.opt"]


@pytest.mark.parametrize("rate", ["1e9", "inf", "1e-9", "0", "-5", "nan"])
def test_export_rates_out_of_range_are_refused(earlier, run_cli, rate):
    _, res = earlier
    before = snapshot(res)
    code, _, err = run_cli("export", res, "--rate", rate)
    assert code == 2 and "--rate" in one_clean_line(err)
    assert snapshot(res) == before


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", '{"fishocp_version": "0.1.0"}'])
@pytest.mark.parametrize("command", ["export", "report"])
def test_export_and_report_of_a_broken_summary_are_refused(tmp_path, run_cli, text, command):
    d = tmp_path / "res"
    d.mkdir()
    (d / "summary.json").write_text(text)
    (d / "solution.csv").write_text("t,X,Y,theta\n0,0,0,0\n1,0,0,0\n")
    code, _, err = run_cli(command, d)
    assert code == 2 and "summary.json" in one_clean_line(err)


def test_plots_without_a_home_create_no_folders(tmp_path, earlier):
    f, _ = earlier
    env = {k: v for k, v in os.environ.items() if k not in ("HOME", "MPLCONFIGDIR")}
    code, _, err = fishocp("solve", f.resolve(), "--out", tmp_path / "res", cwd=tmp_path,
                           env=env)
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
    assert (tmp_path / "res" / "path.png").is_file()


def test_report_never_overwrites_a_report_in_a_folder_that_is_not_a_result(tmp_path, run_cli):
    (tmp_path / "summary.json").write_text('{"command": "solve", "status": "feasible"}')
    (tmp_path / "report.md").write_text("my own report\n")
    code, _, err = run_cli("report", tmp_path)
    assert code == 2 and "not a fishocp result folder" in one_clean_line(err)
    assert (tmp_path / "report.md").read_text() == "my own report\n"


def test_out_on_a_read_only_file_system_is_refused_before_any_work(tmp_path, earlier):
    """A read-only tmpfs (mounted for the test; skipped where this machine does not allow it)."""
    f, _ = earlier
    mnt = tmp_path / "ro"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a read-only file system here: {r.stderr.strip()}")
    try:
        code, out, err = fishocp("solve", f, "--out", mnt / "res")
        assert code == 2 and "cannot write" in one_clean_line(err) and out == ""
        assert "Read-only file system" in err
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


HANG = textwrap.dedent("""
    import sys, time
    import fishocp.transcribe.nlp as N, fishocp.cli.supervise as S
    S.GRACE_S, S.BUDGET_GRACE_S = float(sys.argv[1]), float(sys.argv[2])
    real_eval = N.Monitor.eval
    def ev(self, arg):
        if self.iterations == 3:            # a solve stuck in C code, spinning as the
            print("fishocp: HANG", file=sys.stderr, flush=True)   # allocator does: no
            while True:                                           # signal ends it
                try:
                    while True:
                        pass
                except BaseException:
                    pass
        return real_eval(self, arg)
    N.Monitor.eval = ev
    from fishocp.cli.main import main
    sys.exit(main(sys.argv[3:], supervise=True))
""")


def _hang(tmp_path, earlier, grace, budget_grace, extra=""):
    import shutil
    f, res = earlier
    g = write_problem(tmp_path, SHORT + extra, "hang.yaml")
    d = tmp_path / "res"
    shutil.copytree(res, d)
    runner = tmp_path.parent / f"hang-{tmp_path.name}.py"
    runner.write_text(HANG)
    before = snapshot(tmp_path)
    p = subprocess.Popen([sys.executable, str(runner), str(grace), str(budget_grace), "solve",
                          str(g), "--out", str(d), "--no-plots"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=ROOT)
    return p, before


def test_a_solve_stuck_in_c_code_ends_undecided_after_its_budget(tmp_path, earlier):
    """The child spends more CPU than method.time_budget_s (1 s) + the grace (patched to
    1 s): killed, its staging folder removed, undecided (exit 3), the earlier result
    untouched."""
    p, before = _hang(tmp_path, earlier, 60, 1, "method: {time_budget_s: 1}\n")
    out, err = p.communicate(timeout=300)
    assert p.returncode == 3, (out, err)
    assert "undecided: the solve did not return" in out and "Traceback" not in err
    assert snapshot(tmp_path) == before


def test_a_sigterm_ends_a_solve_stuck_in_c_code(tmp_path, earlier):
    """SIGTERM to the command while the child is stuck: forwarded, not honoured (the child
    cannot run Python), so after the grace (patched to 1 s) the child is killed: exit 143,
    one line, the earlier result untouched."""
    p, before = _hang(tmp_path, earlier, 1, 600)
    for line in p.stderr:
        if "HANG" in line:
            break
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 143, (out, err)
    assert one_clean_line(err) == "fishocp: interrupted (SIGTERM); previous results left unchanged"
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_inside_cvodes_is_honoured(tmp_path, sig, code):
    """A signal that lands inside CVODES (CasADi checks for signals there, runs the handler
    and swallows its exception: "rhs failed: KeyboardInterrupt") ends the run with 130/143
    and keeps the earlier result; before, the run went on and wrote "undecided" (exit 3).
    The long simulation spends ~15 s in one CVODES call; the signal comes 5 s in."""
    text = (ROOT / "problems" / "paper_fig3.yaml").read_text()
    short = write_problem(tmp_path, text.replace("horizon_s: 60", "horizon_s: 5"), "short.yaml")
    assert "horizon_s: 5\n" in short.read_text()
    long_ = write_problem(tmp_path, text.replace("horizon_s: 60", "horizon_s: 3000"),
                          "long.yaml")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "fishocp", "simulate", str(short), "--out",
                        str(out), "--no-plots"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    before = (out / "trajectory.csv").read_bytes()
    p = subprocess.Popen([sys.executable, "-m", "fishocp", "simulate", str(long_), "--out",
                          str(out), "--no-plots"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    import time
    time.sleep(5.0)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert "Traceback" not in err and "undecided" not in err
    assert (out / "trajectory.csv").read_bytes() == before
    assert json.loads((out / "summary.json").read_text())["horizon_s"] == 5


def test_a_users_hidden_folders_beside_out_are_never_cleaned(tmp_path, earlier):
    """Folders of the user's named like staging folders (``.cache.old-3999999``), and one
    named like fishocp's but without its marker, are left as they are by the cleanup."""
    f, res = earlier
    mine = [".cache.old-3999999", ".cache.tmp-3999999", ".x.fishocp-tmp-3999999-ab12",
            ".y.fishocp-old-3999999-cd34"]
    for name in mine:
        (tmp_path / name).mkdir()
        (tmp_path / name / "data.txt").write_text(name)
    code, _, err = fishocp("solve", f, "--out", tmp_path / "res2", "--no-plots")
    assert code == 0, err
    for name in mine:
        assert (tmp_path / name / "data.txt").read_text() == name
    assert not (tmp_path / "cache").exists() and not (tmp_path / "y").exists()


# ------------------------------------------------- a result folder is fishocp's only so far
def _copy(res, d):
    import shutil
    shutil.copytree(res, d)
    return d


def test_export_never_replaces_another_solves_servo_files(tmp_path, earlier, run_cli):
    """`export A --out B` where B is another solve's result: refused, B untouched (its
    servo files are certified for its own plan); into a new folder, and again into that
    export's folder, it is written."""
    _, res = earlier
    a, b = _copy(res, tmp_path / "A"), _copy(res, tmp_path / "B")
    (b / "servo.csv").write_text((b / "servo.csv").read_text())   # B as it was
    before = snapshot(b)
    code, _, err = run_cli("export", a, "--out", b)
    assert code == 2 and "--out" in err and "fishocp solve" in err and "Traceback" not in err
    assert snapshot(b) == before
    assert run_cli("export", a, "--out", tmp_path / "C")[0] == 0
    assert run_cli("export", a, "--out", tmp_path / "C", "--rate", "100")[0] == 0
    assert run_cli("export", a, "--out", tmp_path / "C", "--format", "json")[0] == 0
    assert (tmp_path / "C" / "servo.json").is_file()


@pytest.mark.parametrize("name, command", [("path.png", "solve"), ("servo.json", "export"),
                                           ("report.md", "report")])
def test_a_file_the_marker_does_not_list_is_the_users_and_never_replaced(
        tmp_path, earlier, run_cli, name, command):
    """A file in a result folder with an output's name that the marker does not list (the
    result was written without figures, JSON or a report, and the user put their own there)
    is refused by name, before any work, and left as it was."""
    f, res = earlier
    d = _copy(res, tmp_path / "res")
    m = json.loads((d / ".fishocp-result.json").read_text())
    m["files"] = [n for n in m["files"] if n != name]      # written without it
    (d / ".fishocp-result.json").write_text(json.dumps(m))
    (d / name).write_bytes(b"the user's own")
    before = snapshot(d)
    args = {"solve": ("solve", f, "--out", d), "export": ("export", d, "--format", "json"),
            "report": ("report", d)}[command]
    code, _, err = run_cli(*args)
    assert code == 2 and name in err and "did not" in err and "Traceback" not in err
    assert snapshot(d) == before


def test_a_copied_summary_does_not_make_a_users_folder_a_result(tmp_path, earlier, run_cli):
    """A folder holding a copy of a summary.json (naming fishocp_version, no marker) beside
    the user's own files is not an older result: --out there is refused, nothing deleted."""
    f, res = earlier
    d = tmp_path / "mine"
    d.mkdir()
    (d / "summary.json").write_bytes((res / "summary.json").read_bytes())
    (d / "analysis.ipynb").write_text("{}")
    before = snapshot(d)
    code, _, err = run_cli("solve", f, "--out", d, "--no-plots")
    assert code == 2 and "analysis.ipynb" in err
    assert snapshot(d) == before


def test_a_report_written_in_place_joins_the_marker(tmp_path, earlier, run_cli):
    """`fishocp report` adds report.md to the folder's own files, so a re-run replaces it."""
    f, res = earlier
    d = _copy(res, tmp_path / "res")
    (d / "report.md").unlink(missing_ok=True)
    m = json.loads((d / ".fishocp-result.json").read_text())
    m["files"] = [n for n in m["files"] if n != "report.md"]
    (d / ".fishocp-result.json").write_text(json.dumps(m))
    assert run_cli("report", d)[0] == 0
    assert "report.md" in json.loads((d / ".fishocp-result.json").read_text())["files"]
    assert run_cli("solve", f, "--out", d, "--no-plots")[0] == 0


def test_an_output_rate_below_the_servo_rate_is_solved_and_written(tmp_path, run_cli):
    """output.rate_hz 20 (solution.csv at 20 Hz, servo frames at 50 Hz): the export compares
    its re-simulation with the plan where it was sampled (it crashed on the two grids)."""
    f = write_problem(tmp_path, SHORT + "output: {rate_hz: 20}\n")
    code, out, err = run_cli("solve", f, "--out", tmp_path / "res", "--no-plots")
    assert code == 0 and "Traceback" not in err, err
    meta = json.loads((tmp_path / "res" / "servo_meta.json").read_text())
    assert meta["certified"] and meta["export_resimulation_error_m"] < 1e-3


@pytest.mark.parametrize("where", ["long name", "current folder", "a parent"])
def test_an_out_the_file_system_or_the_shell_cannot_take_is_refused_first(
        tmp_path, run_cli, where, monkeypatch):
    """A name over 255 bytes, the current folder (`--out .`) and a folder holding it: one
    line, exit 2, before any work; nothing written."""
    f = write_problem(tmp_path, SHORT)
    here = tmp_path / "work" / "here"
    here.mkdir(parents=True)
    monkeypatch.chdir(here)
    out = {"long name": tmp_path / ("x" * 300), "current folder": ".", "a parent": ".."}[where]
    before = snapshot(tmp_path)
    code, _, err = run_cli("solve", f, "--out", out)
    assert code == 2 and "--out" in one_clean_line(err)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_while_the_program_starts_is_one_line(sig, code):
    """The program's entry point handles SIGINT/SIGTERM before the heavy imports: it loads
    nothing heavy itself, and a signal then ends it with one line and 130/143 (it printed a
    KeyboardInterrupt traceback from inside numpy's import)."""
    probe = ("import sys, fishocp._entry as e; "
             "assert not {'numpy', 'casadi', 'scipy'} & set(sys.modules), sorted(sys.modules)")
    assert subprocess.run([sys.executable, "-c", probe], cwd=ROOT).returncode == 0
    run = ("import os, signal, time, fishocp._entry as e\n"
           "for s in (signal.SIGINT, signal.SIGTERM): signal.signal(s, e._starting)\n"
           f"os.kill(os.getpid(), signal.{sig})\ntime.sleep(30)\n")
    r = subprocess.run([sys.executable, "-c", run], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == code and "Traceback" not in r.stderr
    assert r.stderr.strip() == f"fishocp: interrupted ({sig} while starting); nothing was written"


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGHUP, signal.SIGQUIT])
def test_the_supervised_child_dies_with_its_parent(tmp_path, sig):
    """`kill -9` (or SIGHUP, SIGQUIT) of the fishocp process: its supervised child ends with
    it (it ran on and replaced the result about 15 s later) and nothing is written."""
    import time

    f = write_problem(tmp_path, SHORT.replace("horizon_s: 2", "horizon_s: 120"))
    out = tmp_path / "res"
    # the signal at its default disposition in the fishocp process: a shell that starts the
    # suite in the background without job control leaves SIGQUIT (and SIGINT) ignored, and
    # an ignored disposition is inherited across exec
    p = subprocess.Popen([sys.executable, "-m", "fishocp", "solve", str(f), "--out", str(out),
                          "--no-plots"], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL,
                         preexec_fn=None if sig == signal.SIGKILL else
                         (lambda: signal.signal(sig, signal.SIG_DFL)))
    children = f"/proc/{p.pid}/task/{p.pid}/children"
    child = None
    for _ in range(600):                           # the fork happens after the imports
        time.sleep(0.05)
        try:
            kids = open(children).read().split()
        except OSError:
            kids = []
        if kids:
            child = int(kids[0])
            break
    assert child is not None, "no supervised child appeared"
    time.sleep(0.5)
    os.kill(p.pid, sig)
    p.wait(timeout=30)
    for _ in range(100):                           # gone within 5 s
        if not os.path.exists(f"/proc/{child}") or \
                open(f"/proc/{child}/stat").read().split()[2] == "Z":
            break
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("the child outlived its parent")
    assert not out.exists()


# ------------------------------------------------------ a verdict that does not depend on load
LOADED = """
name: loaded
horizon_s: 4
initial_state: free
path: {type: circle, radius: 0.3413, speed: 0.05}
tail: {stall_deg: 30, max_rate_deg_s: 200, law: {type: sinusoid, offset_deg: free,
                                                  amplitude_deg: free, frequency_hz: 1.0,
                                                  phase_deg: free}}
method: {starts: 4, time_budget_s: BUDGET}
"""


def _search_record(tmp_path, name, budget, burners=0):
    """Solve LOADED with ``burners`` CPU-bound processes beside it: the search record."""
    f = write_problem(tmp_path, LOADED.replace("BUDGET", f"{budget:.6g}"), f"{name}.yaml")
    burn = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(burners)]
    try:
        code, _, err = fishocp("solve", f, "--out", tmp_path / name, "--no-plots",
                               "--no-suggest")
    finally:
        for b in burn:
            b.kill()
            b.wait()
    assert code in (0, 1, 3) and "Traceback" not in err, err
    from fishocp.io.folders import read_summary

    s = read_summary(tmp_path / name)          # with its timings (run.json)
    return s["status"], s["search"]


@pytest.mark.slow
def test_the_search_is_the_same_on_a_busy_machine(tmp_path):
    """The budget is counted in CPU seconds: with a budget of 1.6 x the work the search needs
    (measured first), the search on a quiet machine and beside three CPU-bound processes (on
    two cores: half a core left, the wall-clock time doubled, past a wall-clock budget of that
    size) makes the same starts, the same solves with the same iterations, and the same
    verdict and deviation.  Asserted on the search record, not on time."""
    _, first = _search_record(tmp_path, "calibrate", 3600)
    assert not first["budget_exhausted"] and first["cpu_s"] > 0
    budget = 1.6 * first["cpu_s"]
    quiet = _search_record(tmp_path, "quiet", budget)
    busy = _search_record(tmp_path, "busy", budget, burners=3)
    for _, rec in (quiet, busy):
        assert not rec["budget_exhausted"], rec["cpu_s"]
    key = lambda rec: (rec["starts"], rec["solves"], rec["ipopt_iterations"],   # noqa: E731
                       [(c["start"], c["objective"], c["iterations"], c["certified"])
                        for c in rec["candidates"]])
    assert quiet[0] == busy[0] and key(quiet[1]) == key(busy[1])
    assert busy[1]["smallest_max_deviation_resimulated_m"] == pytest.approx(
        quiet[1]["smallest_max_deviation_resimulated_m"], rel=1e-9)
