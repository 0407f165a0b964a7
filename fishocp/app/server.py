"""`fishocp app`: the planner in a browser, a thin layer over the public API.

The page (``fishocp/app/webpage/``) draws the tank to scale, lets a researcher click a path's
waypoints (or load a problem file), drag the fish's start pose, set the keys that matter within
the schema's ranges, and ask for a verdict (:func:`fishocp.solve` without the cross-check, as
`fishocp check`) or a solve (its result folder, servo files and report, as `fishocp solve`).
The page holds a problem *document*, the same dict a problem file parses to; everything the
server receives is validated by :func:`fishocp.load_problem` before any work, and bad input gets
the command line's one-line message.

HTTP API (JSON; ``?file=NAME`` names the document in messages and anchors its relative file
names, as a problem file's path does; default ``<request>``):

``POST /api/check``
    body: a problem document; answer: ``status``, ``line`` (the verdict line `fishocp check`
    prints), ``max_deviation_m``, ``summary`` (summary.json's content).  400 with
    ``{"error": "fishocp: error: ..."}`` for a bad document.
``POST /api/solve``
    as check, with the cross-check and the result folder; ``files``: the URLs of servo.csv,
    servo.h, report.md, summary.json.
``POST /api/jobs`` ``{"kind": "check"|"solve", "problem": doc, "page": id, "file": name}``
    the page's background job: at most one job runs at a time per page (a new one cancels the
    page's older one, whose answer is then never returned as current); ``GET /api/jobs/ID``
    its state, last progress line and answer; ``DELETE /api/jobs/ID`` cancels it.
``POST /api/preview``, ``POST /api/yaml``, ``POST /api/load``, ``GET /api/problems``,
``GET /api/schema``
    the page's helpers: the desired path and tank of a document, the document as the YAML
    `fishocp solve` reads, a YAML file's document, the shipped problems, the keys' ranges.

Jobs run one at a time in a child process each (two cores: a solve takes one, the server and
the browser the other); a cancelled job's process is ended.  The server serves on localhost
unless ``--host`` is given.  Its job folders are temporary and removed when it stops; nothing
of the user's is written.
"""
from __future__ import annotations

import math
import shutil
import threading
from pathlib import Path

from fishocp.errors import ProblemError
from fishocp.io.jsonio import to_jsonable as _jsonable

import itertools
import multiprocessing
import secrets
import signal
import time

#: where the page is served (``fishocp app --port/--host``)
DEFAULT_PORT, DEFAULT_HOST = 8050, "127.0.0.1"
#: the page's own files (HTML, JavaScript), shipped with the package
PAGE_DIR = Path(__file__).with_name("webpage")
#: the largest request body read [bytes]: a problem document of ~50,000 waypoints
MAX_BODY_BYTES = 2_000_000
#: the name a posted document goes by in messages, unless ``?file=`` names it
REQUEST_SOURCE = "<request>"
#: the host names a request may address when the app serves this machine only
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
#: the name of a posted document that has none and is not named by ``?file=``
DEFAULT_NAME = "problem"
#: the keys the page edits (each with the schema's range, default and units)
PAGE_KEYS = ("horizon_s", "tolerance_m", "initial_state", "initial_state.X", "initial_state.Y",
             "initial_state.psi_deg", "path.speed", "path.timing", "path.speed_range",
             "path.time_scale", "path.fit (waypoints)", "tail.stall_deg", "tail.max_rate_deg_s",
             "tail.law.type", "tail.law.frequency_hz", "tank.x", "tank.y", "tank.margin_m")
#: the files of a solve's folder the page may download
DOWNLOADS = ("servo.csv", "servo.h", "servo.json", "report.md", "summary.json", "solution.csv",
             "path.png", "tail.png")
#: the servo formats the app's solve exports (servo.csv for the firmware, servo.h for C)
APP_FORMATS = ("csv", "c")
#: the desired path's preview: this many points along it
PREVIEW_POINTS = 400
#: the answer's plan: sampled every this many seconds (at most MAX_PLAN_POINTS)
PLAN_STEP_S, MAX_PLAN_POINTS = 0.05, 4000
#: finished jobs kept (their folders removed beyond this)
KEEP_JOBS = 20


# ============================================================================ documents
def _anchor(file) -> Path:
    """The path a document is named by and its relative file names are read from."""
    return Path(file or REQUEST_SOURCE)


def _inside(path: Path, roots) -> bool:
    return any(path.is_relative_to(r) for r in roots)


