"""Work on the machine's other cores: a function run in a forked child process.

The search runs its starts two at a time on a 2-core machine (:mod:`fishocp.search.feasibility`):
one in its own process, the next in a child forked for it.  A fork shares everything the
search has built — its transcriptions and Ipopt solvers — so the child starts solving at once
(a process pool would rebuild each NLP in each worker: seconds per start).  The child runs one
function, sends back its picklable result and the CPU seconds it spent (charged to the
search's budget, :func:`fishocp.runtime.budget.charge`), and exits.  It ignores SIGINT (the parent
owns the terminal's interrupts and kills it, :meth:`Forked.cancel`) and dies with its parent
(Linux's parent-death signal).
"""
from __future__ import annotations

import os
import pickle
import signal
import time

#: prctl(2)'s option that sends a signal to a process when its parent dies (Linux)
PR_SET_PDEATHSIG = 1


def cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def die_with_parent(parent: int) -> None:
    """End this process when its parent ``parent`` does, however the parent ends: Linux's
    parent-death signal, SIGKILL (nothing where there is no prctl); if the parent is already
    gone, end now."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:                     # the parent died before prctl took
        os._exit(128 + int(signal.SIGKILL))


class ChildFailed(RuntimeError):
    """The child ended without a result (killed, out of memory) or raised."""


class Forked:
    """``fn(*args)`` running in a forked child; :meth:`result` waits for it."""

    def __init__(self, fn, *args):
        parent = os.getpid()
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:                                       # the child
            code = 0
            try:
                os.close(r)
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                die_with_parent(parent)
                c0 = time.process_time()
                try:
                    out = ("ok", fn(*args), time.process_time() - c0)
                except BaseException as exc:              # noqa: BLE001 - sent to the parent
                    out = ("error", f"{type(exc).__name__}: {exc}", time.process_time() - c0)
                data = pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
                with os.fdopen(w, "wb") as fh:
                    fh.write(data)
            except BaseException:                         # noqa: BLE001 - nothing to send
                code = 1
            finally:
                os._exit(code)
        os.close(w)
        self.pid, self._fd, self._done = pid, r, None

    def result(self):
        """The function's return value and the CPU seconds the child spent; raises
        :class:`ChildFailed` if it raised or ended without one."""
        if self._done is None:
            with os.fdopen(self._fd, "rb") as fh:
                data = fh.read()
            self._reap()
            try:
                self._done = pickle.loads(data) if data else ("error", "the child ended "
                                                              "without a result", 0.0)
            except Exception as exc:                      # noqa: BLE001 - a truncated result
                self._done = ("error", f"unreadable result ({exc})", 0.0)
        status, value, cpu_s = self._done
        if status != "ok":
            raise ChildFailed(value)
        return value, cpu_s

    def cancel(self) -> None:
        """Kill the child (its result is not wanted); the CPU seconds it spent are charged to
        the budget all the same."""
        if self._done is not None:
            return
        from fishocp.runtime import budget

        budget.charge(budget.cpu_of(self.pid) or 0.0)
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        try:
            os.close(self._fd)
        except OSError:
            pass
        self._reap()
        self._done = ("error", "cancelled", 0.0)

    def _reap(self) -> None:
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass


class ForkExecutor:
    """An executor (``submit``) whose every task is a :class:`Forked` child: ``workers``
    children at most run beside the calling process."""

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))

    def submit(self, fn, *args) -> Forked:
        return Forked(fn, *args)
