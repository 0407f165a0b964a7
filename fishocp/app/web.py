"""The planner's HTTP API and its page (:func:`make_app`, a bottle application over the public
API), and :func:`serve`, which runs it on a local address."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import threading
from pathlib import Path

from fishocp.app.server import DEFAULT_HOST, DEFAULT_PORT, DOWNLOADS, Jobs, KEEP_JOBS, LOCAL_HOSTS, MAX_BODY_BYTES, PAGE_DIR, _anchor, check_name, document_yaml, load_yaml, preview, schema
from fishocp.errors import ProblemError
from fishocp.io.jsonio import to_jsonable as _jsonable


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
        data = {"status": a["status"], "line": a["line"], "details": a["details"],
                "max_deviation_m": a["max_deviation_m"],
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