def check_name(file, roots, key: str = "file") -> None:
    """A document's name (``?file=`` or a job's ``file``): None, or a file name inside one of
    the folders ``roots`` the app serves (its working folder and its problems folder)."""
    if file is None:
        return
    if not isinstance(file, str):
        raise ProblemError(REQUEST_SOURCE, key, f"must be a file name (a string), got "
                           f"{type(file).__name__}")
    p = Path(file)
    if p.name in ("", ".", "..") or "\0" in file or not _inside(
            (Path.cwd() / p).resolve(), roots):
        raise ProblemError(REQUEST_SOURCE, key, f"must name a file inside the folder the app "
                           f"serves, got {file!r}")


#: the keys of a document that name a file the problem reads
FILE_KEYS = (("path", "file"), ("tail", "law", "file"))


def check_files(doc, file, roots) -> None:
    """The files a document names (``path.file``, ``tail.law.file``) must be inside the
    folders ``roots`` the app serves: a page or a script may read the problems there, nothing
    else."""
    for keys in FILE_KEYS:
        v = doc
        for k in keys:
            v = v.get(k) if isinstance(v, dict) else None
        if not isinstance(v, str):
            continue                                   # absent, or the schema refuses it
        where = (Path.cwd() / _anchor(file).parent / v).resolve()
        if not _inside(where, roots):
            raise ProblemError(_anchor(file), ".".join(keys), f"the app reads files only "
                               f"inside the folders it serves, got {v!r}")


def parse_document(doc, file=None, roots=None):
    """The validated :class:`~fishocp.spec.problem.Problem` of a JSON problem document (raises
    ProblemError naming ``file``, the key and what is allowed, as `fishocp check` does for
    the same document in a file of that name); with ``roots``, the document's name and the
    files it reads must be inside those folders (:func:`check_name`, :func:`check_files`)."""
    from fishocp.spec.problem import problem_from_document

    if roots is not None:
        check_name(file, roots)
    if isinstance(doc, dict):
        if roots is not None:
            check_files(doc, file, roots)
        if file is None and "name" not in doc:      # as a dict given to fishocp.load_problem
            doc = {**doc, "name": DEFAULT_NAME}
    return problem_from_document(doc, _anchor(file))


def document_yaml(doc, file=None, roots=None) -> str:
    """The document as the YAML `fishocp solve` reads: validated, dumped, and read back to the
    same problem (a ProblemError otherwise)."""
    import yaml

    from fishocp.spec.problem import parse_problem
    from fishocp.spec.yamlfile import _Loader

    class Dumper(yaml.SafeDumper):
        """Quotes every string the problem loader would read as something else (``1e5``)."""

    def text(dumper, value):
        tag = _Loader.resolve(_Loader, yaml.ScalarNode, value, (True, False))
        style = "'" if tag != "tag:yaml.org,2002:str" else None
        return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)

    Dumper.add_representer(str, text)
    parse_document(doc, file, roots)
    out = yaml.dump(doc, Dumper=Dumper, sort_keys=False, default_flow_style=None, width=100,
                    allow_unicode=True)
    parse_problem(out, _anchor(file))
    return out


def load_yaml(text: str, file, roots=None) -> dict:
    """The document of a problem file's text (validated; a ProblemError names ``file``)."""
    from fishocp.spec.yamlfile import read_document

    doc = read_document(text, _anchor(file))
    parse_document(doc, file, roots)
    return doc


def preview(doc, file=None, roots=None) -> dict:
    """What the page draws before any solve: the desired path (fixed timing: at its times;
    free timing: along the curve), the tank, the start pose and the horizon."""
    import numpy as np

    p = parse_document(doc, file, roots)
    out = {"name": p.name, "horizon_s": p.horizon_s, "tolerance_m": p.tolerance_m,
           "free_timing": p.free_timing, "tank": _tank(p.tank), "desired": None,
           "initial_state": (p.initial_state if isinstance(p.initial_state, str)
                             else [float(v) for v in p.initial_state]),
           "stall_deg": [math.degrees(p.tail.stall_min), math.degrees(p.tail.stall_max)]}
    if p.geometry is not None:
        s = np.linspace(0.0, p.geometry.length, PREVIEW_POINTS)
        X, Y = p.geometry.point(s)
        out["desired"] = {"X": X, "Y": Y}
    elif p.path is not None:
        t = np.linspace(0.0, p.horizon_s, PREVIEW_POINTS)
        q = p.path(t)
        out["desired"] = {"t": t, "X": q.X, "Y": q.Y}
    return _jsonable(out)


