"""A solve that always ends: the command line runs `solve` and `check` in a child process.

Python handles a signal only when C code returns to it.  Ipopt returns after every iteration,
so an interrupt normally ends a solve within one iteration (:mod:`fishocp.runtime.interrupt`); but
Ipopt's linear solver can hang inside its allocator (seen under a tight address-space limit:
a 60 s circle under `ulimit -v 665600` ran at 98 % CPU until killed), and then no signal and
no time budget can end it from inside.  So the command line forks: the child does the work
exactly as before, the parent only waits.  The parent

* forwards SIGINT and SIGTERM to the child, and if the child has not ended
  :data:`GRACE_S` seconds later, kills it, removes its staging folder and reports the
  interrupt (exit 130 / 143): earlier results are untouched, as after any interrupt;
* ends with the child: the child dies with its parent, however the parent ends (a parent-death
  signal; a result is never moved into place once the parent is gone, :func:`_die_with`);
* kills a child that has spent :data:`BUDGET_GRACE_S` CPU seconds more than
  ``method.time_budget_s`` (the budget is counted in CPU seconds, :mod:`fishocp.runtime.budget`; the
  search itself stops at it, and only a solve stuck in C code runs past it — spinning, as the
  allocator does), or that is still running :data:`BUDGET_GRACE_S` wall-clock seconds past
  ``method.wall_budget_s``, or :data:`WALL_FACTOR` times its budget (a child stuck without
  spending CPU), removes its staging folder and reports the solve undecided (exit 3).

The library (``fishocp.solve``) and in-process calls of :func:`fishocp.cli.main.main` with an
argument list do not fork.
"""
from __future__ import annotations

import os
import signal
import sys
import time
import traceback

from fishocp.cli.exits import EXIT_UNDECIDED
from fishocp.runtime.interrupt import EXIT_CODES
from fishocp.io.folders import clean_stale

#: seconds a child has to end after a forwarded SIGINT/SIGTERM before it is killed
GRACE_S = 10.0
#: seconds past method.time_budget_s after which a child still running is killed
BUDGET_GRACE_S = 120.0
#: a child still running after this many times its CPU budget in wall-clock seconds is killed
#: (a busy machine gives it at least a tenth of a core)
WALL_FACTOR = 10.0
#: how often the parent looks at its child [s] (an ended child is seen this late at most)
POLL_S = 0.01


def run(job, *, budget_s: float, wall_budget_s: float | None = None, target=None,
        name: str = "solve") -> int:
    """Run ``job()`` (it returns an exit code) in a forked child and return its exit code;
    ``budget_s`` its CPU budget [s], ``wall_budget_s`` its wall-clock cap (None: none);
    ``target`` is the result folder, whose staging folders are removed if the child is
    killed (module docstring)."""
    from fishocp.runtime import interrupt
    from fishocp.runtime.budget import cpu_of

    wall_limit = WALL_FACTOR * (budget_s + BUDGET_GRACE_S)
    if wall_budget_s is not None:
        wall_limit = min(wall_limit, wall_budget_s + BUDGET_GRACE_S)

    sys.stdout.flush()
    sys.stderr.flush()
    signals = {signal.SIGINT, signal.SIGTERM}
    # blocked across the fork, so that each side has its own handler before one can arrive
    signal.pthread_sigmask(signal.SIG_BLOCK, signals)
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:                                   # the child: the work, as without a fork
        _die_with(parent)
        for s in signals:
            signal.signal(s, interrupt.handler)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, signals)
        code = 1
        try:
            code = job()
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:                      # noqa: BLE001 - reported, then exit 1
            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    got = {"signum": None, "at": None}

    def forward(signum, frame):
        if got["signum"] is None:
            got["signum"], got["at"] = signum, time.monotonic()
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass

    old = {s: signal.signal(s, forward) for s in signals}
    signal.pthread_sigmask(signal.SIG_UNBLOCK, signals)
    start = time.monotonic()
    try:
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                code = os.waitstatus_to_exitcode(status)
                return code if code >= 0 else 128 - code
            now = time.monotonic()
            if got["signum"] is not None and now - got["at"] > GRACE_S:
                _kill(pid, target)
                sig = signal.Signals(got["signum"]).name
                print(f"fishocp: interrupted ({sig}); previous results left unchanged",
                      file=sys.stderr, flush=True)
                return EXIT_CODES.get(got["signum"], 128 + got["signum"])
            cpu = cpu_of(pid)
            if (cpu is not None and cpu > budget_s + BUDGET_GRACE_S) or \
                    now - start > wall_limit:
                _kill(pid, target)
                what = (f"{cpu:.0f} CPU s, past method.time_budget_s = {budget_s:g} s + "
                        f"{BUDGET_GRACE_S:g} s" if cpu is not None and
                        cpu > budget_s + BUDGET_GRACE_S else
                        f"{now - start:.0f} s of wall-clock time")
                print(f"{name}: undecided: the solve did not return after {what} (stuck "
                      "inside the linear solver, as under a tight address-space limit); it was "
                      "ended, previous results left unchanged", flush=True)
                return EXIT_UNDECIDED
            time.sleep(POLL_S)
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _die_with(parent: int) -> None:
    """The child ends when its parent does, however the parent ends (SIGKILL, SIGHUP,
    SIGQUIT: no forwarding): Linux's parent-death signal, SIGKILL (its staging folder is then
    removed by the next run into the same folder).  Where there is no prctl, and in the
    instant before it was set, :func:`fishocp.io.folders.staged_dir` still never moves a result
    into place once the parent is gone (:data:`fishocp.io.folders.PARENT`)."""
    from fishocp.io import folders
    from fishocp.runtime.forked import die_with_parent

    folders.PARENT = parent
    die_with_parent(parent)


def _kill(pid: int, target) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    try:
        os.waitpid(pid, 0)
    except ChildProcessError:
        pass
    if target is not None:
        from pathlib import Path
        clean_stale(Path(target).parent)
