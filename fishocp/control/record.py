"""A closed loop's result (:class:`ClosedLoopResult`): what the fish did, the estimate, the
re-plans, their timings, and its result folder (closed_loop.json, closed_loop.csv, the figure)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fishocp.model.fish import NX, STATE_NAMES
from fishocp.model.servo import servo_law
from fishocp.results.records import STATE_SAMPLES, Sampled


# ============================================================================ the study
@dataclass
class ClosedLoopResult(Sampled):
    """What :func:`closed_loop` found: the true fish's motion closed and open loop, the
    frames it executed, the camera's measurements and the controller's record.

    Samples as every result does (:meth:`fishocp.results.records.Sampled.sample`): the true fish's
    state closed loop and the executed tail (:data:`fishocp.results.records.STATE_SAMPLES`),
    X_open, Y_open (the same fish open loop), X_desired, Y_desired and deviation_m; exact at
    the record's times ``t``, between them not-a-knot cubic splines through the record (the
    tail: the servo's own spline through the executed frames).
    """

    status: str
    message: str
    summary: dict
    t: np.ndarray                       # [s] the record's times (>= 50 Hz)
    x: np.ndarray                       # true fish closed loop (len(t), 6)
    x_open: np.ndarray                  # the same fish open loop
    desired: tuple                      # (X, Y) desired at t (NaN where unscored; a free
    #                                     timing: the nearest point of the curve)
    theta: np.ndarray                   # executed servo angle at t [rad]
    frames_t: np.ndarray
    frames_theta_deg: np.ndarray
    camera: np.ndarray                  # (n, 5): t, X, Y, psi, delivered at
    replans: list = field(default_factory=list)
    #: the open loop's desired points where they differ from the closed loop's (a free
    #: timing: the nearest points of the curve to each fish); None: ``desired``
    desired_open: tuple | None = None

    names = STATE_SAMPLES + ("X_open", "Y_open", "X_desired", "Y_desired", "deviation_m")

    @property
    def success(self) -> bool:
        return self.status != "failed"

    @property
    def feasible(self) -> bool:
        return self.status == "within_tolerance"

    @property
    def max_deviation_m(self) -> float | None:
        """The true fish's largest deviation [m] from the desired path closed loop, where it
        is scored (None: the loop failed before it ran)."""
        return self.summary.get("max_deviation_m")

    @property
    def open_loop_max_deviation_m(self) -> float | None:
        """The same fish's largest deviation [m] open loop, on the same frames."""
        return self.summary.get("open_loop_max_deviation_m")

    @property
    def replan_time_s(self) -> tuple[float, float]:
        """The re-plans' compute time on this machine [s]: (median, 95th percentile)."""
        rt = self.summary.get("replan_time_s") or {}
        return float(rt.get("median", math.nan)), float(rt.get("p95", math.nan))

    def _sample(self, t, extrapolate):
        from scipy.interpolate import CubicSpline

        if self.x is None:
            raise ValueError(f"a failed closed loop has nothing to sample ({self.message})")
        tc = np.clip(t, self.t[0], self.t[-1])
        i = np.clip(np.searchsorted(self.t, tc), 0, len(self.t) - 1)
        exact = self.t[i] == tc
        Xd, Yd = self.desired

        def at(values):
            values = np.asarray(values, float)
            ok = np.isfinite(values)
            between = (CubicSpline(self.t[ok], values[ok])(tc) if ok.sum() >= 4 else
                       np.interp(tc, self.t[ok], values[ok]) if ok.any() else
                       np.full(len(tc), np.nan))
            return np.where(exact, values[i], between)

        out = {n: at(self.x[:, k]) for k, n in enumerate(STATE_NAMES)}
        law = servo_law(self.frames_t, np.radians(self.frames_theta_deg))
        out.update(theta=law.theta(tc), theta_dot=law.theta_dot(tc),
                   theta_ddot=law.theta_ddot(tc), X_open=at(self.x_open[:, 0]),
                   Y_open=at(self.x_open[:, 1]))
        xd, yd = np.asarray(Xd, float)[i], np.asarray(Yd, float)[i]
        out["X_desired"] = np.where(exact, xd, at(Xd))
        out["Y_desired"] = np.where(exact, yd, at(Yd))
        out["deviation_m"] = np.hypot(out["X"] - out["X_desired"], out["Y"] - out["Y_desired"])
        return out

    def to_dict(self) -> dict:
        """The closed loop as plain JSON data (strict), what :meth:`from_dict` rebuilds it
        from: ``result``, ``status``, ``message``, ``summary`` and the record's arrays (the
        true fish closed and open loop, the desired path, the executed frames, the camera's
        measurements, the re-plans' log)."""
        from fishocp.io.jsonio import to_jsonable

        return to_jsonable({
            "result": "ClosedLoopResult", "status": self.status, "message": self.message,
            "summary": self.summary, "t": self.t, "x": self.x, "x_open": self.x_open,
            "desired": None if self.desired is None else [list(d) for d in self.desired],
            "desired_open": None if self.desired_open is None else
            [list(d) for d in self.desired_open],
            "theta": self.theta, "frames_t": self.frames_t,
            "frames_theta_deg": self.frames_theta_deg,
            "camera": None if self.camera is None else np.asarray(self.camera).tolist(),
            "replans": self.replans})

    @classmethod
    def from_dict(cls, data: dict) -> "ClosedLoopResult":
        """The closed loop :meth:`to_dict` wrote (possibly through JSON); ProblemError for
        a dict that is not one."""
        from fishocp.errors import ProblemError

        if not isinstance(data, dict) or data.get("result") != "ClosedLoopResult":
            raise ProblemError(None, "result", "must be a ClosedLoopResult's to_dict()")

        def arr(v):
            return None if v is None else np.array(
                [[np.nan if e is None else e for e in r] if isinstance(r, list) else
                 (np.nan if r is None else r) for r in v], float)

        desired = data.get("desired")
        return cls(data["status"], data["message"], dict(data["summary"]), arr(data["t"]),
                   arr(data["x"]), arr(data["x_open"]),
                   None if desired is None else (arr(desired[0]), arr(desired[1])),
                   arr(data["theta"]), arr(data["frames_t"]), arr(data["frames_theta_deg"]),
                   arr(data["camera"]), list(data.get("replans") or []),
                   None if data.get("desired_open") is None else
                   (arr(data["desired_open"][0]), arr(data["desired_open"][1])))


