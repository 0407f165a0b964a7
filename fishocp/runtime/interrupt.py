"""Interrupts (SIGINT, SIGTERM) that never leave a half-written result or a misreported solve.

The command line runs inside :func:`installed`.  A signal then raises :class:`Interrupted` at once
in Python code — wherever the run is (building the NLP, re-simulating, writing), the staged
result folder is removed by :func:`fishocp.io.folders.staged_dir` and earlier results stay as they
were.  Inside Ipopt a Python exception would be swallowed by CasADi (it reports
``NonIpopt_Exception_Thrown`` and the run would go on as "undecided"), so while a solve runs
(:func:`deferred`) the signal is only recorded; Ipopt's iteration callback sees it
(:func:`pending`) and stops the solve, and :class:`Interrupted` is raised as soon as Ipopt has
returned.  Outside :func:`installed` (the library used from Python), Ctrl-C inside Ipopt is a
``KeyboardInterrupt`` caught by the callback and raised the same way.
"""
from __future__ import annotations

import contextlib
import signal

#: exit codes: 128 + the signal number, as a shell reports a process killed by it
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
_state = {"pending": None, "deferring": 0, "raised": False}


class Interrupted(BaseException):
    """The run was interrupted by signal ``signum`` (not an error: nothing was written)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return EXIT_CODES.get(self.signum, 128 + self.signum)


def handler(signum, frame):
    """The interrupt handler: raise :class:`Interrupted`, or only record the signal inside
    :func:`deferred`; once raised, further signals (Ctrl-C reaches a whole process group) are
    only recorded, so that the cleanup they interrupt is not cut short."""
    first = _state["pending"] is None and not _state["raised"]
    _state["pending"] = signum
    if first and not _state["deferring"]:
        _state["raised"] = True
        raise Interrupted(signum)


@contextlib.contextmanager
def installed():
    """Handle SIGINT and SIGTERM as interrupts while inside (the command line's choice); the
    previous handlers are restored on leaving."""
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    _state["pending"], _state["raised"] = None, False
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _state["pending"], _state["raised"] = None, False


def record(signum: int = signal.SIGINT) -> None:
    """Note an interrupt seen elsewhere (a KeyboardInterrupt inside a callback)."""
    _state["pending"] = signum


def pending() -> bool:
    return _state["pending"] is not None


def check(message: str = "") -> None:
    """Call after a C library call that runs Python's signal handlers inside (CasADi's
    integrators check for signals: a handler's exception there is swallowed, reported as,
    e.g., ``rhs failed: KeyboardInterrupt``, and the call returns as a failure).  Raises
    :class:`Interrupted` for a signal that arrived (raised and swallowed, or only recorded),
    or KeyboardInterrupt when the library's ``message`` says it swallowed one and no handler
    of ours is installed (the library used from Python)."""
    if _state["pending"] is not None and not _state["deferring"]:
        _state["raised"] = True
        raise Interrupted(_state["pending"])
    if "KeyboardInterrupt" in message:
        raise KeyboardInterrupt


@contextlib.contextmanager
def deferred():
    """While inside: signals are recorded, not raised; on leaving, a recorded one is raised."""
    _state["deferring"] += 1
    try:
        yield
    finally:
        _state["deferring"] -= 1
    if _state["pending"] is not None and not _state["deferring"] and not _state["raised"]:
        _state["raised"] = True
        raise Interrupted(_state["pending"])
