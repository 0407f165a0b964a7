"""Result objects: what every method returns, with one shape (as scipy's ``OdeResult``).

``status`` (a word), ``success``, ``feasible``, ``message``, ``t`` (the result's own time
grid [s]), ``sample(names, grid=...)`` (a mapping of numpy arrays; every result has the state
and the tail's :data:`STATE_SAMPLES`), ``to_summary()`` (what summary.json holds),
``to_dict()`` / ``from_dict()`` (the whole result as strict JSON data and back) and ``problem``
(what was solved, as python-control's results keep theirs).  A solver or integrator failure is a status,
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
from typing import ClassVar

import numpy as np

from fishocp.spec.problem import Problem
from fishocp.search.certificate import Verdicts

#: the statuses that are not a success, whatever the method
FAILED_STATUSES = ("undecided", "failed")
#: the sub-folder of a feasible path's result folder that holds the plan held inside for the
#: closed loop (fishocp.search.tightened: a result folder of its own)
TIGHTENED_DIR = "tightened"
#: the quantities every result's :meth:`Result.sample` gives (SI, rad): the state (13)-(16)
#: and the tail angle with its two derivatives
STATE_SAMPLES = ("X", "Y", "psi", "v_cx", "v_cy", "omega_z", "theta", "theta_dot",
                 "theta_ddot")


class Sampled:
    """What every result samples the same way (a mixin): :attr:`names`, :attr:`t` and
    :meth:`sample`; a subclass gives ``names``, ``t`` and ``_sample(t, extrapolate)``."""

    #: the quantities :meth:`sample` gives (every result gives :data:`STATE_SAMPLES`)
    names: ClassVar[tuple] = ()
    #: ``t``, the result's own time grid [s] (what its files tabulate), is each subclass's:
    #: a field or a property (not defined here, where a dataclass would take it for a
    #: default)

    def sample(self, names=None, grid=None, *, extrapolate: bool = False) -> dict:
        """The result's quantities on a time grid, as rockit's ``sample(expr, grid=)``.

        Parameters
        ----------
        names : str or sequence of str, optional
            Which quantities (default all of :attr:`names`); every result has
            :data:`STATE_SAMPLES`: X, Y [m], psi [rad], v_cx, v_cy [m/s], omega_z [rad/s],
            theta [rad], theta_dot [rad/s], theta_ddot [rad/s²].  Times in its place (a number
            or an array) are the grid: ``sample(t)`` is ``sample(grid=t)``.
        grid : float, array_like or "output", optional
            The times [s] (default "output": :attr:`t`).  Outside the result's span they are
            refused unless ``extrapolate``.
        extrapolate : bool
            Allow times outside the span (how each result continues is its own: a plan is held
            at its ends, a simulation integrates on).

        Returns
        -------
        dict
            ``"t"`` [s] and each name, numpy arrays of the grid's length.

        Raises
        ------
        ProblemError
            A name the result does not have (the message lists those it has), times that are
            not finite or leave the span.
        """
        from fishocp.errors import ProblemError

        if names is not None and not isinstance(names, str) and \
                not (isinstance(names, (list, tuple)) and all(isinstance(n, str) for n in names)):
            if grid is not None:
                raise ProblemError(None, "names", "give the names (strings) and the grid= "
                                   "times, not two grids")
            names, grid = None, names
        want = (names,) if isinstance(names, str) else tuple(names or self.names)
        bad = [n for n in want if n not in self.names]
        if bad:
            raise ProblemError(None, "names", f"{bad[0]!r} is not a quantity of this "
                               f"{type(self).__name__}; it has {', '.join(self.names)}")
        if grid is None or (isinstance(grid, str) and grid == "output"):
            t = self.t
        elif isinstance(grid, str):
            raise ProblemError(None, "grid", f"must be times [s] or 'output', got {grid!r}")
        else:
            t = grid
        t = self._times(t, float(self.t[-1]), extrapolate)
        values = self._sample(t, extrapolate)
        return {"t": t, **{n: np.asarray(values[n]) for n in want}}

    def _sample(self, t: np.ndarray, extrapolate: bool) -> dict:
        """Every quantity of :attr:`names` at the checked times ``t`` [s]."""
        raise NotImplementedError

    def _times(self, t, end_s: float, extrapolate: bool) -> np.ndarray:
        """``t`` [s] as a 1-d array (a scalar is one sample), refused outside [0, ``end_s``]
        unless ``extrapolate``."""
        from fishocp.errors import ProblemError
        from fishocp.model.parts import TIME_EPS_S

        t = np.atleast_1d(np.asarray(t, float))
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise ProblemError(None, "t", "must be finite times [s] (a number or a 1-d array)")
        if not extrapolate and t.size and (t.min() < -TIME_EPS_S or t.max() > end_s + TIME_EPS_S):
            raise ProblemError(None, "t", f"{t.min():g}...{t.max():g} s leaves the result's "
                               f"span [0, {end_s:g}] s; pass extrapolate=True to hold the "
                               "plan's ends (a simulation integrates on)")
        return t


@dataclass
class Result(Sampled):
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

        from fishocp.io.jsonio import to_jsonable
        return to_jsonable(copy.deepcopy(self.summary))

    # ------------------------------------------------------------------ the data model
    def to_dict(self) -> dict:
        """The result as plain JSON data, what :meth:`from_dict` rebuilds it from.

        Returns
        -------
        dict
            ``result`` (the class's name), ``status``, ``message``, ``summary`` (summary.json's
            content, the problem's document in it) and ``samples`` (``t`` [s] and every name of
            :attr:`names` on the result's grid :attr:`t`, lists; NaN as None), plus what the
            kind needs beyond them (an inverse's diagnostic arrays).  Strict JSON:
            ``json.dumps(result.to_dict(), allow_nan=False)`` holds.
        """
        from fishocp.io.jsonio import to_jsonable

        samples = {} if not self._has_samples() else self.sample()
        return to_jsonable({"result": type(self).__name__, "status": self.status,
                            "message": self.message, "summary": self.to_summary(),
                            "samples": samples, **self._extra_dict()})

    @classmethod
    def from_dict(cls, data: dict) -> "Result":
        """The result that :meth:`to_dict` wrote (of the class it names; on a subclass, that
        class only).

        Parameters
        ----------
        data : dict
            :meth:`to_dict`'s output, possibly through JSON.

        Returns
        -------
        Result
            Of the same class, status, message and summary; its problem rebuilt from the
            document in the summary; its samples equal at the grid's times (between them, a
            plan's states are not-a-knot cubic splines through them).

        Raises
        ------
        ProblemError
            Not a result's dict, or one of another class than asked for.
        """
        from fishocp.errors import ProblemError

        kinds = {k.__name__: k for k in (SolveResult, SimulationResult, InverseResult)}
        if not isinstance(data, dict) or data.get("result") not in kinds:
            raise ProblemError(None, "result", f"must be a result's to_dict() (result: one of "
                               f"{', '.join(kinds)}), got "
                               f"{data.get('result') if isinstance(data, dict) else type(data).__name__!r}")
        kind = kinds[data["result"]]
        if not issubclass(kind, cls):
            raise ProblemError(None, "result", f"holds a {kind.__name__}, not a {cls.__name__}")
        for key in ("status", "message", "summary"):
            if key not in data:
                raise ProblemError(None, key, f"missing from the {kind.__name__}'s dict")
        summary = dict(data["summary"])
        samples = {k: np.array([np.nan if v is None else v for v in col], float)
                   for k, col in (data.get("samples") or {}).items()}
        return kind._from_dict(data, summary, problem_of_summary(summary), samples)

    def _has_samples(self) -> bool:
        return True

    def _extra_dict(self) -> dict:
        return {}

    @classmethod
    def _from_dict(cls, data, summary, problem, samples):
        raise NotImplementedError

    def distance_to(self, track) -> dict:
        """How far a measured track (t, X, Y; a :class:`fishocp.identification.track.Track`) is from this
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


@dataclass(frozen=True)
class CertificateRecord(Verdicts):
    """A certificate as a result folder keeps it (summary.json's ``certificate``): what
    :func:`fishocp.load_result` gives as ``certificate``, with the figures of the in-memory
    :class:`fishocp.search.certificate.Certificate` — whether it holds, why, the frame rate
    [Hz], the re-simulated largest deviation [m] and when [s], the tolerance [m], the
    margins to each tail limit (deg, deg/s, deg/s²) and the violations — but not the
    re-simulation itself (``resim`` is None: run :func:`fishocp.export_servo` to redo it)."""

    ok: bool
    message: str
    rate_hz: float
    frames: int
    max_deviation_m: float
    time_of_max_deviation_s: float
    tolerance_m: float
    margins: dict
    violations: list
    resim: None = None

    @classmethod
    def from_summary(cls, c: dict | None) -> "CertificateRecord | None":
        if not c:
            return None
        return cls(bool(c["certified"]), str(c["message"]), float(c["frame_rate_hz"]),
                   int(c["frames"]), _number(c.get("max_deviation_resimulated_m")),
                   _number(c.get("time_of_max_deviation_s")), float(c["tolerance_m"]),
                   dict(c.get("limit_margins") or {}), list(c.get("violations") or []))


@dataclass
class SolveResult(Result):
    """The verdict of :func:`solve` and the plan behind it.

    ``tail`` is the tail law (``theta(t)``, ``theta_dot(t)``, ``theta_ddot(t)`` in rad,
    vectorised; a sinusoid also has ``offset_deg``, ``amplitude_deg``, ``frequency_hz``,
    ``phase_deg``); ``initial_state`` the state at t = 0 [X, Y, ψ, v_cx, v_cy, ω_z];
    ``certificate`` the re-simulation of its servo frames (:mod:`fishocp.search.certificate`).  A
    problem refused before solving (too large for the machine) has no plan: ``tail`` is None.
    """

    max_deviation_m: float = math.nan
    rms_deviation_m: float = math.nan
    tail: object = None
    initial_state: np.ndarray | None = None
    states: object = None                   # fishocp.transcribe.ocp.CollocatedStates
    certificate: object = None              # a Certificate; loaded: a CertificateRecord
    runup_s: float = 0.0                    # the path starts here [s] (servo clock)
    progress: object = None                 # free timing: s(t) [m] (a PiecewiseCubic)
    #: the result folder it was written to (:func:`fishocp.write_results`) or read from
    #: (:func:`fishocp.load_result`); None for a result only in memory
    folder: object = field(default=None, compare=False)
    #: an infeasible path's certified plan at the suggested speed (a SolveResult of the
    #: slower problem; written to the folder's ``suggested/``), None otherwise
    suggested: object = field(default=None, compare=False)
    #: a feasible path's plan held inside for the closed loop (a SolveResult of the problem
    #: with control.margin auto, fishocp.search.tightened; written to the folder's
    #: ``tightened/``), None otherwise
    tightened: object = field(default=None, compare=False)

    @classmethod
    def not_solved(cls, problem, summary: dict) -> "SolveResult":
        """The result of a problem refused before or without a plan (its summary says why):
        no tail, no states."""
        return cls(summary["status"], summary["message"], problem, summary)

    @classmethod
    def from_report(cls, problem, rep) -> "SolveResult":
        """The result of a search's report (:class:`fishocp.search.summary.SolveReport`): its
        plan's tail, states, certificate and, for a free timing, its progress s(t)."""
        tr, w = rep.tr, rep.nlp.w
        progress = None
        if tr.ocp.free_timing:
            from fishocp.model.tail import PiecewiseCubic
            progress = PiecewiseCubic.from_bspline(tr.progress_knots, tr.progress_coefs(w),
                                                   "progress")
        summary = rep.summary
        if rep.tightened_record is not None:     # the plan held inside for the closed loop
            summary = {**summary, "tightened_plan": {
                **rep.tightened_record,
                "folder": TIGHTENED_DIR if rep.tightened is not None else None}}
        return cls(rep.status, rep.message, problem, summary,
                   max_deviation_m=summary["max_deviation_m"],
                   rms_deviation_m=summary["rms_deviation_m"], tail=tr.tail_law(w),
                   initial_state=tr.initial_state(w), states=tr.states(w),
                   certificate=rep.certificate, runup_s=tr.ocp.score_from, progress=progress)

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

    def scored_desired(self, t, X, Y) -> tuple[np.ndarray, np.ndarray]:
        """The desired points (X, Y) [m] that a fish at (X, Y) [m] at the times ``t`` [s] of
        the servo clock is scored against: :meth:`desired` at ``t``, or for a free timing
        (whose path is the curve, its timing the plan's choice) the nearest point of the
        curve within :data:`fishocp.model.paths.CURVE_WINDOW_M` of arc length of it
        (:meth:`fishocp.model.paths.Geometry.nearest`).  NaN where nothing is scored."""
        from fishocp.model.paths import CURVE_WINDOW_M

        t = np.atleast_1d(np.asarray(t, float))
        Xd, Yd = self.desired(t)
        if self.progress is None:
            return Xd, Yd
        sv = np.where(np.isfinite(Xd), self.progress.theta(np.maximum(t, self.runup_s)),
                      np.nan)
        return self.problem.geometry.nearest(sv, X, Y, CURVE_WINDOW_M)

    names = STATE_SAMPLES + ("X_desired", "Y_desired", "residual_26", "s_m", "speed_m_s")

    @property
    def t(self) -> np.ndarray:
        """The plan's output grid [s]: 0 to :attr:`plan_s` at the problem's ``rate_hz`` (the
        times of solution.csv)."""
        from fishocp.sim.simulate import output_grid

        return output_grid(self.plan_s, self.problem.rate_hz)

    def _has_samples(self) -> bool:
        return self.states is not None

    @classmethod
    def _from_dict(cls, data, summary, problem, samples):
        from fishocp.results.export import law_from_summary
        from fishocp.model.tail import PiecewiseCubic

        states = tail = x0 = progress = None
        if summary.get("status") != "undecided" and "tail" in summary and "t" in samples:
            x = np.column_stack([samples[k] for k in ("X", "Y", "psi", "v_cx", "v_cy",
                                                      "omega_z")])
            states = TableStates(samples["t"], x)
            tail = law_from_summary(summary, samples)
            x0 = np.asarray(summary["initial_state"], float)
            s_m = samples.get("s_m")
            if s_m is not None and np.all(np.isfinite(s_m)):
                progress = PiecewiseCubic(samples["t"], s_m, source="solution.csv")
        return cls(data["status"], data["message"], problem, summary,
                   max_deviation_m=_number(summary.get("max_deviation_m")),
                   rms_deviation_m=_number(summary.get("rms_deviation_m")), tail=tail,
                   initial_state=x0, states=states,
                   certificate=CertificateRecord.from_summary(summary.get("certificate")),
                   runup_s=float(summary.get("runup_s") or 0.0), progress=progress)

    def _sample(self, t, extrapolate):
        """The plan at times ``t`` [s] of the servo clock (beyond ``plan_s`` the states are
        held at the ends): X, Y (the closest path), X_desired, Y_desired (NaN where unscored),
        the state, theta, theta_dot, theta_ddot, residual_26 [rad/s²] of (26); for a free timing
        s_m, the progress along the curve [m], and speed_m_s (NaN for a time-stamped path)."""
        if self.states is None:
            raise ValueError(f"an {self.status} solve without a plan has nothing to sample "
                             f"({self.message})")
        from fishocp.model.fish import FishModel
        from fishocp.transcribe.ocp import sample_plan

        m = self.problem.method
        s = sample_plan(self.states, self.tail, FishModel(self.problem.fish, eps_v=m["eps_v"],
                                                          eps_w=m["eps_w"]), t)
        Xd, Yd = self.desired(s["t"])
        out = {"X": s["x"][:, 0], "Y": s["x"][:, 1], "X_desired": Xd, "Y_desired": Yd}
        nan = np.full(len(t), np.nan)
        out["s_m"], out["speed_m_s"] = nan, nan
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

    names = STATE_SAMPLES

    @classmethod
    def _from_dict(cls, data, summary, problem, samples):
        from fishocp.model.fish import STATE_NAMES

        x = np.column_stack([samples[k] for k in STATE_NAMES])
        return cls(data["status"], data["message"], problem, summary, t=samples["t"], x=x,
                   theta=samples["theta"], theta_ddot=samples["theta_ddot"],
                   tail=problem.fixed_law())

    def _sample(self, t, extrapolate):
        """The motion at times ``t`` [s]: on the output grid as computed, elsewhere integrated
        again from the initial state (exact, not interpolated)."""
        from fishocp.model.fish import STATE_NAMES, FishModel
        from fishocp.sim.simulate import simulate as integrate

        i = np.clip(np.searchsorted(self.t, t), 0, len(self.t) - 1)
        if np.array_equal(self.t[i], t):             # all on the output grid: as computed
            x, th, thdd = self.x[i], self.theta[i], self.theta_ddot[i]
        else:
            at = np.union1d([0.0], t)
            r = integrate(FishModel(self.problem.fish), self.tail, self.x[0], at)
            keep = np.searchsorted(at, t)
            x, th, thdd = r.x[keep], r.theta[keep], r.theta_ddot[keep]
        out = {n: x[:, i] for i, n in enumerate(STATE_NAMES)}
        out.update(theta=th, theta_dot=self.tail.theta_dot(t), theta_ddot=thdd)
        return out


@dataclass
class InverseResult(Result):
    """The paper's closed-form inverse (23)-(29) of :func:`inverse` on the desired path;
    ``solution`` the arrays on the output grid (``fishocp.sim.inverse.ClosedFormSolution``)."""

    solution: object = None

    names = STATE_SAMPLES + ("consistency", "residual_26")

    @property
    def t(self) -> np.ndarray:
        """The inverse's output grid [s]."""
        return self.solution.t

    def _extra_dict(self) -> dict:
        import dataclasses

        return {"solution": dataclasses.asdict(self.solution)}

    @classmethod
    def _from_dict(cls, data, summary, problem, samples):
        from fishocp.sim.inverse import ClosedFormSolution

        sol = dict(data["solution"])
        arrays = {k: np.array([np.nan if v is None else v for v in sol[k]],
                              bool if k == "trusted" else float)
                  for k in ("t", "X", "Y", "psi", "omega_z", "theta", "theta_raw",
                            "theta_ddot", "consistency", "residual_26", "trusted")}
        solution = ClosedFormSolution(int(sol["status"]), sol["message"], **arrays,
                                      diagnostics=dict(sol.get("diagnostics") or {}))
        return cls(data["status"], data["message"], problem, summary, solution=solution)

    def _sample(self, t, extrapolate):
        """θ (23), θ̈ (24), ψ and ω_z of (27) at times ``t`` [s] (held at the ends beyond the
        grid): exact on the output grid, between its samples not-a-knot cubic splines through
        them (error O(h⁴) for a smooth solution; θ̇ the derivative of θ's spline, as the
        consistency check takes it).  X, Y are the desired path's, exact; v_cx, v_cy its
        velocity in the body frame at the heading ψ."""
        from scipy.interpolate import CubicSpline

        s = self.solution
        tc = np.clip(t, s.t[0], s.t[-1])
        spl = {n: CubicSpline(s.t, getattr(s, n)) for n in ("psi", "omega_z", "theta",
                                                              "theta_ddot")}
        out = {n: f(tc) for n, f in spl.items()}
        out["theta_dot"] = spl["theta"](tc, 1)
        for n in ("consistency", "residual_26"):
            v = np.asarray(getattr(s, n), float)
            ok = np.isfinite(v)
            out[n] = (np.interp(tc, s.t[ok], v[ok]) if ok.sum() >= 2 else np.full(len(t), np.nan))
        p = self.problem.path(tc)
        c, sn = np.cos(out["psi"]), np.sin(out["psi"])
        out.update(X=p.X, Y=p.Y, v_cx=c * p.X_dot + sn * p.Y_dot, v_cy=-sn * p.X_dot + c * p.Y_dot)
        on = np.searchsorted(s.t, tc).clip(0, len(s.t) - 1)
        exact = s.t[on] == tc                       # on the grid: the values as computed
        for n in ("psi", "omega_z", "theta", "theta_ddot", "consistency", "residual_26"):
            out[n] = np.where(exact, np.asarray(getattr(s, n), float)[on], out[n])
        return out


def _number(v) -> float:
    return math.nan if v is None else float(v)


def problem_of_summary(summary: dict) -> Problem:
    """The problem a result solved, rebuilt from the document its summary keeps
    (:meth:`fishocp.spec.problem.Problem.header`); relative file names in it are read from where the
    problem file was."""
    from pathlib import Path

    from fishocp.errors import ProblemError
    from fishocp.spec.problem import problem_from_document

    if "problem_document" not in summary:
        raise ProblemError("summary.json", "problem_document", "missing: this result was "
                           "written by a fishocp that did not keep the problem in it; run it "
                           "again")
    where = Path(summary.get("problem_dir") or ".") / (summary.get("problem_file") or
                                                        "problem.yaml")
    return problem_from_document(summary["problem_document"], where)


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
