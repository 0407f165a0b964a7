"""Studies of many cases on a Dask cluster: sweeps of a problem's keys, robustness of a plan.

A *sweep* solves every combination of some problem keys (``path.radius``, ``path.speed``,
``tail.stall_deg``, ``fish.C_D`` ...; :func:`sweep_cases`), each case validated as a problem
before anything runs; a *robustness study* re-simulates a solve's servo frames open loop with the
fish's parameters varied on a grid or a Latin hypercube (:func:`robust_cases`).  The unit of
work is a picklable :class:`~fishocp.problem.Problem` (or the frames of a result) and one call
of the public API (:func:`fishocp.solve`, the direct dynamics); it runs on a
``dask.distributed`` cluster — a ``LocalCluster`` of this machine by default, any running
scheduler by its address (:func:`client`).

Rows stream back as cases finish and are written as they come (:class:`StudyFolder`): a case's
row is a file of its own, written atomically, and the table is rewritten from them in case
order.  An interrupted study keeps what finished; the same command resumes it, skipping the
cases already done.  A worker lost mid-case is the scheduler's to handle: the case is run again
(it is counted once, when its row arrives).  The rows do not depend on the number of workers
(each case is deterministic; ``worker`` and ``time_s`` say where and how long it ran).
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import ProblemError

#: the most cases one study may have (each is a solve or a simulation)
MAX_CASES = 10_000
#: the default number of local worker processes (one solve each; this machine has 2 cores)
DEFAULT_WORKERS = 2
#: the most local worker processes
MAX_WORKERS = 64
#: how long to wait for a scheduler given by its address [s]
CONNECT_TIMEOUT_S = 30
#: a worker runs one case at a time (Ipopt's MUMPS is not thread-safe): a process-wide lock
_ONE_AT_A_TIME = threading.Lock()


# ============================================================================ varied keys
@dataclass(frozen=True)
class Vary:
    """One ``--vary KEY=VALUES``: a dotted problem key and its values (in the given order)."""

    key: str
    values: tuple

    @classmethod
    def parse(cls, text: str, option: str = "--vary") -> "Vary":
        """``KEY=a,b,c`` (numbers or words, as YAML reads them) or ``KEY=start:stop:n`` (n
        values evenly spaced, both ends included)."""
        key, sep, spec = str(text).partition("=")
        key = key.strip()
        if not sep or not key or not spec.strip():
            raise ProblemError(None, option, f"must be KEY=VALUES (e.g. path.radius=0.2,0.3 or "
                               f"path.radius=0.2:0.6:5), got {text!r}")
        if any(not part or not part.replace("_", "").isalnum() for part in key.split(".")):
            raise ProblemError(None, option, f"{key!r} is not a dotted problem key (e.g. "
                               "path.radius, fish.C_D)")
        spec = spec.strip()
        if spec.count(":") == 2 and "," not in spec:
            a, b, n = (s.strip() for s in spec.split(":"))
            try:
                start, stop, count = float(a), float(b), int(n)
            except ValueError:
                raise ProblemError(None, option, f"{key}: start:stop:n needs two numbers and a "
                                   f"whole number, got {spec!r}") from None
            if not (math.isfinite(start) and math.isfinite(stop)) or not 1 <= count <= MAX_CASES:
                raise ProblemError(None, option, f"{key}: start:stop:n needs finite ends and "
                                   f"1 <= n <= {MAX_CASES}, got {spec!r}")
            # rounded to 12 digits: 0.05:0.55:11 gives 0.15, not 0.15000000000000002
            values = tuple(float(f"{v:.12g}") for v in np.linspace(start, stop, count))
        else:
            values = tuple(_scalar(s.strip(), option, key) for s in spec.split(","))
        if len(set(map(repr, values))) != len(values):
            raise ProblemError(None, option, f"{key}: a value is given twice in {spec!r}")
        return cls(key, values)


def _scalar(token: str, option: str, key: str):
    """A value as a problem file would read it (numbers, true/false, words)."""
    import yaml

    from .problem import _Loader

    if not token:
        raise ProblemError(None, option, f"{key}: an empty value")
    try:
        v = yaml.load(token, Loader=_Loader)
    except yaml.YAMLError:
        raise ProblemError(None, option, f"{key}: cannot read the value {token!r}") from None
    if isinstance(v, (dict, list)) or v is None:
        raise ProblemError(None, option, f"{key}: a value must be a number or a word, got "
                           f"{token!r}")
    return v


@dataclass(frozen=True)
class Sample:
    """One ``--sample KEY=LO:HI``: a fish parameter drawn in [LO, HI]."""

    key: str
    lo: float
    hi: float

    @classmethod
    def parse(cls, text: str) -> "Sample":
        key, sep, spec = str(text).partition("=")
        parts = spec.split(":")
        try:
            lo, hi = (float(p) for p in parts) if len(parts) == 2 else (None, None)
        except ValueError:
            lo = hi = None
        if not sep or lo is None or not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise ProblemError(None, "--sample", f"must be KEY=LO:HI with LO < HI (e.g. "
                               f"fish.C_D=1.8:2.6), got {text!r}")
        return cls(key.strip(), lo, hi)


def set_key(doc: dict, key: str, value) -> dict:
    """A copy of the problem document ``doc`` with the dotted ``key`` set to ``value``
    (mappings on the way are created; a value on the way that is not a mapping is an error)."""
    import copy

    out = copy.deepcopy(doc)
    node, parts = out, key.split(".")
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise ProblemError(None, "--vary", f"{key}: {'.'.join(parts[:i + 1])} is "
                               f"{nxt!r} in the problem, not a mapping of keys")
        node = nxt
    node[parts[-1]] = value
    return out


def grid(varies: list[Vary]) -> list[dict]:
    """Every combination of the varied values, the first key varying slowest."""
    keys = [v.key for v in varies]
    if len(set(keys)) != len(keys):
        raise ProblemError(None, "--vary", f"a key is varied twice: {', '.join(keys)}")
    n = math.prod(len(v.values) for v in varies)
    if n > MAX_CASES:
        raise ProblemError(None, "--vary", f"{n:,} cases, more than {MAX_CASES:,}")
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v.values for v in varies))]


def latin_hypercube(samples: list[Sample], n: int, seed: int) -> list[dict]:
    """``n`` points of a Latin hypercube (scipy.stats.qmc, seeded) over the sampled ranges."""
    from scipy.stats import qmc

    keys = [s.key for s in samples]
    if len(set(keys)) != len(keys):
        raise ProblemError(None, "--sample", f"a key is sampled twice: {', '.join(keys)}")
    if not 1 <= n <= MAX_CASES:
        raise ProblemError(None, "--samples", f"must be 1 ... {MAX_CASES}, got {n}")
    if not 0 <= seed < 2 ** 32:
        raise ProblemError(None, "--seed", f"must be a whole number in [0, 2^32), got {seed}")
    u = qmc.LatinHypercube(d=len(samples), seed=seed).random(n)
    lo = np.array([s.lo for s in samples])
    hi = np.array([s.hi for s in samples])
    pts = qmc.scale(u, lo, hi)
    return [dict(zip(keys, map(float, row))) for row in pts]


# ============================================================================ the cases
def sweep_cases(problem, varies: list[Vary]) -> tuple[object, list[dict], list]:
    """The base problem, the grid of varied values and a validated problem per case.  A bad
    key or value is a ProblemError naming it and the case, raised before anything runs."""
    from .api import load_problem
    from .problem import problem_from_document
    from .solution import build_ocp

    base = load_problem(problem)
    values = grid(varies)
    problems = []
    for i, case in enumerate(values):
        doc = dict(base.raw)
        for k, v in case.items():
            doc = set_key(doc, k, v)
        doc["name"] = f"{base.name}-{i:04d}"
        try:
            case_problem = problem_from_document(doc, base.file)
            build_ocp(case_problem)        # what `check` refuses (a table law, no path, ...)
            problems.append(case_problem)
        except ProblemError as exc:
            shown = ", ".join(f"{k}={v}" for k, v in case.items())
            raise ProblemError(exc.file, exc.key, f"{exc.message} (in the case {shown} of "
                               "--vary)") from None
    return base, values, problems


def solve_case(problem) -> dict:
    """One sweep case on a worker: :func:`fishocp.solve` as `fishocp check` runs it; a row."""
    from . import api

    t0 = time.perf_counter()
    row = {"status": "error", "max_deviation_m": math.nan, "rms_deviation_m": math.nan}
    with _ONE_AT_A_TIME:
        try:
            r = api.solve(problem, crosscheck=False, suggest=False)   # the sweep is the search
        except Exception as exc:                  # noqa: BLE001 -- a row, the others go on
            row["error"] = f"{type(exc).__name__}: {exc}"
        else:
            s = r.summary
            row.update(status=r.status, max_deviation_m=r.max_deviation_m,
                       rms_deviation_m=r.rms_deviation_m,
                       ipopt_iterations=s.get("search", {}).get("ipopt_iterations"),
                       message=r.message)
            row.update(_law_columns(s.get("tail", {})))
    row["time_s"] = time.perf_counter() - t0
    row["worker"] = _worker()
    return row


def _law_columns(tail: dict) -> dict:
    law = tail.get("law") or {}
    out = {k: law.get(k) for k in ("offset_deg", "amplitude_deg", "frequency_hz", "phase_deg")}
    rng = tail.get("range_deg") or [None, None]
    out.update(theta_min_deg=rng[0], theta_max_deg=rng[1])
    return out


def _worker() -> str:
    try:
        from distributed import get_worker

        w = get_worker()
        return str(w.name) if str(w.name) != str(w.address) else str(w.address)
    except (ImportError, ValueError):
        return "local"


SWEEP_COLUMNS = ("status", "max_deviation_m", "rms_deviation_m", "offset_deg", "amplitude_deg",
                 "frequency_hz", "phase_deg", "theta_min_deg", "theta_max_deg",
                 "ipopt_iterations", "message", "error")


@dataclass
class Plan:
    """What a robustness study re-simulates: a solve's servo frames (``t`` [s],
    ``theta_deg``), the state at the first frame, the fish, the desired path sampled at
    ``t_out`` and the tolerance [m]."""

    source: str
    t: np.ndarray
    theta_deg: np.ndarray
    x0: np.ndarray
    fish: dict
    t_out: np.ndarray
    X_desired: np.ndarray
    Y_desired: np.ndarray
    tolerance_m: float

    @classmethod
    def from_folder(cls, result_dir) -> "Plan":
        from .export import load_solution, read_servo

        result_dir = Path(result_dir)
        summary, cols = load_solution(result_dir)
        servo = result_dir / "servo.csv"
        if not servo.is_file():
            raise ProblemError(result_dir, "servo.csv", "missing: run `fishocp export "
                               f"{result_dir}` first (the study re-simulates the servo frames)")
        t_frames, theta_deg = read_servo(servo, key="servo.csv", where=result_dir)
        try:        # the plan's state at t = 0 [X, Y, psi, v_cx, v_cy, omega_z] (SI, rad)
            x0 = np.asarray(summary["initial_state"], float)
            assert x0.shape == (6,) and np.all(np.isfinite(x0))
        except (ValueError, TypeError, AssertionError):
            raise ProblemError(result_dir / "summary.json", "initial_state", "must be the six "
                               "numbers of the state at the first frame") from None
        if "X_desired" not in cols:
            raise ProblemError(result_dir / "solution.csv", "X_desired", "missing")
        return cls(str(result_dir), t_frames, theta_deg, x0, dict(summary["fish"]),
                   cols["t"], cols["X_desired"], cols["Y_desired"], float(summary["tolerance_m"]))


def plan_of(result, what: str, out) -> tuple[Plan, object]:
    """The plan a study of a solve re-simulates, and what its cases load: from a result folder
    (path-like, or a result written or loaded, :attr:`SolveResult.folder`) its servo.csv and
    the folder; from a result only in memory its servo frames (:func:`fishocp.servo_frames`,
    those its folder's servo.csv would hold) and the result itself, with ``out`` required
    (there is no folder to put the study beside)."""
    from .api import _check_result, servo_frames
    from .results import SolveResult

    if isinstance(result, (str, Path)):
        return Plan.from_folder(result), str(result)
    _check_result(result, what, SolveResult)
    if result.folder is not None:
        return Plan.from_folder(result.folder), str(result.folder)
    if out is None:
        raise ProblemError(result.problem.file, "out", f"{what} of a result only in memory "
                           "needs out=FOLDER (there is no result folder to put it beside)")
    frames = servo_frames(result)
    s = result.sample(["X_desired", "Y_desired"])
    plan = Plan(f"{result.problem.file} (solved in memory)", frames.t, frames.theta_deg,
                np.asarray(result.initial_state, float), result.problem.fish.as_dict(),
                s["t"], s["X_desired"], s["Y_desired"], float(result.problem.tolerance_m))
    return plan, result


def robust_cases(plan: Plan, values: list[dict]) -> list[dict]:
    """The fish of each case: the plan's fish with the varied ``fish.<field>`` keys set, each
    validated (a bad key or value is a ProblemError naming it)."""
    from .problem import problem_from_document

    fishes = []
    for case in values:
        fish = dict(plan.fish)
        for key, v in case.items():
            head, _, name = key.partition(".")
            if head != "fish" or not name:
                raise ProblemError(None, "--vary", f"{key}: a robustness study varies the "
                                   "fish's parameters, fish.<field> (e.g. fish.C_D)")
            fish[name] = v
        try:   # the same validation as a problem file's fish: section
            problem_from_document({"horizon_s": 1.0, "fish": fish}, Path("<robust>"))
        except ProblemError as exc:
            shown = ", ".join(f"{k}={v}" for k, v in case.items())
            raise ProblemError(None, exc.key, f"{exc.message} (in the case {shown})") from None
        fishes.append(fish)
    return fishes


def resimulate_case(fish: dict, plan: Plan, keep_path: bool = True) -> dict:
    """One robustness case on a worker: the plan's servo frames through the servo model, the
    direct dynamics with ``fish`` from the plan's first state; deviation from the desired
    path at the plan's output times."""
    from .model import FishModel
    from .params import FishParams
    from .servo import servo_law
    from .simulate import simulate

    t0 = time.perf_counter()
    law = servo_law(plan.t, np.radians(plan.theta_deg))
    sim = simulate(FishModel(FishParams(**fish)), law, plan.x0, plan.t_out)
    row = {"status": "done" if sim.success else "failed"}
    if sim.success:
        # scored where the path is (not during a run-up, whose desired path is empty)
        dev = np.hypot(sim.x[:, 0] - plan.X_desired, sim.x[:, 1] - plan.Y_desired)
        scored = np.isfinite(dev)
        i = int(np.argmax(np.where(scored, dev, -np.inf)))
        row.update(max_deviation_m=float(dev[i]), time_of_max_deviation_s=float(plan.t_out[i]),
                   rms_deviation_m=float(np.sqrt(np.mean(dev[scored] ** 2))),
                   within_tolerance=bool(dev[i] <= plan.tolerance_m))
        if keep_path:
            step = max(1, len(plan.t_out) // 400)          # enough for the fan figure
            row["_path"] = [sim.x[::step, 0].tolist(), sim.x[::step, 1].tolist()]
    else:
        row.update(max_deviation_m=math.nan, error=sim.message)
    row["time_s"] = time.perf_counter() - t0
    row["worker"] = _worker()
    return row


ROBUST_COLUMNS = ("status", "max_deviation_m", "rms_deviation_m", "time_of_max_deviation_s",
                  "within_tolerance", "error")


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


# ============================================================================ the folder
#: where and how long a study ran — machine facts, not results: kept in the study's run.json
#: (its description's) and cases/NNNNN.run.json (each case's), which git ignores, so that a
#: study run again on another machine leaves its tracked files as they were; the study's
#: result (StudyResult.summary, each row) carries them all the same
STUDY_RUN_KEYS = ("scheduler", "dashboard", "workers", "resumed", "wall_time_s",
                  "wall_time_total_s", "versions", "replan_time_p95_s")
CASE_RUN_KEYS = ("time_s", "worker", "replan_time_median_s", "replan_time_p95_s")


def _split_keys(record: dict, keys) -> tuple[dict, dict]:
    """(the record less ``keys``, the record's ``keys``)."""
    return ({k: v for k, v in record.items() if k not in keys},
            {k: record[k] for k in keys if k in record})


class StudyFolder:
    """A study's result folder, written as the cases finish (module docstring).

    ``cases/NNNNN.json`` holds a case's values and row; the table (``<kind>.csv``) is
    rewritten from them in case order after each; ``<kind>.json`` describes the study and its
    fingerprint (the problem or plan, and the varied keys).  A folder holding a study with the
    same fingerprint is resumed; a new or empty folder is started; anything else is refused
    (a user's files are never replaced)."""

    def __init__(self, target, kind: str, fingerprint: str, columns: tuple, identity=None):
        from .folders import check_target

        self.dir, self.kind, self.fingerprint = Path(target), kind, fingerprint
        # what a study is of (a robustness study: the result folder and the variations),
        # apart from that folder's contents: a complete earlier study of the same identity
        # whose plan was solved again is replaced (None: never)
        self.identity = None if identity is None else _fingerprint(identity)
        self.columns = columns
        self.final = None           # a complete earlier study this one replaces when done
        check_target(self.dir)
        self.lock = None
        self._check_earlier(kind, fingerprint)

    def take(self) -> None:
        """Lock the folder for this study (a second one into it is refused) and check again,
        under the lock, what it holds: another study may have written it since."""
        from .folders import FolderLock

        self.lock = FolderLock(self.dir)
        try:
            self.final = None
            self._check_earlier(self.kind, self.fingerprint)
        except BaseException:
            self.release()
            raise

    def release(self) -> None:
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def _check_earlier(self, kind: str, fingerprint: str) -> None:
        from .folders import is_result_dir

        meta = self.dir / f"{kind}.json"
        entries = list(self.dir.iterdir()) if self.dir.is_dir() else []
        if entries:
            try:
                m = json.loads(meta.read_text(encoding="utf-8"))
                old, old_status, old_id = m["fingerprint"], m.get("status"), m.get("identity")
            except (OSError, ValueError, KeyError, TypeError):
                old = old_status = old_id = None
            if old != fingerprint and old is not None and old_status == "complete" and \
                    self.identity is not None and old_id == self.identity and \
                    is_result_dir(self.dir):
                # a complete study of the same plan folder and variations, whose plan was
                # solved again: this one runs beside it and replaces it once complete
                self.final = self.dir
            elif old != fingerprint:
                what = (f"a different {kind}" if old_status == "complete" else
                        f"an unfinished, different {kind}") if old else (
                    "another fishocp result" if is_result_dir(self.dir) else "other files")
                raise ProblemError(self.dir, "--out", f"holds {what}; give a new folder (an "
                                   f"interrupted {kind} is resumed only by the same command)")

    def stage(self) -> None:
        """Write into a staging folder beside the complete study this one replaces."""
        import tempfile

        from .folders import STAGING_MARKER, clean_stale

        if self.final is None:
            return
        clean_stale(self.final.parent)
        self.dir = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.fishocp-tmp-{os.getpid()}-",
                                         dir=self.final.parent))
        (self.dir / STAGING_MARKER).write_text(json.dumps({"pid": os.getpid()}) + "\n",
                                               encoding="utf-8")

    def swap(self, complete: bool) -> None:
        """The staged study replaces the earlier one when ``complete`` (the user's own files
        in the earlier folder travel with it); otherwise it is removed and the earlier study
        stays as it was."""
        import shutil

        from . import interrupt
        from .folders import STAGING_MARKER, own_files

        if self.final is None:
            return
        staged, final = self.dir, self.final
        if not complete:
            shutil.rmtree(staged, ignore_errors=True)
            self.dir, self.final = final, None
            return
        (staged / STAGING_MARKER).unlink(missing_ok=True)
        mine = own_files(final)
        for p in final.iterdir():
            if p.name not in mine and not (staged / p.name).exists():
                if p.is_dir():
                    shutil.copytree(p, staged / p.name, symlinks=True)
                else:
                    shutil.copy2(p, staged / p.name, follow_symlinks=False)
        aside = final.parent / f".{final.name}.fishocp-old-{os.getpid()}-{os.urandom(4).hex()}"
        with interrupt.deferred():
            os.replace(final, aside)
            os.replace(staged, final)
        shutil.rmtree(aside, ignore_errors=True)
        self.dir, self.final = final, None

    def start(self, description: dict) -> dict:
        """Create the folder (or take up the interrupted study in it); the rows already done
        by case index."""
        from .folders import MARKER, RUN_FILE
        from ._version import __version__

        (self.dir / "cases").mkdir(parents=True, exist_ok=True)
        marker = self.dir / MARKER
        files = ["cases", f"{self.kind}.csv", f"{self.kind}.json", f"{self.kind}.png",
                 RUN_FILE]
        try:
            listed = json.loads(marker.read_text(encoding="utf-8")).get("files", [])
        except (OSError, ValueError, AttributeError):
            listed = None
        if listed is None or RUN_FILE not in listed:     # new, or written before run.json
            self._atomic(marker, json.dumps({"fishocp_version": __version__, "files": files},
                                            indent=1) + "\n")
        self.write_meta({**description, "status": "running"})
        return self.done()

    def previous_wall_time(self) -> float:
        """The wall time [s] of the earlier runs of this study (0 for a new one): its run.json
        (or, for a study written before, its description)."""
        from .folders import RUN_FILE

        for name in (RUN_FILE, f"{self.kind}.json"):
            try:
                meta = json.loads((self.dir / name).read_text(encoding="utf-8"))
                return float(meta.get("wall_time_total_s", meta.get("wall_time_s", 0.0)))
            except (OSError, ValueError, TypeError, AttributeError):
                continue
        return 0.0

    def done(self) -> dict:
        """The finished cases by index: each case file with its run file's timings."""
        rows = {}
        for f in sorted((self.dir / "cases").glob("*.json")):
            if f.name.endswith(".run.json"):
                continue
            try:
                rec = json.loads(f.read_text(encoding="utf-8"))
                rows[int(rec["index"])] = rec
            except (OSError, ValueError, KeyError, TypeError):
                continue        # a case file cut short is run again
            try:
                rec.update(json.loads(f.with_suffix(".run.json").read_text(encoding="utf-8")))
            except (OSError, ValueError, TypeError):
                pass            # its timings are gone (a clone): the row is the row
        return rows

    def record(self, index: int, values: dict, row: dict) -> None:
        """A finished case: its values and row in cases/NNNNN.json, where and how long it ran
        in cases/NNNNN.run.json (first: a case file is complete only with its timings
        written)."""
        from .folders import to_jsonable

        rec, run = _split_keys(to_jsonable({"index": index, "values": values, **row}),
                               CASE_RUN_KEYS)
        self._atomic(self.dir / "cases" / f"{index:05d}.run.json",
                     json.dumps(run, allow_nan=False) + "\n")
        self._atomic(self.dir / "cases" / f"{index:05d}.json",
                     json.dumps(rec, allow_nan=False) + "\n")

    def write_table(self, keys: list[str], n_cases: int) -> list[dict]:
        """Rewrite ``<kind>.csv`` from the case files: one row per finished case, in case
        order; the varied values under their dotted keys, then :attr:`columns`."""
        rows = [r for i, r in sorted(self.done().items()) if i < n_cases]
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["case", *keys, *self.columns])
        for r in rows:
            w.writerow([r["index"], *(_cell(r["values"].get(k)) for k in keys),
                        *(_cell(r.get(c)) for c in self.columns)])
        self._atomic(self.dir / f"{self.kind}.csv", buf.getvalue())
        return rows

    def write_meta(self, meta: dict) -> None:
        """The study's description in <kind>.json, its machine facts in run.json."""
        from .folders import to_jsonable

        from .folders import RUN_FILE

        meta, run = _split_keys(meta, STUDY_RUN_KEYS)
        if run:
            self._atomic(self.dir / RUN_FILE, json.dumps(to_jsonable(run), indent=2,
                                                         allow_nan=False) + "\n")
        self._atomic(self.dir / f"{self.kind}.json", json.dumps(
            to_jsonable({**meta, "fingerprint": self.fingerprint,
                         **({"identity": self.identity} if self.identity else {})}),
            indent=2, allow_nan=False) + "\n")

    @staticmethod
    def _atomic(path: Path, text: str) -> None:
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.10g}"
    if isinstance(v, str):
        return " ".join(v.split())            # one line per row
    return v


