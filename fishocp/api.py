"""The Python API: what the command line does, in memory.

>>> import fishocp
>>> problem = fishocp.load_problem("problems/circle.yaml")      # or a dict with the same keys
>>> result = fishocp.solve(problem)                             # writes nothing, prints nothing
>>> result.status, result.max_deviation_m                       # doctest: +SKIP
('feasible', 0.00457...)
>>> frames = fishocp.servo_frames(result)                       # t [s], theta_deg
>>> fishocp.write_results(result, "results/circle")            # the folder `fishocp solve` writes

Every method returns a result with one shape (as scipy's ``OdeResult``): ``status`` (a word),
``success``, ``message``, ``sample(t)`` (a mapping of numpy arrays at the times ``t`` [s]) and
``to_summary()`` (what summary.json holds).  A solver or integrator failure is a status,
never an exception; bad input raises :class:`~fishocp.errors.ProblemError` (a ValueError).
Results are plain data (numpy arrays, tail-law objects, the problem) and pickle, so a
distributed executor can ship them between processes.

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
from pathlib import Path

import numpy as np

from .errors import ProblemError
from .problem import Problem
from .problem import load_problem as _load


def load_problem(source) -> Problem:
    """A validated problem from a YAML file's path or a dict with the same keys (see the
    README's key table).  Raises :class:`~fishocp.errors.ProblemError` naming the key."""
    if isinstance(source, Problem):
        return source
    return _load(source)


# ============================================================================ result objects
@dataclass
class Result:
    """What every method returns (module docstring)."""

    status: str
    message: str
    problem: Problem
    summary: dict = field(repr=False)

    @property
    def success(self) -> bool:
        return self.status not in ("undecided", "failed")

    def to_summary(self) -> dict:
        """What summary.json holds (JSON types; a copy)."""
        import copy

        from .results import to_jsonable
        return to_jsonable(copy.deepcopy(self.summary))

    def sample(self, t) -> dict:
        raise NotImplementedError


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

    def sample(self, t) -> dict:
        """The plan at times ``t`` [s]: X, Y (the closest path), X_desired, Y_desired, psi,
        v_cx, v_cy, omega_z, theta, theta_dot, theta_ddot, residual_26 (SI, rad)."""
        if self.states is None:
            raise ValueError(f"an {self.status} solve without a plan has nothing to sample "
                             f"({self.message})")
        from .model import FishModel
        from .ocp import sample_plan

        m = self.problem.method
        s = sample_plan(self.states, self.tail, FishModel(self.problem.fish, eps_v=m["eps_v"],
                                                          eps_w=m["eps_w"]), t)
        desired = self.problem.path(s["t"])
        out = {"t": s["t"], "X": s["x"][:, 0], "Y": s["x"][:, 1], "X_desired": desired.X,
               "Y_desired": desired.Y}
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

    def sample(self, t) -> dict:
        """The motion at times ``t`` [s] within the horizon: on the output grid as computed,
        elsewhere integrated again from the initial state (exact, not interpolated)."""
        from .model import STATE_NAMES, FishModel
        from .simulate import simulate as integrate

        t = np.atleast_1d(np.asarray(t, float))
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

    def sample(self, t) -> dict:
        """θ (23), θ̈ (24), ψ and ω_z of (27) and the path at times ``t`` [s], interpolated
        linearly between the output-grid samples."""
        s = self.solution
        t = np.asarray(t, float)
        names = ("X", "Y", "psi", "omega_z", "theta", "theta_ddot", "consistency")
        return {"t": t, **{n: np.interp(t, s.t, getattr(s, n)) for n in names}}


# ============================================================================ the methods
def solve(problem, *, progress=None, verbose: bool = False,
          crosscheck: bool = True) -> SolveResult:
    """Decide the problem's feasibility and find the closest path and the tail profile
    (:mod:`fishocp.feasibility`); in memory: writes nothing, and prints nothing unless
    ``progress`` is True (lines on stderr) or a callable (given each line); ``verbose`` shows
    Ipopt's own log; ``crosscheck`` runs the paper's closed-form method on the desired and the
    closest path too (summary's ``crosscheck``; `fishocp check` skips it).  Never raises for a
    solver failure (status "undecided")."""
    from .solution import NotSolved, solve_problem

    problem = load_problem(problem)
    try:
        rep = solve_problem(problem, verbose=verbose, progress=progress,
                            with_crosscheck=crosscheck)
    except NotSolved as exc:
        return SolveResult(exc.summary["status"], exc.summary["message"], problem, exc.summary)
    tr, w = rep.tr, rep.nlp.w
    return SolveResult(rep.status, rep.message, problem, rep.summary,
                       max_deviation_m=rep.summary["max_deviation_m"],
                       rms_deviation_m=rep.summary["rms_deviation_m"], tail=tr.tail_law(w),
                       initial_state=tr.initial_state(w), states=tr.states(w),
                       certificate=rep.certificate)


