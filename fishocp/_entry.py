"""The ``fishocp`` program's entry point: SIGINT and SIGTERM are handled from the first
instant, before the command line's heavy imports (numpy, CasADi: about a second under load).

A signal during those imports ends the program at once with one line and the signal's exit
code (130, 143); nothing has been read or written yet.  Once the command runs, the handlers of
:mod:`fishocp.runtime.interrupt` take over.
"""
import os
import signal

_state = {"started": False}


def _starting(signum, frame):
    """Before the command's own handlers (and in the instants after them): end at once; while
    starting nothing has been read or written, and after the command its result is complete."""
    name = signal.Signals(signum).name
    what = (f"{name} while starting); nothing was written" if not _state["started"] else
            f"{name})")
    try:
        os.write(2, f"fishocp: interrupted ({what}\n".encode())
    finally:
        os._exit(128 + signum)


def main() -> int:
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _starting)
    from fishocp.cli.main import main as command_line

    _state["started"] = True
    return command_line()
