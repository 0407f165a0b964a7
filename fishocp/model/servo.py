"""What the tail servo executes: frames sampled from a tail law, and the servo model.

Frames are θ at a constant rate from t = 0 until the first frame at or after the horizon
(so the frames cover the whole horizon).  The model's thrust (7)-(8) and moment (12) are
driven by θ̈, so a zero-order hold (impulsive θ̈) is not a model of a servo; the servo is
modelled as following a not-a-knot cubic spline through its frames (θ̈ continuous), what a
smoothly interpolating servo loop approximates.  Everything that is said about "the executed
profile" — the certificate's limits, the export's re-simulation — is said of that spline.

Sign convention: θ > 0 turns the tail (which points backwards) to the fish's right, i.e. the
fin counter-clockwise seen from above (eq. (11)); θ = 0 is the tail straight behind the body.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fishocp.model.parts import BAND_ENERGY_MAX, ROUND_EPS
from fishocp.model.tail import PiecewiseCubic, TailLaw

SERVO_MODEL = "not-a-knot cubic spline through the frames (theta_ddot continuous)"
SIGN_CONVENTION = ("theta > 0: tail turned counter-clockwise seen from above (towards the "
                   "fish's right side); theta = 0: tail straight behind the body")
#: the servo frame rate when the problem's ``export`` says none [Hz], and the range allowed
DEFAULT_RATE_HZ = 50.0
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 10000.0
#: the export a problem without an ``export`` key gets: 50 Hz frames in servo.csv, unclipped and
#: uncalibrated (angles in degrees)
DEFAULT_EXPORT = {"rate_hz": DEFAULT_RATE_HZ, "format": ["csv"], "clip": False, "calibration": None}
#: at most this many frames (a 10-minute run at 1 kHz) before anything is allocated
MAX_FRAMES = 600_000


def frame_times(horizon_s: float, rate_hz: float) -> np.ndarray:
    """0, 1/rate, ... up to the first frame at or after ``horizon_s`` [s]."""
    n = max(math.ceil(horizon_s * rate_hz - ROUND_EPS), 1)
    return np.arange(n + 1) / rate_hz


def frames(law: TailLaw, horizon_s: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], θ [rad]) of the servo frames of ``law``."""
    t = frame_times(horizon_s, rate_hz)
    return t, np.asarray(law.theta(t), float)


def periodogram(t_frames, x) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies [Hz], power) of ``x`` sampled at the equally spaced ``t_frames`` [s]: its
    mean removed, no window."""
    t, x = np.asarray(t_frames, float), np.asarray(x, float)
    f = np.fft.rfftfreq(len(x), (t[-1] - t[0]) / max(len(t) - 1, 1))
    return f, np.abs(np.fft.rfft(x - x.mean())) ** 2


def energy_above(t_frames, theta, bandwidth_hz: float) -> float:
    """The fraction of the frames' energy at frequencies above ``bandwidth_hz`` [Hz]: the
    periodogram of θ at the frame rate (its mean removed, no window: the servo file as it is),
    summed above the band over its sum at every frequency but zero.  What a certificate holds
    against :data:`~fishocp.model.parts.BAND_ENERGY_MAX` (``tail.bandwidth_hz``).  ``t_frames``
    equally spaced [s]; 0 for a constant profile."""
    x = np.asarray(theta, float)
    if len(x) < 3 or np.ptp(x) <= 1e-12 * max(float(np.max(np.abs(x))), 1.0):
        return 0.0                                   # constant (to rounding)
    f, p = periodogram(t_frames, x)
    total = float(p[1:].sum())
    return float(p[f > bandwidth_hz + ROUND_EPS].sum() / total) if total > 0 else 0.0


def band_text(fraction: float, bandwidth_hz: float) -> str:
    """``12.3 % of the servo frames' energy lies above 2 Hz (tail.bandwidth_hz; at most 1 %)``."""
    return (f"{100 * fraction:.2g} % of the servo frames' energy lies above {bandwidth_hz:g} Hz "
            f"(tail.bandwidth_hz; at most {100 * BAND_ENERGY_MAX:g} %)")


