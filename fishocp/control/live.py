"""The live loop in the tank: camera in, servo frames out, over UDP, in real time.

The protocol is one JSON object per UDP datagram (README "The live loop"):

* camera -> fishocp (to ``--camera HOST:PORT``, where fishocp listens):
  ``{"t": <s, the tank's clock>, "X": <m>, "Y": <m>, "psi": <rad>}``;
* fishocp -> fish (to ``--servo HOST:PORT``): ``{"seq": <n>, "t0": <s, the tank's clock>,
  "rate_hz": <Hz>, "theta_deg": [...]}`` (and ``"pulse_us": [...]`` with a calibration): frames
  from t0 on at rate_hz, which replace the frames the fish held from t0 on for their length;
* fishocp -> fish at the end: ``{"stop": true, "theta_deg": <the rest angle>}``.

:func:`run_live` runs :class:`fishocp.control.controller.Controller` against them.  The tank's clock is
the camera's: fishocp maps its own monotonic clock onto it from the smallest delivery delay
seen, less the camera's latency it is told (``latency_s``).  The plan starts ``lead_s`` after
the first measurement's delivery (its frames sent at once); the controller re-plans at
``replan_hz`` after that.  The run ends at the plan's end or after ``duration_s`` (exit 0), on
SIGINT/SIGTERM (130/143) or when the camera is silent for ``silence_s`` (exit
:data:`EXIT_CAMERA_SILENT`); the stop datagram is always sent first.  The log folder is written
as the run goes, each line flushed and the files synced at least every second, so that a crash
or SIGKILL keeps what was logged.

Only the camera steers the loop: datagrams are taken from one sender (``camera_from``, default
the sender of the first well-formed measurement), a measurement stamped more than
:data:`CLOCK_SKEW_S` ahead of the tank's clock is refused, every parse error is counted, at
most :data:`DRAIN_MAX` datagrams are read between two looks at the run's end, and events.txt
is bounded (:data:`EVENT_LINES_PER_KIND`).

:class:`fishocp.control.tanksim.TankSim` (``fishocp tank-sim``) is a simulated tank that
speaks the same protocol in real time: a true fish, a camera and the servo model, for a
rehearsal before the tank.
"""
from __future__ import annotations

import json
import math
import os
import select
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fishocp.errors import ProblemError


#: exit code of a run the camera's silence ended
EXIT_CAMERA_SILENT = 5


#: the camera may be silent this long [s] before the run ends
SILENCE_S = 1.0


#: how far ahead of the first measurement's delivery the plan starts [s]
START_LEAD_S = 0.3


#: a measurement delivered later than the camera's latency plus this [s] is reported late
LATE_S = 0.1


#: at most this many frames in one datagram (a UDP datagram holds ~64 kB; a frame is ~10 B)
MAX_FRAMES_PER_DATAGRAM = 4000


#: the time allowed for a command to reach the fish [s]: the re-plan starts its frames this
#: much later than in simulation (control.LEAD_S) and keeps its compute budget (LEAD_S less
#: 20 ms), so that a command sent at the budget's end still arrives before its t0
NETWORK_S = 0.1


#: the log's files are synced to disk at least this often [s]
SYNC_S = 1.0


#: one line per kind of bad datagram at most this often [s] (the rest are counted)
MESSAGE_EVERY_S = 1.0


#: events.txt keeps the first this many lines of each kind, then one per MESSAGE_EVERY_S (the
#: rest are counted in live.json): a flood of bad datagrams cannot fill the disk
EVENT_LINES_PER_KIND = 50


#: the longest camera datagram parsed [bytes]: a measurement is about 80 B; a longer one is
#: refused unparsed
MAX_CAMERA_DATAGRAM = 1024


#: a measurement may be stamped at most this far ahead of the tank's clock [s], and that clock
#: (set by the first measurement, refined by the fastest deliveries after it) may move at most
#: this far in all: a stamp a second or more off is a wrong clock, not a faster delivery
CLOCK_SKEW_S = 0.5


#: at most this many datagrams are read between two looks at the run's end and the camera's
#: silence, so that a flood cannot keep the run from ending on time
DRAIN_MAX = 64