def _tank(tank) -> dict | None:
    if tank is None:
        return None
    return {"x": list(tank.x), "y": list(tank.y), "margin_m": tank.margin, "inset_m": tank.inset,
            "obstacles": [{"center": list(c), "radius": r} for c, r in tank.obstacles]}


def schema() -> dict:
    """The page's keys with the schema's kind, range, default and meaning (units in it)."""
    from fishocp.spec.schema import SCHEMA

    out = {}
    for k in PAGE_KEYS:
        key = SCHEMA[k]
        out[k] = {"kind": key.kind, "lo": key.lo, "hi": key.hi, "lo_open": key.lo_open,
                  "hi_open": key.hi_open, "choices": list(key.choices), "words": list(key.words),
                  "allowed": key.allowed_text(), "default": key.default_shown(),
                  "meaning": key.meaning}
    return out


# ============================================================================ the work
def answer(result, folder: Path | None = None) -> dict:
    """The page's answer of a solve: the verdict line (and its details), the deviation, the suggestion, the
    spans outside the tolerance, the plan (closest path and theta(t)) and the limits."""
    import numpy as np

    from fishocp.results.report import short_verdict, verdict_line

    s = result.summary
    tail = result.problem.tail
    out = {"status": s["status"], "line": short_verdict(result.problem.name, s),
           "details": verdict_line(result.problem.name, s),
           "max_deviation_m": s.get("max_deviation_m"), "tolerance_m": s.get("tolerance_m"),
           "suggestion": (s.get("suggestion") or {}).get("message"),
           "outside_tolerance": s.get("outside_tolerance") or [],
           "warnings": s.get("warnings") or [], "runup_s": result.runup_s,
           "limits": {"stall_deg": [math.degrees(tail.stall_min), math.degrees(tail.stall_max)],
                      "max_rate_deg_s": (None if tail.max_rate is None
                                         else math.degrees(tail.max_rate))},
           "plan": None, "files": {}, "summary": s}
    if result.states is not None:
        n = min(MAX_PLAN_POINTS, int(result.plan_s / PLAN_STEP_S) + 1)
        t = np.linspace(0.0, result.plan_s, max(n, 2))
        smp = result.sample(t)
        out["plan"] = {"t": t, "X": smp["X"], "Y": smp["Y"], "X_desired": smp["X_desired"],
                       "Y_desired": smp["Y_desired"], "psi": smp["psi"],
                       "theta_deg": np.degrees(smp["theta"])}
    if folder is not None:
        out["files"] = {n: n for n in DOWNLOADS if (folder / n).is_file()}
    return _jsonable(out)


def run_job(kind: str, doc: dict, file, folder: Path | None, *, suggest: bool = True,
            progress=None) -> dict:
    """A check (the verdict, as `fishocp check`) or a solve (with the cross-check, its result
    folder ``folder`` and the servo files :data:`APP_FORMATS`, as `fishocp solve`) of a
    document; returns :func:`answer`."""
    from fishocp import api

    problem = parse_document(doc, file)
    result = api.solve(problem, progress=progress, crosscheck=kind == "solve", suggest=suggest,
                       closest=kind == "solve", tightened=kind == "solve")
    if kind != "solve" or folder is None:
        return answer(result)
    api.write_results(result, folder)
    if result.status != "undecided" and result.tail is not None:
        from fishocp.model.servo import DEFAULT_EXPORT

        e = problem.export or DEFAULT_EXPORT
        formats = list(dict.fromkeys([*e["format"], *APP_FORMATS]))
        if set(formats) - set(e["format"]):
            api.export_servo(folder, rate_hz=e["rate_hz"], formats=formats, clip=e["clip"])
            api.write_report(folder)
    return answer(result, folder)