def _version() -> str:
    from fishocp._version import __version__
    return __version__


def write_closed_loop(cl: ClosedLoopResult, out, *, plots: bool = True,
                      figures=("png",)) -> Path:
    """The closed loop's folder ``out``: closed_loop.csv (the true fish at the record's
    rate, the desired path, the deviation, the executed servo angle, the same fish open
    loop), servo_executed.csv (the frames the servo executed, servo.csv's format),
    camera.csv (the measurements as delivered), replans.csv (each re-plan: when, its
    frames' start, compute time, status, the estimate), closed_loop.json and
    closed_loop.png.  Written atomically (fishocp.io.folders); returns the folder."""
    from fishocp.io.csvio import write_csv
    from fishocp.io.folders import staged_dir, write_summary

    out = Path(out)
    with staged_dir(out, command="closed-loop") as tmp:
        Xd, Yd = cl.desired
        Xo, Yo = cl.desired_open if cl.desired_open is not None else cl.desired
        dev = np.hypot(cl.x[:, 0] - Xd, cl.x[:, 1] - Yd)
        dev_o = np.hypot(cl.x_open[:, 0] - Xo, cl.x_open[:, 1] - Yo)
        write_csv(tmp / "closed_loop.csv", list(CLOSED_LOOP_COLUMNS),
                  [cl.t, cl.x[:, 0], cl.x[:, 1], cl.x[:, 2], Xd, Yd, dev,
                   np.degrees(cl.theta), cl.x_open[:, 0], cl.x_open[:, 1], dev_o])
        write_csv(tmp / "servo_executed.csv", ["t", "theta_deg"],
                  [cl.frames_t, cl.frames_theta_deg])
        cam = cl.camera if len(cl.camera) else np.zeros((0, 5))
        write_csv(tmp / "camera.csv", ["t", "X", "Y", "psi", "received_s"],
                  [cam[:, i] for i in range(5)])
        rows = cl.replans
        # each re-plan's compute time is the machine's: in run.json, not in replans.csv
        names = ["t", "t0", "iterations", "missed", "predicted_deviation_m"]
        cols = [np.array([float(r.get(k, np.nan)) if k != "missed" else float(bool(r.get(k)))
                          for r in rows]) for k in names]
        est = np.array([r["state"] for r in rows]) if rows else np.zeros((0, NX))
        fish_keys = list(rows[0]["fish"]) if rows else []
        fish = [np.array([r["fish"][k] for r in rows]) for k in fish_keys]
        status = [r["status"] for r in rows]
        header = names + ["status"] + [f"{k}_estimated" for k in
                                       ("X", "Y", "psi", "v_cx", "v_cy", "omega_z")] + \
            [f"{k}_estimated" for k in fish_keys]
        lines = [",".join(header)]
        for i in range(len(rows)):
            vals = [c[i] for c in cols]
            lines.append(",".join([*(("" if v != v else f"{v:.9g}") for v in vals), status[i],
                                   *(f"{v:.9g}" for v in est[i]),
                                   *(f"{f[i]:.9g}" for f in fish)]))
        (tmp / "replans.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
        write_summary(tmp, cl.summary, "closed_loop.json",
                      {"replans_compute_s": [float(r.get("compute_s", np.nan)) for r in rows]})
        if plots:
            from fishocp.results import plots as pl
            from fishocp.results.study_figures import closed_loop_figure

            pl.save(closed_loop_figure(cl), tmp / "closed_loop.png", figures)
    return out


#: closed_loop.csv's columns
CLOSED_LOOP_COLUMNS = ("t", "X", "Y", "psi", "X_desired", "Y_desired", "deviation_m",
                       "theta_deg", "X_open", "Y_open", "deviation_open_m")
