"""Result objects: what every method returns, with one shape (as scipy's ``OdeResult``).

``status`` (a word), ``success``, ``message``, ``sample(t)`` (a mapping of numpy arrays at
the times ``t`` [s]), ``to_summary()`` (what summary.json holds) and ``problem`` (what was
solved, as python-control's results keep theirs).  A solver or integrator failure is a status,
never an exception.  Results are plain data (numpy arrays, tail-law objects, the problem) and
pickle, so a distributed executor can ship them between processes.

=================  =========================================  ==================================
result             ``status``                                 ``success``
=================  =========================================  ==================================
SolveResult        "feasible" | "infeasible" | "undecided"    the verdict was decided (not
                                                              "undecided")
SimulationResult   "done" | "failed"                          integrated
InverseResult      "done" | "failed"                          (27) integrated
=================  =========================================  ==================================
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .problem import Problem

#: the statuses that are not a success, whatever the method
FAILED_STATUSES = ("undecided", "failed")


@dataclass
class Result:
    """What every method returns (module docstring)."""

    status: str
    message: str
    problem: Problem
    summary: dict = field(repr=False)

    @property
    def success(self) -> bool:
        """The method did its job (a verdict was decided; an integration finished) — an
        ``infeasible`` verdict is a success; see :attr:`feasible`."""
        return self.status not in FAILED_STATUSES

    @property
    def feasible(self) -> bool:
        """The verdict is ``feasible`` (a certificate): a solve's; False for every other
        status and every other method."""
        return self.status == "feasible"

    def to_summary(self) -> dict:
        """What summary.json holds (JSON types; a copy)."""
        import copy

        from .folders import to_jsonable
        return to_jsonable(copy.deepcopy(self.summary))

    def sample(self, t, *, extrapolate: bool = False) -> dict:
        raise NotImplementedError

    def _times(self, t, end_s: float, extrapolate: bool) -> np.ndarray:
        """``t`` [s] as a 1-d array (a scalar is one sample), refused outside [0, ``end_s``]
        unless ``extrapolate``."""
        from .errors import ProblemError
        from .spec import TIME_EPS_S

        t = np.atleast_1d(np.asarray(t, float))
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise ProblemError(None, "t", "must be finite times [s] (a number or a 1-d array)")
        if not extrapolate and t.size and (t.min() < -TIME_EPS_S or t.max() > end_s + TIME_EPS_S):
            raise ProblemError(None, "t", f"{t.min():g}...{t.max():g} s leaves the result's "
                               f"span [0, {end_s:g}] s; pass extrapolate=True to hold the "
                               "plan's ends (a simulation integrates on)")
        return t

    def distance_to(self, track) -> dict:
        """How far a measured track (t, X, Y; a :class:`fishocp.identify.Track`) is from this
        result's centre of mass at the track's times within the horizon: ``rms_m``,
        ``max_m`` and ``samples`` (None when fewer than 2 samples fall in the horizon)."""
        inside = (track.t >= 0) & (track.t <= self.problem.horizon_s)
        out = {"track": track.source, "samples": int(inside.sum()), "rms_m": None,
               "max_m": None}
        if inside.sum() >= 2:
            s = self.sample(track.t[inside])
            d = np.hypot(s["X"] - track.X[inside], s["Y"] - track.Y[inside])
            out.update(rms_m=float(np.sqrt(np.mean(d ** 2))), max_m=float(d.max()))
        return out


@dataclass
class SolveResult(Result):
    """The verdict of :func:`solve` and the plan behind it.

    ``tail`` is the tail law (``theta(t)``, ``theta_dot(t)``, ``theta_ddot(t)`` in rad,
    vectorised; a sinusoid also has ``offset_deg``, ``amplitude_deg``, ``frequency_hz``,
    ``phase_deg``); ``initial_state`` the state at t = 0 [X, Y, ψ, v_cx, v_cy, ω_z];
    ``certificate`` the re-simulation of its servo frames (:mod:`fishocp.certificate`).  A
    problem refused before solving (too large for the machine) has no plan: ``tail`` is None.
    """

    max_deviation_m: float = math.nan
    rms_deviation_m: float = math.nan
    tail: object = None
    initial_state: np.ndarray | None = None
    states: object = None                   # fishocp.ocp.CollocatedStates
    certificate: object = None              # fishocp.certificate.Certificate
    runup_s: float = 0.0                    # the path starts here [s] (servo clock)
    progress: object = None                 # free timing: s(t) [m] (a PiecewiseCubic)

    @property
    def plan_s(self) -> float:
        """How long the plan (and the servo file) runs [s]: the run-up and the path."""
        return self.runup_s + self.problem.horizon_s

    def desired(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The desired point (X, Y) [m] at times ``t`` [s] of the servo clock; NaN where
        nothing is scored (the run-up; a free timing's fish past the curve's end)."""
        t = np.atleast_1d(np.asarray(t, float))
        early = t < self.runup_s - 1e-9
        if self.progress is not None:
            g = self.problem.geometry
            sv = np.where(early, 0.0, self.progress.theta(np.maximum(t, self.runup_s)))
            X, Y = g.point(sv)
            early = early | (sv > g.length * (1 + 1e-9) + 1e-12)
        else:
            p = self.problem.path(np.maximum(t - self.runup_s, 0.0))
            X, Y = p.X.copy(), p.Y.copy()
        X, Y = np.array(X, float), np.array(Y, float)
        X[early], Y[early] = np.nan, np.nan
        return X, Y

    def sample(self, t, *, extrapolate: bool = False) -> dict:
        """The plan at times ``t`` [s] (from the first servo frame, within ``plan_s``; beyond
        it only with ``extrapolate``, the states then held at the ends): X, Y (the closest
        path), X_desired, Y_desired (NaN where unscored), psi, v_cx, v_cy, omega_z, theta,
        theta_dot, theta_ddot, residual_26 (SI, rad); for a free timing s_m, the progress
        along the curve [m], and speed_m_s."""
        if self.states is None:
            raise ValueError(f"an {self.status} solve without a plan has nothing to sample "
                             f"({self.message})")
        from .model import FishModel
        from .ocp import sample_plan

        m = self.problem.method
        t = self._times(t, self.plan_s, extrapolate)
        s = sample_plan(self.states, self.tail, FishModel(self.problem.fish, eps_v=m["eps_v"],
                                                          eps_w=m["eps_w"]), t)
        Xd, Yd = self.desired(s["t"])
        out = {"t": s["t"], "X": s["x"][:, 0], "Y": s["x"][:, 1], "X_desired": Xd,
               "Y_desired": Yd}
        if self.progress is not None:
            tt = np.maximum(s["t"], self.runup_s)
            early = s["t"] < self.runup_s
            out["s_m"] = np.where(early, 0.0, self.progress.theta(tt))
            out["speed_m_s"] = np.where(early, 0.0, self.progress.theta_dot(tt))
        out.update({n: s["x"][:, i] for i, n in enumerate(("psi", "v_cx", "v_cy", "omega_z"),
                                                          start=2)})
        out.update({k: s[k] for k in ("theta", "theta_dot", "theta_ddot", "residual_26")})
        return out


