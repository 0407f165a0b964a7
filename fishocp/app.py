"""`fishocp app`: the planner in a browser, a thin layer over the public API.

The page (``fishocp/webpage/``) draws the tank to scale, lets a researcher click a path's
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

import itertools
import json
import math
import multiprocessing
import os
import secrets
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path

from .errors import ProblemError
from .folders import to_jsonable as _jsonable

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
    """The validated :class:`~fishocp.problem.Problem` of a JSON problem document (raises
    ProblemError naming ``file``, the key and what is allowed, as `fishocp check` does for
    the same document in a file of that name); with ``roots``, the document's name and the
    files it reads must be inside those folders (:func:`check_name`, :func:`check_files`)."""
    from .problem import problem_from_document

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

    from .problem import _Loader, parse_problem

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
    from .problem import read_document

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
    from .problem import SCHEMA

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
    """The page's answer of a solve: the verdict line, the deviation, the suggestion, the
    spans outside the tolerance, the plan (closest path and theta(t)) and the limits."""
    import numpy as np

    from .report import verdict_line

    s = result.summary
    tail = result.problem.tail
    out = {"status": s["status"], "line": verdict_line(result.problem.name, s),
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
    from . import api

    problem = parse_document(doc, file)
    result = api.solve(problem, progress=progress, crosscheck=kind == "solve", suggest=suggest,
                       closest=kind == "solve")
    if kind != "solve" or folder is None:
        return answer(result)
    api.write_results(result, folder)
    if result.status != "undecided" and result.tail is not None:
        from .export import DEFAULT_EXPORT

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


# ============================================================================ the server
def make_app(jobs: Jobs, problems_dir: Path | None, allowed_hosts=LOCAL_HOSTS):
    """The WSGI application (bottle) of the page and its API; ``allowed_hosts``: the host
    names a request may address (None: any, for ``--host`` serving a network)."""
    import bottle

    app = bottle.Bottle()
    roots = jobs.roots

    def reply(data, status=200):
        bottle.response.status = status
        bottle.response.content_type = "application/json"
        bottle.response.set_header("Cache-Control", "no-store")
        return json.dumps(_jsonable(data), allow_nan=False)

    def body():
        where = _anchor(_file())
        if "chunked" in bottle.request.headers.get("Transfer-Encoding", "").lower():
            raise ProblemError(where, "", "send the document with a Content-Length (not "
                               "chunked)")
        try:
            n = int(bottle.request.headers.get("Content-Length") or 0)
        except ValueError:
            raise ProblemError(where, "", "the Content-Length is not a number") from None
        if n > MAX_BODY_BYTES:
            raise ProblemError(where, "", f"the request is {n:,} bytes, more than "
                               f"{MAX_BODY_BYTES:,}")
        raw = bottle.request.environ["wsgi.input"].read(n) if n > 0 else b""

        def pairs(items):
            seen = {}
            for k, v in items:
                if k in seen:
                    raise ProblemError(where, k, "appears twice in one mapping; give it once")
                seen[k] = v
            return seen
        try:
            return json.loads(raw.decode("utf-8") or "null", object_pairs_hook=pairs)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            if isinstance(exc, ProblemError):
                raise
            what = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
            raise ProblemError(where, "", f"not a JSON document: {what}") from None

    def _file():
        file = bottle.request.query.getunicode("file") or None
        check_name(file, roots, "?file")
        return file

    @app.hook("before_request")
    def same_origin():
        """Only this page and local scripts: a request from another site's page (an Origin
        that is not this server's) or under another host name (DNS rebinding) is refused."""
        host = bottle.request.headers.get("Host", "")
        origin = bottle.request.headers.get("Origin")
        if origin is not None and origin.rstrip("/") not in (f"http://{host}",):
            bottle.abort(403, "requests from other sites' pages are refused")
        if allowed_hosts and host.rsplit(":", 1)[0].strip("[]") not in allowed_hosts:
            bottle.abort(403, f"unknown host {host!r}")

    @app.error(400)
    @app.error(403)
    @app.error(404)
    @app.error(405)
    @app.error(500)
    def http_error(err):
        bottle.response.content_type = "application/json"
        return json.dumps({"error": f"fishocp: error: {err.status_line}: {err.body}"})

    def guarded(fn):
        def wrapper(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except ProblemError as exc:
                return reply({"error": f"fishocp: error: {exc}"}, 400)
        return wrapper

    @app.get("/")
    def page():
        return bottle.static_file("index.html", root=str(PAGE_DIR))

    @app.get("/static/<name>")
    def static(name):
        return bottle.static_file(name, root=str(PAGE_DIR))

    @app.get("/api/schema")
    def get_schema():
        return reply(schema())

    @app.get("/api/problems")
    def get_problems():
        names = [] if problems_dir is None else sorted(
            p.name for p in problems_dir.glob("*.yaml") if p.is_file())
        return reply({"dir": None if problems_dir is None else str(problems_dir),
                      "problems": names})

    @app.get("/api/problems/<name>")
    @guarded
    def get_problem(name):
        f = None if problems_dir is None else problems_dir / name
        if f is None or Path(name).name != name or not name.endswith(".yaml") or \
                not f.is_file():
            return reply({"error": f"fishocp: error: {name}: not a problem of "
                          f"{problems_dir or 'the app (no problems folder)'}"}, 404)
        text = f.read_text(encoding="utf-8")
        rel = Path(os.path.relpath(f)) if not f.is_absolute() else f
        return reply({"file": str(rel), "document": load_yaml(text, str(rel), roots),
                      "yaml": text})

    @app.post("/api/load")
    @guarded
    def post_load():
        b = body()
        if not isinstance(b, dict) or not isinstance(b.get("yaml"), str):
            raise ProblemError(_anchor(_file()), "", 'send {"yaml": the file\'s text, "file": its name}')
        file = b.get("file") or "uploaded.yaml"
        doc = load_yaml(b["yaml"], file, roots)
        return reply({"file": file, "document": doc})

    @app.post("/api/preview")
    @guarded
    def post_preview():
        return reply(preview(body(), _file(), roots))

    @app.post("/api/yaml")
    @guarded
    def post_yaml():
        text = document_yaml(body(), _file(), roots)
        bottle.response.content_type = "application/x-yaml; charset=utf-8"
        return text

    def sync(kind):
        job = jobs.submit(kind, body(), _file(), page=None)
        job.finished.wait()
        if job.state == "error":
            return reply({"error": job.error}, 400)
        if job.state != "done":
            return reply({"error": job.error or f"the {kind} was {job.state}"}, 500)
        a = job.answer
        data = {"status": a["status"], "line": a["line"], "max_deviation_m": a["max_deviation_m"],
                "summary": a["summary"]}
        if kind == "solve":
            data["files"] = {n: f"/api/jobs/{job.id}/files/{n}" for n in a["files"]}
        return reply(data)

    @app.post("/api/check")
    @guarded
    def post_check():
        return sync("check")

    @app.post("/api/solve")
    @guarded
    def post_solve():
        return sync("solve")

    @app.post("/api/jobs")
    @guarded
    def post_job():
        b = body()
        if not isinstance(b, dict):
            raise ProblemError(_anchor(_file()), "", 'send {"kind": "check" or "solve", "problem": a '
                               'problem document, "page": an id}')
        file = b.get("file") or _file()
        check_name(file, roots)
        page, suggest = b.get("page"), b.get("suggest", True)
        if page is not None and not isinstance(page, str):
            raise ProblemError(_anchor(file), "page", "must be a string (the page's id)")
        if not isinstance(suggest, bool):
            raise ProblemError(_anchor(file), "suggest", f"must be true or false, got "
                               f"{suggest!r}")
        job = jobs.submit(str(b.get("kind")), b.get("problem"), file, page=page or None,
                          suggest=suggest)
        return reply(job.view())

    @app.get("/api/jobs/<jid>")
    def get_job(jid):
        job = jobs.jobs.get(jid)
        if job is None:
            return reply({"error": f"no job {jid} (finished jobs are kept {KEEP_JOBS} at "
                          "most)"}, 404)
        return reply(job.view())

    @app.delete("/api/jobs/<jid>")
    def delete_job(jid):
        job = jobs.jobs.get(jid)
        if job is None:
            return reply({"error": f"no job {jid}"}, 404)
        jobs.cancel(job)
        return reply(job.view())

    @app.get("/api/jobs/<jid>/files/<name>")
    def get_file(jid, name):
        job = jobs.jobs.get(jid)
        if job is None or job.folder is None or name not in DOWNLOADS or \
                not (job.folder / name).is_file():
            return reply({"error": f"no file {name} for job {jid}"}, 404)
        return bottle.static_file(name, root=str(job.folder), download=name)

    return app


def serve(*, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, problems_dir=None,
          open_browser: bool = True, ready=None) -> None:
    """Serve the page and its API until interrupted (``ready(url)`` is called once listening).
    Raises ProblemError when the port cannot be taken."""
    import socketserver
    from wsgiref.simple_server import WSGIRequestHandler, WSGIServer, make_server

    class Server(socketserver.ThreadingMixIn, WSGIServer):
        daemon_threads = True
        allow_reuse_address = True

    class Quiet(WSGIRequestHandler):
        def log_message(self, *args):          # the page polls: no line per request
            pass

    problems = Path(problems_dir) if problems_dir is not None else (
        Path("problems") if Path("problems").is_dir() else None)
    roots = (Path.cwd().resolve(),) + (() if problems is None else (problems.resolve(),))
    workdir = Path(tempfile.mkdtemp(prefix="fishocp-app-"))
    jobs = Jobs(workdir, roots)
    try:
        try:
            local = host in LOCAL_HOSTS
            httpd = make_server(host, port, make_app(jobs, problems,
                                                     LOCAL_HOSTS if local else None),
                                server_class=Server, handler_class=Quiet)
        except OSError as exc:
            raise ProblemError(None, "--port", f"cannot serve on {host}:{port}: "
                               f"{exc.strerror or exc}; choose another --port") from None
        url = f"http://{'127.0.0.1' if host in ('', '0.0.0.0') else host}:{httpd.server_port}/"
        if ready is not None:
            ready(url)
        if open_browser:
            import webbrowser

            threading.Timer(0.5, webbrowser.open, args=(url,)).start()
        try:
            httpd.serve_forever(poll_interval=0.2)
        finally:
            httpd.server_close()
    finally:
        jobs.close()
        shutil.rmtree(workdir, ignore_errors=True)
