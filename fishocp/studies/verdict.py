"""The closed-loop verdict (``fishocp check --closed-loop``): does a certified plan hold in the
tank, with the camera's feedback, for the fish the model may be off from?  Its evidence is a
closed-loop study (:func:`fishocp.studies.core.closed_loop_study`): true fish drawn from a
Latin hypercube, each seen by a camera of its own seed, each executed tail re-simulated and
scored against the tolerance and every constraint of the problem."""
from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from fishocp.errors import ProblemError

#: the fish's uncertainty a closed-loop verdict draws from by default: each of these
#: parameters within ± this fraction of the plan's own.  The paper's fish, identified again
#: from a tracked run, moved its drag coefficient by 15 % (C_D 2.44 -> 2.074, Fig. 3); 20 %
#: covers that with room
DEFAULT_UNCERTAINTY = {"C_D": 0.2}
#: true fish (and camera seeds) of a closed-loop verdict by default: with all 16 within the
#: tolerance the fraction of such fish that are is at least 79 % at 95 % confidence
#: (Clopper-Pearson)
DEFAULT_SAMPLES = 16


@dataclass
class ClosedLoopVerdict:
    """A closed-loop verdict: ``status`` "feasible" (every true fish of the study within the
    tolerance, every constraint kept, the executed tail within its limits), "infeasible" (at
    least one not), "undecided" (the plan is not certified open loop, or the study did not
    finish); ``message`` its line; ``cases`` the study's true fish, ``within`` those within
    the tolerance, ``fraction_ci95`` the 95 % confidence interval of the fraction of such fish
    within it, ``worst`` the worst case (its parameters and largest deviation [m]),
    ``constraints_kept`` and ``tail_within_limits`` the cases that kept them, ``failed`` the
    cases whose true fish could not be simulated, ``sample`` the ranges drawn from, and
    ``study`` its :class:`fishocp.studies.core.StudyResult` (None when not run)."""

    status: str
    message: str
    cases: int = 0
    within: int = 0
    fraction_ci95: list = field(default_factory=list)
    worst: dict | None = None
    constraints_kept: int = 0
    tail_within_limits: int = 0
    failed: int = 0
    sample: dict = field(default_factory=dict)
    study: object = field(default=None, repr=False, compare=False)

    @property
    def feasible(self) -> bool:
        return self.status == "feasible"

    def to_dict(self) -> dict:
        """What a JSON file of the verdict holds (SI units: the worst deviation in m)."""
        return {"status": self.status, "message": self.message, "cases": self.cases,
                "within_tolerance": self.within, "fraction_ci95": self.fraction_ci95,
                "worst_case": self.worst, "constraints_kept": self.constraints_kept,
                "tail_within_limits": self.tail_within_limits, "failed": self.failed,
                "sample": self.sample}


def default_sample(fish: dict) -> list[str]:
    """``--sample`` ranges for the fish's uncertainty (:data:`DEFAULT_UNCERTAINTY`) around
    ``fish``'s own parameters."""
    return [f"fish.{k}={fish[k] * (1 - f):.6g}:{fish[k] * (1 + f):.6g}"
            for k, f in DEFAULT_UNCERTAINTY.items()]


def check_options(fish: dict, sample=(), samples: int = DEFAULT_SAMPLES,
                  seed: int = 0) -> list:
    """The study's true fish checked before any work: ``sample``'s ranges (default
    :func:`default_sample` of ``fish``), ``samples`` and ``seed``; the ranges, parsed."""
    from types import SimpleNamespace

    from fishocp.studies.cases import Sample, latin_hypercube, robust_cases

    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ProblemError(None, "--samples", f"must be a whole number >= 1, got {samples!r}")
    parsed = [s if isinstance(s, Sample) else Sample.parse(s)
              for s in (sample or default_sample(fish))]
    # each range's ends as fish, validated as a problem file's fish: section would be
    robust_cases(SimpleNamespace(fish=fish), latin_hypercube(parsed, 2, seed) +
                 [{s.key: s.lo for s in parsed}, {s.key: s.hi for s in parsed}])
    return parsed


