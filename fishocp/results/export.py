"""Servo angle export a firmware can load, certified by open-loop re-simulation.

The frames are sampled from the solve's tail law itself (rebuilt from summary.json: the
sinusoid's parameters, or the B-spline's knots and coefficients; a result folder without them
falls back to a not-a-knot spline through solution.csv's θ) at the servo frame rate, from
t = 0 until the first frame at or after the horizon (:mod:`fishocp.model.servo`).  They are checked
against the stall bounds, the servo speed limit (between consecutive frames) and the pulse
range of the calibration; a violation is an error naming the time and the limit, unless
clipping was asked for, in which case every clipped frame is reported.  (A servo-rate
violation cannot be clipped away without changing the profile: it is always an error.)  When
`fishocp solve` exports, a violation is never an error (the solve is not lost): frames are
clipped and the clipping reported.

Verification: the certificate (:func:`fishocp.search.certificate.certify`) — the frames through the
servo model (:data:`fishocp.model.servo.SERVO_MODEL`) re-simulated from the solution's state at
t = 0 — measured against the *desired path*: ``within_tolerance`` says the executed path stays
within the tolerance of it, ``max_deviation_from_path_m`` by how much.  The distance from the
planned path is ``export_resimulation_error_m``.

Sign convention: :data:`fishocp.model.servo.SIGN_CONVENTION`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from fishocp.model.parts import LIMIT_SLACK, TankSpec
from fishocp.search.certificate import certify
from fishocp.io.csvio import read_table
from fishocp.errors import ProblemError
from fishocp.model.params import FishParams
from fishocp.io.formats import META_FILE, SERVO_FORMATS, SERVO_HEADER  # noqa: F401 - SERVO_HEADER: API
from fishocp.io.folders import EXPORT_OUTPUTS, MARKER, own_files, read_summary, result_command, staged_dir, write_summary
from fishocp.io.jsonio import write_json
from fishocp.model.servo import (DEFAULT_EXPORT, DEFAULT_RATE_HZ, MAX_FRAMES, SERVO_MODEL, SIGN_CONVENTION,  # noqa: F401
                    pulse_map, DEFAULT_RESOLUTION_US)
from fishocp.model.tail import PiecewiseCubic, law_from_dict
from fishocp.spec.constraints import of_limits, of_tank




def read_servo(path: Path, *, key: str, where=None) -> tuple[np.ndarray, np.ndarray]:
    """The frames of a servo file ``t,theta_deg[,pulse_us]`` (servo.csv): t [s], θ [deg]."""
    cols = read_table(Path(path), key=key, problem_file=where or path,
                      required=SERVO_HEADER[:2], optional=SERVO_HEADER[2:], min_rows=4)
    return cols["t"], cols["theta_deg"]


def load_solution(result_dir: Path) -> tuple[dict, dict]:
    summary_file = result_dir / "summary.json"
    if not (result_dir / "solution.csv").is_file() or not summary_file.is_file():
        raise ProblemError(result_dir, "", "not a `fishocp solve` result folder (needs "
                           "solution.csv and summary.json)")
    summary = read_summary(result_dir, need=("limits", "tolerance_m", "fish", "initial_state"))
    lim = summary["limits"]
    if not isinstance(lim, dict) or not isinstance(lim.get("stall_deg"), list):
        raise ProblemError(summary_file, "limits", "must hold stall_deg [min, max]")
    cols = read_table(result_dir / "solution.csv", key="solution.csv", problem_file=result_dir,
                      required=("t", "X", "Y", "theta"),
                      optional=("X_desired", "Y_desired", "psi", "v_cx", "v_cy", "omega_z",
                                "theta_dot", "theta_ddot", "residual_26", "s_m", "speed_m_s"),
                      nullable=("X_desired", "Y_desired"))
    return summary, cols


@dataclass(frozen=True)
class PlanFiles:
    """What a study re-simulates of a plan's folder (:func:`load_plan_files`): its state at
    t = 0 [X, Y, ψ, v_cx, v_cy, ω_z] (SI, rad), its fish's parameters, its tolerance [m],
    whether its timing is free, and solution.csv's columns."""

    initial_state: np.ndarray
    fish: dict
    tolerance_m: float
    free_timing: bool
    columns: dict