def _child(conn, kind, doc, file, folder, suggest):
    """A job's process: the work, its progress lines and its answer over ``conn``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)       # the server's Ctrl-C ends it, not this
    try:
        ans = run_job(kind, doc, file, None if folder is None else Path(folder),
                      suggest=suggest, progress=lambda line: conn.send(("progress", line)))
        conn.send(("done", ans))
    except ProblemError as exc:
        conn.send(("error", f"fishocp: error: {exc}"))
    except Exception as exc:  # noqa: BLE001 - reported to the page, never a silent verdict
        conn.send(("failed", f"fishocp: the {kind} failed: {type(exc).__name__}: {exc}"))
    finally:
        conn.close()


class Job:
    """One check or solve of a page: ``state`` queued, running, done, error (bad input),
    failed, cancelled or superseded (the page asked for a newer one)."""

    _ids = itertools.count(1)

    def __init__(self, kind, doc, file, page, suggest, folder):
        self.id = f"{next(self._ids)}-{secrets.token_hex(4)}"
        self.kind, self.doc, self.file, self.page, self.suggest = kind, doc, file, page, suggest
        self.folder = folder
        self.state, self.progress, self.answer, self.error = "queued", "", None, None
        self.started = self.ended = None
        self.cancel = threading.Event()
        self.cancelled_as = "cancelled"          # or "superseded": the page asked for a newer one
        self.finished = threading.Event()

    def view(self) -> dict:
        return {"id": self.id, "kind": self.kind, "state": self.state, "progress": self.progress,
                "answer": self.answer, "error": self.error,
                "elapsed_s": (None if self.started is None else
                              (self.ended or time.monotonic()) - self.started)}


class Jobs:
    """The server's jobs: run one at a time, in order, each in a child process; a page's new
    job supersedes its older ones (cancelled if running, never returned as current)."""

    def __init__(self, workdir: Path, roots=None):
        self.workdir, self.roots = workdir, roots
        self.jobs: dict[str, Job] = {}
        self.queue: list[Job] = []
        self.lock = threading.Condition()
        self.closed = False
        self.ctx = multiprocessing.get_context("spawn")
        self.runner = threading.Thread(target=self._loop, name="fishocp-app-jobs", daemon=True)
        self.runner.start()

    def submit(self, kind: str, doc, file, page: str | None, suggest: bool = True) -> Job:
        if kind not in ("check", "solve"):
            raise ProblemError(_anchor(file), "kind", f"must be check or solve, got {kind!r}")
        parse_document(doc, file, self.roots)            # bad input: refused before any work
        with self.lock:
            job = Job(kind, doc, file, page, suggest, None)
            if kind == "solve":
                job.folder = self.workdir / f"job-{job.id}"
            if page is not None:
                for old in self.jobs.values():
                    if old.page == page and not old.finished.is_set():
                        self._stop(old, "superseded")
            self.jobs[job.id] = job
            self.queue.append(job)
            self._forget()
            self.lock.notify_all()
        return job

    def cancel(self, job: Job) -> None:
        with self.lock:
            if not job.finished.is_set():
                self._stop(job, "cancelled")

    def _stop(self, job: Job, why: str) -> None:
        job.cancelled_as = why
        job.cancel.set()
        if job.state == "queued":
            self._end(job, why)

    def _end(self, job: Job, state: str) -> None:
        job.state, job.ended = state, time.monotonic()
        if job in self.queue:
            self.queue.remove(job)
        job.finished.set()

    def _forget(self) -> None:
        done = [j for j in self.jobs.values() if j.finished.is_set()]
        for j in done[:max(0, len(done) - KEEP_JOBS)]:
            del self.jobs[j.id]
            if j.folder is not None:
                shutil.rmtree(j.folder, ignore_errors=True)

    def _loop(self) -> None:
        while True:
            with self.lock:
                while not self.queue and not self.closed:
                    self.lock.wait()
                if self.closed:
                    return
                job = self.queue.pop(0)
                job.state, job.started = "running", time.monotonic()
            self._run(job)

    def _run(self, job: Job) -> None:
        parent, child = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_child, args=(child, job.kind, job.doc, job.file,
                                                     None if job.folder is None else
                                                     str(job.folder), job.suggest),
                                daemon=True)
        proc.start()
        child.close()
        state, result = "failed", None
        try:
            while True:
                if job.cancel.is_set() or self.closed:
                    state = job.cancelled_as
                    break
                if parent.poll(0.1):
                    try:
                        what, value = parent.recv()
                    except EOFError:
                        result = f"fishocp: the {job.kind}'s process ended without an answer " \
                                 f"(exit code {proc.exitcode})"
                        break
                    if what == "progress":
                        job.progress = value
                        continue
                    state, result = what, value
                    break
                elif not proc.is_alive() and not parent.poll():
                    result = f"fishocp: the {job.kind}'s process ended without an answer " \
                             f"(exit code {proc.exitcode})"
                    break
        finally:
            if proc.is_alive():
                proc.terminate()
            proc.join(5)
            if proc.is_alive():
                proc.kill()
                proc.join()
            parent.close()
        with self.lock:
            if state == "done":
                job.answer = result
            elif state in ("error", "failed"):
                job.error = result
            self._end(job, state)

    def close(self) -> None:
        with self.lock:
            self.closed = True
            for j in self.jobs.values():
                j.cancel.set()
            self.lock.notify_all()
        self.runner.join(10)