def closed_loop_verdict(result, *, sample=(), samples: int = DEFAULT_SAMPLES, seed: int = 0,
                        camera=None, replan_hz: float | None = None,
                        horizon_s: float | None = None, out=None,
                        scheduler: str | None = None, workers: int | None = None,
                        progress=None) -> ClosedLoopVerdict:
    """Whether a certified plan holds closed loop, for the camera and the fish's uncertainty.

    Parameters
    ----------
    result : SolveResult or path-like
        A solve's result (in memory, or its folder).  Only a plan certified open loop
        ("feasible") is studied; any other is "undecided".
    sample : sequence of str
        The true fish's ranges, ``"fish.KEY=LO:HI"`` each (default :func:`default_sample`:
        C_D within ±20 % of the plan's).
    samples : int
        True fish of the Latin hypercube, each with a camera of its own seed (``seed`` plus
        its index).
    seed : int
        The hypercube's and the first camera's seed.
    camera : fishocp.control.camera.Camera, optional
        The camera (default the paper's: 30 Hz, 0.1 s latency, 1 mm noise, of seed
        ``seed``); case i's is this one with its seed plus i.
    replan_hz, horizon_s : float, optional
        The controller's re-plan rate [Hz] and horizon [s] (default its own).
    out : path-like, optional
        Where the study's folder is kept (default a temporary folder, removed after).
    scheduler, workers
        The Dask cluster (:func:`fishocp.studies.core.closed_loop_study`).
    progress
        True (a bar on stderr), a callable, or None.

    Returns
    -------
    ClosedLoopVerdict

    Raises
    ------
    ProblemError
        A bad sample range, sample count or seed, before any case runs.
    """
    from fishocp.studies.core import closed_loop_study

    if isinstance(result, (str, Path)):
        from fishocp.api import load_result

        result = load_result(result)
    status = getattr(result, "status", None)
    if status != "feasible":
        return ClosedLoopVerdict("undecided", "no closed-loop verdict: the plan is not "
                                 f"certified open loop ({status}); a closed loop needs a "
                                 "certified plan to follow")
    sample = check_options(result.problem.fish.as_dict(), sample, samples, seed)
    if camera is None:
        from fishocp.control.camera import Camera

        camera = Camera(seed=seed)
    with tempfile.TemporaryDirectory(prefix="fishocp-closed-loop-") as tmp:
        study = closed_loop_study(result, sample=sample, samples=samples, seed=seed,
                                  camera=camera, replan_hz=replan_hz, horizon_s=horizon_s,
                                  out=Path(out) if out is not None else Path(tmp) / "study",
                                  scheduler=scheduler, workers=workers, progress=progress,
                                  plots=out is not None)
    if out is None:
        study.folder = None                       # removed with the temporary folder
    return _verdict(study)


def _verdict(study) -> ClosedLoopVerdict:
    """The verdict of a finished (or interrupted) closed-loop study: its findings
    (:func:`fishocp.studies.findings._closed_loop_findings`: the worst case, the cases that
    kept every constraint and the tail's limits), with a true fish that could not be
    simulated counted as outside the tolerance."""
    from fishocp.studies.findings import clopper_pearson

    s = study.summary
    rows = study.rows
    ranges = s.get("latin_hypercube", {})
    shown = ", ".join(f"{k} {lo:g} ... {hi:g}" for k, (lo, hi) in ranges.items())
    cam = s.get("camera", {})
    cam_text = (f"the camera ({cam.get('rate_hz', float('nan')):g} Hz, "
                f"{cam.get('latency_s', float('nan')):g} s latency, "
                f"{cam.get('noise_m', float('nan')) * 1e3:g} mm noise)")
    n = len(rows)
    done = [r for r in rows if r["status"] == "done"]
    failed = n - len(done)
    within = sum(bool(r.get("within_tolerance")) for r in done)
    kept, tail_ok = s.get("constraints_kept", 0), s.get("tail_within_limits", 0)
    tol = s.get("tolerance_m", float("nan"))
    if not study.success or n < s.get("cases", n):
        return ClosedLoopVerdict("undecided", f"no closed-loop verdict: the study stopped "
                                 f"after {n} of {s.get('cases', n)} true fish ({study.message})",
                                 n, within, [], None, kept, tail_ok, failed, ranges, study)
    ci = clopper_pearson(within, n)
    worst = s.get("worst_case")
    ok = within == n and kept == n and tail_ok == n
    head = ("feasible closed loop" if ok else "infeasible closed loop")
    msg = (f"{head} for {cam_text} and the fish's uncertainty ({shown}; {n} true fish, "
           f"camera seeds {s.get('camera', {}).get('seed', 0)} ... "
           f"{s.get('camera', {}).get('seed', 0) + n - 1}): {within} of {n} within the "
           f"{tol * 1e3:g} mm tolerance (95 % confidence {ci[0]:.0%} ... {ci[1]:.0%} of such "
           "fish)")
    if worst is not None:
        vals = ", ".join(f"{k}={v:.4g}" for k, v in worst["values"].items())
        msg += f", worst {worst['max_deviation_m'] * 1e3:.3g} mm at {vals}"
    msg += (f"; every constraint kept in {kept} of {n}, the executed tail within its limits "
            f"in {tail_ok} of {n}")
    if failed:
        msg += f"; {failed} true fish could not be simulated (counted as outside)"
    return ClosedLoopVerdict("feasible" if ok else "infeasible", msg, n, within, ci, worst,
                             kept, tail_ok, failed, ranges, study)