def load_plan_files(result_dir: Path) -> PlanFiles:
    """A solve's folder read as :class:`PlanFiles` (:func:`load_solution`'s checks, and the
    initial state's six finite numbers); ProblemError naming the file and key otherwise."""
    result_dir = Path(result_dir)
    summary, cols = load_solution(result_dir)
    try:
        x0 = np.asarray(summary["initial_state"], float)
        assert x0.shape == (6,) and np.all(np.isfinite(x0))
    except (ValueError, TypeError, AssertionError):
        raise ProblemError(result_dir / "summary.json", "initial_state", "must be the six "
                           "numbers of the state at the first frame") from None
    if "X_desired" not in cols:
        raise ProblemError(result_dir / "solution.csv", "X_desired", "missing")
    return PlanFiles(x0, dict(summary["fish"]), float(summary["tolerance_m"]),
                     (summary.get("path") or {}).get("timing") == "free", cols)


#: body velocities below this count as rest [m/s, m/s, rad/s]
REST_SPEED = 1e-6


def export_servo(result_dir: Path, *, rate_hz: float = DEFAULT_RATE_HZ, formats=("csv",),
                 calibration: dict | None = None, clip: bool = False,
                 out: Path | None = None) -> dict:
    """`fishocp export`: write the servo files into ``result_dir`` (whose summary.json then
    records the export) or into ``out``, atomically; return the export summary."""
    result_dir = Path(result_dir)
    load_solution(result_dir)          # bad input is reported before anything is staged
    target = Path(out) if out is not None else result_dir
    if out is not None:
        check_export_target(target, result_dir)
    with staged_dir(target, update=True) as tmp:
        return write_export(tmp, result_dir, record=out is None, rate_hz=rate_hz,
                            formats=formats, calibration=calibration, clip=clip)


def check_export_target(target: Path, result_dir: Path) -> None:
    """``--out`` of an export: the solve's own folder, a new or empty one, or an earlier
    export's (servo files only); another result — whose servo files are certified for its own
    plan — is refused, before anything is written."""
    if not target.is_dir() or target.resolve() == result_dir.resolve() or \
            not any(target.iterdir()):
        return
    if (target / MARKER).is_file() and own_files(target) <= EXPORT_OUTPUTS | {MARKER}:
        return
    what = result_command(target)
    raise ProblemError(target, "--out", (f"holds a `fishocp {what}` result" if what else
                                         "is not an export's folder") +
                       f": its servo files are its own; export {result_dir} into that result "
                       "folder itself (no --out) or into a new or empty one")


def constraints_of(summary: dict) -> list:
    """A written result's constraints, as its solve kept them: its tank's and its limits'
    (:func:`fishocp.spec.constraints.of_problem`), from summary.json."""
    return of_tank(TankSpec.from_summary(summary.get("tank"))) + \
        of_limits((summary.get("limits") or {}).get("max_speed_m_s"))


def law_from_summary(summary: dict, cols: dict):
    """The tail law of a solve, from its summary.json (``tail.law``,
    :func:`fishocp.model.tail.law_from_dict`); for a result folder that predates it, a not-a-knot
    spline through solution.csv's θ."""
    law = law_from_dict((summary.get("tail") or {}).get("law") or {})
    return law if law is not None else PiecewiseCubic(cols["t"], cols["theta"],
                                                      source="solution.csv")


