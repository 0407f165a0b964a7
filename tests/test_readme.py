"""Every README command runs as shown, in the order shown, on a fresh copy of the repository
(its tracked files, as a clone has them), after the quick start; afterwards git reports no
tracked file changed: the shipped results a command reads or resumes are reproduced by it
byte for byte, and timings and machine facts are only in the files git ignores (run.json).

How each command runs, and the few that cannot run here as written (the install, this suite,
the live loop in a real tank), is scripts/readme_commands.py's docstring."""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("readme_commands",
                                                  ROOT / "scripts" / "readme_commands.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _git(*args, cwd):
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, env=env,
                          check=True).stdout


def test_the_plan_covers_every_readme_command_and_skips_only_what_cannot_run_here():
    """The plan is the README's: every command of its sh blocks once, in order; the skipped
    ones are the install's test command and the one marked as needing the tank."""
    mod = _script()
    steps = [s for s in mod.plan(ROOT / "README.md") if s[2][0] != "end"]
    text = (ROOT / "README.md").read_text()
    assert steps[0][2] == ("run", ".venv/bin/fishocp solve problems/circle.yaml")
    skipped = [raw for _, raw, (how, _) in steps if how == "skip"]
    assert skipped == [".venv/bin/python -m pytest -q", next(
        line for line in text.splitlines() if mod.IN_THE_TANK in line)]
    for _, raw, _ in steps:
        assert raw.splitlines()[0] in text
    assert sum(how == "run" for _, _, (how, _) in steps) >= 15


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_every_readme_command_runs_and_leaves_the_tracked_files_as_they_were(tmp_path):
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs git and a git checkout of the repository")
    files = _git("ls-files", "-z", cwd=ROOT).split("\0")
    repo = tmp_path / "repo"
    for f in filter(None, files):
        src = ROOT / f
        if src.is_file():
            (repo / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, repo / f)
    _git("init", "-q", cwd=repo)
    _git("add", "-A", cwd=repo)
    _git("commit", "-qm", "the tracked files", cwd=repo)
    done = _script().run(repo, log=lambda line: None)
    ran = [d for d in done if "code" in d]
    assert ran and all(d["code"] == 0 for d in ran)
    # the README's two API answers: a verdict, and the command line's one-line error
    curls = [d["stdout"] for d in ran if d["how"] == "curl"]
    assert '"status": "feasible"' in curls[0]
    assert curls[1].startswith('{"error": "fishocp: error: bad.yaml: tolerance_m: ')
    changed = _git("status", "--porcelain", "--untracked-files=all", cwd=repo)
    assert changed == "", "tracked files changed, or files git does not ignore appeared:\n" + \
        changed
