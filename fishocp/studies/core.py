"""Studies of many cases on a Dask cluster: sweeps of a problem's keys, robustness of a plan.

A *sweep* solves every combination of some problem keys (``path.radius``, ``path.speed``,
``tail.stall_deg``, ``fish.C_D`` ...; :func:`sweep_cases`), each case validated as a problem
before anything runs; a *robustness study* re-simulates a solve's servo frames open loop with the
fish's parameters varied on a grid or a Latin hypercube (:func:`robust_cases`).  The unit of
work is a picklable :class:`~fishocp.spec.problem.Problem` (or the frames of a result) and one call
of the public API (:func:`fishocp.solve`, the direct dynamics); it runs on a
``dask.distributed`` cluster — a ``LocalCluster`` of this machine by default, any running
scheduler by its address (:func:`client`).

Rows stream back as cases finish and are written as they come (:class:`StudyFolder`): a case's
row is a file of its own, written atomically, and the table is rewritten from them in case
order.  An interrupted study keeps what finished; the same command resumes it, skipping the
cases already done.  A worker lost mid-case is the scheduler's to handle: the case is run again
(it is counted once, when its row arrives).  The rows do not depend on the number of workers
(each case is deterministic; ``worker`` and ``time_s`` say where and how long it ran).
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from fishocp.errors import ProblemError
from fishocp.studies.cases import CLOSED_LOOP_COLUMNS, Plan, ROBUST_COLUMNS, SWEEP_COLUMNS, Sample, Vary, _closed_loop_item, grid, latin_hypercube, plan_of, resimulate_case, robust_cases, solve_case, sweep_cases
from fishocp.studies.cluster import client, describe, progress_bar, stream
from fishocp.studies.findings import _closed_loop_findings, _closed_loop_message, _robust_findings, _robust_message, _sweep_findings, _sweep_message
from fishocp.studies.folder import StudyFolder, fingerprint, versions


@dataclass
class StudyResult:
    """A finished (or interrupted) study: ``status`` "complete" | "interrupted",
    ``success``, ``message``, ``rows`` (a dict per case: ``values`` and the row's columns, in
    case order), ``summary`` (what ``<kind>.json`` holds) and ``folder``."""

    status: str
    message: str
    rows: list
    summary: dict
    folder: Path

    @property
    def success(self) -> bool:
        return self.status == "complete"


# ============================================================================ kinds of study
@dataclass(frozen=True)
class StudyKind:
    """A kind of study: the extension point for a new one (CONTRIBUTING.md).

    ``name`` names its files (NAME.csv, NAME.json, NAME.png); ``columns`` are its table's
    after the varied keys; ``case(item, *extra)`` computes one case's row on a worker (a dict
    of JSON values, ``status`` first); ``findings(keys, values, rows, tolerance)`` is what its
    JSON adds to the description; ``figure(keys, values, rows, tolerance, plan)`` its figure;
    ``message(summary)`` its one line."""

    name: str
    columns: tuple
    case: Callable
    findings: Callable
    figure: Callable
    message: Callable


#: the kinds of study, by name
STUDIES: dict[str, StudyKind] = {}


def register_study(kind: StudyKind) -> StudyKind:
    """Add ``kind`` to :data:`STUDIES` (a name used twice is refused)."""
    if kind.name in STUDIES:
        raise ValueError(f"a study kind {kind.name!r} is registered already")
    STUDIES[kind.name] = kind
    return kind


def _sweep_figure(keys, values, rows, tolerance, plan):
    from fishocp.results import study_figures as sf
    return sf.sweep_figure(keys, values, rows, tolerance)


def _robust_figure(keys, values, rows, tolerance, plan):
    from fishocp.results import study_figures as sf
    return sf.robust_figure(keys, rows, plan, tolerance=tolerance)


def _closed_loop_figure(keys, values, rows, tolerance, plan):
    from fishocp.results import study_figures as sf
    return sf.robust_figure(keys, rows, plan, closed_loop=True, tolerance=tolerance)


@dataclass
class StudyCases:
    """What one run of a study is of: its folder, its description (the JSON's head), the
    varied keys and each case's values, the items the case function takes (index -> item),
    arguments every case shares (scattered once), the tolerance [m] and the plan (a
    robustness study's)."""

    folder: "StudyFolder"
    description: dict
    keys: list
    values: list
    items: dict
    extra: tuple = ()
    tolerance: float = 0.01
    plan: "Plan | None" = None


def sweep(problem, varies, *, out, scheduler: str | None = None, workers: int | None = None,
          progress=None, plots: bool = True) -> StudyResult:
    """`fishocp sweep`: solve every combination of the varied keys on a Dask cluster (or in
    process when there are no more cases than workers), writing sweep.csv, sweep.json and
    sweep.png into ``out`` as the cases finish; an interrupted sweep is resumed by the same
    call.

    Parameters
    ----------
    problem : Problem, str, path-like or dict
        The base problem (:func:`fishocp.load_problem`).
    varies : sequence of Vary or str
        The keys and their values, ``"path.radius=0.05:0.55:11"`` or ``"path.speed=0.02,0.03"``.
    out : str or path-like
        The study's folder (new, empty, or this study's earlier one).
    scheduler : str, optional
        A Dask scheduler's address (default a LocalCluster).
    workers : int, optional
        The LocalCluster's workers (1: in process).
    progress : bool or callable, optional
        True: a bar on stderr; a callable (done, total, failed, elapsed_s).
    plots : bool
        Write sweep.png.

    Returns
    -------
    StudyResult
        ``status`` "complete" or "interrupted", the rows, the summary (sweep.json) and the
        folder.

    Raises
    ------
    ProblemError
        A bad key or value (naming it and the case), a folder holding another study, before
        anything runs or is written.
    """
    varies = [v if isinstance(v, Vary) else Vary.parse(v) for v in varies]
    if not varies:
        raise ProblemError(None, "--vary", "give at least one KEY=VALUES")
    base, values, problems = sweep_cases(problem, varies)
    keys = [v.key for v in varies]
    refs = base.referenced_files()          # only when there are some: earlier sweeps resume
    folder = StudyFolder(out, "sweep", fingerprint(base.raw, str(base.file),
                                                   [[v.key, list(v.values)] for v in varies],
                                                   *([refs] if refs else [])),
                         SWEEP_COLUMNS)
    desc = {"command": "sweep", "problem": base.name, "problem_file": str(base.file),
            "tolerance_m": base.tolerance_m, "varied": {v.key: list(v.values) for v in varies},
            "cases": len(values)}
    return run_study("sweep", StudyCases(folder, desc, keys, values, dict(enumerate(problems)),
                                         tolerance=base.tolerance_m),
                     scheduler=scheduler, workers=workers, progress=progress, plots=plots)


def robust(result_dir, *, vary=(), sample=(), samples: int = 16, seed: int = 0, out=None,
           scheduler: str | None = None, workers: int | None = None, progress=None,
           plots: bool = True) -> StudyResult:
    """`fishocp robust`: a solve's servo frames re-simulated open loop with the fish's
    parameters varied; robust.csv, robust.json (the worst case, the fraction within the
    tolerance, the parameter that matters most) and robust.png (the fan of paths).

    Parameters
    ----------
    result_dir : SolveResult or path-like
        The solve: its folder, or the result object (one only in memory needs ``out``;
        :func:`plan_of`).
    vary : sequence of Vary or str
        A grid, ``"fish.C_D=2.074,2.44"`` (or ``vary`` or ``sample``, not both).
    sample : sequence of Sample or str
        Latin hypercube ranges, ``"fish.C_D=1.8:2.6"``.
    samples : int
        The hypercube's points.
    seed : int
        The hypercube's seed.
    out : str or path-like, optional
        The study's folder (default ``RESULT_DIR-robust``).
    scheduler, workers, progress, plots
        As :func:`sweep`'s.

    Returns
    -------
    StudyResult

    Raises
    ------
    ProblemError
        A key that is not a fish parameter, a bad value, a folder without servo.csv, before
        anything runs.
    """
    vary = [v if isinstance(v, Vary) else Vary.parse(v) for v in vary]
    sample = [s if isinstance(s, Sample) else Sample.parse(s) for s in sample]
    if bool(vary) == bool(sample):
        raise ProblemError(None, "--vary", "give --vary KEY=VALUES or --sample KEY=LO:HI "
                           "(with --samples N), not both, not neither")
    plan, source = plan_of(result_dir, "robust", out)
    values = grid(vary) if vary else latin_hypercube(sample, samples, seed)
    keys = [v.key for v in vary] if vary else [s.key for s in sample]
    fishes = robust_cases(plan, values)
    out = Path(out) if out is not None else robust_folder(source)
    how = ({"grid": {v.key: list(v.values) for v in vary}} if vary else
           {"latin_hypercube": {s.key: [s.lo, s.hi] for s in sample}, "samples": samples,
            "seed": seed})
    folder = StudyFolder(out, "robust", fingerprint(plan.source, plan.fish, plan.x0,
                                                    plan.theta_deg, how), ROBUST_COLUMNS,
                         identity=(os.path.normpath(plan.source), how))
    desc = {"command": "robust", "result": plan.source, "tolerance_m": plan.tolerance_m,
            "fish": plan.fish, **how, "cases": len(values)}
    return run_study("robust", StudyCases(folder, desc, keys, values, dict(enumerate(fishes)),
                                          (plan,), plan.tolerance_m, plan),
                     scheduler=scheduler, workers=workers, progress=progress, plots=plots)


def closed_loop_study(result_dir, *, sample=(), samples: int = 16, seed: int = 0,
                      camera=None, replan_hz: float | None = None,
                      horizon_s: float | None = None, out=None, scheduler: str | None = None,
                      workers: int | None = None, progress=None,
                      plots: bool = True) -> StudyResult:
    """`fishocp closed-loop --sample`: the closed loop (:func:`fishocp.control.closed_loop.closed_loop`)
    of a solve's plan on ``samples`` true fish, a Latin hypercube over the ``sample`` ranges
    (``"fish.C_D=1.952:2.928"``, seeded by ``seed``), on a Dask cluster;
    closed_loop_study.csv, closed_loop_study.json (the fraction within tolerance closed loop
    and open loop, the worst case, the parameter that matters most, the re-plans' times) and
    closed_loop_study.png (the fan of closed-loop paths) in ``out`` (default
    ``RESULT_DIR-closed-loop-study``; a SolveResult only in memory needs it, :func:`plan_of`).
    ``camera`` is a :class:`fishocp.control.camera.Camera`
    (default the paper's); its seed is each case's, plus the case's index."""
    import dataclasses

    from fishocp.control.camera import Camera

    sample = [s if isinstance(s, Sample) else Sample.parse(s) for s in sample]
    if not sample:
        raise ProblemError(None, "--sample", "give at least one KEY=LO:HI (e.g. "
                           "fish.C_D=1.952:2.928)")
    plan, source = plan_of(result_dir, "closed_loop_study", out)
    values = latin_hypercube(sample, samples, seed)
    keys = [s.key for s in sample]
    fishes = robust_cases(plan, values)
    camera = camera or Camera()
    options = {k: v for k, v in (("replan_hz", replan_hz), ("horizon_s", horizon_s))
               if v is not None}
    out = Path(out) if out is not None else Path(f"{Path(source)}-closed-loop-study")
    how = {"latin_hypercube": {s.key: [s.lo, s.hi] for s in sample}, "samples": samples,
           "seed": seed, "camera": camera.to_dict(), "controller": options}
    folder = StudyFolder(out, "closed_loop_study",
                         fingerprint(plan.source, plan.fish, plan.x0, plan.theta_deg, how),
                         CLOSED_LOOP_COLUMNS, identity=(os.path.normpath(plan.source), how))
    desc = {"command": "closed-loop", "result": plan.source, "tolerance_m": plan.tolerance_m,
            "fish": plan.fish, **how, "cases": len(values)}
    items = {i: (f, source, dataclasses.asdict(
        dataclasses.replace(camera, seed=camera.seed + i)), options)
        for i, f in enumerate(fishes)}
    return run_study("closed_loop_study", StudyCases(folder, desc, keys, values, items, (),
                                                     plan.tolerance_m, plan),
                     scheduler=scheduler, workers=workers, progress=progress, plots=plots)


def robust_folder(result_dir) -> Path:
    """The default folder of a robustness study of ``result_dir``: its sibling NAME-robust."""
    return Path(f"{Path(result_dir)}-robust")


def run_study(kind, cases: StudyCases, *, scheduler: str | None = None,
              workers: int | None = None, progress=None, plots: bool = True) -> StudyResult:
    """Run the study of kind ``kind`` (a :class:`StudyKind` or its name in :data:`STUDIES`)
    on ``cases``: stream the cases on the cluster (or in process, :func:`client`), resume an
    interrupted run, write the table as the cases finish, then the JSON (the description and
    the kind's findings) and the figure; a replacing study is swapped in once complete.
    ``progress``: True (a bar on stderr), a callable (done, total, failed, elapsed_s) or
    None."""
    kind = STUDIES[kind] if isinstance(kind, str) else kind
    folder, desc, keys, values = cases.folder, cases.description, cases.keys, cases.values
    items, extra, tolerance, plan = cases.items, cases.extra, cases.tolerance, cases.plan
    fn = kind.case
    show = progress_bar(folder.kind) if progress is True else progress
    t0 = time.monotonic()
    folder.take()                                      # one study at a time into a folder
    try:
        with client(scheduler, workers, cases=len(values)) as c:   # folder written once up
            where = describe(c)
            before = folder.previous_wall_time() if folder.final is None else 0.0
            folder.stage()
            done = folder.start({**desc, **where})
            if done and progress is True:
                print(f"fishocp {folder.kind}: resuming {folder.dir}: {len(done)} of "
                      f"{len(values)} cases already done", file=sys.stderr, flush=True)
            todo = {i: item for i, item in items.items() if i not in done}
            status = "interrupted"
            try:
                def on_row(i, row):
                    folder.record(i, values[i], row)
                    folder.write_table(keys, len(values))

                bar = None if not show else (
                    lambda n, total, failed, el: show(n + len(done), len(values), failed, el))
                stream(c, fn, todo, on_row=on_row, progress=bar, extra=extra)
                status = "complete"
            finally:
                rows = folder.write_table(keys, len(values))
                summary = {**desc, **where, "status": status, "resumed": len(done),
                           "wall_time_s": time.monotonic() - t0,
                           "wall_time_total_s": before + time.monotonic() - t0,
                           "versions": versions(),
                           **kind.findings(keys, values, rows, tolerance)}
                folder.write_meta(summary)
    except BaseException:
        folder.swap(False)             # a replacing study cut short: the earlier one stays
        folder.release()
        raise
    try:
        if plots and rows and (status == "complete" or folder.final is None):
            from fishocp.results import plots as pl

            pl.save(kind.figure(keys, values, rows, tolerance, plan),
                    folder.dir / f"{folder.kind}.png")
    finally:
        try:
            folder.swap(status == "complete")
        finally:
            folder.release()
    msg = kind.message(summary)
    return StudyResult(status, msg, rows, summary, folder.dir)


register_study(StudyKind("sweep", SWEEP_COLUMNS, solve_case, _sweep_findings, _sweep_figure,
                         _sweep_message))
register_study(StudyKind("robust", ROBUST_COLUMNS, resimulate_case, _robust_findings,
                         _robust_figure, _robust_message))
register_study(StudyKind("closed_loop_study", CLOSED_LOOP_COLUMNS, _closed_loop_item,
                         _closed_loop_findings, _closed_loop_figure, _closed_loop_message))
