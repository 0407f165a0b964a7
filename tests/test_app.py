"""`fishocp app`: the planner's HTTP API against the command line, its jobs, and the page in a
real headless browser (Debian's chromium driven by playwright; skipped, with the reason, where
either is missing).

The API is checked against `fishocp check` run on the same document written as a YAML file:
the same one-line message for bad input, the same verdict line (less its timings) for good
input.  The browser test follows a user: load problems/circle.yaml, Check, Solve, draw a
too-tight circle, Check, download the YAML and the servo file; the downloaded YAML is checked
by the command line, and the downloaded servo.csv is re-simulated by an integrator that is not
the tool's (conftest.independent_run).  Screenshots of each state go to $FISHOCP_APP_SHOTS
(results/app/ when the shipped ones are made again) or the test's own folder.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import independent_run

ROOT = Path(__file__).resolve().parents[1]
FISHOCP = [sys.executable, "-m", "fishocp"]
#: a problem the tool decides in about a second (no run-up, a 2 s line)
QUICK = {"name": "quick", "horizon_s": 2, "initial_state": "free",
         "path": {"type": "line", "speed": 0.02},
         "tail": {"law": {"type": "sinusoid", "offset_deg": 0, "amplitude_deg": "free",
                          "frequency_hz": 1, "phase_deg": "free"}}}


@pytest.fixture(scope="module")
def server():
    """`fishocp app --no-browser --port 0` from the repository (so it lists problems/); its
    URL from the line it prints once listening."""
    proc = subprocess.Popen(FISHOCP + ["app", "--no-browser", "--port", "0"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    m = re.search(r"(http://\S+/)", line)
    if not m:
        proc.kill()
        raise AssertionError(f"the app did not start: {line!r} {proc.stderr.read()!r}")
    yield m.group(1)
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the app did not stop on SIGINT") from None
    assert proc.returncode == 130, proc.stderr.read()


def _post(url, doc, *, raw: bytes | None = None):
    req = urllib.request.Request(url, data=raw if raw is not None else json.dumps(doc).encode(),
                                 headers={"Content-Type": "application/json"}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=900) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def _cli_check(doc, folder: Path, name: str = "problem.yaml"):
    """`fishocp check` of the document written as ``name`` in ``folder``: (exit code, stdout,
    stderr)."""
    (folder / name).write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    r = subprocess.run(FISHOCP + ["check", name, "--quiet"], cwd=folder, capture_output=True,
                       text=True, timeout=900)
    return r.returncode, r.stdout.strip(), r.stderr.strip()


def _cli_details(doc, folder: Path) -> str:
    """The details line `fishocp check` prints on stderr (its search kept: no new solve)."""
    (folder / "problem.yaml").write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    r = subprocess.run(FISHOCP + ["check", "problem.yaml"], cwd=folder, capture_output=True,
                       text=True, timeout=900)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("fishocp: details: ")]
    assert len(lines) == 1, r.stderr
    return lines[0][len("fishocp: details: "):]


def _untimed(line: str) -> str:
    """A verdict line less its timings (Ipopt's seconds and the wall clock's)."""
    line = re.sub(r" \(\d+(\.\d+)? s\)", " (T s)", line)
    return re.sub(r"; \d+(\.\d+)? s in all, wall-clock", "; T s in all, wall-clock", line)


BAD = [
    ("a stall bound past 90 deg", {**QUICK, "tail": {**QUICK["tail"], "stall_deg": 100}}),
    ("a misspelt key", {**QUICK, "horizon": 2}),
    ("a word where a number goes", {**QUICK, "tolerance_m": "small"}),
    ("a path of an unknown type", {**QUICK, "path": {"type": "spiral", "speed": 0.02}}),
]


@pytest.mark.parametrize("what,doc", BAD, ids=[b[0] for b in BAD])
def test_a_bad_document_gets_a_400_with_the_command_lines_message(server, tmp_path, what,
                                                                   doc):
    code, out, err = _cli_check(doc, tmp_path, "bad.yaml")
    assert code == 2 and out == "" and len(err.splitlines()) == 1, (code, out, err)
    status, body = _post(server + "api/check?file=bad.yaml", doc)
    assert status == 400
    assert body == {"error": err}


def test_a_request_that_is_not_a_problem_is_refused_in_one_line(server):
    status, body = _post(server + "api/check", None, raw=b"{not json")
    assert status == 400 and body["error"].startswith("fishocp: error: <request>: not a JSON")
    status, body = _post(server + "api/check", [1, 2])
    assert status == 400 and "<document>: must be a mapping of keys" in body["error"]
    status, body = _post(server + "api/jobs", {"kind": "optimise", "problem": QUICK})
    assert status == 400 and "kind: must be check or solve" in body["error"]


def _raw(url, body: bytes, headers=None):
    req = urllib.request.Request(url, data=body, headers=headers or {}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode()


def test_the_server_reads_no_file_outside_the_folders_it_serves(server):
    """A document may read the problems' CSVs, not any file on the machine (whose first line
    a message would show)."""
    for name in ("../../etc/passwd", "/etc/passwd", "problems/../../etc/hostname"):
        doc = {**QUICK, "path": {"type": "csv", "file": name}}
        status, body = _post(server + "api/preview", doc)
        assert status == 400 and "reads files only inside the folders it serves" in \
            body["error"] and "root:" not in body["error"], body
    law = {**QUICK, "tail": {"law": {"type": "table", "file": "/etc/hostname"}}}
    status, body = _post(server + "api/check", law)
    assert status == 400 and "tail.law.file" in body["error"]
    # the anchor itself: ?file= may not climb out either
    status, body = _post(server + "api/check?file=../x.yaml", QUICK)
    assert status == 400 and "?file: must name a file inside" in body["error"]
    # a shipped problem's own CSV is read
    doc = yaml.safe_load((ROOT / "problems" / "paper_inverse.yaml").read_text())
    status, body = _post(server + "api/preview?file=problems/paper_inverse.yaml", doc)
    assert status == 200 and len(body["desired"]["X"]) > 10


def test_requests_from_another_sites_page_are_refused(server):
    status, body = _raw(server + "api/check", json.dumps(QUICK).encode(),
                        {"Origin": "http://example.com"})
    assert status == 403 and "other sites" in body
    status, body = _raw(server + "api/check", json.dumps(QUICK).encode(),
                        {"Host": "attacker.example"})            # DNS rebinding
    assert status == 403 and "unknown host" in body
    status, body = _raw(server + "api/check", b"{}", {"Content-Length": "abc"})
    assert status == 400


def test_json_is_read_as_strictly_as_yaml(server):
    """A key twice, a number of 5000 digits, nesting 100,000 deep: one line each, as the YAML
    loader's."""
    for raw, said in ((b'{"horizon_s": 2, "horizon_s": 3}', "horizon_s: appears twice"),
                      (b'{"horizon_s": 1' + b"0" * 5000 + b"}", "not a JSON document"),
                      (b"[" * 100000, "nested too deeply")):
        status, body = _raw(server + "api/check", raw)
        assert status == 400 and said in json.loads(body)["error"], body