def parse_address(text: str, key: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); ProblemError naming ``key`` otherwise."""
    host, sep, port = str(text).rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not sep or not host or not 0 < p < 65536:
        raise ProblemError(None, key, f"must be HOST:PORT with a port 1 ... 65535 (e.g. "
                           f"127.0.0.1:9870), got {text!r}")
    return host, p


def resolve_address(text: str, key: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (IPv4 address, port), the host name looked up now, before any work;
    ProblemError naming ``key`` otherwise."""
    host, port = parse_address(text, key)
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as exc:
        raise ProblemError(None, key, f"cannot resolve host {host!r} of {text!r} "
                           f"({getattr(exc, 'strerror', None) or exc}): give an IPv4 address "
                           "or a name this machine resolves") from None
    return infos[0][4][0], port


def parse_sender(text: str, key: str = "--camera-from") -> tuple[str, int | None]:
    """``HOST`` or ``HOST:PORT`` -> (IPv4 address, port or None: any port of that host);
    ProblemError naming ``key`` otherwise."""
    host, sep, port = str(text).rpartition(":")
    if sep:
        return resolve_address(text, key)
    return resolve_address(f"{text}:1", key)[0], None


def _json_object(data: bytes, limit: int | None = None) -> dict:
    """A datagram -> its JSON object; ValueError saying what is wrong (never another
    exception: a nesting too deep for the parser is "not a JSON object" too)."""
    if limit is not None and len(data) > limit:
        raise ValueError(f"{len(data)} bytes, longer than the {limit} B a message takes")
    try:
        d = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise ValueError("not a JSON object") from None
    if not isinstance(d, dict):
        raise ValueError("not a JSON object")
    return d