def check_frames(t, theta_deg, *, stall_deg, max_rate_deg_s, calibration, clip: bool,
                 strict: bool = True, where=None):
    """Check servo frames against the stall bounds, the servo speed limit (between consecutive
    frames) and the calibration's pulse range.  A frame outside a bound is a ProblemError
    naming the first, unless ``clip`` (or not ``strict``): then it is clipped and reported.  A
    rate violation cannot be clipped away: an error when ``strict``, else a warning.  Returns
    (θ [deg], pulses [µs] or None, clipped frames, warnings)."""
    rate_hz = 1.0 / (t[1] - t[0])
    clipped, warnings = [], []
    soft = clip or not strict

    def bounded(values, lo, hi, *, name, unit, limit, key):
        slack = LIMIT_SLACK * max(abs(lo), abs(hi), 1.0)
        bad = np.nonzero((values < lo - slack) | (values > hi + slack))[0]
        if bad.size and not soft:
            i = bad[0]
            raise ProblemError(where, key, f"frame at t = {t[i]:.3f} s: {name} = "
                               f"{values[i]:.3f} {unit} is outside the {limit} [{lo:g}, {hi:g}] "
                               f"{unit}")
        clipped.extend({"t_s": float(t[i]), name: float(values[i]), "limit": limit} for i in bad)
        return np.clip(values, lo, hi)

    theta = bounded(np.asarray(theta_deg, float), *stall_deg, name="theta_deg", unit="deg",
                    limit="stall bounds", key="export")
    if max_rate_deg_s is not None:
        rate = np.abs(np.diff(theta)) * rate_hz
        over = np.nonzero(rate > max_rate_deg_s * (1 + LIMIT_SLACK))[0]
        if over.size:
            i = over[0]
            msg = (f"frames at t = {t[i]:.3f}...{t[i + 1]:.3f} s need {rate[i]:.1f} deg/s > "
                   f"tail.max_rate_deg_s = {max_rate_deg_s:g}")
            if strict:
                raise ProblemError(where, "export", msg)
            warnings.append(msg)
    pulses = None
    f = pulse_map(calibration)
    if f is not None:
        pulses = bounded(f(theta), calibration["min_us"], calibration["max_us"], name="pulse_us",
                         unit="us", limit="pulse range", key="export.calibration")
        res = float(calibration.get("resolution_us", DEFAULT_RESOLUTION_US))
        pulses = np.rint(pulses / res) * res          # what the firmware can send
        if float(res).is_integer():
            pulses = pulses.astype(int)
    return theta, pulses, clipped, warnings