def test_the_yaml_download_quotes_what_would_read_back_as_a_number(server):
    doc = {**QUICK, "name": "1e5", "description": "2e3"}
    status, text = _raw(server + "api/yaml", json.dumps(doc).encode())
    assert status == 200
    back = yaml.safe_load(text)
    assert back["name"] == "1e5" and back["description"] == "2e3"


def test_a_good_document_gets_the_verdict_of_fishocp_check(server, tmp_path):
    code, out, _ = _cli_check(QUICK, tmp_path)
    status, body = _post(server + "api/check", QUICK)
    assert status == 200 and code == 0
    assert body["status"] == "feasible"
    # the same line; its details the same, iterations and digits included, less the seconds
    assert body["line"] == out and len(out) <= 250
    details = _cli_details(QUICK, tmp_path)
    assert _untimed(body["details"]) == _untimed(details)
    dev = float(re.search(r"max deviation ([0-9.e-]+) m", details).group(1))
    assert body["max_deviation_m"] == pytest.approx(dev, rel=5e-3)    # the line's 3 digits


def test_the_yaml_download_reads_back_as_the_same_problem(server, tmp_path):
    from fishocp.spec.problem import load_problem

    doc = yaml.safe_load((ROOT / "problems" / "circle.yaml").read_text())
    req = urllib.request.Request(server + "api/yaml", data=json.dumps(doc).encode(),
                                 method="POST")
    with urllib.request.urlopen(req, timeout=60) as r:
        text = r.read().decode()
    (tmp_path / "circle.yaml").write_text(text)
    a, b = load_problem(tmp_path / "circle.yaml"), load_problem(ROOT / "problems/circle.yaml")
    assert a.raw == b.raw and a.horizon_s == b.horizon_s and a.tail == b.tail


def test_a_pages_newer_job_supersedes_its_older_one(server):
    """One job at a time per page: the older answer is never the current one."""
    import time

    slow = {**QUICK, "name": "slow", "horizon_s": 6}
    s1, j1 = _post(server + "api/jobs", {"kind": "check", "problem": slow, "page": "p1"})
    s2, j2 = _post(server + "api/jobs", {"kind": "check", "problem": QUICK, "page": "p1"})
    assert s1 == s2 == 200
    for _ in range(600):
        with urllib.request.urlopen(server + f"api/jobs/{j2['id']}") as r:
            v2 = json.loads(r.read())
        if v2["state"] not in ("queued", "running"):
            break
        time.sleep(0.2)
    with urllib.request.urlopen(server + f"api/jobs/{j1['id']}") as r:
        v1 = json.loads(r.read())
    assert v1["state"] == "superseded" and v1["answer"] is None
    assert v2["state"] == "done" and v2["answer"]["line"].startswith("quick: feasible")


