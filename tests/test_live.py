"""The live loop over UDP (fishocp live), against a simulated tank written here, independently
of fishocp's: its own frame store, scipy's not-a-knot spline through the frames it received,
scipy's DOP853 between camera exposures, its own camera with noise and a network delay.  Only
the model's equations (13)-(16) are shared.  Real-time tests assert what they can count (late
commands, datagrams logged, exit codes), with margins; timings are reported, not asserted."""
from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from tests.conftest import ROOT

PLAN = ROOT / "results" / "circle"


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Tank(threading.Thread):
    """A tank in real time: the true fish at the plan's pose, driven by the frames received,
    a 30 Hz camera with ``noise_m`` and ``delay_s`` of network latency each way (frames are
    applied ``delay_s`` after they arrive).  ``bad`` maps a camera tick to a datagram sent in
    its place (bytes) or beside it; ``silent_after_s`` stops the camera."""

    def __init__(self, camera_port, servo_port, *, fish=None, noise_m=1e-3, delay_s=0.05,
                 duration_s=40.0, bad=None, silent_after_s=None, seed=1):
        super().__init__(daemon=True)
        from fishocp.api import load_result
        from fishocp.model.fish import FishModel
        from fishocp.model.params import FishParams

        plan = load_result(PLAN)
        self.x = np.asarray(plan.initial_state, float)
        params = {**plan.problem.fish.as_dict(), **(fish or {})}
        self.f = FishModel(FishParams(**params)).f
        self.cam = ("127.0.0.1", camera_port)
        self.rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rx.bind(("127.0.0.1", servo_port))
        self.rx.settimeout(0.0)
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.noise, self.delay, self.duration = noise_m, delay_s, duration_s
        self.bad = bad or {}
        self.silent_after = silent_after_s
        self.rng = np.random.default_rng(seed)
        self.grid = None                  # [t0, rate, theta rad]
        self.spline = None
        self.inbox = []                   # (apply at, datagram)
        self.arrivals = []                # (arrival, t0) of each command datagram
        self.sent = 0
        self.sent_t = []                  # the camera's t of each measurement sent
        self.truth = []
        self.stop_msg = None
        self.max_lag = 0.0                # how far behind real time the tank's loop fell [s],
                                          # from its first command on

    def theta(self, t):
        if self.spline is None:
            return 0.0, 0.0
        t0, rate, th = self.grid
        tau = min(max(t - t0, 0.0), (len(th) - 1) / rate)
        if t < t0:
            return 0.0, 0.0
        return float(self.spline(tau)), float(self.spline(tau, 2))

    def apply(self, d):
        from scipy.interpolate import CubicSpline

        if d.get("stop"):
            self.stop_msg = d
            return
        t0, rate, th = d["t0"], d["rate_hz"], np.radians(d["theta_deg"])
        if self.grid is None:
            self.grid = [t0, rate, np.array(th)]
        else:
            g0, r, old = self.grid
            k = int(round((t0 - g0) * r))
            need = k + len(th)
            if need > len(old):
                old = np.concatenate([old, np.full(need - len(old), old[-1])])
            old[k:need] = th
            self.grid = [g0, r, old]
        g0, r, old = self.grid
        self.spline = CubicSpline(np.arange(len(old)) / r, old, bc_type="not-a-knot")

    def run(self):
        from scipy.integrate import solve_ivp

        def rhs(t, x):
            th, thdd = self.theta(t)
            return np.array(self.f(x, th, thdd)).ravel()

        start = time.monotonic()
        k, outbox = 0, []
        while self.stop_msg is None and time.monotonic() - start < self.duration:
            now = time.monotonic() - start
            while True:
                try:
                    data, _ = self.rx.recvfrom(65536)
                except (BlockingIOError, socket.timeout):
                    break
                d = json.loads(data)
                if "t0" in d:
                    self.arrivals.append((now + self.delay, d["t0"]))
                self.inbox.append((now + self.delay, d))
            while self.inbox and self.inbox[0][0] <= now:
                self.apply(self.inbox.pop(0)[1])
            t_k = k / 30.0
            if now >= t_k:                # the exposure: the fish moved on to it
                if self.grid is not None:     # once the plan runs (not the start-up)
                    self.max_lag = max(self.max_lag, now - t_k)
                t_prev = max((k - 1) / 30.0, 0.0)
                if k > 0:
                    sol = solve_ivp(rhs, (t_prev, t_k), self.x, method="DOP853", rtol=1e-8,
                                    atol=1e-10, max_step=0.01)
                    self.x = sol.y[:, -1]
                self.truth.append((t_k, *self.x[:3]))
                if self.silent_after is None or t_k < self.silent_after:
                    z = {"t": t_k, "X": self.x[0] + self.rng.normal(0, self.noise),
                         "Y": self.x[1] + self.rng.normal(0, self.noise),
                         "psi": self.x[2] + self.rng.normal(0, 10 * self.noise)}
                    extra = self.bad.get(k)
                    data = json.dumps(z).encode()
                    outbox.append((t_k + self.delay, data))
                    if extra is not None:       # b"DUP": the same datagram twice
                        outbox.append((t_k + self.delay, data if extra == b"DUP" else extra))
                k += 1
            while outbox and outbox[0][0] <= time.monotonic() - start:
                data = outbox.pop(0)[1]
                self.tx.sendto(data, self.cam)
                self.sent += 1
                try:
                    self.sent_t.append(json.loads(data)["t"])
                except (ValueError, KeyError, TypeError, RecursionError):
                    pass
            time.sleep(0.002)
        self.rx.close()
        self.tx.close()


