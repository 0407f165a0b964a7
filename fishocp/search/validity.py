"""The plan's stroke against the range the model was validated for.

A certificate says that the model fish, executing the servo file, stays on the path.  It does
not say that the model still describes the fish for that tail: the paper validated its model
at one stroke, the sinusoid (6) with θ0 = -9.5°, A = 15.5° at 1 Hz (Fig. 3: 5 % error at
C_D 2.44, none at C_D 2.074), on a circle swum at 0.0206 m/s
(:data:`~fishocp.model.parts.VALIDATED_STROKE`).  :func:`model_range` states the plan's stroke
beside it (its frequencies, amplitude, offset, the tail's largest angle and the speed reached)
in summary.json's ``model_range``, and what of it lies outside.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from fishocp.model.parts import BAND_ENERGY_MAX, VALIDATED_BAND_HZ, VALIDATED_C_D, VALIDATED_STROKE
from fishocp.model.servo import energy_above, periodogram


def _stroke(t, th_deg, tx, x) -> dict:
    """The stroke of frames ``th_deg`` [deg] at ``t`` [s], and the progression speed of the
    plan's states ``x`` at ``tx`` over the same span."""
    f, p = periodogram(t, th_deg)
    m = (tx >= t[0] - 1e-9) & (tx <= t[-1] + 1e-9)
    return {"from_s": float(t[0]), "to_s": float(t[-1]),
            "dominant_frequency_hz": float(f[1:][np.argmax(p[1:])]) if p[1:].sum() > 0 else 0.0,
            "energy_above_validated_band": energy_above(t, np.radians(th_deg), VALIDATED_BAND_HZ),
            "offset_deg": float(th_deg.mean()),
            "amplitude_deg": float(0.5 * (th_deg.max() - th_deg.min())),
            "peak_deg": float(np.max(np.abs(th_deg))),
            "max_progression_speed_m_s": progression_speed(tx[m], x[m])}


def model_range(cert, sample, score_from: float = 0.0) -> dict | None:
    """The plan's stroke beside :data:`VALIDATED_STROKE`: on the path (``path``, from
    ``score_from`` [s], the run-up's end) and in the run-up (``runup``, before it; None
    without one), each from the certificate's servo frames (dominant frequency [Hz], the
    energy above the validated band by the certificate's measure, offset, amplitude and
    largest angle [deg]) and the plan ``sample``'s progression speed
    (:func:`progression_speed`, [m/s]); the whole servo file's energy above the band the
    certificate holds or reports (``servo_file``); and what lies outside (``outside``, short
    phrases; ``inside`` when none).  None without servo frames."""
    if cert is None or getattr(cert, "t_frames", None) is None or len(cert.t_frames) < 3:
        return None
    t, th = np.asarray(cert.t_frames, float), np.degrees(np.asarray(cert.theta_frames, float))
    tx, x = np.asarray(sample["t"], float), np.asarray(sample["x"], float)
    val = {**VALIDATED_STROKE, "speed_m_s": validated_speed()}
    val_peak = abs(val["offset_deg"]) + val["amplitude_deg"]
    on = t >= score_from - 1e-9
    parts = {"path": _stroke(t[on], th[on], tx, x) if on.sum() >= 3 else None,
             "runup": _stroke(t[~on], th[~on], tx, x) if (~on).sum() >= 3 else None}
    outside = []
    if cert.bandwidth_hz is not None and cert.bandwidth_hz > VALIDATED_BAND_HZ:
        outside.append(f"tail.bandwidth_hz {cert.bandwidth_hz:g} Hz, wider than the validated "
                       f"{VALIDATED_BAND_HZ:g} Hz")
    for name, part in parts.items():
        if part is None:
            continue
        where = "on the path" if name == "path" else "in the run-up"
        if part["energy_above_validated_band"] > BAND_ENERGY_MAX:
            outside.append(f"{100 * part['energy_above_validated_band']:.2g} % of the servo "
                           f"energy above {VALIDATED_BAND_HZ:g} Hz {where}")
        if part["peak_deg"] > val_peak * (1 + 1e-9):
            outside.append(f"tail to {part['peak_deg']:.3g} deg {where} (validated "
                           f"{val_peak:g})")
        if part["max_progression_speed_m_s"] > val["speed_m_s"] * (1 + 1e-9):
            outside.append(f"speed to {part['max_progression_speed_m_s']:.2g} m/s {where} "
                           f"(validated {val['speed_m_s']:.3g})")
    return {"validated": {**val, "band_hz": VALIDATED_BAND_HZ, "peak_deg": val_peak,
                          "max_energy_above_band": BAND_ENERGY_MAX,
                          "source": f"the paper's Fig. 3: (6) at 1 Hz, C_D {VALIDATED_C_D:g}"},
            **parts,
            "servo_file": {"band_hz": cert.band_hz, "energy_above_band": cert.energy_above_band,
                           "held": cert.bandwidth_hz is not None},
            "inside": not outside, "outside": outside}


@functools.lru_cache(maxsize=1)
def validated_speed() -> float:
    """The largest progression speed [m/s] (:func:`progression_speed`) the validated stroke
    reaches: the paper's fish (C_D 2.074) swimming it from rest for 40 s.  Above the steady
    circle's 0.0206 m/s: the fish overshoots it as it settles onto its circle."""
    from fishocp.model.fish import FishModel
    from fishocp.model.params import FishParams
    from fishocp.model.tail import Sinusoid
    from fishocp.sim.simulate import simulate

    v = VALIDATED_STROKE
    t = np.arange(0.0, 40.0 + 1e-9, 0.02)
    law = Sinusoid(math.radians(v["offset_deg"]), math.radians(v["amplitude_deg"]),
                   v["frequency_hz"])
    sim = simulate(FishModel(FishParams(C_D=VALIDATED_C_D)), law, np.zeros(6), t)
    return progression_speed(t, sim.x)


def progression_speed(t, x, window_s: float = 1.0 / VALIDATED_STROKE["frequency_hz"]) -> float:
    """The largest speed of progression [m/s]: the centre of mass's displacement over one
    validated stroke period (1 s), so that the wiggle at the stroke frequency does not count
    (the steady circle's 0.0206 m/s is the validated stroke's progression speed).  0 for a
    plan shorter than the window."""
    if len(t) < 2 or t[-1] - t[0] < window_s:
        return 0.0
    j = np.searchsorted(t, t + window_s - 1e-9)
    ok = j < len(t)
    i, j = np.flatnonzero(ok), j[ok]
    d = np.hypot(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]) / (t[j] - t[i])
    return float(d.max()) if len(d) else 0.0
