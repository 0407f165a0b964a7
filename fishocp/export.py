"""Servo angle export a firmware can load, verified by open-loop re-simulation.

The tail profile of a solution (``solution.csv``: θ at the output rate, interpolated by a
not-a-knot cubic spline, error ~1e-8 rad) is sampled at the servo frame rate.  Frames are
checked against the stall bounds, the servo speed limit (between consecutive frames) and the
pulse range of the calibration; a violation is an error naming the time and the limit, unless
clipping was asked for, in which case every clipped frame is reported.  (A servo-rate
violation cannot be clipped away without changing the profile: it is always an error.)

Verification: the frames are re-simulated with the direct integrator from the solution's state
at t = 0.  The model's thrust is driven by θ̈, so a zero-order hold (impulsive θ̈) is not a model
of a servo; the servo is modelled as following a not-a-knot cubic spline through its frames
(θ̈ continuous), which is what a smoothly interpolating servo loop approximates.  The largest
distance of the re-simulated path from the planned one is ``export_resimulation_error_m``.

Sign convention: θ > 0 turns the tail (which points backwards) to the fish's right, i.e. the
fin counter-clockwise seen from above (eq. (11)); θ = 0 is the tail straight behind the body.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .csvio import read_table, write_csv
from .errors import ProblemError
from .model import FishModel
from .params import FishParams
from .results import staged_dir, write_json
from .simulate import simulate
from .tail import PiecewiseCubic

SIGN_CONVENTION = ("theta > 0: tail turned counter-clockwise seen from above (towards the "
                   "fish's right side); theta = 0: tail straight behind the body")
SERVO_MODEL = "not-a-knot cubic spline through the frames (theta_ddot continuous)"


def pulse_map(cal: dict | None):
    """θ [deg] -> pulse width [µs] for a calibration (linear, or a monotone PCHIP table)."""
    if cal is None:
        return None
    if cal["type"] == "linear":
        return lambda th: cal["center_us"] + cal["us_per_deg"] * (np.asarray(th) + cal["trim_deg"])
    from scipy.interpolate import PchipInterpolator

    f = PchipInterpolator(cal["theta_deg"], cal["pulse_us"], extrapolate=True)
    return lambda th: f(np.asarray(th, float))


def load_solution(result_dir: Path) -> tuple[dict, dict]:
    summary_file = result_dir / "summary.json"
    if not (result_dir / "solution.csv").is_file() or not summary_file.is_file():
        raise ProblemError(result_dir, "", "not a `fishocp solve` result folder (needs "
                           "solution.csv and summary.json)")
    summary = json.loads(summary_file.read_text())
    cols = read_table(result_dir / "solution.csv", key="solution.csv", problem_file=result_dir,
                      required=("t", "X", "Y", "theta"),
                      optional=("X_desired", "Y_desired", "psi", "v_cx", "v_cy", "omega_z",
                                "theta_dot", "theta_ddot", "residual_26"))
    return summary, cols


DEFAULT_EXPORT = {"rate_hz": 50.0, "format": ["csv"], "clip": False, "calibration": None}


def export_servo(result_dir: Path, *, rate_hz: float = 50.0, formats=("csv",),
                 calibration: dict | None = None, clip: bool = False,
                 out: Path | None = None) -> dict:
    """`fishocp export`: write the servo files into ``result_dir`` (whose summary.json then
    records the export) or into ``out``, atomically; return the export summary."""
    result_dir = Path(result_dir)
    load_solution(result_dir)          # bad input is reported before anything is staged
    target = Path(out) if out is not None else result_dir
    with staged_dir(target, update=True) as tmp:
        return write_export(tmp, result_dir, record=out is None, rate_hz=rate_hz,
                            formats=formats, calibration=calibration, clip=clip)


def write_export(folder: Path, result_dir: Path, *, record: bool, rate_hz: float, formats,
                 calibration: dict | None, clip: bool) -> dict:
    """Sample, check, verify and write the servo files of the solve in ``result_dir`` into
    ``folder`` (the two may be the same); with ``record`` update ``folder``/summary.json."""
    summary, cols = load_solution(result_dir)
    if summary.get("status") == "undecided":
        raise ProblemError(result_dir, "status", "the solve was undecided; nothing to export")
    t_plan = cols["t"]
    horizon = float(t_plan[-1])
    source = PiecewiseCubic(t_plan, cols["theta"], source="solution.csv")
    n = int(math.floor(horizon * rate_hz + 1e-9))
    t = np.arange(n + 1) / rate_hz
    theta = np.degrees(source.theta(t))
    lim = summary["limits"]
    lo, hi = lim["stall_deg"]
    clipped = []

    def bounded(values, lo, hi, *, name, unit, limit, key):
        """Frames outside [lo, hi]: an error naming the first, or (clip) each one reported."""
        bad = np.nonzero((values < lo - 1e-9) | (values > hi + 1e-9))[0]
        if bad.size and not clip:
            i = bad[0]
            raise ProblemError(result_dir, key, f"frame at t = {t[i]:.3f} s: {name} = "
                               f"{values[i]:.3f} {unit} is outside the {limit} [{lo:g}, {hi:g}] "
                               f"{unit}")
        clipped.extend({"t_s": float(t[i]), name: float(values[i]), "limit": limit} for i in bad)
        return np.clip(values, lo, hi)

    theta = bounded(theta, lo, hi, name="theta_deg", unit="deg", limit="stall bounds",
                    key="export")
    if lim.get("max_rate_deg_s") is not None:
        rate = np.abs(np.diff(theta)) * rate_hz
        over = np.nonzero(rate > lim["max_rate_deg_s"] * (1 + 1e-9))[0]
        if over.size:
            i = over[0]
            raise ProblemError(result_dir, "export", f"frames at t = {t[i]:.3f}...{t[i + 1]:.3f} s "
                               f"need {rate[i]:.1f} deg/s > tail.max_rate_deg_s = "
                               f"{lim['max_rate_deg_s']:g}")
    pulses = None
    f = pulse_map(calibration)
    if f is not None:
        pulses = bounded(f(theta), calibration["min_us"], calibration["max_us"], name="pulse_us",
                         unit="us", limit="pulse range", key="export.calibration")
        pulses = np.rint(pulses).astype(int)
    err = resimulation_error(summary, cols, t, theta)
    tol = summary["tolerance_m"]
    meta = {"rate_hz": rate_hz, "frames": len(t), "t_end_s": float(t[-1]),
            "units": {"t": "s", "theta_deg": "deg", "pulse_us": "microseconds"},
            "sign_convention": SIGN_CONVENTION, "source_problem": summary.get("problem"),
            "source": "solution.csv", "servo_model": SERVO_MODEL,
            "calibration": calibration, "clipped": clipped,
            "export_resimulation_error_m": err, "tolerance_m": tol,
            "within_tolerance": bool(err <= tol)}
    if not err <= tol:
        meta["warning"] = (f"the exported frames re-simulate {err:.3g} m from the planned path, "
                           f"more than the tolerance {tol:g} m")
        meta["recommended_rate_hz"] = recommend_rate(summary, cols, source, rate_hz, tol)
    for fmt in formats:
        write_format(folder, fmt, t, theta, pulses, meta)
    write_json(folder / "servo_meta.json", meta)
    if record:
        s = json.loads((folder / "summary.json").read_text())
        s["export"] = {k: meta[k] for k in ("rate_hz", "frames", "export_resimulation_error_m",
                                           "within_tolerance", "servo_model", "clipped")}
        s["export_resimulation_error_m"] = err
        write_json(folder / "summary.json", s)
    return meta


def resimulation_error(summary, cols, t_frames, theta_deg) -> float:
    """Largest distance [m] between the planned path and the open-loop re-simulation of the
    frames through the servo model."""
    law = PiecewiseCubic(t_frames, np.radians(theta_deg), source="servo frames")
    x0 = np.asarray(summary["initial_state"], float)
    sim = simulate(FishModel(FishParams(**summary["fish"])), law, x0, cols["t"])
    if not sim.success:
        return math.inf
    return float(np.max(np.hypot(sim.x[:, 0] - cols["X"], sim.x[:, 1] - cols["Y"])))


def recommend_rate(summary, cols, source, rate_hz, tol) -> float | None:
    r = rate_hz
    for _ in range(5):
        r *= 2
        t = np.arange(int(math.floor(cols["t"][-1] * r + 1e-9)) + 1) / r
        if resimulation_error(summary, cols, t, np.degrees(source.theta(t))) <= tol:
            return r
    return None


def write_format(folder: Path, fmt: str, t, theta, pulses, meta):
    if fmt == "csv":
        header = ["t", "theta_deg"] + (["pulse_us"] if pulses is not None else [])
        columns = [t, theta] + ([pulses] if pulses is not None else [])
        write_csv(folder / "servo.csv", header, columns)
    elif fmt == "json":
        d = dict(meta)
        d["t"] = [float(v) for v in t]
        d["theta_deg"] = [float(f"{v:.12g}") for v in theta]
        if pulses is not None:
            d["pulse_us"] = [int(v) for v in pulses]
        write_json(folder / "servo.json", d)
    elif fmt == "c":
        (folder / "servo.h").write_text(c_header(theta, pulses, meta), encoding="utf-8")


def c_header(theta, pulses, meta) -> str:
    """A C header with the frames as a const array: integer pulse widths [µs] when calibrated,
    centi-degrees otherwise."""
    if pulses is not None:
        name, ctype, vals, unit = "FISH_SERVO_PULSE_US", "uint16_t", [int(v) for v in pulses], "us"
    else:
        name, ctype, unit = "FISH_SERVO_CENTIDEG", "int16_t", "centi-degrees"
        vals = [int(v) for v in np.rint(np.asarray(theta) * 100)]
    body = ",\n".join("  " + ", ".join(str(v) for v in vals[i:i + 12])
                      for i in range(0, len(vals), 12))
    return (f"/* Tail servo frames from fishocp, problem {meta['source_problem']!s}.\n"
            f" * {meta['frames']} frames at {meta['rate_hz']:g} Hz, values in {unit}.\n"
            f" * Sign: {meta['sign_convention']}.\n"
            f" * Servo model used to verify: {meta['servo_model']}.\n */\n"
            "#ifndef FISH_SERVO_H\n#define FISH_SERVO_H\n#include <stdint.h>\n"
            f"#define FISH_SERVO_RATE_HZ {meta['rate_hz']:g}\n"
            f"#define FISH_SERVO_FRAMES {meta['frames']}\n"
            f"static const {ctype} {name}[FISH_SERVO_FRAMES] = {{\n{body}\n}};\n"
            "#endif\n")
