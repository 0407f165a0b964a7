"""Where a study's cases run: a Dask cluster (a local one of a few workers, or a scheduler's
address), in process for one worker, and the progress of the cases as they finish."""
from __future__ import annotations

import contextlib
import hashlib
import math
import sys
import threading
import time

from fishocp.errors import ProblemError

#: the default number of local worker processes (one solve each; this machine has 2 cores)
DEFAULT_WORKERS = 2
#: the most local worker processes
MAX_WORKERS = 64
#: how long to wait for a scheduler given by its address [s]
CONNECT_TIMEOUT_S = 30
#: a worker runs one case at a time (Ipopt's MUMPS is not thread-safe): a process-wide lock
_ONE_AT_A_TIME = threading.Lock()


# ============================================================================ the cluster
class InProcess:
    """In place of a dask Client: the cases run in this process, one after another.  A study
    with no more cases than workers (or ``--workers 1``) runs so: starting a LocalCluster
    takes longer (~10 s) than such a study's cases often do."""

    dashboard_link = None

    def scheduler_info(self) -> dict:
        return {"address": "in-process",
                "workers": {"in-process": {"name": "in-process", "nthreads": 1}}}


@contextlib.contextmanager
def client(scheduler: str | None = None, workers: int | None = None,
           cases: int | None = None):
    """A ``dask.distributed`` Client: of the scheduler at ``scheduler`` (an address, e.g.
    tcp://10.0.0.5:8786), or of a LocalCluster of ``workers`` processes (default
    :data:`DEFAULT_WORKERS`), one thread each, its dashboard on a free port (the link is in
    the study's JSON); closed on leaving.  A scheduler that cannot be reached, or does not
    answer as one within :data:`CONNECT_TIMEOUT_S`, is a ProblemError naming ``--scheduler``.
    With no scheduler, one worker, or no more ``cases`` than workers: :class:`InProcess`."""
    import logging

    from distributed import Client, LocalCluster

    n = DEFAULT_WORKERS if workers is None else workers
    if scheduler is None and (n == 1 or (cases is not None and cases <= n)):
        yield InProcess()
        return
    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler is not None:
        c = _connect(Client, scheduler)
        try:
            yield c
        finally:
            c.close()
        return
    cluster = c = None
    try:
        with _sigint_blocked():
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)
        c = Client(cluster)
        yield c
    finally:
        if c is not None:
            c.close()
        if cluster is not None:
            cluster.close()


def _connect(Client, address: str):
    """Client(address), in a thread that is abandoned after CONNECT_TIMEOUT_S: a listener
    that is not a dask scheduler may never answer, or answer garbage."""
    import threading

    got = {}

    def run():
        try:
            got["client"] = Client(address, timeout=CONNECT_TIMEOUT_S)
        except BaseException as exc:               # noqa: BLE001 -- reported below
            got["error"] = exc

    th = threading.Thread(target=run, daemon=True, name="fishocp-connect")
    th.start()
    th.join(CONNECT_TIMEOUT_S + 5)
    if "client" in got:
        return got["client"]
    why = ("no answer" if th.is_alive() else
           f"{type(got['error']).__name__}: {str(got['error']).splitlines()[0][:160]}"
           if str(got["error"]) else type(got["error"]).__name__)
    raise ProblemError(None, "--scheduler", f"no dask scheduler answered at {address!r} within "
                       f"{CONNECT_TIMEOUT_S} s ({why}); give its address as tcp://HOST:PORT "
                       "(`dask scheduler` prints it)")


@contextlib.contextmanager
def _sigint_blocked():
    """SIGINT ignored while the LocalCluster starts: the worker processes it spawns inherit the
    disposition (Python then installs no KeyboardInterrupt handler), so a Ctrl-C, which reaches
    the whole process group, is the client's to stop the study and close the cluster, not the
    workers' to die printing tracebacks.  A Ctrl-C during the start itself (about a second) is
    lost.  Outside the main thread (a library call) signals are left as they are."""
    import signal

    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def describe(c) -> dict:
    """The scheduler's address and its workers (address -> name, threads)."""
    info = c.scheduler_info()
    return {"scheduler": info.get("address"), "dashboard": getattr(c, "dashboard_link", None),
            "workers": {a: {"name": str(w.get("name")), "threads": w.get("nthreads")}
                        for a, w in info.get("workers", {}).items()}}


def stream(c, fn, items: dict, *, on_row, progress=None, extra=()):
    """Run ``fn(item, *extra)`` for each ``items`` value (index -> item) on client ``c`` (or
    :class:`InProcess`, one after another); call ``on_row(index, row)`` as each finishes.
    ``extra`` arguments are scattered once.  A case whose task fails (its worker lost more
    than the scheduler allows, or it raised) is a row with an error."""
    if not items:
        return
    t0 = time.monotonic()
    done = failed = 0
    for i, row in _finished(c, fn, items, extra):
        on_row(i, row)
        done += 1
        failed += row.get("status") in ("error", "failed")
        if progress:
            progress(done, len(items), failed, time.monotonic() - t0)


def _finished(c, fn, items: dict, extra):
    """(index, row) of each case as it finishes."""
    def outcome(call):
        try:
            return call()
        except Exception as exc:                  # noqa: BLE001 -- KilledWorker and the like
            return {"status": "error", "error": f"{type(exc).__name__}: {exc}"}

    if isinstance(c, InProcess):
        for i, item in items.items():
            yield i, outcome(lambda item=item: fn(item, *extra))
        return
    from distributed import as_completed

    shared = [c.scatter(e, broadcast=True) for e in extra]
    futures = {}
    for i, item in items.items():
        f = c.submit(fn, item, *shared, key=f"fishocp-case-{i}-{_digest(item)[:12]}",
                     pure=False)
        futures[f] = i
    for f in as_completed(futures):
        yield futures[f], outcome(f.result)


def _digest(obj) -> str:
    import pickle

    try:
        return hashlib.sha256(pickle.dumps(obj)).hexdigest()
    except Exception:                             # noqa: BLE001
        return hashlib.sha256(repr(obj).encode()).hexdigest()


def progress_bar(label: str, stream_=None):
    """A progress callback: cases done / total, failures, elapsed and the estimate left, on
    one line of stderr (redrawn on a terminal)."""
    out = stream_ or sys.stderr
    tty = getattr(out, "isatty", lambda: False)()

    def show(done, total, failed, elapsed):
        left = elapsed / done * (total - done) if done else math.nan
        line = (f"fishocp {label}: {done}/{total} cases done, {failed} failed, "
                f"{_clock(elapsed)} elapsed, ~{_clock(left)} left")
        if tty:
            out.write("\r" + line + ("\n" if done == total else ""))
        else:
            out.write(line + "\n")
        out.flush()
    return show


def _clock(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
