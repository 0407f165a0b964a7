"""Post-processing of trajectories: steady-circle fit and path deviations."""
from __future__ import annotations

import math

import numpy as np


def fit_circle(X, Y) -> tuple[float, float, float, float]:
    """Algebraic least-squares circle (Kåsa fit): returns (xc, yc, R, rms radial residual) in m."""
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    A = np.column_stack([2 * X, 2 * Y, np.ones_like(X)])
    b = X ** 2 + Y ** 2
    (xc, yc, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    R = math.sqrt(max(c + xc ** 2 + yc ** 2, 0.0))
    rms = float(np.sqrt(np.mean((np.hypot(X - xc, Y - yc) - R) ** 2)))
    return float(xc), float(yc), R, rms


def steady_circle(t, x, *, period_s: float | None = None, settle_fraction: float = 1 / 3) -> dict:
    """Fit the steady circle of a simulated trajectory.

    The first ``settle_fraction`` of the horizon is skipped as transient, and the fit window is
    cut to a whole number of tail periods (``period_s``) so the wiggle averages out.

    Returns the radius [m], centre [m], mean speed ‖v_c‖ [m/s], progression speed along the
    circle R·|mean angular rate about the centre| [m/s], mean yaw rate [rad/s], the radial RMS
    residual [m] and ``settled`` (radial residual below 5 % of R and over 30° of arc swept).
    """
    t = np.asarray(t, float)
    t0 = t[0] + settle_fraction * (t[-1] - t[0])
    t1 = t[-1]
    if period_s:
        n = math.floor((t1 - t0) / period_s)
        if n >= 1:
            t0 = t1 - n * period_s
    m = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    X, Y = x[m, 0], x[m, 1]
    xc, yc, R, rms = fit_circle(X, Y)
    ang = np.unwrap(np.arctan2(Y - yc, X - xc))
    dt = t[m][-1] - t[m][0]
    rate = (ang[-1] - ang[0]) / dt
    psi = x[m, 2]
    speed = np.hypot(x[m, 3], x[m, 4])
    return {
        "window_s": [float(t[m][0]), float(t[m][-1])],
        "radius_m": R,
        "center_m": [xc, yc],
        "radial_rms_m": rms,
        "mean_speed_m_s": float(np.trapezoid(speed, t[m]) / dt),
        "progression_speed_m_s": float(R * abs(rate)),
        "mean_yaw_rate_rad_s": float((psi[-1] - psi[0]) / dt),
        "arc_swept_deg": float(math.degrees(abs(ang[-1] - ang[0]))),
        "direction": "ccw" if rate > 0 else "cw",
        "settled": bool(rms < 0.05 * R and abs(ang[-1] - ang[0]) > math.radians(30)),
    }


PERIODOGRAM_SAMPLES = 2000  # samples the periodogram sees (the least-squares fit sees all)
PERIODOGRAM_CHUNK = 2e6     # frequencies x samples per block of the periodogram (16 MB arrays)


def periodogram(t, y, freqs) -> np.ndarray:
    """The floating-mean (generalised Lomb-Scargle) periodogram of samples ``y`` at times
    ``t`` (uneven spacing allowed) at frequencies ``freqs`` [Hz]: for each f, how much the
    least-squares fit y ≈ c + a sin 2πft + b cos 2πft reduces the sum of squares of y about
    its mean (Zechmeister & Kürster 2009) — the same model :func:`fit_sinusoid` fits, its
    3 x 3 normal equations solved for every frequency at once.  (scipy.signal's
    ``lombscargle`` did this job; importing scipy.signal took 0.8 s of a 3.4 s `solve`.)"""
    t, y = np.asarray(t, float), np.asarray(y, float)
    y = y - y.mean()
    out = []
    step = max(1, int(PERIODOGRAM_CHUNK // len(t)))
    for i in range(0, len(freqs), step):
        wt = 2 * math.pi * np.asarray(freqs[i:i + step], float)[:, None] * t[None, :]
        S, C = np.sin(wt), np.cos(wt)
        n = np.full(len(wt), float(len(t)))
        M = np.stack([np.stack([n, S.sum(1), C.sum(1)], -1),
                      np.stack([S.sum(1), (S * S).sum(1), (S * C).sum(1)], -1),
                      np.stack([C.sum(1), (S * C).sum(1), (C * C).sum(1)], -1)], -2)
        b = np.stack([np.zeros(len(wt)), S @ y, C @ y], -1)
        M += 1e-12 * len(t) * np.eye(3)             # f near 0 or the Nyquist frequency
        coef = np.linalg.solve(M, b[..., None])[..., 0]
        out.append(np.sum(coef * b, axis=-1))
    return np.concatenate(out) if out else np.zeros(0)


def fit_sinusoid(t, y, *, frequency: float | None = None, mask=None) -> dict:
    """Least-squares fit y ≈ y0 + A sin(2π f t + φ).

    With ``frequency`` given only y0, A, φ are fitted (linear least squares); otherwise f starts
    at the peak of the :func:`periodogram` (the samples may be unevenly spaced after masking)
    and is refined with y0, A, φ by scipy's ``least_squares``.
    Returns offset, amplitude [units of y], frequency [Hz], phase [rad] and the RMS residual.
    """
    from scipy.optimize import least_squares

    t, y = np.asarray(t, float), np.asarray(y, float)
    if mask is not None:
        t, y = t[mask], y[mask]

    def linear(f):
        w = 2 * math.pi * f
        A = np.column_stack([np.ones_like(t), np.sin(w * t), np.cos(w * t)])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        return coef, y - A @ coef

    if frequency is None:
        span = t[-1] - t[0]
        # the periodogram only starts the fit: on at most PERIODOGRAM_SAMPLES samples
        sub = np.unique(np.linspace(0, len(t) - 1, min(len(t), PERIODOGRAM_SAMPLES)).astype(int))
        ts, ys = t[sub], y[sub]
        nyq = 0.5 / np.median(np.diff(ts))
        freqs = np.arange(max(1.0 / span, 0.05), min(nyq, 20.0), 0.1 / span)
        power = periodogram(ts, ys, freqs)
        f0 = freqs[np.argmax(power)]
        res = least_squares(lambda p: linear(p[0])[1], [f0], x_scale=[f0],
                            bounds=([f0 * 0.9], [f0 * 1.1]))
        frequency = float(res.x[0])
    coef, r = linear(frequency)
    y0, a, b = coef
    return {"offset": float(y0), "amplitude": float(math.hypot(a, b)), "frequency_hz": frequency,
            "phase": float(math.atan2(b, a)), "rms_residual": float(np.sqrt(np.mean(r ** 2)))}
