"""The ``fishocp`` program's entry point: SIGINT and SIGTERM are handled from the first
instant, before the command line's heavy imports (numpy, CasADi: about a second under load).

A signal during those imports ends the program at once with one line and the signal's exit
code (130, 143); nothing has been read or written yet.  Once the command runs, the handlers of
:mod:`fishocp.interrupt` take over.
"""
import os
import signal


def _starting(signum, frame):
    try:
        os.write(2, f"fishocp: interrupted ({signal.Signals(signum).name} while starting); "
                    "nothing was written\n".encode())
    finally:
        os._exit(128 + signum)


def main() -> int:
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _starting)
    from .cli import main as command_line

    return command_line()