# ============================================================================ the browser
def _chromium() -> str | None:
    for name in (os.environ.get("FISHOCP_CHROMIUM"), "chromium", "chromium-browser",
                 "google-chrome"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


@contextlib.contextmanager
def _no_address_space_cap():
    """Chromium reserves far more address space than it uses (its JavaScript heap's cage):
    under the cap a solve in this process put on it (fishocp.runtime.memory.limit_memory, a soft
    RLIMIT_AS, inherited by the browser playwright starts) it dies at launch.  The soft
    limit is lifted to the hard one meanwhile."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (hard, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@pytest.mark.slow
def test_the_page_in_a_headless_browser(server, tmp_path):
    pw = pytest.importorskip("playwright.sync_api", reason="playwright is not installed "
                             "(pip install playwright; it is in the test extra)")
    browser_exe = _chromium()
    if browser_exe is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install chromium)")
    shots = Path(os.environ.get("FISHOCP_APP_SHOTS") or tmp_path / "shots")
    shots.mkdir(parents=True, exist_ok=True)
    circle = ROOT / "problems" / "circle.yaml"
    with _no_address_space_cap(), pw.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=browser_exe, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 800}, accept_downloads=True)
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(server)
        verdict = page.get_by_test_id("verdict")

        ended = [0]

        def finished(timeout_s=900):
            """The verdict once the job just asked for has ended (the page counts them)."""
            ended[0] += 1
            page.wait_for_function(f"(document.querySelector('[data-testid=verdict]').dataset"
                                   f".answered || 0) >= {ended[0]}", timeout=timeout_s * 1000)
            return verdict.get_attribute("data-status"), verdict.inner_text()

        # 2. load problems/circle.yaml
        page.get_by_test_id("problem-file").set_input_files(str(circle))
        page.wait_for_function("document.querySelector('[data-testid=path-kind]').textContent"
                               ".includes('circle.yaml')")
        page.wait_for_timeout(500)
        page.screenshot(path=shots / "1_loaded.png")
        # its YAML is the file's problem
        with page.expect_download() as dl:
            page.get_by_test_id("download-yaml").click()
        dl.value.save_as(tmp_path / "circle_downloaded.yaml")
        from fishocp.spec.problem import load_problem

        assert load_problem(tmp_path / "circle_downloaded.yaml").raw == load_problem(circle).raw

        # 3. Check: feasible
        page.get_by_test_id("check").click()
        status, text = finished()
        assert status == "feasible", text
        assert "circle: feasible: max deviation" in text
        page.screenshot(path=shots / "2_circle_feasible.png")

        # Solve, then download the servo file
        page.get_by_test_id("solve").click()
        status, text = finished()
        assert status == "feasible", text
        page.screenshot(path=shots / "3_circle_solved.png")
        with page.expect_download() as dl:
            page.get_by_test_id("download-servo").click()
        got = tmp_path / "servo"
        got.mkdir()
        dl.value.save_as(got / "servo.csv")
        href = page.get_by_test_id("download-servo").get_attribute("href")
        with urllib.request.urlopen(server.rstrip("/") + href.replace("servo.csv",
                                                                      "summary.json")) as r:
            summary = json.loads(r.read())
        (got / "summary.json").write_text(json.dumps(summary))
        # the downloaded frames, re-simulated independently from the fish's start, follow
        # the circle within its tolerance after the run-up
        t = np.arange(summary["runup_s"], summary["plan_s"], 0.02)
        x = independent_run(got, summary["initial_state"], np.r_[0.0, t])[:, 1:]
        q = load_problem(circle).path(t - summary["runup_s"])
        dev = np.hypot(x[0] - q.X, x[1] - q.Y)
        assert dev.max() <= summary["tolerance_m"], dev.max()
        # within 1 mm of the certificate's own figure (two integrators of one model)
        assert abs(dev.max() - summary["max_deviation_resimulated_m"]) < 1e-3

        # 4. draw a too-tight circle: nine clicks round a 6 cm circle, the fish free
        page.get_by_test_id("draw").click()
        page.get_by_test_id("key-initial_state").select_option("free")
        c, r = (0.1, -0.2), 0.06
        for k in range(9):
            a = 2 * math.pi * k / 8 - math.pi / 2
            pt = page.evaluate("([x, y]) => planner.toClient(x, y)",
                               [c[0] + r * math.cos(a), c[1] + r * math.sin(a)])
            page.mouse.click(pt["x"], pt["y"])
        page.get_by_test_id("draw").click()                  # finish drawing
        page.wait_for_timeout(500)
        assert "9 waypoint" in page.get_by_test_id("path-kind").inner_text()
        page.get_by_test_id("check").click()
        status, text = finished()
        assert status == "infeasible", text
        assert "drawn: infeasible: no tail within 10 mm" in text
        suggestion = page.get_by_test_id("suggestion").inner_text()
        page.screenshot(path=shots / "4_tight_circle_infeasible.png")

        # 5. its YAML, checked by the command line: the same verdict and deviation
        with page.expect_download() as dl:
            page.get_by_test_id("download-yaml").click()
        dl.value.save_as(tmp_path / "drawn.yaml")
        r = subprocess.run(FISHOCP + ["check", "drawn.yaml", "--quiet"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 1, r.stderr
        page_line = text[len("infeasible"):].strip()
        assert _untimed(r.stdout.strip()) == _untimed(page_line)
        if "swimmable at" in page_line:
            assert suggestion.startswith("What to change: swimmable at")
        assert not errors, errors
        browser.close()
