"""The Python API: what the command line does, in memory.

>>> import fishocp
>>> problem = fishocp.load_problem("problems/circle.yaml")      # or a dict with the same keys
>>> result = fishocp.solve(problem)                             # writes nothing, prints nothing
>>> result.status, result.max_deviation_m                       # doctest: +SKIP
('feasible', 0.00457...)
>>> frames = fishocp.servo_frames(result)                       # t [s], theta_deg
>>> fishocp.write_results(result, "results/circle")            # the folder `fishocp solve` writes

Every method returns a result of :mod:`fishocp.results.records` (status / success / message /
``sample(t)`` / ``to_summary()``, as scipy's ``OdeResult``): a solver or integrator failure is
a status, never an exception; bad input raises :class:`~fishocp.errors.ProblemError` (a
ValueError).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fishocp.errors import ProblemError
from fishocp.spec.problem import Problem
from fishocp.spec.problem import load_problem as _load
from fishocp.results.records import (InverseResult, Result, ServoFrames, SimulationResult,  # noqa: F401
                      SolveResult)
from fishocp.results.output import _check_result, _memory_only, check_figures, read_tracks


def load_problem(source) -> Problem:
    """A validated problem (the README's key table; `fishocp keys`).

    Parameters
    ----------
    source : str, path-like, dict or Problem
        A YAML problem file, or a dict with the same keys (relative file names then read from
        the working folder); a Problem is returned as it is.

    Returns
    -------
    Problem

    Raises
    ------
    ProblemError
        Bad input: the file, the key and what is allowed (a ValueError).
    """
    if isinstance(source, Problem):
        return source
    return _load(source)


# ============================================================================ the methods
def solve(problem, *, progress=None, verbose: bool = False,
          crosscheck: bool = True, suggest: bool = True, executor=None,
          workers: int | None = None, closest: bool = True,
          cache: bool = False, tightened: bool = True) -> SolveResult:
    """Decide the problem's feasibility and find the closest path and the tail profile
    (:mod:`fishocp.search.feasibility`: the collocation NLP of (13)-(16) with (26) as an equality),
    in memory: it writes nothing.

    Parameters
    ----------
    problem : Problem, str, path-like or dict
        What :func:`load_problem` takes.
    progress : bool or callable, optional
        True: progress lines on stderr; a callable: given each line; None: silent.
    verbose : bool
        Show Ipopt's own log.
    crosscheck : bool
        Run the paper's closed-form method (23)-(29) on the desired and the closest path too
        (summary's ``crosscheck``; `fishocp check` skips it).
    suggest : bool
        For an infeasible time-stamped path, search the fastest speed at which it is certified
        (summary's ``suggestion``).
    executor : dask.distributed.Client or executor, optional
        Runs the search's further starts in parallel (any executor with ``submit``), with the
        same verdict and tail as in process.
    workers : int, optional
        How many of the executor's workers (default all of a client's).  Without an
        executor: how many processes the search's starts run in at a time (default one per
        core; 1: in this process only, one after another).
    closest : bool
        A solve (``False``: `fishocp check`): past a geometric fact (a path through an
        obstacle's or a wall's margin) plan the closest path around it, and keep an infeasible
        verdict's certified suggestion as ``result.suggested``.  Either way a certified plan
        is carried on to the closest one, so check and solve give the same deviation.
    cache : bool
        Continue from this problem's search where one was kept (:mod:`fishocp.runtime.cache`: the same
        problem, files and code), and keep this one; the command line does (``--no-cache``
        does not).  False (the default): nothing is read or written.
    tightened : bool
        A certified plan gets the plan held inside for the closed loop beside it
        (:mod:`fishocp.search.tightened`: ``control.margin: auto``, from the certified plan),
        as ``result.tightened`` where it is certified (unless the problem's
        ``control.tightened_plan`` is false, or its ``control.margin`` holds the plan inside
        already).  `fishocp solve` makes it, `fishocp check` only with ``--closed-loop``;
        the studies solve without it.

    Returns
    -------
    SolveResult
        ``status`` "feasible" (a certificate: the servo frames re-simulated from where the
        fish starts stay within the tolerance and the limits), "infeasible" (with what was
        searched and what to change) or "undecided" (a solver failure, never raised).

    Raises
    ------
    ProblemError
        Bad input, before any work.
    """
    from fishocp.search.pipeline import NotSolved, solve_problem

    problem = load_problem(problem)
    try:
        if executor is not None and workers is None:
            info = getattr(executor, "scheduler_info", None)
            workers = len(info()["workers"]) if info else 1
        if executor is None:
            from fishocp.runtime.forked import ForkExecutor, cores

            n = cores() if workers is None else int(workers)
            executor, workers = (ForkExecutor(n - 1), n - 1) if n > 1 else (None, 1)
        rep = solve_problem(problem, verbose=verbose, progress=progress,
                            with_crosscheck=crosscheck, with_suggestion=suggest,
                            executor=executor, workers=max(1, workers or 1), closest=closest,
                            cache=cache, tightened=tightened)
    except NotSolved as exc:
        return SolveResult.not_solved(problem, exc.summary)
    result = SolveResult.from_report(problem, rep)
    if rep.suggested is not None:
        result.suggested = SolveResult.from_report(*rep.suggested)
    if rep.tightened is not None:
        result.tightened = SolveResult.from_report(*rep.tightened)
    return result


def load_result(folder) -> Result:
    """The result object of a result folder that `fishocp solve` (or
    :func:`write_results`) wrote: a :class:`SolveResult` with the same status, message,
    deviations and summary, the tail law rebuilt from summary.json (exact), the plan's states
    from solution.csv (splines through its samples), the certificate's figures in its
    summary.  The folder must hold the problem's document (fishocp 0.x writes it into
    summary.json); relative file names in it are read from where the problem file was.

    Parameters
    ----------
    folder : str or path-like
        A result folder of `fishocp solve`.

    Returns
    -------
    SolveResult

    Raises
    ------
    ProblemError
        Not a solve result folder, or one written before results kept their problem.
    """
    from fishocp.io.csvio import read_table
    from fishocp.io.folders import read_summary

    folder = Path(folder)
    s = read_summary(folder, need=("command", "status"))
    if s.get("command") != "solve":
        raise ProblemError(folder, "command", f"load_result reads a `fishocp solve` folder; this "
                           f"one holds a `fishocp {s.get('command')}` result")
    if "problem_document" not in s:
        raise ProblemError(folder / "summary.json", "problem_document", "missing: this result "
                           "was written by a fishocp that did not keep the problem in it; solve "
                           "it again")
    cols = {}
    sol = folder / "solution.csv"
    if s.get("status") != "undecided" and sol.is_file() and "tail" in s:
        cols = read_table(sol, key="solution.csv", problem_file=folder,
                          required=("t", "X", "Y", "psi", "v_cx", "v_cy", "omega_z", "theta"),
                          optional=("X_desired", "Y_desired", "theta_dot", "theta_ddot",
                                    "residual_26", "s_m", "speed_m_s"),
                          nullable=("X_desired", "Y_desired"))
    result = SolveResult.from_dict({"result": "SolveResult", "status": s["status"],
                                    "message": s["message"], "summary": s,
                                    "samples": {k: v.tolist() for k, v in cols.items()}})
    result.folder = folder
    return result


def simulate(problem) -> SimulationResult:
    """The direct dynamics (13)-(16) of the problem's fixed tail law from its initial state
    (the paper's Fig. 3).

    Parameters
    ----------
    problem : Problem, str, path-like or dict
        What :func:`load_problem` takes; its ``tail.law`` fixed (no free parameter).

    Returns
    -------
    SimulationResult
        ``status`` "done" or "failed" (the integrator's failure, never raised).

    Raises
    ------
    ProblemError
        Bad input, or a law with free parameters.
    """
    from fishocp.results.runs import simulate_problem

    return simulate_problem(load_problem(problem))


def inverse(problem) -> InverseResult:
    """The paper's closed-form inverse (23)-(29) on the problem's desired path, with its
    diagnostics (tail reversals, consistency of (23) with (24), branch, sensitivity).

    Parameters
    ----------
    problem : Problem, str, path-like or dict
        What :func:`load_problem` takes.

    Returns
    -------
    InverseResult
        ``status`` "done" or "failed" (the integration of (27) failed, never raised).

    Raises
    ------
    ProblemError
        Bad input (e.g. ``method.sign: frequency`` without a tail frequency).
    """
    from fishocp.results.runs import inverse_problem

    return inverse_problem(load_problem(problem))


def servo_frames(result: SolveResult, *, rate_hz: float | None = None,
                 calibration: dict | None = None, clip: bool = False) -> ServoFrames:
    """The servo frames of a solve's tail law (not re-read from a file), from t = 0 (the
    fish at rest before a run-up) to the first frame at or after the plan's end.

    Parameters
    ----------
    result : SolveResult
        A solve with a plan.
    rate_hz : float, optional
        The frame rate [Hz] (default the problem's ``export.rate_hz``, else 50).
    calibration : dict, optional
        The servo's pulse map (default the problem's ``export.calibration``): adds pulse
        widths [µs], the angles quantised as the servo receives them.
    clip : bool
        Clip frames outside the stall bounds or the pulse range (reported in ``clipped``)
        instead of refusing them.

    Returns
    -------
    ServoFrames
        ``t`` [s], ``theta_deg`` [deg], ``pulse_us`` [µs] or None, ``rate_hz``, ``clipped``;
        unpacks as ``t, theta_deg``.

    Raises
    ------
    ProblemError
        Checked as `fishocp export` checks them (:func:`fishocp.results.export.check_frames`): a
        frame outside the stall bounds or the pulse range unless ``clip``; one that needs
        more than the servo speed limit always; a solve without a plan.
    """
    from fishocp.model.servo import DEFAULT_EXPORT
    from fishocp.results.export import check_frames
    from fishocp.model.servo import MAX_RATE_HZ, MIN_RATE_HZ, frames, received

    _check_result(result, "servo_frames", SolveResult)
    if result.tail is None:
        raise ProblemError(result.problem.file, "status", f"the solve was {result.status} "
                           "without a plan; there are no frames")
    if rate_hz is not None and (isinstance(rate_hz, bool) or
                                not isinstance(rate_hz, (int, float))):
        raise ProblemError(None, "rate_hz", f"must be a number [Hz], got {rate_hz!r}")
    e = result.problem.export or DEFAULT_EXPORT
    rate = float(rate_hz if rate_hz is not None else e["rate_hz"])
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise ProblemError(result.problem.file, "rate_hz", f"must be in [{MIN_RATE_HZ:g}, "
                           f"{MAX_RATE_HZ:g}] Hz, got {rate:g}")
    cal = calibration if calibration is not None else e["calibration"]
    t, th = frames(result.tail, result.plan_s, rate)
    th = received(cal, th)                   # as the servo receives them (quantised)
    tail = result.problem.tail
    th, pulses, clipped, _ = check_frames(
        t, np.degrees(th), stall_deg=[math.degrees(tail.stall_min), math.degrees(tail.stall_max)],
        max_rate_deg_s=None if tail.max_rate is None else math.degrees(tail.max_rate),
        calibration=cal, clip=clip, where=result.problem.file)
    return ServoFrames(t, th, pulses, rate, clipped)


def write_results(result: Result, folder, *, plots: bool = True, figures=("png",),
                  tracks=()) -> Path:
    """Write ``result`` as the command line does: the same files in the same atomic folder
    (``fishocp solve``'s solution.csv byte for byte).

    Parameters
    ----------
    result : SolveResult, SimulationResult or InverseResult
        The result; a SolveResult then remembers the folder (``result.folder``).
    folder : str or path-like
        New, empty, or an earlier result of fishocp (a user's files are never replaced).
    plots : bool
        Write the figures.
    figures : str or sequence of str
        Their formats: png, pdf, svg.
    tracks : sequence
        Measured ``t,X,Y`` CSVs (or :class:`fishocp.identification.track.Track`) overlaid on the path
        figure of a simulation or a solve, as the paper's Fig. 3.

    Returns
    -------
    pathlib.Path
        The folder.

    Raises
    ------
    ProblemError
        Not a result, a folder that is not fishocp's, bad figure formats or tracks, before
        anything is written.
    """
    from fishocp.results import runs

    _check_result(result, "write_results")
    folder = Path(folder)
    figures = check_figures(figures)
    tracks = read_tracks(tracks)
    if tracks and isinstance(result, InverseResult):
        raise ProblemError(result.problem.file, "--track", "overlays the path figure of "
                           "simulate and solve; the inverse draws no path")
    writer = {SolveResult: runs.write_solution, SimulationResult: runs.write_simulation,
              InverseResult: runs.write_inverse}[type(result)]
    writer(result, folder, plots=plots, figures=figures, tracks=tracks)
    if isinstance(result, SolveResult):
        result.folder = folder
    return folder


def plot(result: Result) -> dict:
    """The figures of a result, nothing shown (matplotlib is imported here, never by
    ``import fishocp``).

    Parameters
    ----------
    result : SolveResult, SimulationResult or InverseResult

    Returns
    -------
    dict
        matplotlib figures by name ("path", "tail", "states" or "inverse").

    Raises
    ------
    ProblemError
        Not a result.
    """
    from fishocp.results import plots

    _check_result(result, "plot")
    return plots.figures(result)


def export_servo(result_dir, *, rate_hz: float | None = None, formats=("csv",), clip: bool = False,
                 out=None) -> dict:
    """`fishocp export`: the servo files of a solve, checked against its limits and
    re-simulated open loop, written atomically.

    Parameters
    ----------
    result_dir : SolveResult or path-like
        The solve: its result folder, or the result object (one that was written or loaded
        exports from its folder; one only in memory is written into ``out`` with its servo
        files, and needs it).
    rate_hz : float, optional
        The frame rate [Hz] (default 50).
    formats : str or sequence of str
        "csv" (servo.csv), "json" (servo.json), "c" (servo.h), or several (a sequence, or one string, comma-separated: "csv,json").
    clip : bool
        Clip frames past a limit (and report them) instead of refusing.
    out : path-like, optional
        Write into this folder instead of the result folder (whose summary.json then records
        the export).

    Returns
    -------
    dict
        The export's summary (servo_meta.json).

    Raises
    ------
    ProblemError
        Bad input (rate, formats, folder), before anything is written.
    """
    from fishocp.results.export import export_servo as export
    from fishocp.io.folders import check_target
    from fishocp.model.servo import DEFAULT_RATE_HZ, MAX_RATE_HZ, MIN_RATE_HZ

    memory = _memory_only(result_dir, "export_servo", out)
    rate = DEFAULT_RATE_HZ if rate_hz is None else rate_hz
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not \
            MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise ProblemError(result_dir, "rate_hz", f"must be a number in [{MIN_RATE_HZ:g}, "
                           f"{MAX_RATE_HZ:g}] Hz, got {rate!r}")
    items = [formats] if isinstance(formats, str) else list(formats)
    formats = [p.strip() for f in items for p in str(f).split(",") if p.strip()]
    from fishocp.io.formats import SERVO_FORMATS

    bad = [f for f in formats if f not in SERVO_FORMATS]
    if bad or not formats:
        raise ProblemError(result_dir, "formats", f"must be {', '.join(SERVO_FORMATS)} (or "
                           f"several, comma-separated), got {bad[0] if bad else 'none'!r}")
    if out is not None:
        check_target(Path(out))
    # a result only in memory is written into out, and exported there (in its own folder)
    folder = result_folder(result_dir, "export_servo", out=out)
    return export(folder, rate_hz=float(rate), formats=list(dict.fromkeys(formats)),
                  clip=clip, out=None if memory or out is None else Path(out))


def write_report(result_dir, *, out=None) -> Path:
    """`fishocp report`: report.md, one Markdown page of a result (verdict, limits,
    deviations, export, figures).

    Parameters
    ----------
    result_dir : SolveResult or path-like
        A result folder fishocp wrote, or a solve result (written or loaded: its folder; only
        in memory: written into ``out`` first, with its figures).
    out : path-like, optional
        Where an in-memory result is written (a new or empty folder, or an earlier result).

    Returns
    -------
    pathlib.Path
        The report's path (in the result folder).

    Raises
    ------
    ProblemError
        Not a result folder; an in-memory result without ``out``.
    """
    from fishocp.io.folders import is_result_dir
    from fishocp.results.report import write_report as write

    result_dir = result_folder(result_dir, "write_report", out=out, plots=True)
    if not is_result_dir(result_dir):           # report.md is written in place
        raise ProblemError(result_dir, "", "not a fishocp result folder (no marker "
                           ".fishocp-result.json, no summary.json naming fishocp_version)")
    return write(result_dir)


def keys() -> str:
    """`fishocp keys`: the reference of every problem-file key.

    Returns
    -------
    str
        A Markdown table (type and allowed values, default, meaning with units), generated
        from the schema (``fishocp.spec.schema.SCHEMA``); the README's table is this text.
    """
    from fishocp.spec.schema import schema_markdown

    return schema_markdown()


def identify(track, *, estimate, tail=None, problem=None, fish=None):
    """Estimate fish parameters from a tracked run (:mod:`fishocp.identify`: the collocation
    of (13)-(16) fitted to the track).

    Parameters
    ----------
    track : str, path-like or Track
        A CSV ``t,X,Y`` [s, m].
    estimate : str or sequence of str
        The FishParams names to estimate (e.g. ["C_D"]).
    tail : str, path-like or TailLaw, optional
        The commanded tail: a servo CSV ``t,theta_deg`` (as servo.csv) or a law.
    problem : Problem, str, path-like or dict, optional
        Its fixed ``tail.law`` instead of ``tail`` (one of the two).
    fish : FishParams, dict or path-like, optional
        The starting and fixed values (a YAML file with a ``fish:`` block; default the
        problem's fish, else Table I).

    Returns
    -------
    Identification
        ``status`` "identified", "not_identifiable", "poor_fit" or "failed", the estimates
        with their standard deviations and 95 % intervals.

    Raises
    ------
    ProblemError
        Bad input, before any fitting.
    """
    from fishocp.identification.track import Track, check_names
    from fishocp.identification.fit import identify as fit
    from fishocp.model.params import FishParams

    tr = track if isinstance(track, Track) else Track.read(track)
    names = check_names([estimate] if isinstance(estimate, str) else list(estimate),
                            tr.source)
    if (tail is None) == (problem is None):
        raise ProblemError(tr.source, "--tail", "give the commanded tail: --tail TAIL.csv or "
                           "--problem PROBLEM.yaml (one of them)")
    base = None
    if problem is not None:
        prob = load_problem(problem)
        law, base = prob.fixed_law(), prob.fish
        if tr.t[0] < 0 or tr.t[-1] > prob.horizon_s + 1e-9:
            raise ProblemError(tr.source, "t", f"the track covers {tr.t[0]:g} ... "
                               f"{tr.t[-1]:g} s but the problem's tail law runs 0 ... "
                               f"horizon_s = {prob.horizon_s:g} s; trim the track or raise "
                               "horizon_s")
    elif hasattr(tail, "theta_ddot"):
        law = tail
    else:
        law = _servo_file_law(Path(tail))
    if fish is not None:
        base = fish if isinstance(fish, FishParams) else _fish_from(fish)
    return fit(tr, law, base or FishParams(), names)


def _servo_file_law(path: Path):
    """The profile a servo executes through a ``t,theta_deg`` file (servo.csv)."""
    from fishocp.results.export import read_servo
    from fishocp.model.servo import servo_law

    t, theta_deg = read_servo(path, key="--tail")
    return servo_law(t, np.radians(theta_deg))


def _fish_from(source):
    """Fish parameters from a dict of fields or a YAML file holding a ``fish:`` block (or
    the fields themselves), validated as a problem file's ``fish:`` is."""
    from fishocp.spec.problem import problem_from_document
    from fishocp.spec.yamlfile import read_document

    where = Path("<fish>")
    if isinstance(source, dict):
        doc = source
    else:
        where = Path(source)
        if not where.is_file():
            raise ProblemError(where, "--fish", "file not found")
        try:
            doc = read_document(where.read_text(encoding="utf-8"), where)
        except (OSError, UnicodeDecodeError) as exc:
            raise ProblemError(where, "--fish", f"cannot read: {exc}") from None
    if not isinstance(doc, dict):
        raise ProblemError(where, "fish", "must be a mapping with a fish: block")
    return problem_from_document({"horizon_s": 1.0, "fish": doc.get("fish", doc)}, where).fish


def write_identification(ident, folder, *, track=None, plots: bool = True,
                         figures=("png",)) -> Path:
    """Write an Identification as `fishocp identify` does, atomically: identify.json,
    identified.yaml (a ``fish:`` block to paste into a problem) and identify.png.

    Parameters
    ----------
    ident : Identification
    folder : str or path-like
        New, empty, or an earlier identification's.
    track : Track, optional
        The track, drawn beside the fit.
    plots : bool
        Write identify.png.
    figures : str or sequence of str
        Its formats: png, pdf, svg.

    Returns
    -------
    pathlib.Path
        The folder.

    Raises
    ------
    ProblemError
        Bad figure formats, a folder that is not fishocp's.
    """
    from fishocp.results import runs

    folder = Path(folder)
    runs.write_identification(ident, folder, track=track, plots=plots,
                              figures=check_figures(figures))
    return folder


def result_folder(result, what: str, *, out=None, plots: bool = False) -> Path:
    """The result folder a folder-reading command works on, from a result object or a folder:
    a folder as given; a solve result's own :attr:`~SolveResult.folder` (where it was written
    or loaded from); an in-memory solve result written first into ``out``
    (:func:`write_results`, with its figures if ``plots``).  ProblemError for anything else
    (:func:`_memory_only`)."""
    if _memory_only(result, what, out):
        return write_results(result, out, plots=plots)
    return Path(result) if isinstance(result, (str, Path)) else Path(result.folder)
