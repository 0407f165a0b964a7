"""What the closed loop sees and sends: the camera (its rate [Hz], latency [s] and noise
[m, rad]), the commands of new servo frames, and the frame buffer the servo executes from."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fishocp.model.parts import CAMERA_HEADING_NOISE_PER_M as HEADING_NOISE_PER_M
from fishocp.model.parts import CAMERA_LATENCY_S, CAMERA_NOISE_M, CAMERA_RATE_HZ
from fishocp.model.servo import servo_law


@dataclass(frozen=True)
class Camera:
    """An overhead camera: ``rate_hz`` [Hz], ``latency_s`` from exposure to delivery [s], the
    noise of X and Y ``noise_m`` [m] (Gaussian) and of ψ (``noise_psi_rad`` [rad], default
    :data:`HEADING_NOISE_PER_M` × noise_m), ``seed`` of the noise.  The paper's: 30 fps over
    a 5 × 1 m tank."""

    rate_hz: float = CAMERA_RATE_HZ
    latency_s: float = CAMERA_LATENCY_S
    noise_m: float = CAMERA_NOISE_M
    noise_psi_rad: float | None = None
    seed: int = 0

    @property
    def psi_noise(self) -> float:
        return HEADING_NOISE_PER_M * self.noise_m if self.noise_psi_rad is None \
            else self.noise_psi_rad

    def to_dict(self) -> dict:
        return {"rate_hz": self.rate_hz, "latency_s": self.latency_s, "noise_m": self.noise_m,
                "noise_psi_rad": self.psi_noise, "seed": self.seed}


@dataclass
class Command:
    """Servo frames from ``t0`` [s, the tank's clock] on at ``rate_hz``: ``theta_deg`` [deg]
    (``pulse_us`` [µs] with a calibration); ``seq`` counts the commands (0: the plan's)."""

    seq: int
    t0: float
    rate_hz: float
    theta_deg: np.ndarray
    pulse_us: np.ndarray | None = None
    compute_s: float = 0.0

    @property
    def t(self) -> np.ndarray:
        return self.t0 + np.arange(len(self.theta_deg)) / self.rate_hz

    def to_dict(self) -> dict:
        """The command as the live protocol's datagram (README "The live loop")."""
        d = {"seq": self.seq, "t0": self.t0, "rate_hz": self.rate_hz,
             "theta_deg": [round(float(v), 6) for v in self.theta_deg]}
        if self.pulse_us is not None:
            d["pulse_us"] = [int(v) for v in self.pulse_us]
        return d


class FrameBuffer:
    """The frames the servo holds, on its frame grid k / rate: a command replaces those from
    its t0 on (for its length); the executed profile is the servo model's not-a-knot spline
    through them (:func:`fishocp.model.servo.servo_law`)."""

    def __init__(self, theta_rad, rate_hz: float):
        self.theta = np.asarray(theta_rad, float).copy()
        self.rate = float(rate_hz)
        self._law = None

    @property
    def t(self) -> np.ndarray:
        return np.arange(len(self.theta)) / self.rate

    def apply(self, cmd: Command) -> None:
        k0 = int(round(cmd.t0 * self.rate))
        th = np.radians(cmd.theta_deg)
        end = k0 + len(th)
        if end > len(self.theta):
            self.theta = np.concatenate([self.theta, np.full(end - len(self.theta),
                                                             self.theta[-1])])
        self.theta[k0:end] = th
        self._law = None

    @property
    def law(self) -> "fishocp.model.tail.PiecewiseCubic":  # noqa: F821 - the servo model's spline
        if self._law is None:
            self._law = servo_law(self.t, self.theta)
        return self._law