@dataclass
class SimulationResult(Result):
    """The direct dynamics (13)-(16) of :func:`simulate`: ``t`` [s], ``x`` (len(t) × 6),
    ``theta``, ``theta_ddot`` on the output grid; ``tail`` the law that drove it."""

    t: np.ndarray = None
    x: np.ndarray = None
    theta: np.ndarray = None
    theta_ddot: np.ndarray = None
    tail: object = None

    def sample(self, t, *, extrapolate: bool = False) -> dict:
        """The motion at times ``t`` [s] within the horizon (beyond it with ``extrapolate``):
        on the output grid as computed, elsewhere integrated again from the initial state
        (exact, not interpolated)."""
        from .model import STATE_NAMES, FishModel
        from .simulate import simulate as integrate

        t = self._times(t, float(self.t[-1]), extrapolate)
        i = np.clip(np.searchsorted(self.t, t), 0, len(self.t) - 1)
        if np.array_equal(self.t[i], t):             # all on the output grid: as computed
            x, th, thdd = self.x[i], self.theta[i], self.theta_ddot[i]
        else:
            grid = np.union1d([0.0], t)
            r = integrate(FishModel(self.problem.fish), self.tail, self.x[0], grid)
            keep = np.searchsorted(grid, t)
            x, th, thdd = r.x[keep], r.theta[keep], r.theta_ddot[keep]
        out = {"t": t, **{n: x[:, i] for i, n in enumerate(STATE_NAMES)}}
        out.update(theta=th, theta_dot=self.tail.theta_dot(t), theta_ddot=thdd)
        return out


@dataclass
class InverseResult(Result):
    """The paper's closed-form inverse (23)-(29) of :func:`inverse` on the desired path;
    ``solution`` the arrays on the output grid (``fishocp.inverse.ClosedFormSolution``)."""

    solution: object = None

    def sample(self, t, *, extrapolate: bool = False) -> dict:
        """θ (23), θ̈ (24), ψ and ω_z of (27) and the path at times ``t`` [s] within the
        horizon (``extrapolate``: held at the ends), interpolated linearly between the
        output-grid samples."""
        s = self.solution
        t = self._times(t, float(s.t[-1]), extrapolate)
        names = ("X", "Y", "psi", "omega_z", "theta", "theta_ddot", "consistency")
        return {"t": t, **{n: np.interp(t, s.t, getattr(s, n)) for n in names}}


class ServoFrames:
    """Servo frames: ``t`` [s], ``theta_deg`` [deg] and, with a calibration, ``pulse_us``
    [µs] (None without a calibration); ``rate_hz``; ``clipped`` (the frames clipped: time,
    value, limit).  Unpacks as ``t, theta_deg`` always (two values, calibrated or not; the
    pulses are the attribute) and reads as a mapping."""

    def __init__(self, t, theta_deg, pulse_us, rate_hz, clipped):
        self.t, self.theta_deg, self.pulse_us = t, theta_deg, pulse_us
        self.rate_hz, self.clipped = rate_hz, clipped

    def __iter__(self):
        yield self.t
        yield self.theta_deg

    def __getitem__(self, key):
        return getattr(self, key)

    def keys(self):
        return ["t", "theta_deg"] + (["pulse_us"] if self.pulse_us is not None else [])


class TableStates:
    """A plan's body states read back from its table (solution.csv): each state a not-a-knot
    cubic spline through the table's samples, its derivative that spline's (what
    :func:`fishocp.load_result` gives a solve result in place of the collocation
    polynomials; exact at the samples)."""

    def __init__(self, t, x):
        from scipy.interpolate import CubicSpline

        self.t0, self.t_end = float(t[0]), float(t[-1])
        self.spline = CubicSpline(np.asarray(t, float), np.asarray(x, float), axis=0)

    def __call__(self, t):
        t = np.clip(np.asarray(t, float), self.t0, self.t_end)
        return self.spline(t), self.spline(t, 1)
