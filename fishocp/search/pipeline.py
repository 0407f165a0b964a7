"""`fishocp solve` / `check` behind :func:`fishocp.api.solve`: from a problem to a verdict.

* :func:`build_ocp` — the problem file's "what to achieve" as an :class:`~fishocp.transcribe.ocpproblem.OcpProblem`
  (the free tail's breakpoint spacing, the lead-in of a free initial state);
* :func:`solve_problem` — refuses an NLP too large for the machine, runs the study
  (:mod:`fishocp.search.feasibility`: grids, refinement, minimax, starts, budget, certificates) and
  returns a :class:`SolveReport` with the summary (summary.json's layout, written here once);
* :func:`crosscheck` — the paper's closed-form method on the same desired path and on the path
  the certified tail swims, compared with the collocation;
* :func:`active_constraints` — the limits the chosen plan touches, by their problem keys.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from fishocp.errors import ProblemError
from fishocp.model.fish import FishModel
from fishocp.model.parts import FREE
from fishocp.model.paths import Delayed, TimedGeometry
from fishocp.model.servo import DEFAULT_EXPORT
from fishocp.runtime import budget as B
from fishocp.runtime import cache as C
from fishocp.runtime import interrupt
from fishocp.runtime.memory import machine_memory_bytes
from fishocp.search import runup
from fishocp.search import suggestion as S
from fishocp.search import tightened as TG
from fishocp.search.candidates import SearchRecord
from fishocp.search.facts import geometric_facts
from fishocp.search.feasibility import Search
from fishocp.search.summary import SolveReport
from fishocp.search.summary import _summary, crosscheck
from fishocp.sim.simulate import output_grid
from fishocp.spec.constraints import of_problem
from fishocp.spec.constraints import violations as constraint_violations
from fishocp.spec.problem import Problem, problem_from_document
from fishocp.spec.schema import RUNUP_STEP_S
from fishocp.transcribe import guess as G
from fishocp.transcribe.grids import Grid, aligned_to_knots, grid_intervals, variable_sizes
from fishocp.transcribe.nlp import NlpSolution
from fishocp.transcribe.ocp import Transcription
from fishocp.transcribe.ocpproblem import OcpProblem

#: the starts of each slower version of a path the suggestion tries (fishocp.search.suggestion)
SUGGEST_STARTS = 1
#: memory per NLP variable [bytes] while Ipopt runs, for the refusal before building: measured
#: 11.6 kB (964 MB resident, 83,336 variables, the figure-eight at 20 intervals/s; 6.6 kB on a
#: 320 s line), with a margin.
#: The estimate cannot see everything a run allocates (a periodogram of the cross-check once
#: took 17.5 GB, and the kernel killed a run at 23.6 GB), so :func:`limit_memory` also caps the
#: address space: an allocation beyond it fails (undecided) instead of the process being killed.
BYTES_PER_VARIABLE = 15e3
#: breakpoint spacing of the free tail's B-spline [s]: ten changes of the jerk per second, which
#: resolves tail motion up to ~5 Hz, above the fish's ~1 Hz stroke and near a hobby servo's
#: small-signal bandwidth; independent of the collocation grid (see :func:`free_knot_spacing`).
FREE_KNOT_SPACING_S = 0.1


class NotSolved(Exception):
    """The NLP was not attempted or was abandoned (too large for this machine, out of memory):
    the answer is undecided.  ``summary`` says why, in the layout of a solve summary."""

    def __init__(self, message: str, summary: dict):
        super().__init__(message)
        self.summary = summary


def nlp_size(ocp: OcpProblem, grid: Grid) -> int:
    """Number of NLP variables of ``ocp`` on ``grid`` (the Transcription's layout)."""
    return sum(variable_sizes(ocp, grid).values())


def fits_in_memory(ocp: OcpProblem, grid: Grid) -> tuple[bool, str]:
    n = nlp_size(ocp, grid)
    need, have = n * BYTES_PER_VARIABLE, 0.75 * machine_memory_bytes()
    return need <= have, (f"the NLP has {n:,} variables and needs ~{need / 1e9:.3g} GB, more "
                          f"than 75 % of this machine's {have / 0.75e9:.3g} GB")


def build_ocp(problem: Problem, runup: float | None = None,
              path_horizon: float | None = None) -> OcpProblem:
    """The problem file's "what to achieve" as an :class:`OcpProblem`, on the servo's clock
    (t = 0 at the first frame): a run-up of ``runup`` seconds (default the problem's
    ``runup_s``; 'auto' is resolved by :func:`solve_problem`) from rest at the pose, then the
    path, scored, over ``horizon_s`` (or its first ``path_horizon`` seconds)."""
    law = problem.tail.law
    if law is None:                # required to solve (the inverse needs none)
        raise ProblemError(problem.file, "tail.law", "missing (required by solve and check: "
                           "type free, sinusoid, or a table for simulate)")
    if law.type == "table":
        raise ProblemError(problem.file, "tail.law.type", "a table law is for `fishocp simulate`; "
                           "to solve, use free or sinusoid")
    if problem.geometry is None:
        problem.require_path()
    f = problem.tail.frequency or (law.frequency if law.type == "sinusoid" and
                                   law.frequency != FREE else 1.0)
    m = problem.method
    model = FishModel(problem.fish, eps_v=m["eps_v"], eps_w=m["eps_w"])
    free_init = isinstance(problem.initial_state, str) and problem.initial_state == "free"
    lead = max(2.0, 2.0 / f) if free_init else 0.0
    spacing = law.knot_spacing if law.type == "free" and law.knot_spacing else \
        free_knot_spacing(export_rate(problem))
    if not free_init:
        x0 = problem.x0()
        for c in of_problem(problem):                  # the walls, the obstacles, the limits
            if c.check([0.0], [[v] for v in x0]):
                raise ProblemError(problem.file, "initial_state", f"the fish starts at "
                                   f"({x0[0]:g}, {x0[1]:g}) m, {c.refusal()}")
    if runup is None:
        runup = problem.runup if problem.runup != "auto" else first_runup(problem)
    runup = float(runup)
    # a start at rest: the tail starts at rest too (unless runup_s: 0 asks for the law as it is)
    rest_start = problem.starts_at_rest and not (problem.runup == 0.0 and runup == 0.0)
    if problem.geometry is not None:
        path = None
    else:
        path = Delayed(problem.path, runup) if runup > 0 else problem.path
    H = problem.horizon_s if path_horizon is None else min(path_horizon, problem.horizon_s)
    reach_end = H >= problem.horizon_s        # the path's beginning only: its end not reached
    ocp = OcpProblem(model, runup + H, path, problem.tolerance_m,
                     problem.initial_state, (problem.tail.stall_min, problem.tail.stall_max),
                     problem.tail.max_rate, problem.tail.max_accel, law, problem.forward_only,
                     f, lead_in=lead, knot_spacing=spacing, tank=problem.tank,
                     constraints=tuple(of_problem(problem)),
                     score_from=runup, rest_start=rest_start, geometry=problem.geometry,
                     speed_range=problem.speed_range, reach_end=reach_end,
                     tail_out=tail_out(problem, law, path) if reach_end else 0.0,
                     end_rest=problem.end == "rest" and reach_end,
                     bandwidth=problem.tail.bandwidth)
    if ocp.free_timing:
        ocp = dataclasses.replace(ocp, path=TimedGeometry(problem.geometry, ocp.nominal_speed,
                                                          runup))
    return aligned_to_knots(ocp)


def tail_out(problem: Problem, law, path) -> float:
    """How long [s] the plan is scored past its horizon (``method.tail_out_s``): only where
    the law's last stroke may differ from the others (its parametrisation's ``free_end``: a
    free or varying tail) and the path goes on: an analytic path (circle, line, figure-eight,
    lemniscate) as it is; a free timing's curve and time-stamped waypoints along their end
    tangent at their end speed (:attr:`~fishocp.model.paths.SplinePath.continues`); a CSV
    track ends where its samples do.  A run-up probe
    (the path's first seconds, ``path_horizon``) has none: its end is no end of the path,
    and scored past it the figure-eight's 3 s probe arrived 9.4 mm off where it arrives
    5.3 mm off without."""
    from fishocp.transcribe.tailparam import law_parametrisation

    if not law_parametrisation(law).free_end or problem.end == "rest":
        return 0.0                   # end: rest: the plan ends at rest, nothing comes after
    if problem.geometry is None and math.isfinite(getattr(path, "t_end", math.inf)) and \
            not getattr(getattr(path, "inner", path), "continues", False):
        return 0.0
    return float(problem.method["tail_out_s"])


def first_runup(problem: Problem) -> float:
    """The shortest run-up ``runup_s: auto`` tries [s]: 0 for a free tail (its B-spline starts
    at rest by itself), one step for a sinusoid law (which needs a run-up's tail to start from
    rest)."""
    law = problem.tail.law
    return 0.0 if law is None or law.type == "free" else RUNUP_STEP_S


def _executed(study) -> float:
    """The re-simulated largest deviation [m] of a study's best converged plan (inf: none)."""
    best = study.best_converged()
    return best.executed_deviation if best is not None else math.inf


def _better(new, old) -> bool:
    """Whether study ``new`` makes the verdict in place of ``old`` (an infeasible one): it is
    certified, or it is infeasible too with a closer best plan."""
    return new.status == "feasible" or (new.status == "infeasible" and
                                        _executed(new) < _executed(old))


def _prefer(new, study, record: dict, note: str):
    """(the study that makes the verdict, ``record`` with ``used``): ``new``, its message
    followed by ``note`` (how it was found), where it is :func:`_better` than ``study``."""
    record["used"] = _better(new, study)
    if not record["used"]:
        return study, record
    new.message += note
    return new, record


def free_knot_spacing(rate_hz: float) -> float:
    """Default breakpoint spacing [s] of the free tail: the multiple (at least two) of the servo
    frame period 1/``rate_hz`` nearest :data:`FREE_KNOT_SPACING_S`, so that the frames
    reproduce the planned θ(t) exactly (see :func:`fishocp.transcribe.grids.knot_times`)."""
    return max(2, round(FREE_KNOT_SPACING_S * rate_hz)) / rate_hz


def grid_for(ocp: OcpProblem, method: dict, factor: int = 1) -> Grid:
    n = grid_intervals(ocp, method["intervals_per_s"]) * factor
    return Grid(max(n, 2), method["degree"], method["scheme"])


def solve_problem(problem: Problem, *, verbose=False, progress=True,
                  with_crosscheck=True, should_stop=None, with_suggestion=True,
                  executor=None, workers: int = 1, closest: bool = True,
                  cache: bool = False, tightened: bool = False) -> SolveReport:
    """The feasibility study (:mod:`fishocp.search.feasibility`) and its report; ``with_crosscheck``
    runs the closed-form method on the desired and the closest path too (`fishocp check`
    skips it: 2.4 of its 4.9 s on circle.yaml, for files it does not write).  A fish put at
    rest is searched in two stages (:mod:`fishocp.search.runup`), another by the problem's own
    search (:func:`fishocp.search.runup.direct`); an infeasible
    time-stamped path gets a suggestion, the fastest speed at which it is certified
    (:func:`suggest`), unless ``with_suggestion`` is False.  ``executor`` (a dask Client, or
    anything with ``submit``) runs the whole path's further starts on ``workers`` workers.
    With ``tightened``, a certified plan gets the plan held inside for the closed loop beside
    it (:mod:`fishocp.search.tightened`; the report's ``tightened``)."""
    problem = problem.planned()            # control.margin: the plan held inside for feedback
    budget = float(problem.method["time_budget_s"])
    B.set_wall_cap(problem.method["wall_budget_s"])
    t_wall, cpu0 = time.monotonic(), B.now()
    deadline = cpu0 + budget                     # work (CPU s), not wall time: load-independent
    say = _sayer(progress)
    kw = dict(verbose=verbose, progress=progress, should_stop=should_stop)
    par = dict(executor=executor, workers=workers)
    build_ocp(problem, 0.0 if problem.runup == "auto" else None)   # bad input: before any work
    geometry = geometric_facts(problem)
    if geometry and not closest:
        # a fact of the path and the tank, before any solve: no plan needs to be searched
        # for `check` to know (the closest one around it is for `solve`)
        _not_solved(problem, geometry, "Not_Run_Geometry", verdict="infeasible")
    tightened = tightened and TG.wanted(problem)
    key = C.fingerprint(problem, suggestion=with_suggestion) if cache else None
    kept = _restore(problem, C.load(key)) if key else None
    plan = None                # a suggestion's certified plan: (its problem, its search)
    held = None                # the plan held inside for the closed loop: the same
    held_record = None

    def hold(study):
        """The tightened plan of a certified ``study`` (fishocp.search.tightened)."""
        return TG.plan(problem, study, deadline, say, run_search=run_search,
                       build_ocp=build_ocp, kw=kw,
                       search=lambda v: _search(v, deadline, say, par, kw, False))

    if kept is not None:
        say("the search of this problem was made before (its verdict kept): continuing from it")
        study, ocp, runup_search, finer, suggestion, extra = kept
        plan, held, held_record = extra["suggested"], extra["tightened"], extra["record"]
        if (tightened and held_record is None and study.status == "feasible"
                and B.now() < deadline):
            # kept by a check, which makes no tightened plan: made now, and kept with it
            held, held_record = hold(study)
            if held_record is not None and B.now() < deadline and not interrupt.pending():
                _keep(key, problem, study, ocp, runup_search, finer, suggestion,
                      {"suggested": plan, "tightened": held}, held_record)
    else:
        # the suggestion's certified plan is kept where a solve writes it, or where the search
        # is kept for the solve that follows
        study, ocp, runup_search, finer, suggestion = _search(
            problem, deadline, say, par, kw, with_suggestion and not geometry,
            closest or key is not None)
        if study.status == "feasible" and B.now() < deadline:
            # check and solve alike: the verdict's deviation is the closest plan's
            study = closest_plan(problem, study, deadline, **kw)
        plan = (suggestion or {}).pop("_plan", None)
        if tightened and study.status == "feasible" and B.now() < deadline:
            held, held_record = hold(study)
        if (key and study.status in ("feasible", "infeasible") and study.chosen is not None
                and not study.budget_exhausted and B.now() < deadline
                and not interrupt.pending()):        # a search made to its end, only
            _keep(key, problem, study, ocp, runup_search, finer, suggestion,
                  {"suggested": plan, "tightened": held}, held_record)
    if not closest:
        plan = None                                  # check writes no suggested/ folder
    if geometry and study.status != "feasible":
        study.message = geometry + "; " + study.message
    if problem.margin is not None:
        study.message += margin_phrase(problem.margin, study.status)
    if held_record is not None:
        study.message += "; " + held_record["message"]
    study.elapsed_s = time.monotonic() - t_wall
    study.cpu_s = min(B.now(), deadline) - cpu0
    rep = _report(problem, study, ocp, runup_search, finer, suggestion, with_crosscheck)
    if plan is not None:                    # the certified plan at the suggested speed, kept
        variant, (v_study, v_ocp, v_runup, v_finer, _) = plan
        rep.suggested = (variant, _report(variant, v_study, v_ocp, v_runup, v_finer, None,
                                          False))
    rep.tightened_record = held_record
    if held is not None:                    # the plan held inside for the closed loop
        variant, (v_study, v_ocp, v_runup, v_finer, _) = held
        v_study.message += margin_phrase(variant.margin, v_study.status)
        rep.tightened = (variant, _report(variant, v_study, v_ocp, v_runup, v_finer, None,
                                          False))
    return rep


def margin_phrase(margin, status: str) -> str:
    """What the verdict line says of a plan held inside by ``control.margin``."""
    what = f"control.margin {margin.source}: {margin.text()}"
    if status == "feasible":
        return (f"; feasible with the closed loop's margin ({what}): the plan keeps that much "
                "inside the walls', obstacles' and tail's limits, which the closed loop may use")
    return (f"; searched with the closed loop's margin ({what}); without it (control.margin: "
            "none) the problem's own limits are searched")


def _report(problem: Problem, study, ocp, runup_search, finer, suggestion,
            with_crosscheck: bool) -> SolveReport:
    """The search's verdict and its chosen plan as a :class:`SolveReport` (its summary)."""
    c = study.chosen
    t = output_grid(ocp.horizon, problem.rate_hz)
    desired = c.desired
    if ocp.tank is not None and desired is not None:
        leaves = constraint_violations(ocp.tank, t, desired.X, desired.Y)
        walls = [v for v in leaves if "obstacles" not in v["wall"]]
        if walls:
            w = max(walls, key=lambda v: v["by_m"])
            study.message += (f"; the desired path leaves the tank's allowed region "
                              f"({w['wall']}, by {w['by_m'] * 1e3:.3g} mm at t = "
                              f"{w['at_s']:.2f} s, first at t = {w['first_s']:.2f} s): the "
                              "closest path inside the walls is planned")
        for w in (v for v in leaves if "obstacles" in v["wall"]):
            study.message += (f"; the desired path passes {w['by_m'] * 1e3:.3g} mm inside "
                              f"{w['wall']}'s margin (at t = {w['at_s']:.2f} s, first at t = "
                              f"{w['first_s']:.2f} s): the closest path around it is planned")
    resim = c.cert.resim if c.cert is not None and c.cert.resim.success else None
    rep = SolveReport(study.status, study.message, c.tr, c.sol, t, c.sample, desired,
                      c.deviation, resim, c.resimulation_error, study.grids,
                      certificate=c.cert, study=study)
    rep.runup_search = runup_search
    rep.suggestion = suggestion
    rep.finer_tail = finer
    if c.sol.success and with_crosscheck:
        rep.crosscheck = crosscheck(rep, problem)
    rep.summary = _summary(rep, problem)
    rep.suggested = None
    return rep


def _search(problem: Problem, deadline: float, say, par: dict, kw: dict,
            with_suggestion: bool, keep_plan: bool = False):
    """The search of a problem (its verdict's study, OcpProblem, run-up record, finer-tail
    record, suggestion); "infeasible" only where the search was made to its end within the
    budget, otherwise "undecided" with the best plan."""
    finer = None
    tools = dict(run_search=run_search, build_ocp=build_ocp, export_rate=export_rate,
                 parallel=par)
    if problem.starts_at_rest and problem.runup == 0.0:
        # at rest with no run-up: the tail as the law has it from the first frame; the
        # problem's own search first, then the two stages of a start at rest
        study, ocp, _, runup_search = runup.direct(problem, deadline, say, **tools, **kw)
        if study.status != "feasible" and B.now() < deadline:
            again = runup.search(problem, deadline, say, evaluate=None, **tools, **kw)
            if again[0].status == "feasible" or runup.executed(again[0]) < runup.executed(study):
                study, ocp, _, runup_search = again
    elif problem.starts_at_rest:
        study, ocp, _, runup_search = runup.search(
            problem, deadline, say, run_search=run_search, build_ocp=build_ocp,
            export_rate=export_rate, parallel=par,
            evaluate=lambda label, tr, sol: evaluate_plan(problem, tr, sol, label), **kw)
    else:
        study, ocp, _, runup_search = runup.direct(
            problem, deadline, say, run_search=run_search, build_ocp=build_ocp,
            export_rate=export_rate, parallel=par, **kw)
    if study.status == "infeasible" and B.now() >= deadline:
        study.status = "undecided"
        study.message = (f"the budget (method.time_budget_s {problem.method['time_budget_s']:g}"
                         " CPU s) ran out before the search was made to its end: "
                         + study.message)
    suggestion = None
    if (with_suggestion and study.status == "infeasible" and not problem.free_timing
            and B.now() < deadline):
        say("infeasible: searching the fastest speed at which the path is swimmable")
        quiet = {**kw, "progress": False}

        def swim(variant):
            v = runup.swimming(variant) if variant.starts_at_rest else variant
            window = runup.SWIM_MAX_S if v.horizon_s > runup.SWIM_MAX_S else None
            return run_search(v, build_ocp(v, None, window), deadline,
                             method={"starts": SUGGEST_STARTS}, **quiet)

        def search(variant):
            return _search(variant, deadline, lambda msg: None, par, quiet, False)

        stages = [(runup_search or {}).get(k) or {} for k in ("swimming", "swimming_fine")]
        devs = [r["max_deviation_resimulated_m"] for r in stages
                if r.get("max_deviation_resimulated_m") is not None]
        own = min(devs) if devs else None
        suggestion = S.suggest(problem, deadline, say, swim=swim, search=search,
                               swim_is_search=not problem.starts_at_rest,
                               own_dev=own if own is not None else runup.executed(study),
                               keep_plan=keep_plan)
        if study.status == "infeasible":
            study.message += "; " + suggestion["message"]
    return study, ocp, runup_search, finer, suggestion


def closest_plan(problem: Problem, study, deadline: float, **kw):
    """The search goes on from the certified plan to the closest one the budget allows
    (:meth:`fishocp.search.feasibility.Search.closest`: the largest deviation minimised from it); the
    verdict's study with it chosen where it is certified closer."""
    c = study.chosen
    if c is None or not c.certified:
        return study
    ocp = dataclasses.replace(c.tr.ocp, minimax=False)
    search = _search_of(problem, ocp, deadline, **kw)
    search.keep(c.tr)
    best = search.closest(c)
    study.closest = list(search.candidates)
    if best is not None and best.certified and best.sol.success and \
            best.executed_deviation < c.executed_deviation:
        study.chosen = best
        study.message = (f"max deviation {best.cert.max_deviation_m:.4g} m <= tolerance "
                         f"{ocp.tolerance:g} m; {best.cert.message}")
    return study


def _search_of(problem: Problem, ocp: OcpProblem, deadline=None, *, verbose=False,
               progress=False, should_stop=None) -> Search:
    """A :class:`~fishocp.search.feasibility.Search` of ``ocp`` with the problem's options."""
    return Search(ocp, output_grid(ocp.horizon, problem.rate_hz), method=problem.method,
                  options=problem.solver, grid_for=grid_for, fits=fits_in_memory,
                  rate_hz=export_rate(problem),
                  calibration=(problem.export or DEFAULT_EXPORT)["calibration"],
                  progress=progress, verbose=verbose, should_stop=should_stop,
                  deadline=deadline)


def _plan_variant(problem: Problem, ocp: OcpProblem) -> dict:
    """How to build the OcpProblem ``ocp`` of ``problem`` again: a free tail's breakpoints
    where the search chose others, the run-up of a fish put at rest."""
    law = problem.tail.law
    default = law.knot_spacing or free_knot_spacing(export_rate(problem))
    ks = (ocp.knot_spacing if ocp.free_tail and not math.isclose(ocp.knot_spacing, default)
          else None)
    T = ocp.score_from if problem.starts_at_rest else None
    return {"knot_spacing_s": ks, "runup_s": T}


def _kept_entry(problem, study, ocp, runup_search, finer, suggestion) -> dict:
    """What :mod:`fishocp.runtime.cache` keeps of a search: its verdict, its record and how to build
    its plan's NLP again (the plan's variables are kept beside it)."""
    c = study.chosen
    sol = c.sol
    return {"status": study.status, "message": study.message, "record": study.record(),
            "grids": study.grids, "starts": study.starts,
            "best_max_deviation_m": study.best_max_deviation_m,
            "runup_search": runup_search, "finer_tail": finer, "suggestion": suggestion,
            "plan": {**_plan_variant(problem, c.tr.ocp), "minimax": c.tr.ocp.minimax,
                     "grid": [c.tr.grid.intervals, c.tr.grid.degree, c.tr.grid.scheme],
                     "label": c.label,
                     "sol": {"success": sol.success, "status": sol.status,
                             "message": sol.message, "iterations": sol.iterations,
                             "time_s": sol.time_s, "cost_deviation": sol.cost_deviation,
                             "cost_regularisation": sol.cost_regularisation,
                             "max_constraint_violation": sol.max_constraint_violation}}}


def _keep(key: str, problem: Problem, study, ocp, runup_search, finer, suggestion,
          plans: dict, record: dict | None):
    """Keep a search made to its end under ``key`` (:mod:`fishocp.runtime.cache`); each of
    its further certified ``plans`` ({"suggested": the suggestion's, "tightened": the plan held
    inside for the closed loop}: (its variant problem, its search), or None) under the
    variant's own fingerprint, named in the entry (the solve that follows writes them as the
    result's suggested/ and tightened/ folders); ``record``: the tightened plan's."""
    entry = _kept_entry(problem, study, ocp, runup_search, finer, suggestion)
    entry["tightened_record"] = record
    for name, plan in plans.items():
        if plan is None:
            continue
        variant, (v_study, v_ocp, v_runup, v_finer, _) = plan
        v_key = C.fingerprint(variant, suggestion=False, kept_as=name)
        if v_study.chosen is not None:
            C.store(v_key, _kept_entry(variant, v_study, v_ocp, v_runup, v_finer, None),
                    v_study.chosen.sol.w)
            entry[name] = {"key": v_key, "document": variant.raw,
                           "tightened": variant.tightened}
    C.store(key, entry, study.chosen.sol.w)


def _restore(problem: Problem, entry: dict | None):
    """The search kept in ``entry`` (:func:`_kept_entry`) rebuilt: its plan's NLP, the plan
    certified again (as every plan is), and its suggestion's certified plan where it has one
    (:func:`_keep`); None where it cannot be rebuilt."""
    if entry is None:
        return None
    extra = {"suggested": None, "tightened": None, "record": entry.get("tightened_record")}
    for name in ("suggested", "tightened"):
        if not entry.get(name):
            continue
        try:
            variant = problem_from_document(entry[name]["document"], problem.file)
        except ProblemError:
            return None
        if entry[name].get("tightened"):
            variant = variant.planned()
        got = _restore(variant, C.load(entry[name]["key"]))
        if got is None:
            return None                # its folder would be missing: search again
        extra[name] = (variant, got[:5])
    try:
        plan = entry["plan"]
        variant = (runup.with_knots(problem, plan["knot_spacing_s"])
                   if plan["knot_spacing_s"] else problem)
        ocp = build_ocp(variant, plan["runup_s"])
        tr = Transcription(dataclasses.replace(ocp, minimax=plan["minimax"]),
                           Grid(*plan["grid"]))
        w = np.asarray(entry["w"], float)
        if w.size != tr.nw:
            return None
        sol = NlpSolution(w=w, **plan["sol"])
        c = evaluate_plan(problem, tr, sol, plan["label"])
    except (KeyError, TypeError, ValueError, ProblemError):
        return None
    study = SearchRecord(entry["status"], entry["message"], c, [c], entry["grids"], entry["starts"],
                  float(problem.method["time_budget_s"]), kept=entry["record"],
                  best_max_deviation_m=entry["best_max_deviation_m"])
    return study, ocp, entry["runup_search"], entry["finer_tail"], \
        entry["suggestion"], extra


def _sayer(progress):
    """A progress line printer for the stages of a solve (run-ups tried, suggestions), each
    with the time elapsed since the solve began."""
    t0 = time.monotonic()

    def say(msg):
        line = f"{msg} [{time.monotonic() - t0:.0f} s]"
        if callable(progress):
            progress(line)
        elif progress:
            import sys
            print(f"fishocp: {line}", file=sys.stderr, flush=True)
    return say


def run_search(problem: Problem, ocp: OcpProblem, deadline: float, *, method=None,
              verbose=False, progress=True, should_stop=None, seed=None, executor=None,
              workers: int = 1, until=None) -> SearchRecord:
    """The feasibility study of one problem variant ``ocp`` (its run-up fixed), stopping at
    ``deadline`` (on the work clock, :func:`fishocp.runtime.budget.now`); ``method`` overrides the
    problem's keys."""
    m = {**problem.method, **(method or {})}
    ok, why = fits_in_memory(ocp, grid_for(ocp, m))
    if not ok:
        _not_solved(problem, f"not solved: {why}; shorten horizon_s or lower "
                    "method.intervals_per_s", "Not_Run_Too_Large")
    t = output_grid(ocp.horizon, problem.rate_hz)
    search = Search(ocp, t, method=m, options=problem.solver, grid_for=grid_for,
                    fits=fits_in_memory, rate_hz=export_rate(problem),
                    calibration=(problem.export or DEFAULT_EXPORT)["calibration"], progress=progress,
                    verbose=verbose, should_stop=should_stop, deadline=deadline, seed=seed,
                    executor=executor, workers=workers, until=until)
    try:
        return search.run()
    except MemoryError:
        _not_solved(problem, "out of memory building or solving the NLP; shorten horizon_s "
                    "or lower method.intervals_per_s", "Out_Of_Memory")


def evaluate_plan(problem: Problem, tr: Transcription, sol: NlpSolution, label: str):
    """A plan of ``problem`` (its transcription ``tr`` and solution ``sol``) sampled and
    certified as the search does (:meth:`fishocp.search.feasibility.Search.evaluate`)."""
    search = _search_of(problem, tr.ocp)
    search.keep(tr)
    return search.evaluate(label, tr, sol)


def staged_study(problem: Problem, ocp: OcpProblem, deadline: float, *, method=None,
                 executor=None, workers: int = 1, **kw):
    """:func:`run_search` of ``ocp``; after a run-up from rest on a path longer than
    :data:`fishocp.search.runup.PROBE_PATH_S`, its first start is the plan of the run-up and the path's first
    seconds (a probe study of its own) extended to the whole path: a single start over the
    whole horizon often settles in a poor local optimum of the run-up (the paper's circle from
    0.1 m behind, 8 s: 23.9 mm from the tool's guess, 9.2 mm and certified so)."""
    seed = None
    T = ocp.score_from
    if ocp.rest_start and T > 0 and problem.horizon_s > runup.PROBE_PATH_S + 1e-9:
        short = run_search(problem, build_ocp(problem, T, runup.PROBE_PATH_S), deadline,
                          method={"starts": 1, "probe": True}, **{**kw, "progress": False})
        best = short.best_converged()
        if best is not None:
            seed = ("the plan of the run-up and the path's first "
                    f"{runup.PROBE_PATH_S:g} s, extended to the whole path",
                    lambda tr, c=best: G.extend_solution(tr, c.tr, c.sol.w))
    return run_search(problem, ocp, deadline, method=method, seed=seed, executor=executor,
                     workers=workers, **kw)


def export_rate(problem: Problem) -> float:
    """The servo frame rate [Hz] the verdict is certified at (``export.rate_hz``)."""
    return (problem.export or DEFAULT_EXPORT)["rate_hz"]


def _not_solved(problem: Problem, message: str, status: str, *, verdict: str = "undecided"):
    s = problem.header()
    s.update({"command": "solve", "status": verdict, "feasible": False, "message": message,
              "tolerance_m": problem.tolerance_m,
              "solver": {"status": status, "iterations": 0, "time_s": 0.0, "success": False}})
    raise NotSolved(message, s)
