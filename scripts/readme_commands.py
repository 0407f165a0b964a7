"""Run the README's commands, in the order shown, in a repository folder (default: this one).

    python scripts/readme_commands.py [--in FOLDER] [--list]

Every command of the README's ``sh`` blocks runs as it is written, with `fishocp` and `python`
being this interpreter's (``python -m fishocp``), except:

* the quick start's install (``python3 -m venv ... && pip install ...``): the package is
  installed already; the command's solve runs;
* the test command (``python -m pytest -q``): it is the suite that runs this;
* ``fishocp app``: it serves until stopped; it is started with ``--no-browser`` on a free port
  (the ``curl`` commands after it are sent to that port) and stopped before the next command;
* a command run in the background (``... &``): started, and ended when the block's last
  command has finished (the rehearsal's simulated tank);
* a command the README marks ``# in the tank``: it needs the fish, the camera and the servo on
  their network; the rehearsal after it runs the same loop against a simulated tank.

Each command must exit 0.  The tests (tests/test_readme.py) run this on a copy of the
repository's tracked files and then ask git whether any tracked file changed.
"""
from __future__ import annotations

import argparse
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: a README comment that marks a command that needs the real tank
IN_THE_TANK = "# in the tank"


def blocks(readme: Path) -> list[list[str]]:
    """The commands of each ``sh`` block: lines joined where a backslash ends one or a quote
    is still open; comments kept (they mark commands)."""
    out, block, cur = [], None, ""
    for line in readme.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            if block is None and line.strip() == "```sh":
                block = []
            elif block is not None:
                out.append(block)
                block = None
            continue
        if block is None:
            continue
        cur = f"{cur}\n{line}" if cur else line
        if cur.endswith("\\"):
            cur = cur[:-1].rstrip() + " "
            continue
        if _open_quote(cur):
            continue
        if cur.strip() and not cur.lstrip().startswith("#"):
            block.append(cur)
        cur = ""
    return out


def _open_quote(text: str) -> bool:
    """Whether a quote is still open at the end of ``text`` (comments skipped)."""
    q, i = None, 0
    while i < len(text):
        c = text[i]
        if q is None and c == "#" and (i == 0 or text[i - 1].isspace()):
            j = text.find("\n", i)
            i = len(text) if j < 0 else j
            continue
        if c in "'\"" and q in (None, c):
            q = None if q == c else c
        i += 1
    return q is not None


def _comment(cmd: str) -> tuple[str, str]:
    """(the command, its trailing ``#`` comment), a ``#`` inside quotes kept."""
    q = None
    for i, c in enumerate(cmd):
        if c in "'\"" and q in (None, c):
            q = None if q == c else c
        elif c == "#" and q is None and (i == 0 or cmd[i - 1].isspace()):
            return cmd[:i].rstrip(), cmd[i:]
    return cmd.rstrip(), ""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _argv(cmd: str) -> list[str]:
    """A fishocp or python command as this interpreter runs it."""
    argv = shlex.split(cmd)
    head = argv[0]
    if head in ("fishocp", ".venv/bin/fishocp"):
        return [sys.executable, "-m", "fishocp", *argv[1:]]
    if head in ("python", "python3", ".venv/bin/python"):
        return [sys.executable, *argv[1:]]
    return argv


def plan(readme: Path) -> list[tuple[str, str, object]]:
    """(what, the command as written, how it runs) for every README command, in order;
    ``how``: "run", "skip: reason", "app", "curl", "background"."""
    steps = []
    for block in blocks(readme):
        for raw in block:
            cmd, note = _comment(raw)
            if cmd.startswith("python3 -m venv"):
                steps.append(("quick start", raw, ("run", cmd.split("&&")[-1].strip())))
            elif re.search(r"-m pytest\b", cmd):
                steps.append(("tests", raw, ("skip", "the suite running this")))
            elif IN_THE_TANK in note:
                steps.append(("tank", raw, ("skip", "needs the fish, the camera and the servo "
                                                    "on their network")))
            elif re.match(r"(\.venv/bin/)?fishocp app\b", cmd):
                steps.append(("app", raw, ("app", cmd)))
            elif cmd.startswith("curl "):
                steps.append(("curl", raw, ("curl", cmd)))
            elif cmd.endswith("&"):
                steps.append(("background", raw, ("background", cmd[:-1].strip())))
            else:
                steps.append(("run", raw, ("run", cmd)))
        steps.append(("end of block", "", ("end", None)))
    return steps