def _finite(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def parse_measurement(data: bytes) -> tuple[float, float, float, float]:
    """A camera datagram -> (t, X, Y, psi); ValueError saying what is wrong."""
    d = _json_object(data, MAX_CAMERA_DATAGRAM)
    out = []
    for k in ("t", "X", "Y", "psi"):
        v = d.get(k)
        if not _finite(v):
            raise ValueError(f"{k!r} must be a finite number, got {v!r}")
        out.append(float(v))
    return tuple(out)


class LiveLog:
    """The live run's folder, written as the run goes: camera.csv, commands.csv,
    replans.csv, events.txt (the lines said), live.json (rewritten each second and at the
    end); servo_executed.csv and live.png at the end.  Each line is flushed; the files are
    synced every :data:`SYNC_S`."""

    @staticmethod
    def check(folder: Path) -> None:
        """ProblemError unless ``folder`` is new or empty and its parent can be written."""
        folder = Path(folder)
        if folder.is_symlink() or folder.exists() and (not folder.is_dir() or
                                                        any(folder.iterdir())):
            raise ProblemError(folder, "--out", "exists and is not an empty folder: a live "
                               "run's log is never written over; give a new folder")
        parent = folder.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ProblemError(folder, "--out", f"cannot write into {parent}: "
                               f"{exc.strerror or exc}") from None
        if not os.access(parent, os.W_OK):
            raise ProblemError(folder, "--out", f"cannot write into {parent}")

    def __init__(self, folder: Path):
        folder = Path(folder)
        self.check(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.dir = folder
        from fishocp._version import __version__
        from fishocp.io.folders import MARKER

        (folder / MARKER).write_text(json.dumps({"fishocp_version": __version__, "files": [
            "camera.csv", "commands.csv", "replans.csv", "events.txt", "live.json",
            "servo_executed.csv", "live.png"]}, indent=1) + "\n", encoding="utf-8")
        self.files = {}
        for name, header in (("camera", "t,X,Y,psi,received_s,t_tank"),
                             ("commands", "seq,sent_s,t0,rate_hz,frames,theta_deg"),
                             ("replans", "t,t0,compute_s,status,missed,predicted_deviation_m,"
                                         "X,Y,psi,v_cx,v_cy,omega_z"),
                             ("events", None)):
            f = open(folder / (f"{name}.csv" if header else f"{name}.txt"), "w",
                     encoding="utf-8", buffering=1)
            if header:
                f.write(header + "\n")
            self.files[name] = f
        self._synced = time.monotonic()

    def line(self, name: str, text: str) -> None:
        f = self.files[name]
        f.write(text + "\n")
        f.flush()
        if time.monotonic() - self._synced >= SYNC_S:
            self.sync()

    def sync(self) -> None:
        for f in self.files.values():
            f.flush()
            os.fsync(f.fileno())
        self._synced = time.monotonic()

    def write_json(self, name: str, data: dict) -> None:
        from fishocp.io.jsonio import to_jsonable

        tmp = self.dir / f".{name}.tmp"
        tmp.write_text(json.dumps(to_jsonable(data), indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, self.dir / name)

    def close(self) -> None:
        self.sync()
        for f in self.files.values():
            f.close()


@dataclass
class LiveResult:
    """How a live run ended: ``reason`` ("end of plan", "duration", "camera silent",
    "interrupted (SIGINT)", ...), the exit code and live.json's summary."""

    reason: str
    exit_code: int
    summary: dict = field(default_factory=dict)


def run_live(result, *, camera: str, servo: str, out, replan_hz: float | None = None,
             duration_s: float | None = None, latency_s: float | None = None,
             silence_s: float = SILENCE_S, camera_from: str | None = None,
             say=None, note: str | None = None) -> LiveResult:
    """The live loop (module docstring).

    Parameters
    ----------
    result : SolveResult or path-like
        The plan (:func:`fishocp.load_result` for a folder).
    camera, servo : str
        ``HOST:PORT`` fishocp listens on for the camera; ``HOST:PORT`` of the fish.
    out : path-like
        The log folder (new or empty).
    replan_hz : float, optional
        Re-plans per second [Hz] (default :data:`fishocp.model.parts.REPLAN_HZ`).
    duration_s : float, optional
        End after this long from the plan's start [s] (default the plan's length).
    latency_s : float, optional
        The camera's latency, exposure to delivery [s] (default the camera default).
    silence_s : float
        End when no measurement came for this long [s].
    camera_from : str, optional
        ``HOST`` or ``HOST:PORT``: the only sender whose datagrams are the camera's (default
        the sender of the first well-formed measurement).  Datagrams from any other sender
        are refused and counted (``foreign``).
    say : callable, optional
        Where the run's lines go (default stderr).
    note : str, optional
        A line said after the first ("waiting for the camera ..."): which plan runs.

    Returns
    -------
    LiveResult
    """
    from fishocp.runtime import interrupt
    from fishocp._version import __version__
    from fishocp.control.controller import Controller
    from fishocp.control.camera import Camera
    from fishocp.runtime.interrupt import Interrupted

    say = say or (lambda text: print(f"fishocp live: {text}", file=sys.stderr, flush=True))
    cam_addr = resolve_address(camera, "--camera")
    servo_addr = resolve_address(servo, "--servo")
    sender = None if camera_from is None else parse_sender(camera_from)
    for key, v in (("--duration-s", duration_s), ("--silence-s", silence_s),
                   ("--latency-s", latency_s)):
        if v is not None and not (math.isfinite(v) and v > 0 or key == "--latency-s" and
                                  math.isfinite(v) and v >= 0):
            raise ProblemError(None, key, f"must be a number > 0, got {v:g}")
    from fishocp.control.closed_loop import REPLAN_HZ
    from fishocp.control.defaults import LEAD_S

    LiveLog.check(Path(out))
    cam = Camera() if latency_s is None else Camera(latency_s=latency_s)
    ctrl = Controller(result, replan_hz=replan_hz or REPLAN_HZ, camera=cam,
                      lead_s=LEAD_S + NETWORK_S, budget_s=LEAD_S - 0.02)
    plan_s = ctrl.plan_s
    end_s = plan_s if duration_s is None else min(plan_s, duration_s)
    cal = (ctrl.problem.export or {}).get("calibration")
    from fishocp.model.servo import pulses_sent
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(cam_addr)
    except OSError as exc:
        rx.close()
        raise ProblemError(None, "--camera", f"cannot listen on {camera}: "
                           f"{exc.strerror or exc}") from None
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        log = LiveLog(Path(out))
    except BaseException:
        rx.close()
        tx.close()
        raise
    counts = {"measurements": 0, "used": 0, "malformed": 0, "duplicated": 0, "out_of_order": 0,
              "late": 0, "before_start": 0, "foreign": 0, "ahead": 0,
              "commands": 0, "datagrams": 0, "commands_late": 0, "send_errors": 0}
    last_said: dict = {}
    told: dict = {}
    state = {"offset": None, "offset0": None, "T0": None, "last_t": None, "last_rx": None,
             "first_t": None, "sender": sender}
    sent = []                                            # (seq, t0 tank, frames deg)
    seen = []                                            # (t plan, X, Y) of those used

    def tank_now() -> float:
        return time.monotonic() - state["offset"]

    def tell(kind: str, text: str) -> None:
        """``text`` into events.txt (the first :data:`EVENT_LINES_PER_KIND` of a kind, then
        with the lines said) and said at most once a :data:`MESSAGE_EVERY_S` per kind."""
        now = time.monotonic()
        told[kind] = told.get(kind, 0) + 1
        due = now - last_said.get(kind, -math.inf) >= MESSAGE_EVERY_S
        if told[kind] <= EVENT_LINES_PER_KIND or due:
            log.line("events", f"{now:.6f} {kind}: {text}")
        if due:
            last_said[kind] = now
            say(text)

    def sendto(data: bytes) -> bool:
        try:
            tx.sendto(data, servo_addr)
            return True
        except OSError as exc:
            counts["send_errors"] += 1
            tell("send_error", f"cannot send to the servo at {servo} "
                 f"({exc.strerror or exc}); the fish keeps the frames it has")
            return False

    def send(cmd) -> None:
        t0_tank = state["T0"] + cmd.t0
        th = np.asarray(cmd.theta_deg, float)
        for k in range(0, len(th), MAX_FRAMES_PER_DATAGRAM):
            chunk = th[k:k + MAX_FRAMES_PER_DATAGRAM]
            d = {"seq": cmd.seq, "t0": round(t0_tank + k / cmd.rate_hz, 9),
                 "rate_hz": cmd.rate_hz, "theta_deg": [round(float(v), 6) for v in chunk]}
            if cal is not None:
                d["pulse_us"] = [int(v) if float(v).is_integer() else float(v)
                                 for v in pulses_sent(cal, chunk)]
            if sendto(json.dumps(d).encode()):
                counts["datagrams"] += 1
        now = tank_now()
        counts["commands"] += 1
        if now > t0_tank:
            counts["commands_late"] += 1
        sent.append((cmd.seq, t0_tank, th))
        log.line("commands", f"{cmd.seq},{now:.6f},{t0_tank:.6f},{cmd.rate_hz:g},{len(th)},"
                 + ";".join(f"{v:.6g}" for v in th))

    def summary(reason: str | None) -> dict:
        st = ctrl.stats()
        return {"command": "live", "plan": ctrl.problem.name, "camera": camera,
                "servo": servo, "replan_hz": ctrl.replan_hz, "latency_s": cam.latency_s,
                "plan_s": plan_s, "end_s": end_s, "started": state["T0"] is not None,
                "plan_start_tank_s": state["T0"], "counts": dict(counts), **st,
                "end_reason": reason, "fishocp_version": __version__}

    reason, code = None, 0
    rx.setblocking(False)
    say(f"waiting for the camera on {camera}")
    if note:                                   # after the first line, which says it listens
        say(note)
    t_sum = time.monotonic()
    try:
        while True:
            now_mono = time.monotonic()
            if state["T0"] is not None:
                if tank_now() - state["T0"] >= end_s:
                    reason = "end of plan" if end_s >= plan_s else "duration"
                    break
                if now_mono - state["last_rx"] > silence_s:
                    reason, code = f"camera silent for {silence_s:g} s", EXIT_CAMERA_SILENT
                    tell("silent", f"the camera has been silent for {silence_s:g} s: "
                         "stopping the fish")
                    break
            if now_mono - t_sum >= SYNC_S:
                log.write_json("live.json", summary(None))
                t_sum = now_mono
            wait = 0.05 if state["T0"] is None else max(0.0, min(
                0.05, silence_s - (now_mono - state["last_rx"])))
            ready, _, _ = select.select([rx], [], [], wait)
            if not ready:
                continue
            for _ in range(DRAIN_MAX):
                try:
                    data, addr = rx.recvfrom(65536)
                except BlockingIOError:
                    break
                recv = time.monotonic()
                counts["measurements"] += 1
                known = state["sender"]
                if known is not None and (addr[0] != known[0] or
                                          known[1] is not None and addr[1] != known[1]):
                    counts["foreign"] += 1
                    tell("foreign", f"datagram from {addr[0]}:{addr[1]}, not the camera "
                         f"({known[0]}:{known[1] or '*'}); refused")
                    continue
                try:
                    t, X, Y, psi = parse_measurement(data)
                except ValueError as exc:
                    counts["malformed"] += 1
                    tell("malformed", f"malformed camera datagram ({exc}); ignored")
                    continue
                if known is None:
                    state["sender"] = (addr[0], addr[1])
                    say(f"the camera is {addr[0]}:{addr[1]}; datagrams from any other sender "
                        "are refused")
                delay = recv - t                  # the clock offset plus the delivery delay
                off = delay - cam.latency_s
                if state["offset"] is not None:
                    ahead = state["offset"] - off     # how far ahead of the tank's clock [s]
                    if off < state["offset0"] - CLOCK_SKEW_S:
                        counts["ahead"] += 1
                        tell("ahead", f"camera measurement stamped t = {t:.6g} s, {ahead:.3g} s "
                             f"ahead of the tank's clock (at most {CLOCK_SKEW_S:g} s): a wrong "
                             "clock; ignored")
                        continue
                    state["offset"] = min(state["offset"], off)
                else:
                    state["offset"] = state["offset0"] = off
                if state["last_t"] is not None and t == state["last_t"]:
                    counts["duplicated"] += 1
                    tell("duplicated", f"duplicated camera measurement at t = {t:.3f} s; "
                         "ignored")
                    continue
                if state["last_t"] is not None and t < state["last_t"]:
                    counts["out_of_order"] += 1
                    tell("out_of_order", f"camera measurement out of order (t = {t:.3f} s "
                         f"after {state['last_t']:.3f} s); ignored")
                    continue
                state["last_t"], state["last_rx"] = t, recv
                received = tank_now()
                if received - t > cam.latency_s + LATE_S:
                    counts["late"] += 1
                    tell("late", f"camera measurement late: delivered {received - t:.3f} s "
                         f"after it was taken (latency {cam.latency_s:g} s); used")
                if state["T0"] is None:
                    state["T0"] = received + START_LEAD_S
                    say(f"camera found: the plan starts at t = {state['T0']:.3f} s (the "
                        f"tank's clock); {plan_s:g} s, re-planning at {ctrl.replan_hz:g} Hz")
                    send(ctrl.initial_command())
                tp = t - state["T0"]
                if state["first_t"] is None:
                    state["first_t"] = tp
                log.line("camera", f"{tp:.6f},{X:.9g},{Y:.9g},{psi:.9g},"
                         f"{received - state['T0']:.6f},{t:.6f}")
                if tp < 0:
                    counts["before_start"] += 1
                    continue
                counts["used"] += 1
                seen.append((tp, X, Y))
                n_before = len(ctrl.log)
                cmd = ctrl.update(tp, X, Y, psi, now=tank_now() - state["T0"])
                interrupt.check()        # a signal a C library swallowed during the re-plan
                if cmd is not None:
                    send(cmd)
                for rec in ctrl.log[n_before:]:
                    s_ = rec["state"]
                    log.line("replans", f"{rec['t']:.6f},{rec['t0']:.6f},"
                             f"{rec['compute_s']:.6f},{rec['status']},"
                             f"{int(bool(rec.get('missed')))},"
                             f"{rec.get('predicted_deviation_m', float('nan')):.6g},"
                             + ",".join(f"{v:.9g}" for v in s_))
                    if rec.get("missed"):
                        tell("deadline", f"re-plan at t = {rec['t']:.2f} s missed its "
                             f"deadline ({rec['compute_s'] * 1e3:.0f} ms): the frames sent "
                             "keep running")
    except Interrupted as exc:
        reason, code = f"interrupted ({exc})", exc.exit_code
    finally:
        try:
            if not sendto(json.dumps({"stop": True, "theta_deg": 0.0}).encode()):
                say("the stop datagram could not be sent: stop the fish by hand")
        finally:
            rx.close()
            tx.close()
    s = summary(reason)
    s["camera_deviation"] = camera_deviation(ctrl.result, seen, end_s)
    log.write_json("live.json", s)
    _write_executed(log.dir, ctrl, sent, state["first_t"])
    log.close()
    if sent:
        try:
            _figure(log.dir, ctrl)
        except Exception as exc:                  # noqa: BLE001 - the log is what matters
            say(f"live.png not drawn ({exc})")
    dv = s["camera_deviation"]
    how = ("no measurement on the path to score" if dv["max_m"] is None else
           f"the camera saw the fish at most {dv['max_m'] * 1e3:.3g} mm from the path "
           f"({'within' if dv['within_tolerance'] else 'outside'} the "
           f"{dv['tolerance_m'] * 1e3:g} mm tolerance; its noise included)")
    say(f"{reason}: {counts['used']} measurements used, {st_text(s)}; {how} -> {log.dir}")
    return LiveResult(reason, code, s)


def camera_deviation(result, seen, end_s: float) -> dict:
    """How far from the path the camera saw the fish: the measurements ``seen`` [(t on the
    plan's clock [s], X, Y [m])] up to ``end_s``, scored as a plan is
    (:meth:`~fishocp.results.records.SolveResult.scored_desired`: after the run-up, a free
    timing from its curve).  The camera's noise is in it.  ``max_m`` None: none scored."""
    tol = result.problem.tolerance_m
    out = {"max_m": None, "rms_m": None, "at_s": None, "tolerance_m": tol,
           "within_tolerance": None, "measurements": 0}
    if not seen:
        return out
    t, X, Y = (np.array(c, float) for c in zip(*seen))
    keep = t <= end_s + 1e-9
    t, X, Y = t[keep], X[keep], Y[keep]
    Xd, Yd = result.scored_desired(t, X, Y)
    dev = np.hypot(X - Xd, Y - Yd)
    ok = np.isfinite(dev)
    if not ok.any():
        return out
    i = int(np.argmax(np.where(ok, dev, -np.inf)))
    out.update(max_m=float(dev[i]), rms_m=float(np.sqrt(np.mean(dev[ok] ** 2))),
               at_s=float(t[i]), within_tolerance=bool(dev[i] <= tol),
               measurements=int(ok.sum()))
    return out


def st_text(s: dict) -> str:
    c = s["counts"]
    return (f"{c['commands']} commands ({c['commands_late']} sent after their t0), "
            f"{s['replans']} re-plans (median {s['replan_time_s']['median'] * 1e3:.0f} ms), "
            f"{s['deadline_misses']} deadline misses; {c['malformed']} malformed, "
            f"{c['duplicated']} duplicated, {c['out_of_order']} out of order, {c['late']} late"
            + "".join(f", {c[k]} {name}" for k, name in (
                ("foreign", "from another sender"), ("ahead", "stamped ahead of the clock"),
                ("send_errors", "not sent to the servo")) if c.get(k)))


def _write_executed(folder: Path, ctrl, sent, first_t) -> None:
    """servo_executed.csv: the frames the fish holds after every command (the plan's clock:
    t = 0 at its first frame), servo.csv's format; from the first measurement on (``first_t``
    [s], before the plan's start: the tail at rest there), so that `fishocp identify` takes
    camera.csv with it."""
    from fishocp.io.csvio import write_csv

    if not sent:
        return
    n = max(0, math.ceil(-(first_t or 0.0) * ctrl.rate_hz - 1e-9))
    t = np.concatenate([-np.arange(n, 0, -1) / ctrl.rate_hz, ctrl.buffer.t])
    th = np.concatenate([np.zeros(n), np.degrees(ctrl.buffer.theta)])
    write_csv(folder / "servo_executed.csv", ["t", "theta_deg"], [t, th])


def _figure(folder: Path, ctrl) -> None:
    from fishocp.results import plots as pl
    from fishocp.results.study_figures import tolerance_band
    import matplotlib.pyplot as plt

    cols = np.genfromtxt(folder / "camera.csv", delimiter=",", names=True)
    cols = np.atleast_1d(cols)
    fig, ax = plt.subplots(figsize=(6.4, 5.2), constrained_layout=True)
    t = np.linspace(0.0, ctrl.plan_s, 2000)
    Xd, Yd = ctrl.result.desired(t)
    ax.plot(Xd, Yd, "k--", lw=1.2, label="desired path")
    tol = ctrl.problem.tolerance_m
    tolerance_band(ax, Xd, Yd, tol, color="0.85", zorder=0,
                   label=f"within {tol * 1e3:g} mm")
    ax.plot(cols["X"], cols["Y"], ".", ms=2, color="tab:blue", label="camera")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Live run of {ctrl.problem.name}")
    pl.save(fig, folder / "live.png")
