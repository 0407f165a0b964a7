"""``fishocp tank-sim``: a simulated tank that speaks the live protocol
(:mod:`fishocp.control.live`) in real time — a true fish, a camera and the servo model — for a
rehearsal before the tank.  It takes the servo datagrams it can execute
(:func:`parse_command`) and refuses and counts the others."""
from __future__ import annotations

import json
import math
import socket
import sys
import time

import numpy as np

from fishocp.control.live import (DRAIN_MAX, MAX_FRAMES_PER_DATAGRAM, MESSAGE_EVERY_S, _finite,
                                  _json_object, resolve_address)
from fishocp.errors import ProblemError

#: the servo's frame rates tank-sim takes [Hz]
MAX_SERVO_RATE_HZ = 10_000.0
#: tank-sim takes frames at most this far after its first frame [s]
MAX_FRAMES_AHEAD_S = 3600.0


def _short(v) -> str:
    """``repr(v)``, cut to 40 characters (a bad value in a message, not the datagram)."""
    r = repr(v)
    return r if len(r) <= 40 else r[:37] + "..."


def parse_command(data: bytes) -> dict:
    """A servo datagram (the module docstring's protocol) -> ``{"stop": True}`` or ``{"seq",
    "t0" [s], "rate_hz" [Hz], "theta_deg" (array) [deg]}``; ValueError saying what is wrong:
    not a JSON object, a t0 that is not a finite number, a rate outside (0,
    :data:`MAX_SERVO_RATE_HZ`], frames that are not 1 ... :data:`MAX_FRAMES_PER_DATAGRAM`
    finite numbers, a seq that is not a whole number."""
    d = _json_object(data)
    if d.get("stop") is True:
        return {"stop": True}
    t0, rate, th, seq = d.get("t0"), d.get("rate_hz"), d.get("theta_deg"), d.get("seq", 0)
    if not _finite(t0):
        raise ValueError(f"'t0' must be a finite number, got {_short(t0)}")
    if not (_finite(rate) and 0 < rate <= MAX_SERVO_RATE_HZ):
        raise ValueError(f"'rate_hz' must be a number in (0, {MAX_SERVO_RATE_HZ:g}], got "
                         f"{_short(rate)}")
    if not (isinstance(th, list) and 0 < len(th) <= MAX_FRAMES_PER_DATAGRAM and
            all(_finite(v) for v in th)):
        raise ValueError(f"'theta_deg' must be a list of 1 ... {MAX_FRAMES_PER_DATAGRAM} finite "
                         f"numbers, got {_short(th)}")
    if isinstance(seq, bool) or not isinstance(seq, int):
        raise ValueError(f"'seq' must be a whole number, got {_short(seq)}")
    return {"seq": seq, "t0": float(t0), "rate_hz": float(rate),
            "theta_deg": np.asarray(th, float)}