def live(camera_port, servo_port, out, *args):
    return subprocess.Popen([sys.executable, "-m", "fishocp", "live", str(PLAN), "--camera",
                             f"127.0.0.1:{camera_port}", "--servo", f"127.0.0.1:{servo_port}",
                             "--latency-s", "0.05", "--out", str(out), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def ports():
    return free_port(), free_port()


def started(proc) -> str:
    """Block until `fishocp live` says it listens (its first line), and return that line."""
    line = proc.stderr.readline()
    assert "waiting for the camera" in line, line + proc.stderr.read()
    return line


def finish(proc, head: str, timeout: float = 120):
    out, err = proc.communicate(timeout=timeout)
    return out, head + err


def wait_rows(path, n: int, timeout: float = 60.0) -> None:
    """Until the log file ``path`` holds ``n`` data rows."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.is_file() and len(path.read_text().splitlines()) > n:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {n} rows")


@pytest.mark.slow
def test_the_circle_live_on_the_papers_fish(tmp_path):
    """The whole circle plan in real time on C_D 2.074, 30 Hz, 1 mm, 50 ms each way."""
    from fishocp.api import load_result

    cp, sp_ = ports()
    proc = live(cp, sp_, tmp_path / "run")
    head = started(proc)
    tank = Tank(cp, sp_, fish={"C_D": 2.074})
    tank.start()
    out, err = finish(proc, head)
    tank.join(timeout=10)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    s = json.loads((tmp_path / "run" / "live.json").read_text())
    assert s["end_reason"] == "end of plan"
    assert tank.stop_msg == {"stop": True, "theta_deg": 0.0}
    # every datagram the camera sent while fishocp ran is in camera.csv (the tank sends on
    # until the stop datagram reaches it, 50 ms later: those few are not)
    cam = np.genfromtxt(tmp_path / "run" / "camera.csv", delimiter=",", names=True)
    assert len(cam) == s["counts"]["measurements"], (len(cam), s["counts"])
    # camera.csv writes the camera's t to 1e-6 s: matched within 1e-6 s, not bit for bit
    before_end = np.array([t for t in tank.sent_t if t <= cam["t_tank"][-1] + 1e-6])
    assert len(before_end) == len(cam), (cam["t_tank"][-3:], before_end[-3:])
    assert np.max(np.abs(cam["t_tank"] - before_end)) <= 1e-6
    assert len(tank.sent_t) - len(before_end) <= 5
    # at most 5 % of the commands arrive after their t0
    late = sum(a > t0 for a, t0 in tank.arrivals)
    assert late <= 0.05 * len(tank.arrivals)
    # ~46 commands at 2 Hz over 23 s; a re-plan that misses its deadline or cannot keep the
    # limits sends none (counted), so a margin for a loaded machine
    assert len(tank.arrivals) >= 0.6 * s["replans"] >= 0.6 * 40
    # the true fish stays within the tolerance of the desired path from the run-up's end on
    plan = load_result(PLAN)
    tr = np.array(tank.truth)
    tp = tr[:, 0] - s["plan_start_tank_s"]
    m = (tp >= plan.runup_s) & (tp <= plan.plan_s)
    Xd, Yd = plan.desired(tp[m])
    dev = np.hypot(tr[m, 1] - Xd, tr[m, 2] - Yd)
    print(f"live circle: {dev.max() * 1e3:.2f} mm, re-plans median "
          f"{s['replan_time_s']['median'] * 1e3:.0f} ms, p95 "
          f"{s['replan_time_s']['p95'] * 1e3:.0f} ms, {s['deadline_misses']} misses, "
          f"{late} late commands, the tank {tank.max_lag * 1e3:.0f} ms behind at worst")
    # within the tolerance while the loop keeps real time: the tank (this test's Python
    # thread) within a camera frame of it and no command late; a loaded machine puts the
    # tank itself behind (its exposures and the frames it applies late), and the bar is
    # then twice the tolerance
    kept = tank.max_lag <= 1 / 30.0 and late == 0
    assert dev.max() <= plan.problem.tolerance_m * (1 if kept else 2)
    # deadline misses are counted, and few while the machine keeps up (0 on a quiet one); a
    # machine loaded enough to put the tank seconds behind misses more (16 of 43 seen beside
    # two solves, the tank 9.7 s behind), and the loop still holds twice the tolerance
    assert s["deadline_misses"] <= (0.2 if kept else 0.5) * s["replans"]


def test_bad_datagrams_each_get_a_line_and_no_crash(tmp_path):
    cp, sp_ = ports()
    proc = live(cp, sp_, tmp_path / "run", "--duration-s", "4")
    head = started(proc)
    # early in the run (the camera starts 0.3 s before the plan, which runs 4 s)
    bad = {20: b"not json", 40: b'{"t": 1.0, "X": "a", "Y": 0, "psi": 0}',
           50: json.dumps({"t": 50 / 30.0 - 1.0, "X": 0.0, "Y": 0.0, "psi": 0.0}).encode()}
    bad[60] = b"DUP"                      # the same measurement twice
    tank = Tank(cp, sp_, bad=bad)
    tank.start()
    out, err = finish(proc, head)
    tank.join(timeout=10)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert err.count("malformed camera datagram") == 1    # two malformed: one line a second
    assert err.count("out of order (t =") == 1
    assert err.count("duplicated camera measurement") == 1
    s = json.loads((tmp_path / "run" / "live.json").read_text())
    assert s["counts"]["malformed"] == 2 and s["counts"]["out_of_order"] == 1
    assert s["counts"]["duplicated"] == 1
    assert tank.stop_msg is not None


def test_silent_camera_ends_the_run_with_a_stop(tmp_path):
    cp, sp_ = ports()
    proc = live(cp, sp_, tmp_path / "run")
    head = started(proc)
    tank = Tank(cp, sp_, silent_after_s=2.5)
    tank.start()
    out, err = finish(proc, head)
    tank.join(timeout=10)
    assert proc.returncode == 5, err
    assert err.count("has been silent") == 1 and "Traceback" not in err
    assert tank.stop_msg is not None
    s = json.loads((tmp_path / "run" / "live.json").read_text())
    assert s["end_reason"].startswith("camera silent")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_sends_the_stop_and_keeps_the_log(tmp_path, sig, code):
    cp, sp_ = ports()
    proc = live(cp, sp_, tmp_path / "run")
    head = started(proc)
    tank = Tank(cp, sp_)
    tank.start()
    wait_rows(tmp_path / "run" / "camera.csv", 60)          # 2 s of the run logged
    proc.send_signal(sig)
    out, err = finish(proc, head, timeout=30)
    tank.join(timeout=10)
    assert proc.returncode == code, err
    assert "Traceback" not in err
    assert tank.stop_msg is not None
    cam = np.genfromtxt(tmp_path / "run" / "camera.csv", delimiter=",", names=True)
    assert len(cam) >= 60                 # ~3 s at 30 Hz were logged
    s = json.loads((tmp_path / "run" / "live.json").read_text())
    assert s["end_reason"].startswith("interrupted")


def test_sigkill_keeps_the_log_up_to_the_last_second(tmp_path):
    cp, sp_ = ports()
    proc = live(cp, sp_, tmp_path / "run")
    started(proc)
    tank = Tank(cp, sp_)
    tank.start()
    wait_rows(tmp_path / "run" / "camera.csv", 90)
    time.sleep(1.0)
    sent = tank.sent
    proc.kill()
    proc.communicate(timeout=30)
    cam = np.genfromtxt(tmp_path / "run" / "camera.csv", delimiter=",", names=True)
    # every row is whole, and the rows reach to within a second of the kill
    assert len(cam) >= sent - 30
    cmds = (tmp_path / "run" / "commands.csv").read_text().splitlines()
    assert len(cmds) >= 2 and all(len(c.split(",")) >= 6 for c in cmds[1:])
    json.loads((tmp_path / "run" / "live.json").read_text())      # rewritten atomically


@pytest.mark.parametrize("args, key", [
    (["--camera", "nohost", "--servo", "127.0.0.1:9"], "--camera"),
    (["--camera", "127.0.0.1:9", "--servo", "127.0.0.1:0"], "--servo"),
    # a name that cannot resolve (RFC 6761's .invalid): refused before listening, not at the
    # first camera datagram
    (["--camera", "127.0.0.1:9", "--servo", "nosuch-host.invalid:9000"], "--servo"),
    (["--camera", "127.0.0.1:9", "--servo", "127.0.0.1:10", "--camera-from",
      "nosuch-host.invalid"], "--camera-from"),
    (["--camera", "127.0.0.1:9", "--servo", "127.0.0.1:10", "--replan-hz", "0"],
     "--replan-hz"),
])
def test_bad_addresses_are_refused(run_cli, tmp_path, args, key):
    code, out, err = run_cli("live", PLAN, *args, "--out", tmp_path / "run")
    assert code == 2 and key in err and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_a_used_folder_is_refused(run_cli, tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "mine.txt").write_text("mine")
    code, _, err = run_cli("live", PLAN, "--camera", f"127.0.0.1:{free_port()}", "--servo",
                           "127.0.0.1:9", "--out", tmp_path / "run")
    assert code == 2 and "--out" in err
    assert (tmp_path / "run" / "mine.txt").read_text() == "mine"


def test_a_rehearsal_with_fishocp_tank_sim(tmp_path):
    """`fishocp tank-sim` and `fishocp live` on 127.0.0.1 for 4 s of the plan: both end by
    themselves (live after --duration-s, the tank on the stop datagram), the tank's truth is
    written, and every command live sent reached the tank."""
    cp, sp_ = ports()
    tank = subprocess.Popen([sys.executable, "-m", "fishocp", "tank-sim", str(PLAN), "--camera",
                             f"127.0.0.1:{cp}", "--servo", f"127.0.0.1:{sp_}", "--fish",
                             "fish.C_D=2.074", "--latency-s", "0.05", "--duration-s", "60",
                             "--out", str(tmp_path / "tank")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc = live(cp, sp_, tmp_path / "run", "--duration-s", "4")
    head = started(proc)
    out, err = finish(proc, head, timeout=90)
    t_out, t_err = tank.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert tank.returncode == 0, t_err
    assert "stopped by fishocp" in t_err and "Traceback" not in t_err + err
    s = json.loads((tmp_path / "run" / "live.json").read_text())
    assert f"{s['counts']['datagrams']} datagrams of frames" in t_err
    truth = np.genfromtxt(tmp_path / "tank" / "truth.csv", delimiter=",", names=True)
    assert len(truth) >= 30 * 4
    # the fish was put at the plan's pose, at rest, and has moved since
    x0 = json.loads((PLAN / "summary.json").read_text())["initial_state"]
    assert truth["X"][0] == pytest.approx(x0[0]) and truth["Y"][0] == pytest.approx(x0[1])
    assert np.hypot(truth["X"][-1] - x0[0], truth["Y"][-1] - x0[1]) > 0.01
    # how the fish did: live scores what its camera saw, tank-sim the truth, each checked
    # here from the logged files (camera.csv's t to 1e-6 s moves a point 2e-8 m at 0.02 m/s)
    from fishocp.api import load_result

    plan = load_result(PLAN)
    cam = np.genfromtxt(tmp_path / "run" / "camera.csv", delimiter=",", names=True)
    m = (cam["t"] >= 0) & (cam["t"] <= s["end_s"])
    Xd, Yd = plan.desired(cam["t"][m])
    dev = np.hypot(cam["X"][m] - Xd, cam["Y"][m] - Yd)
    dv = s["camera_deviation"]
    assert dv["measurements"] == np.isfinite(dev).sum() > 0
    assert dv["max_m"] == pytest.approx(np.nanmax(dev), abs=1e-6)
    assert f"the camera saw the fish at most {dv['max_m'] * 1e3:.3g} mm" in err
    Xt, Yt = plan.desired(truth["t"] - s["plan_start_tank_s"])
    true_dev = np.nanmax(np.hypot(truth["X"] - Xt, truth["Y"] - Yt))
    said = float(re.search(r"the true fish was at most ([0-9.e+-]+) mm", t_err).group(1))
    assert said == pytest.approx(true_dev * 1e3, rel=5e-3)


def test_stray_datagrams_are_refused_and_counted_and_the_run_ends_on_time(tmp_path):
    """The adversarial datagrams that once hung or crashed the loop, each refused and counted,
    the run ending at its duration with the stop sent: a measurement stamped 1e6 s ahead of
    the tank's clock (once stepped the estimator 3e7 times), one 30 s ahead (once ended the
    run at once), 60000 '[' (once a RecursionError), a datagram longer than a measurement
    takes, and measurements from another sender (once taken as the camera's)."""
    cp, sp_ = ports()
    proc = live(cp, sp_, tmp_path / "run", "--duration-s", "3")
    head = started(proc)

    def measurement(t, dx=0.0):
        return json.dumps({"t": t, "X": dx, "Y": 0.0, "psi": 0.0}).encode()

    bad = {20: measurement(1e6), 30: measurement(30 / 30.0 + 30.0), 40: b"[" * 60000,
           50: b" " * 2000 + measurement(50 / 30.0)}
    tank = Tank(cp, sp_, bad=bad)
    tank.start()
    # another sender, after the camera was found: plausible stamps, the fish 1 m away
    wait_rows(tmp_path / "run" / "camera.csv", 5)
    def plausible():                      # the stamps of the tank's own camera (its run: ~4 s)
        return [t for t in tank.sent_t if t < 20.0]

    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for _ in range(10):
        stranger.sendto(measurement(plausible()[-1], 1.0), ("127.0.0.1", cp))
        time.sleep(0.05)
    stranger.close()
    out, err = finish(proc, head)
    tank.join(timeout=10)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    s = json.loads((tmp_path / "run" / "live.json").read_text())
    c = s["counts"]
    assert s["end_reason"] == "duration"
    # the 60 kB datagram of '[' may be dropped by the kernel before the loop reads it (a full
    # receive buffer on a loaded machine: seen once, in a fresh clone's CI run); each that
    # arrives is counted, and none crashes the run (above) or is used (below)
    assert c["ahead"] == 2 and 1 <= c["malformed"] <= 2 and c["foreign"] == 10, c
    assert tank.stop_msg == {"stop": True, "theta_deg": 0.0}
    # none of them reached the log of what was used, nor moved the tank's clock: every
    # measurement logged is the camera's, its stamp within the clock's bounded skew
    cam = np.genfromtxt(tmp_path / "run" / "camera.csv", delimiter=",", names=True)
    assert np.all(np.abs(cam["X"]) < 0.5)
    assert np.all(cam["t_tank"] <= max(plausible()) + 1e-6)
    assert "stamped ahead of the clock" in err and "from another sender" in err


def test_a_camera_from_another_host_is_never_taken(tmp_path):
    """--camera-from pins the camera's sender: the tank's datagrams, from 127.0.0.1, are all
    refused when 127.0.0.2 is the camera, so the run never starts and ends on SIGINT."""
    cp, sp_ = ports()
    proc = live(cp, sp_, tmp_path / "run", "--camera-from", "127.0.0.2")
    head = started(proc)
    tank = Tank(cp, sp_, duration_s=3.0)
    tank.start()
    tank.join(timeout=20)
    proc.send_signal(signal.SIGINT)
    out, err = finish(proc, head, timeout=30)
    assert proc.returncode == 130, err
    s = json.loads((tmp_path / "run" / "live.json").read_text())
    assert not s["started"] and s["counts"]["used"] == 0
    assert s["counts"]["foreign"] == s["counts"]["measurements"] >= 30
    # events.txt is bounded: at most EVENT_LINES_PER_KIND lines of a kind, then one a second
    from fishocp.control.live import EVENT_LINES_PER_KIND

    lines = (tmp_path / "run" / "events.txt").read_text().splitlines()
    assert sum(" foreign: " in ln for ln in lines) <= EVENT_LINES_PER_KIND + 10


@pytest.mark.parametrize("datagram, why", [
    (b"[1]", "not a JSON object"), (b'"stop"', "not a JSON object"),
    (b"[" * 60000, "not a JSON object"),
    (b'{"seq": 1, "t0": 0.5, "rate_hz": 50, "theta_deg": []}', "'theta_deg'"),
    (b'{"seq": 1, "t0": 0.5, "rate_hz": 0, "theta_deg": [1.0]}', "'rate_hz'"),
    (b'{"seq": 1, "t0": 0.5, "rate_hz": 50, "theta_deg": [1.0, NaN]}', "'theta_deg'"),
    (b'{"seq": 1, "t0": NaN, "rate_hz": 50, "theta_deg": [1.0]}', "'t0'"),
    (b'{"seq": 1, "t0": 0.5, "rate_hz": 25, "theta_deg": [1.0]}', "held are at 50 Hz"),
    (b'{"seq": 1, "t0": 1e12, "rate_hz": 50, "theta_deg": [1.0]}', "from the first frame"),
    (b'{"seq": true, "t0": 0.5, "rate_hz": 50, "theta_deg": [1.0]}', "'seq'"),
])
def test_tank_sim_refuses_a_malformed_servo_datagram(datagram, why):
    """A datagram tank-sim cannot execute raises ValueError naming what is wrong, and leaves
    the frames it holds as they were (once: an AttributeError or a ZeroDivisionError that
    killed the tank)."""
    from fishocp.control.tanksim import TankSim

    sim = TankSim(PLAN, camera="127.0.0.1:9", servo="127.0.0.1:9")
    sim._apply(json.dumps({"seq": 0, "t0": 0.0, "rate_hz": 50,
                           "theta_deg": [0.0, 1.0, 2.0]}).encode(), 0.0)
    before = sim.buffer.theta.copy()
    with pytest.raises(ValueError, match=re.escape(why)):
        sim._apply(datagram, 0.1)
    assert np.array_equal(sim.buffer.theta, before) and len(sim.received) == 1
    th, _ = sim._theta(np.array([0.02]))
    assert np.isfinite(th).all()


def test_tank_sim_keeps_running_through_malformed_servo_datagrams(tmp_path):
    """Bad datagrams to a running tank-sim are counted and said once a second; it runs on,
    and ends on the stop datagram with exit 0."""
    cp, sp_ = ports()
    tank = subprocess.Popen([sys.executable, "-m", "fishocp", "tank-sim", str(PLAN), "--camera",
                             f"127.0.0.1:{cp}", "--servo", f"127.0.0.1:{sp_}", "--duration-s",
                             "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cam = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cam.bind(("127.0.0.1", cp))
    cam.settimeout(30)
    cam.recvfrom(65536)                   # the tank runs: its camera sends
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bad = [b"[1]", b'"stop"', b'{"t0": 0, "rate_hz": 50, "theta_deg": []}',
           b'{"t0": 0, "rate_hz": 0, "theta_deg": [1]}',
           b'{"t0": 0, "rate_hz": 50, "theta_deg": [NaN]}', b"[" * 60000]
    for d in bad:
        tx.sendto(d, ("127.0.0.1", sp_))
    time.sleep(0.5)
    tx.sendto(json.dumps({"stop": True, "theta_deg": 0.0}).encode(), ("127.0.0.1", sp_))
    out, err = tank.communicate(timeout=30)
    tx.close()
    cam.close()
    assert tank.returncode == 0, err
    assert "Traceback" not in err and "stopped by fishocp" in err
    assert f"0 datagrams of frames, {len(bad)} refused" in err
    assert err.count("servo datagram refused") == 1          # said once a second


def test_a_closed_loop_whose_true_fish_diverges_ends_with_one_line(run_cli, tmp_path):
    """fish.C_D = 1e5: RK4 at 2 ms cannot carry that fish (once a TypeError traceback while
    writing the folder); one line, exit 3, nothing written."""
    code, out, err = run_cli("closed-loop", PLAN, "--fish", "fish.C_D=1e5", "--out",
                             tmp_path / "cl")
    assert code == 3, err
    assert err.strip().splitlines()[-1].startswith("fishocp: circle: closed loop not scored")
    assert "fish.C_D = 100000" in err and "Traceback" not in err
    assert not (tmp_path / "cl").exists()