def simulate(problem) -> SimulationResult:
    """The direct dynamics of the problem's tail law from its initial state (Fig. 3)."""
    from .runs import simulate_problem

    return simulate_problem(load_problem(problem))


def inverse(problem) -> InverseResult:
    """The paper's closed-form inverse on the problem's path, with its diagnostics."""
    from .runs import inverse_problem

    return inverse_problem(load_problem(problem))


class ServoFrames:
    """Servo frames: ``t`` [s], ``theta_deg`` [deg] and, with a calibration, ``pulse_us``
    [µs]; ``rate_hz``; ``clipped`` (the frames clipped: time, value, limit).  Unpacks as
    ``t, theta_deg`` (and ``pulse_us`` when calibrated) and reads as a mapping."""

    def __init__(self, t, theta_deg, pulse_us, rate_hz, clipped):
        self.t, self.theta_deg, self.pulse_us = t, theta_deg, pulse_us
        self.rate_hz, self.clipped = rate_hz, clipped

    def __iter__(self):
        yield self.t
        yield self.theta_deg
        if self.pulse_us is not None:
            yield self.pulse_us

    def __getitem__(self, key):
        return getattr(self, key)

    def keys(self):
        return ["t", "theta_deg"] + (["pulse_us"] if self.pulse_us is not None else [])


def servo_frames(result: SolveResult, *, rate_hz: float | None = None,
                 calibration: dict | None = None, clip: bool = False) -> ServoFrames:
    """The servo frames of a solve's tail law (not re-read from a file): at ``rate_hz``
    (default the problem's ``export.rate_hz``, else 50 Hz), from t = 0 to the first frame at
    or after the horizon; ``calibration`` (default the problem's) adds pulse widths.  Checked as
    `fishocp export` checks them (:func:`fishocp.export.check_frames`): a frame outside the
    stall bounds or the pulse range raises ProblemError unless ``clip``; one that needs more
    than the servo speed limit always does."""
    from .export import DEFAULT_EXPORT, check_frames
    from .servo import MAX_RATE_HZ, MIN_RATE_HZ, frames

    if result.tail is None:
        raise ProblemError(result.problem.file, "status", f"the solve was {result.status} "
                           "without a plan; there are no frames")
    e = result.problem.export or DEFAULT_EXPORT
    rate = float(rate_hz if rate_hz is not None else e["rate_hz"])
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise ProblemError(result.problem.file, "rate_hz", f"must be in [{MIN_RATE_HZ:g}, "
                           f"{MAX_RATE_HZ:g}] Hz, got {rate:g}")
    cal = calibration if calibration is not None else e["calibration"]
    t, th = frames(result.tail, result.problem.horizon_s, rate)
    tail = result.problem.tail
    th, pulses, clipped, _ = check_frames(
        t, np.degrees(th), stall_deg=[math.degrees(tail.stall_min), math.degrees(tail.stall_max)],
        max_rate_deg_s=None if tail.max_rate is None else math.degrees(tail.max_rate),
        calibration=cal, clip=clip, where=result.problem.file)
    return ServoFrames(t, th, pulses, rate, clipped)


def write_results(result: Result, folder, *, plots: bool = True) -> Path:
    """Write ``result`` as the command line does: the same files in the same atomic folder
    (``fishocp solve``'s solution.csv byte for byte), refusing a folder that is neither new,
    empty nor an earlier result.  Returns the folder."""
    from . import runs

    folder = Path(folder)
    writer = {SolveResult: runs.write_solution, SimulationResult: runs.write_simulation,
              InverseResult: runs.write_inverse}[type(result)]
    writer(result, folder, plots=plots)
    return folder


def plot(result: Result) -> dict:
    """The figures of a result as matplotlib figures by name ("path", "tail" or "states" or
    "inverse"); matplotlib is imported here, never by ``import fishocp``; nothing is shown."""
    from . import plots

    return plots.figures(result)