# ============================================================================ the tank
class TankSim:
    """A simulated tank that speaks the live protocol in real time: the true fish (the
    plan's fish with ``fish`` changed) put at the plan's pose, driven by the servo model
    through the frames it receives on ``servo`` (HOST:PORT it listens on), seen by a camera
    whose measurements it sends to ``camera`` (HOST:PORT) with the camera's latency.  The
    tank's clock starts with it."""

    def __init__(self, result, *, camera: str, servo: str, fish=None, cam=None,
                 duration_s: float = 600.0, say=None):
        from fishocp.api import load_result
        from fishocp.control.camera import Camera
        from fishocp.control.plant import Tank

        if not hasattr(result, "sample"):
            result = load_result(result)
        self.result = result
        self.cam_addr = resolve_address(camera, "--camera")
        self.servo_addr = resolve_address(servo, "--servo")
        self.cam = cam or Camera()
        # the one simulated tank (fishocp.control.plant), the closed loop's
        self.tank = Tank(result.problem.fish, fish, result.initial_state, self.cam)
        self.fish = self.tank.fish
        self.duration_s = float(duration_s)
        self.buffer = None                   # the frames the servo holds, from grid0 on
        self.grid0 = None                    # the tank's time of its first frame [s]
        self.truth = []
        self.received = []                   # (arrival, t0, n)
        self.stopped = False
        self.malformed = 0                   # servo datagrams refused (parse_command)
        self.diverged_s = None               # when the true fish's state stopped being finite
        self.say = say or (lambda text: print(f"fishocp tank-sim: {text}", file=sys.stderr,
                                              flush=True))
        self._said = -math.inf

    def _tell(self, text: str) -> None:
        """``text`` said at most once a :data:`MESSAGE_EVERY_S` (the rest are counted)."""
        now = time.monotonic()
        if now - self._said >= MESSAGE_EVERY_S:
            self._said = now
            self.say(text)

    def _apply(self, data: bytes, now: float) -> None:
        """A datagram from fishocp (:func:`parse_command`): the stop, or frames into the
        servo's buffer (the controller's :class:`~fishocp.control.camera.FrameBuffer`, on a
        grid from the first t0).  ValueError, the buffer untouched, for a datagram that is
        malformed, changes the frame rate, or starts before the first frame or more than
        :data:`MAX_FRAMES_AHEAD_S` after it."""
        from fishocp.control.camera import Command, FrameBuffer

        d = parse_command(data)
        if d.get("stop"):
            self.stopped = True
            return
        t0, rate, th = d["t0"], d["rate_hz"], d["theta_deg"]
        if self.buffer is not None:
            if rate != self.buffer.rate:
                raise ValueError(f"'rate_hz' {rate:g} Hz, but the frames held are at "
                                 f"{self.buffer.rate:g} Hz")
            if not -1e-9 <= t0 - self.grid0 <= MAX_FRAMES_AHEAD_S:
                raise ValueError(f"'t0' {t0:.6g} s is {t0 - self.grid0:+.6g} s from the first "
                                 f"frame (allowed 0 ... {MAX_FRAMES_AHEAD_S:g} s)")
        self.received.append((now, t0, len(th)))
        if self.buffer is None:           # before the first frames the fish is at rest
            self.grid0, self.buffer = t0, FrameBuffer(np.radians(th), rate)
        else:
            self.buffer.apply(Command(d["seq"], t0 - self.grid0, rate, th))

    @property
    def servo(self):
        """The tail the servo executes, as the tank's fish takes it (``theta``,
        ``theta_ddot`` at tank times; :meth:`_theta`)."""
        sim = self

        class _Servo:
            def theta(self, t):
                return sim._theta(t)[0]

            def theta_ddot(self, t):
                return sim._theta(t)[1]

        return _Servo()

    def _theta(self, t):
        """θ, θ̈ of the servo at tank times ``t`` (at rest before the first frame, the last
        frame held after the end)."""
        t = np.asarray(t, float)
        if self.buffer is None:
            return np.zeros_like(t), np.zeros_like(t)
        law, span = self.buffer.law, self.buffer.t[-1]
        tau = t - self.grid0
        tc = np.clip(tau, 0.0, span)
        th = np.where(tau < 0, 0.0, law.theta(tc))
        thdd = np.where((tau >= 0) & (tau <= span), law.theta_ddot(tc), 0.0)
        return th, thdd

    def run(self) -> dict:
        """Until the stop datagram, ``duration_s`` or an interrupt; the truth at 100 Hz."""
        from fishocp.control.plant import RECORD_STEP_S

        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            rx.bind(self.servo_addr)
        except OSError as exc:
            rx.close()
            raise ProblemError(None, "--servo", f"cannot listen on {self.servo_addr[0]}:"
                               f"{self.servo_addr[1]}: {exc.strerror or exc}") from None
        rx.setblocking(False)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        servo = self.servo
        start = time.monotonic()
        t_sim, next_cam, pending = 0.0, 0.0, []
        try:
            while not self.stopped:
                now = time.monotonic() - start
                if now >= self.duration_s:
                    break
                for _ in range(DRAIN_MAX):
                    try:
                        data, _ = rx.recvfrom(65536)
                    except BlockingIOError:
                        break
                    try:
                        self._apply(data, time.monotonic() - start)
                    except ValueError as exc:
                        self.malformed += 1
                        self._tell(f"servo datagram refused ({exc}); ignored")
                # the fish up to now, in RK4 steps; the camera's exposures on the way
                while t_sim < now - 1e-12:
                    t1 = min(t_sim + RECORD_STEP_S, max(next_cam, t_sim + 1e-9), now)
                    x = self.tank.advance(servo, t1)
                    t_sim = t1
                    if not np.all(np.isfinite(x)):
                        self.diverged_s = t_sim
                        self.say(f"the true fish could not be simulated past t = {t_sim:.3f} s "
                                 "(its state is not finite): the tank stops")
                        return self._out()
                    if t_sim >= next_cam - 1e-12:
                        X, Y, psi = self.tank.measure()
                        z = {"t": round(next_cam, 6), "X": X, "Y": Y, "psi": psi}
                        pending.append((next_cam + self.cam.latency_s, z))
                        self.truth.append((next_cam, *x[:3]))
                        next_cam += 1.0 / self.cam.rate_hz
                now = time.monotonic() - start
                while pending and pending[0][0] <= now:
                    tx.sendto(json.dumps(pending.pop(0)[1]).encode(), self.cam_addr)
                time.sleep(0.001)
        finally:
            rx.close()
            tx.close()
        return self._out()

    def _out(self) -> dict:
        return {"truth": np.array(self.truth), "received": self.received,
                "stopped": self.stopped, "malformed": self.malformed,
                "diverged_s": self.diverged_s}