def run(folder: Path, *, log=print) -> list[dict]:
    """Run the README's commands in ``folder``; a list of {command, how, code, seconds}.
    Raises RuntimeError at the first command that fails (its output in the message)."""
    folder = Path(folder)
    procs: list = []
    try:
        return _run(folder, log, procs)
    finally:
        for p in procs:                           # whatever still runs when it stops
            if p.poll() is None:
                p.kill()
                p.wait()


def _run(folder: Path, log, procs: list) -> list[dict]:
    done, background, app, port = [], [], None, None
    for _, raw, (how, cmd) in plan(folder / "README.md"):
        t0 = time.monotonic()
        if how == "end":
            for p in background:                  # the block's background job: ended
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
            background = []
            continue
        if app is not None and how != "curl":     # the app's requests are done: stopped
            app.send_signal(signal.SIGINT)
            app.wait(30)
            app = None
        if how == "skip":
            done.append({"command": raw, "how": f"skipped: {cmd}"})
            log(f"skipped ({cmd}): {raw}")
            continue
        if how == "app":
            port = _free_port()
            argv = _argv(cmd) + ["--no-browser", "--port", str(port)]
            app = subprocess.Popen(argv, cwd=folder, stdout=subprocess.PIPE,
                                   stderr=subprocess.DEVNULL, text=True)
            procs.append(app)
            line = app.stdout.readline()
            if "serving" not in line:
                raise RuntimeError(f"{raw}: did not start: {line!r}")
            done.append({"command": raw, "how": f"served on port {port}"})
            log(f"started: {' '.join(argv)}")
            continue
        if how == "background":
            p = subprocess.Popen(_argv(cmd), cwd=folder, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
            background.append(p)
            procs.append(p)
            time.sleep(2.0)                       # listening before the command it serves
            done.append({"command": raw, "how": "background"})
            log(f"started in the background: {cmd}")
            continue
        if how == "curl":
            if port is None:
                raise RuntimeError(f"{raw}: no app is running for it")
            cmd = cmd.replace("localhost:8050", f"localhost:{port}")
            r = subprocess.run(cmd, shell=True, cwd=folder, capture_output=True, text=True,
                               timeout=900)
        else:
            r = subprocess.run(_argv(cmd), cwd=folder, capture_output=True, text=True,
                               timeout=3600)
        took = time.monotonic() - t0
        done.append({"command": raw, "how": how, "code": r.returncode, "seconds": took,
                     "stdout": r.stdout})
        log(f"exit {r.returncode} in {took:.0f} s: {cmd}")
        if r.returncode != 0:
            raise RuntimeError(f"{raw}\nexit {r.returncode}\n{r.stdout[-2000:]}\n"
                               f"{r.stderr[-2000:]}")
    if app is not None:
        app.send_signal(signal.SIGINT)
        app.wait(30)
    return done


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--in", dest="folder", type=Path, default=ROOT)
    ap.add_argument("--list", action="store_true", help="list the plan, run nothing")
    args = ap.parse_args()
    if args.list:
        for _, raw, (how, _cmd) in plan(args.folder / "README.md"):
            if how != "end":
                print(f"{how:10s} {raw}")
        return 0
    try:
        run(args.folder)
    except RuntimeError as exc:
        print(f"readme_commands: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