def servo_law(t_frames, theta_rad) -> PiecewiseCubic:
    """The profile the servo executes through its frames (:data:`SERVO_MODEL`)."""
    return PiecewiseCubic(t_frames, theta_rad, source="servo frames")


@dataclass(frozen=True)
class Extremes:
    """Extremes of an executed profile over an interval, found exactly (the profile is a
    piecewise cubic: θ's extremes are at the ends, the breakpoints or the roots of θ̇; θ̇'s at
    the roots of θ̈; θ̈ is piecewise linear).  Angles in rad, with the times [s]."""

    theta_min: float
    theta_max: float
    max_abs_rate: float
    max_abs_accel: float
    t_theta_min: float
    t_theta_max: float
    t_rate: float
    t_accel: float


def extremes(law: PiecewiseCubic, t0: float, t1: float) -> Extremes:
    """Exact extremes of θ, |θ̇|, |θ̈| of the piecewise cubic ``law`` on [t0, t1]."""
    sp = law.spline
    bp = sp.x[(sp.x > t0) & (sp.x < t1)]
    base = np.concatenate([[t0, t1], bp])

    def roots(order):
        r = sp.derivative(order).roots(discontinuity=False, extrapolate=False)
        r = np.asarray(r, float)
        return r[np.isfinite(r) & (r >= t0) & (r <= t1)]

    tt = np.concatenate([base, roots(1)])
    th = sp(tt)
    tr = np.concatenate([base, roots(2)])
    rate = np.abs(sp(tr, 1))
    acc = np.abs(sp(base, 2))
    i, j, k, m = np.argmin(th), np.argmax(th), np.argmax(rate), np.argmax(acc)
    return Extremes(float(th[i]), float(th[j]), float(rate[k]), float(acc[m]),
                    float(tt[i]), float(tt[j]), float(tr[k]), float(base[m]))


def pulse_map(cal: dict | None):
    """θ [deg] -> pulse width [µs] for a calibration (linear, or a monotone PCHIP table)."""
    if cal is None:
        return None
    if cal["type"] == "linear":
        return lambda th: cal["center_us"] + cal["us_per_deg"] * (np.asarray(th) + cal["trim_deg"])
    from scipy.interpolate import PchipInterpolator

    f = PchipInterpolator(cal["theta_deg"], cal["pulse_us"], extrapolate=True)
    return lambda th: f(np.asarray(th, float))


#: the firmware's pulse resolution when the calibration names none [µs]
DEFAULT_RESOLUTION_US = 1.0


def pulses_sent(cal: dict, theta_deg) -> np.ndarray:
    """The pulse widths [µs] the servo receives for θ [deg]: the calibration's map, rounded
    to the firmware's resolution (``resolution_us``, default :data:`DEFAULT_RESOLUTION_US`);
    not clipped to the pulse range (the export checks that)."""
    res = float(cal.get("resolution_us", DEFAULT_RESOLUTION_US))
    return np.rint(np.asarray(pulse_map(cal)(theta_deg), float) / res) * res


def theta_of_pulses(cal: dict, pulses_us) -> np.ndarray:
    """θ [deg] a pulse width [µs] commands: the calibration's map inverted (exactly for a
    linear map; a monotone table by inverse interpolation on a dense sampling of its PCHIP,
    within 1e-6 deg)."""
    p = np.asarray(pulses_us, float)
    if cal["type"] == "linear":
        return (p - cal["center_us"]) / cal["us_per_deg"] - cal["trim_deg"]
    th = np.asarray(cal["theta_deg"], float)
    grid = np.linspace(th[0], th[-1], 200_001)
    us = pulse_map(cal)(grid)
    if us[0] > us[-1]:
        grid, us = grid[::-1], us[::-1]
    return np.interp(p, us, grid)


def received(cal: dict | None, theta_rad) -> np.ndarray:
    """θ [rad] the servo executes when it is sent the frames θ [rad] through the calibration
    ``cal`` (quantised to its pulse resolution, :func:`pulses_sent`); θ unchanged without a
    calibration."""
    theta_rad = np.asarray(theta_rad, float)
    if cal is None:
        return theta_rad
    return np.radians(theta_of_pulses(cal, pulses_sent(cal, np.degrees(theta_rad))))