def write_export(folder: Path, result_dir: Path, *, record: bool, rate_hz: float, formats,
                 calibration: dict | None, clip: bool, strict: bool = True,
                 certificate=None) -> dict:
    """Sample, check, certify and write the servo files of the solve in ``result_dir`` into
    ``folder`` (the two may be the same); with ``record`` update ``folder``/summary.json.
    ``strict`` = False (the export of `fishocp solve`): limit violations are clipped and
    reported, never errors.  ``certificate``: the solve's own, reused when its frame rate is
    ``rate_hz`` (the frames written are then exactly those certified)."""
    summary, cols = load_solution(result_dir)
    if summary.get("status") == "undecided" and strict:
        raise ProblemError(result_dir, "status", "the solve was undecided; nothing to export")
    horizon = float(cols["t"][-1])
    if horizon * rate_hz > MAX_FRAMES:
        raise ProblemError(result_dir, "--rate", f"{rate_hz:g} Hz over {horizon:g} s is "
                           f"{horizon * rate_hz:.3g} frames, more than {MAX_FRAMES:,}")
    lim = summary["limits"]
    if getattr(certificate, "t_frames", None) is None or certificate.rate_hz != rate_hz or \
            certificate.calibration != calibration:
        law = law_from_summary(summary, cols)
        desired = SimpleNamespace(X=cols["X_desired"], Y=cols["Y_desired"]) \
            if "X_desired" in cols else SimpleNamespace(X=cols["X"], Y=cols["Y"])
        rad = lambda v: None if v is None else math.radians(v)     # noqa: E731
        end = (summary.get("timing") or {}).get("end_point_m")
        certificate = certify(FishParams(**summary["fish"]), law, summary["initial_state"],
                              desired, cols["t"], tolerance=summary["tolerance_m"], end=end,
                              stall=tuple(math.radians(v) for v in lim["stall_deg"]),
                              max_rate=rad(lim.get("max_rate_deg_s")),
                              max_accel=rad(lim.get("max_accel_deg_s2")), rate_hz=rate_hz,
                              tank=TankSpec.from_summary(summary.get("tank")),
                              calibration=calibration, constraints=constraints_of(summary),
                              bandwidth=lim.get("bandwidth_hz"))
    t = certificate.t_frames
    theta, pulses, clipped, warnings = check_frames(
        t, np.degrees(certificate.theta_frames), stall_deg=lim["stall_deg"],
        max_rate_deg_s=lim.get("max_rate_deg_s"), calibration=calibration, clip=clip,
        strict=strict, where=result_dir)
    tol = summary["tolerance_m"]
    sim = certificate.resim
    # the plan (solution.csv, at output.rate_hz) where the re-simulation was sampled
    err = (float(np.max(np.hypot(sim.x[:, 0] - np.interp(sim.t, cols["t"], cols["X"]),
                                 sim.x[:, 1] - np.interp(sim.t, cols["t"], cols["Y"]))))
           if sim.success else math.inf)
    x0 = np.asarray(summary["initial_state"], float)
    meta = {"rate_hz": rate_hz, "frames": len(t), "t_end_s": float(t[-1]),
            "units": {"t": "s", "theta_deg": "deg", "pulse_us": "microseconds"},
            "sign_convention": SIGN_CONVENTION, "source_problem": summary.get("problem"),
            "source": "tail law of summary.json", "servo_model": SERVO_MODEL,
            "calibration": calibration, "clipped": clipped,
            "initial_state": {"X_m": x0[0], "Y_m": x0[1], "psi_deg": math.degrees(x0[2]),
                              "v_cx_m_s": x0[3], "v_cy_m_s": x0[4], "omega_z_rad_s": x0[5]},
            # at rest: the problem's initial state, or velocities below what Ipopt's relaxed
            # bounds leave of a fixed zero (~1e-8 of their scale)
            "starts_from_rest": bool(summary.get("starts_from_rest") or
                                     summary.get("initial_state_mode") == "rest" or
                                     np.all(np.abs(x0[3:]) < REST_SPEED)),
            "runup_s": summary.get("runup_s", 0.0),
            "certified": bool(certificate.ok and not clipped and not warnings),
            "certificate": certificate.message,
            "max_deviation_from_path_m": certificate.max_deviation_m,
            "export_resimulation_error_m": err, "tolerance_m": tol,
            "within_tolerance": certificate.within_tolerance}
    if meta["starts_from_rest"]:
        tail = ("tail straight (theta 0)" if summary.get("tail_starts_at_rest") else
                f"tail at the first frame's {float(np.degrees(certificate.theta_frames[0])):.3g} deg")
        meta["pose"] = {"X_m": x0[0], "Y_m": x0[1], "psi_deg": math.degrees(x0[2]),
                        "where": f"put the fish at rest at X = {x0[0]:.3f} m, Y = {x0[1]:.3f} m, "
                                 f"heading {math.degrees(x0[2]) + 0.0:.1f} deg, {tail}; start the "
                                 f"frames; the path begins {summary.get('runup_s', 0.0):g} s later"}
    if not meta["starts_from_rest"]:
        warnings.append("the frames assume the fish already swimming at the first frame "
                        "(initial_state in this file), not at rest")
    if not certificate.within_tolerance:
        warnings.append(f"the exported frames, re-simulated, leave the desired path by "
                        f"{certificate.max_deviation_m:.3g} m, more than the tolerance {tol:g} m")
        if err > tol:
            meta["recommended_rate_hz"] = recommend_rate(summary, cols, rate_hz, tol)
    if warnings:
        meta["warning"] = "; ".join(warnings)
    for fmt in formats:                          # the registry's writers (fishocp.io.formats)
        f = SERVO_FORMATS[fmt]
        f.write(folder / f.filename, t, theta, pulses, meta)
    write_json(folder / META_FILE, meta)
    if record:
        s = read_summary(folder)
        s["export"] = {k: meta[k] for k in ("rate_hz", "frames", "export_resimulation_error_m",
                                           "max_deviation_from_path_m", "within_tolerance",
                                           "certified", "servo_model", "clipped")}
        s["export_resimulation_error_m"] = err
        write_summary(folder, s)
    return meta


def recommend_rate(summary, cols, rate_hz, tol) -> float | None:
    """The lowest doubling of ``rate_hz`` (up to 32x) whose frames re-simulate within ``tol``
    of the planned path."""
    from fishocp.model.fish import FishModel
    from fishocp.sim.simulate import simulate
    from fishocp.model.servo import frames, servo_law

    law = law_from_summary(summary, cols)
    model = FishModel(FishParams(**summary["fish"]))
    r = rate_hz
    for _ in range(5):
        r *= 2
        sim = simulate(model, servo_law(*frames(law, float(cols["t"][-1]), r)),
                       summary["initial_state"], cols["t"])
        if sim.success and np.max(np.hypot(sim.x[:, 0] - cols["X"], sim.x[:, 1] - cols["Y"])) <= tol:
            return r
    return None