def fingerprint(*parts) -> str:
    from .folders import to_jsonable

    text = json.dumps(to_jsonable(list(parts)), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


_fingerprint = fingerprint        # StudyFolder's argument of that name shadows it


def versions() -> dict:
    import casadi
    import dask
    import distributed
    import scipy

    from ._version import __version__
    return {"fishocp": __version__, "casadi": casadi.__version__, "numpy": np.__version__,
            "scipy": scipy.__version__, "dask": dask.__version__,
            "distributed": distributed.__version__,
            "python": sys.version.split()[0]}


# ============================================================================ the studies
@dataclass
class StudyResult:
    """A finished (or interrupted) study: ``status`` "complete" | "interrupted",
    ``success``, ``message``, ``rows`` (a dict per case: ``values`` and the row's columns, in
    case order), ``summary`` (what ``<kind>.json`` holds) and ``folder``."""

    status: str
    message: str
    rows: list
    summary: dict
    folder: Path

    @property
    def success(self) -> bool:
        return self.status == "complete"


# ============================================================================ kinds of study
@dataclass(frozen=True)
class StudyKind:
    """A kind of study: the extension point for a new one (CONTRIBUTING.md).

    ``name`` names its files (NAME.csv, NAME.json, NAME.png); ``columns`` are its table's
    after the varied keys; ``case(item, *extra)`` computes one case's row on a worker (a dict
    of JSON values, ``status`` first); ``findings(keys, values, rows, tolerance)`` is what its
    JSON adds to the description; ``figure(keys, values, rows, tolerance, plan)`` its figure;
    ``message(summary)`` its one line."""

    name: str
    columns: tuple
    case: Callable
    findings: Callable
    figure: Callable
    message: Callable


#: the kinds of study, by name
STUDIES: dict[str, StudyKind] = {}


def register_study(kind: StudyKind) -> StudyKind:
    """Add ``kind`` to :data:`STUDIES` (a name used twice is refused)."""
    if kind.name in STUDIES:
        raise ValueError(f"a study kind {kind.name!r} is registered already")
    STUDIES[kind.name] = kind
    return kind


def _sweep_figure(keys, values, rows, tolerance, plan):
    from . import plots as pl
    return pl.sweep_figure(keys, values, rows, tolerance)


def _robust_figure(keys, values, rows, tolerance, plan):
    from . import plots as pl
    return pl.robust_figure(keys, rows, plan, tolerance=tolerance)


def _closed_loop_figure(keys, values, rows, tolerance, plan):
    from . import plots as pl
    return pl.robust_figure(keys, rows, plan, closed_loop=True, tolerance=tolerance)


@dataclass
class StudyCases:
    """What one run of a study is of: its folder, its description (the JSON's head), the
    varied keys and each case's values, the items the case function takes (index -> item),
    arguments every case shares (scattered once), the tolerance [m] and the plan (a
    robustness study's)."""

    folder: "StudyFolder"
    description: dict
    keys: list
    values: list
    items: dict
    extra: tuple = ()
    tolerance: float = 0.01
    plan: "Plan | None" = None


def sweep(problem, varies, *, out, scheduler: str | None = None, workers: int | None = None,
          progress=None, plots: bool = True) -> StudyResult:
    """`fishocp sweep`: solve every combination of the varied keys on a Dask cluster (or in
    process when there are no more cases than workers), writing sweep.csv, sweep.json and
    sweep.png into ``out`` as the cases finish; an interrupted sweep is resumed by the same
    call.

    Parameters
    ----------
    problem : Problem, str, path-like or dict
        The base problem (:func:`fishocp.load_problem`).
    varies : sequence of Vary or str
        The keys and their values, ``"path.radius=0.05:0.55:11"`` or ``"path.speed=0.02,0.03"``.
    out : str or path-like
        The study's folder (new, empty, or this study's earlier one).
    scheduler : str, optional
        A Dask scheduler's address (default a LocalCluster).
    workers : int, optional
        The LocalCluster's workers (1: in process).
    progress : bool or callable, optional
        True: a bar on stderr; a callable (done, total, failed, elapsed_s).
    plots : bool
        Write sweep.png.

    Returns
    -------
    StudyResult
        ``status`` "complete" or "interrupted", the rows, the summary (sweep.json) and the
        folder.

    Raises
    ------
    ProblemError
        A bad key or value (naming it and the case), a folder holding another study, before
        anything runs or is written.
    """
    varies = [v if isinstance(v, Vary) else Vary.parse(v) for v in varies]
    if not varies:
        raise ProblemError(None, "--vary", "give at least one KEY=VALUES")
    base, values, problems = sweep_cases(problem, varies)
    keys = [v.key for v in varies]
    refs = base.referenced_files()          # only when there are some: earlier sweeps resume
    folder = StudyFolder(out, "sweep", fingerprint(base.raw, str(base.file),
                                                   [[v.key, list(v.values)] for v in varies],
                                                   *([refs] if refs else [])),
                         SWEEP_COLUMNS)
    desc = {"command": "sweep", "problem": base.name, "problem_file": str(base.file),
            "tolerance_m": base.tolerance_m, "varied": {v.key: list(v.values) for v in varies},
            "cases": len(values)}
    return run_study("sweep", StudyCases(folder, desc, keys, values, dict(enumerate(problems)),
                                         tolerance=base.tolerance_m),
                     scheduler=scheduler, workers=workers, progress=progress, plots=plots)


def robust(result_dir, *, vary=(), sample=(), samples: int = 16, seed: int = 0, out=None,
           scheduler: str | None = None, workers: int | None = None, progress=None,
           plots: bool = True) -> StudyResult:
    """`fishocp robust`: a solve's servo frames re-simulated open loop with the fish's
    parameters varied; robust.csv, robust.json (the worst case, the fraction within the
    tolerance, the parameter that matters most) and robust.png (the fan of paths).

    Parameters
    ----------
    result_dir : SolveResult or path-like
        The solve: its folder, or the result object (one only in memory needs ``out``;
        :func:`plan_of`).
    vary : sequence of Vary or str
        A grid, ``"fish.C_D=2.074,2.44"`` (or ``vary`` or ``sample``, not both).
    sample : sequence of Sample or str
        Latin hypercube ranges, ``"fish.C_D=1.8:2.6"``.
    samples : int
        The hypercube's points.
    seed : int
        The hypercube's seed.
    out : str or path-like, optional
        The study's folder (default ``RESULT_DIR-robust``).
    scheduler, workers, progress, plots
        As :func:`sweep`'s.

    Returns
    -------
    StudyResult

    Raises
    ------
    ProblemError
        A key that is not a fish parameter, a bad value, a folder without servo.csv, before
        anything runs.
    """
    vary = [v if isinstance(v, Vary) else Vary.parse(v) for v in vary]
    sample = [s if isinstance(s, Sample) else Sample.parse(s) for s in sample]
    if bool(vary) == bool(sample):
        raise ProblemError(None, "--vary", "give --vary KEY=VALUES or --sample KEY=LO:HI "
                           "(with --samples N), not both, not neither")
    plan, source = plan_of(result_dir, "robust", out)
    values = grid(vary) if vary else latin_hypercube(sample, samples, seed)
    keys = [v.key for v in vary] if vary else [s.key for s in sample]
    fishes = robust_cases(plan, values)
    out = Path(out) if out is not None else robust_folder(source)
    how = ({"grid": {v.key: list(v.values) for v in vary}} if vary else
           {"latin_hypercube": {s.key: [s.lo, s.hi] for s in sample}, "samples": samples,
            "seed": seed})
    folder = StudyFolder(out, "robust", fingerprint(plan.source, plan.fish, plan.x0,
                                                    plan.theta_deg, how), ROBUST_COLUMNS,
                         identity=(os.path.normpath(plan.source), how))
    desc = {"command": "robust", "result": plan.source, "tolerance_m": plan.tolerance_m,
            "fish": plan.fish, **how, "cases": len(values)}
    return run_study("robust", StudyCases(folder, desc, keys, values, dict(enumerate(fishes)),
                                          (plan,), plan.tolerance_m, plan),
                     scheduler=scheduler, workers=workers, progress=progress, plots=plots)


#: a closed-loop study's table (closed_loop_study.csv)
CLOSED_LOOP_COLUMNS = ("status", "max_deviation_m", "rms_deviation_m", "time_of_max_deviation_s",
                       "within_tolerance", "open_loop_max_deviation_m",
                       "open_loop_within_tolerance", "replans", "deadline_misses",
                       "error")


def closed_loop_case(fish: dict, result_dir, camera: dict, options: dict) -> dict:
    """One closed-loop case on a worker: :func:`fishocp.control.closed_loop` of the plan in
    ``result_dir`` (a folder's path, or the SolveResult) on the true fish ``fish`` (all its parameters), the camera and controller
    ``options`` given."""
    from .control import Camera, closed_loop
    from .params import FishParams

    t0 = time.perf_counter()
    cl = closed_loop(result_dir, fish=FishParams(**fish), camera=Camera(**camera), **options)
    row = {"status": "done" if cl.status != "failed" else "failed"}
    if cl.status != "failed":
        s = cl.summary
        tol = s["tolerance_m"]
        row.update(max_deviation_m=s["max_deviation_m"], rms_deviation_m=s["rms_deviation_m"],
                   time_of_max_deviation_s=s["time_of_max_deviation_s"],
                   within_tolerance=bool(s["within_tolerance"]),
                   open_loop_max_deviation_m=s["open_loop_max_deviation_m"],
                   open_loop_within_tolerance=bool(s["open_loop_max_deviation_m"] <= tol),
                   replans=s["replans"], deadline_misses=s["deadline_misses"],
                   replan_time_median_s=s["replan_time_s"]["median"],
                   replan_time_p95_s=s["replan_time_s"]["p95"])
        step = max(1, len(cl.t) // 400)                      # enough for the fan figure
        row["_path"] = [cl.x[::step, 0].tolist(), cl.x[::step, 1].tolist()]
    else:
        row.update(max_deviation_m=math.nan, error=cl.message)
    row["time_s"] = time.perf_counter() - t0
    row["worker"] = _worker()
    return row


def closed_loop_study(result_dir, *, sample=(), samples: int = 16, seed: int = 0,
                      camera=None, replan_hz: float | None = None,
                      horizon_s: float | None = None, out=None, scheduler: str | None = None,
                      workers: int | None = None, progress=None,
                      plots: bool = True) -> StudyResult:
    """`fishocp closed-loop --sample`: the closed loop (:func:`fishocp.control.closed_loop`)
    of a solve's plan on ``samples`` true fish, a Latin hypercube over the ``sample`` ranges
    (``"fish.C_D=1.952:2.928"``, seeded by ``seed``), on a Dask cluster;
    closed_loop_study.csv, closed_loop_study.json (the fraction within tolerance closed loop
    and open loop, the worst case, the parameter that matters most, the re-plans' times) and
    closed_loop_study.png (the fan of closed-loop paths) in ``out`` (default
    ``RESULT_DIR-closed-loop-study``; a SolveResult only in memory needs it, :func:`plan_of`).
    ``camera`` is a :class:`fishocp.control.Camera`
    (default the paper's); its seed is each case's, plus the case's index."""
    import dataclasses

    from .control import Camera

    sample = [s if isinstance(s, Sample) else Sample.parse(s) for s in sample]
    if not sample:
        raise ProblemError(None, "--sample", "give at least one KEY=LO:HI (e.g. "
                           "fish.C_D=1.952:2.928)")
    plan, source = plan_of(result_dir, "closed_loop_study", out)
    values = latin_hypercube(sample, samples, seed)
    keys = [s.key for s in sample]
    fishes = robust_cases(plan, values)
    camera = camera or Camera()
    options = {k: v for k, v in (("replan_hz", replan_hz), ("horizon_s", horizon_s))
               if v is not None}
    out = Path(out) if out is not None else Path(f"{Path(source)}-closed-loop-study")
    how = {"latin_hypercube": {s.key: [s.lo, s.hi] for s in sample}, "samples": samples,
           "seed": seed, "camera": camera.to_dict(), "controller": options}
    folder = StudyFolder(out, "closed_loop_study",
                         fingerprint(plan.source, plan.fish, plan.x0, plan.theta_deg, how),
                         CLOSED_LOOP_COLUMNS, identity=(os.path.normpath(plan.source), how))
    desc = {"command": "closed-loop", "result": plan.source, "tolerance_m": plan.tolerance_m,
            "fish": plan.fish, **how, "cases": len(values)}
    items = {i: (f, source, dataclasses.asdict(
        dataclasses.replace(camera, seed=camera.seed + i)), options)
        for i, f in enumerate(fishes)}
    return run_study("closed_loop_study", StudyCases(folder, desc, keys, values, items, (),
                                                     plan.tolerance_m, plan),
                     scheduler=scheduler, workers=workers, progress=progress, plots=plots)


def _closed_loop_item(item) -> dict:
    return closed_loop_case(*item)


def robust_folder(result_dir) -> Path:
    """The default folder of a robustness study of ``result_dir``: its sibling NAME-robust."""
    return Path(f"{Path(result_dir)}-robust")


def run_study(kind, cases: StudyCases, *, scheduler: str | None = None,
              workers: int | None = None, progress=None, plots: bool = True) -> StudyResult:
    """Run the study of kind ``kind`` (a :class:`StudyKind` or its name in :data:`STUDIES`)
    on ``cases``: stream the cases on the cluster (or in process, :func:`client`), resume an
    interrupted run, write the table as the cases finish, then the JSON (the description and
    the kind's findings) and the figure; a replacing study is swapped in once complete.
    ``progress``: True (a bar on stderr), a callable (done, total, failed, elapsed_s) or
    None."""
    kind = STUDIES[kind] if isinstance(kind, str) else kind
    folder, desc, keys, values = cases.folder, cases.description, cases.keys, cases.values
    items, extra, tolerance, plan = cases.items, cases.extra, cases.tolerance, cases.plan
    fn = kind.case
    show = progress_bar(folder.kind) if progress is True else progress
    t0 = time.monotonic()
    folder.take()                                      # one study at a time into a folder
    try:
        with client(scheduler, workers, cases=len(values)) as c:   # folder written once up
            where = describe(c)
            before = folder.previous_wall_time() if folder.final is None else 0.0
            folder.stage()
            done = folder.start({**desc, **where})
            if done and progress is True:
                print(f"fishocp {folder.kind}: resuming {folder.dir}: {len(done)} of "
                      f"{len(values)} cases already done", file=sys.stderr, flush=True)
            todo = {i: item for i, item in items.items() if i not in done}
            status = "interrupted"
            try:
                def on_row(i, row):
                    folder.record(i, values[i], row)
                    folder.write_table(keys, len(values))

                bar = None if not show else (
                    lambda n, total, failed, el: show(n + len(done), len(values), failed, el))
                stream(c, fn, todo, on_row=on_row, progress=bar, extra=extra)
                status = "complete"
            finally:
                rows = folder.write_table(keys, len(values))
                summary = {**desc, **where, "status": status, "resumed": len(done),
                           "wall_time_s": time.monotonic() - t0,
                           "wall_time_total_s": before + time.monotonic() - t0,
                           "versions": versions(),
                           **kind.findings(keys, values, rows, tolerance)}
                folder.write_meta(summary)
    except BaseException:
        folder.swap(False)             # a replacing study cut short: the earlier one stays
        folder.release()
        raise
    try:
        if plots and rows and (status == "complete" or folder.final is None):
            from . import plots as pl

            pl.save(kind.figure(keys, values, rows, tolerance, plan),
                    folder.dir / f"{folder.kind}.png")
    finally:
        try:
            folder.swap(status == "complete")
        finally:
            folder.release()
    msg = kind.message(summary)
    return StudyResult(status, msg, rows, summary, folder.dir)


def _counts(rows) -> dict:
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    return {"counts": counts, "finished": len(rows)}


def _sweep_findings(keys, values, rows, tolerance) -> dict:
    """A sweep's: counts by verdict and the boundary."""
    return {**_counts(rows), "boundary": _boundary(keys, rows)}


def _robust_findings(keys, values, rows, tolerance) -> dict:
    """A robustness study's: the worst case, the fraction within tolerance, the parameter
    that matters most."""
    out = _counts(rows)
    ok = [r for r in rows if r["status"] == "done"]
    if ok:
        worst = max(ok, key=lambda r: r["max_deviation_m"])
        out["worst_case"] = {"values": worst["values"],
                             "max_deviation_m": worst["max_deviation_m"]}
        out["fraction_within_tolerance"] = sum(r["within_tolerance"] for r in ok) / len(ok)
        out["matters_most"] = _matters_most(keys, ok)
    return out


def _closed_loop_findings(keys, values, rows, tolerance) -> dict:
    """A closed-loop study's: the robustness study's, with the open loop beside it and the
    re-plans' deadline misses and times."""
    out = _robust_findings(keys, values, rows, tolerance)
    ok = [r for r in rows if r["status"] == "done"]
    if ok:
        out["open_loop_fraction_within_tolerance"] = sum(
            r["open_loop_within_tolerance"] for r in ok) / len(ok)
        out["open_loop_worst_max_deviation_m"] = max(r["open_loop_max_deviation_m"]
                                                     for r in ok)
        out["deadline_misses"] = int(sum(r["deadline_misses"] for r in ok))
        # this machine's (run.json): a clone's resumed cases have none
        times = [r["replan_time_p95_s"] for r in ok if r.get("replan_time_p95_s") is not None]
        out["replan_time_p95_s"] = max(times) if times else None
    return out


def _boundary(keys, rows) -> list | dict | None:
    """Where the verdict changes.  One key: the pairs of neighbouring values between which it
    changes (feasible <-> infeasible).  Two keys: the feasible region's outline in both, a
    table for each key: at each value of the other key, this key's feasible runs (of grid
    values) and the neighbouring values between which the verdict changes."""
    decided = [r for r in rows if r["status"] in ("feasible", "infeasible")]
    if len(keys) == 1:
        return _changes(decided, keys[0])
    if len(keys) == 2:
        out = {"keys": list(keys)}
        for k, other in (keys, keys[::-1]):
            table = []
            for v in sorted({r["values"][other] for r in decided}, key=_order):
                line = [r for r in decided if r["values"][other] == v]
                table.append({other: v, "feasible": _runs(line, k),
                              "changes": _changes(line, k)})
            out[k] = table
        return out
    return None


def _order(v):
    return (0, v, "") if isinstance(v, (int, float)) else (1, 0, str(v))


def _line(rows, key) -> list:
    return sorted(((r["values"][key], r["status"] == "feasible") for r in rows),
                  key=lambda p: _order(p[0]))


def _changes(rows, key) -> list[dict]:
    """Neighbouring values of ``key`` (the others fixed) between which the verdict changes."""
    line = _line(rows, key)
    return [{"between": [a[0], b[0]], "feasible_at": a[0] if a[1] else b[0]}
            for a, b in zip(line, line[1:]) if a[1] != b[1]]


def _runs(rows, key) -> list[list]:
    """The runs of neighbouring feasible values of ``key``: [[first, last], ...]."""
    out = []
    prev = False
    for v, ok in _line(rows, key):
        if ok and prev:
            out[-1][1] = v
        elif ok:
            out.append([v, v])
        prev = ok
    return out


#: a sampled parameter's values are grouped in this many quantile bins for its main effect
EFFECT_BINS = 4


def _matters_most(keys, rows) -> dict | None:
    """The varied parameter that moves the largest deviation most: its *main effect*, the
    spread (max - min) of the mean largest deviation over its values — each grid value, or
    :data:`EFFECT_BINS` quantile bins of a sampled one — the other parameters averaged over."""
    dev = np.array([r["max_deviation_m"] for r in rows], float)
    effects = {}
    for k in keys:
        x = np.array([r["values"][k] for r in rows], float)
        uniq = np.unique(x)
        if len(uniq) < 2:
            continue
        if len(uniq) <= 2 * EFFECT_BINS:
            groups = [dev[x == u] for u in uniq]
        else:
            edges = np.quantile(x, np.linspace(0, 1, EFFECT_BINS + 1))
            idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, EFFECT_BINS - 1)
            groups = [dev[idx == b] for b in range(EFFECT_BINS)]
        means = [g.mean() for g in groups if len(g)]
        effects[k] = float(max(means) - min(means))
    if not effects:
        return None
    key = max(effects, key=effects.get)
    return {"key": key, "main_effect_m": effects[key], "main_effects_m": effects}


def _head(kind: str, s: dict) -> str:
    counts = ", ".join(f"{n} {k}" for k, n in sorted(s["counts"].items()))
    return f"{kind} {s['status']}: {s['finished']}/{s['cases']} cases ({counts or 'none'})"


def _sweep_message(s: dict) -> str:
    head = _head("sweep", s)
    b = s.get("boundary")
    if isinstance(b, list) and b and "between" in b[0]:
        head += "; the verdict changes between " + ", ".join(
            f"{x['between'][0]:g} and {x['between'][1]:g}" for x in b)
    elif isinstance(b, dict):                     # two keys: the outline in both
        head += "; the feasible region's outline (sweep.json: boundary): " + "; ".join(
            f"{sum(len(e['changes']) for e in b[k])} changes of verdict along {k}"
            for k in b["keys"])
    return head


def _worst_text(s: dict) -> str:
    w = s["worst_case"]
    shown = ", ".join(f"{k}={v:g}" for k, v in w["values"].items())
    return (f"; worst max deviation {w['max_deviation_m'] * 1e3:.3g} mm at {shown}; "
            f"{s['fraction_within_tolerance']:.0%} within tolerance "
            f"{s['tolerance_m'] * 1e3:.3g} mm")


def _matters_text(s: dict) -> str:
    m = s.get("matters_most")
    return (f"; {m['key']} matters most (moves it by {m['main_effect_m'] * 1e3:.3g} mm)"
            if m else "")


def _robust_message(s: dict) -> str:
    head = _head("robust", s)
    if "worst_case" in s:
        head += _worst_text(s) + _matters_text(s)
    return head


def _closed_loop_message(s: dict) -> str:
    head = _head("closed_loop_study", s)
    if "worst_case" in s:
        head += (_worst_text(s) + f" closed loop; open loop "
                 f"{s['open_loop_fraction_within_tolerance']:.0%} (worst "
                 f"{s['open_loop_worst_max_deviation_m'] * 1e3:.3g} mm); "
                 f"{s['deadline_misses']} deadline misses" + _matters_text(s))
    return head


register_study(StudyKind("sweep", SWEEP_COLUMNS, solve_case, _sweep_findings, _sweep_figure,
                         _sweep_message))
register_study(StudyKind("robust", ROBUST_COLUMNS, resimulate_case, _robust_findings,
                         _robust_figure, _robust_message))
register_study(StudyKind("closed_loop_study", CLOSED_LOOP_COLUMNS, _closed_loop_item,
                         _closed_loop_findings, _closed_loop_figure, _closed_loop_message))
