"""`fishocp solve` / `check` behind :func:`fishocp.api.solve`: from a problem to a verdict.

* :func:`build_ocp` — the problem file's "what to achieve" as an :class:`~fishocp.ocp.OcpProblem`
  (the free tail's breakpoint spacing, the lead-in of a free initial state);
* :func:`solve_problem` — refuses an NLP too large for the machine, runs the study
  (:mod:`fishocp.feasibility`: grids, refinement, minimax, starts, budget, certificates) and
  returns a :class:`SolveReport` with the summary (summary.json's layout, written here once);
* :func:`crosscheck` — the paper's closed-form method on the same desired path and on the path
  the certified tail swims, compared with the collocation;
* :func:`active_constraints` — the limits the chosen plan touches, by their problem keys.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import budget as B
from . import cache as C
from . import interrupt
from . import guess as G
from . import runup
from . import suggestion as S
from .certificate import Certificate
from .constraints import of_tank
from .constraints import violations as constraint_violations
from .feasibility import REFINE_FRACTION, Search, Study
from .inverse import closed_form_inverse
from .model import FishModel
from .ocp import (WALL_BACKOFF_M, Grid, NlpSolution, OcpProblem, Transcription,
                  aligned_to_knots, grid_intervals, variable_sizes)
from .paths import Delayed, SplinePath, TimedGeometry
from .problem import RUNUP_STEP_S, Problem
from .spec import FREE
from .tailparam import parametrisation
from .simulate import Trajectory, output_grid
from .errors import ProblemError
from .export import DEFAULT_EXPORT

#: the starts of each slower version of a path the suggestion tries (fishocp.suggestion)
SUGGEST_STARTS = 1
#: when a limit counts as active (``active_constraints``), for every kind of limit: the plan
#: (the NLP's solution) or the servo frames it exports (the certificate's executed profile)
#: come within this fraction of the limit's scale of the bound the NLP keeps (the stated
#: limit tightened by its back-off, ocp.LIMIT_BACKOFF / WALL_BACKOFF_M).  Scales: the half
#: stall range, the rate and acceleration limits, the width of a sinusoid parameter's range,
#: the tolerance for a wall or an obstacle, the velocity box and the surge speed's scale.
ACTIVE_FRACTION = 1e-3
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
MEMORY_FRACTION = 0.85     # address-space cap, as a fraction of physical memory


class NotSolved(Exception):
    """The NLP was not attempted or was abandoned (too large for this machine, out of memory):
    the answer is undecided.  ``summary`` says why, in the layout of a solve summary."""

    def __init__(self, message: str, summary: dict):
        super().__init__(message)
        self.summary = summary


def limit_memory(fraction: float = MEMORY_FRACTION) -> None:
    """Cap this process's address space at ``fraction`` of physical memory (never raising an
    existing lower cap), so that running out of memory is an allocation failure the solver
    reports rather than the kernel's out-of-memory kill."""
    import resource
    phys = machine_memory_bytes()
    if not math.isfinite(phys):
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = int(fraction * phys)
    if soft == resource.RLIM_INFINITY or soft > cap:
        if hard != resource.RLIM_INFINITY:
            cap = min(cap, hard)
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))


def machine_memory_bytes() -> float:
    """Physical memory of this machine [bytes] (inf where the OS does not say)."""
    import os
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def nlp_size(ocp: OcpProblem, grid: Grid) -> int:
    """Number of NLP variables of ``ocp`` on ``grid`` (the Transcription's layout)."""
    return sum(variable_sizes(ocp, grid).values())


def fits_in_memory(ocp: OcpProblem, grid: Grid) -> tuple[bool, str]:
    n = nlp_size(ocp, grid)
    need, have = n * BYTES_PER_VARIABLE, 0.75 * machine_memory_bytes()
    return need <= have, (f"the NLP has {n:,} variables and needs ~{need / 1e9:.3g} GB, more "
                          f"than 75 % of this machine's {have / 0.75e9:.3g} GB")


@dataclass
class SolveReport:
    status: str                         # feasible | infeasible | undecided
    message: str
    tr: Transcription
    nlp: NlpSolution
    t: np.ndarray
    sample: dict
    desired: object
    deviation: np.ndarray
    resim: Trajectory | None
    resimulation_error: float
    grids: list = field(default_factory=list)
    crosscheck: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    certificate: Certificate | None = None
    study: Study | None = None
    runup_search: dict | None = None
    suggestion: dict | None = None
    finer_tail: dict | None = None      # the search again with finer breakpoints (finer_tail)

    @property
    def feasible(self) -> bool:
        return self.status == "feasible"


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
    if problem.tank is not None and not free_init:
        X0, Y0 = problem.x0()[:2]
        for c in of_tank(problem.tank):                # the walls, then the obstacles
            if c.violations([0.0], [X0], [Y0]):
                raise ProblemError(problem.file, "initial_state", f"the fish starts at "
                                   f"({X0:g}, {Y0:g}) m, {c.refusal()}")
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
                     constraints=tuple(of_tank(problem.tank)),
                     score_from=runup, rest_start=rest_start, geometry=problem.geometry,
                     speed_range=problem.speed_range, reach_end=reach_end,
                     tail_out=tail_out(problem, law, path) if reach_end else 0.0,
                     end_rest=problem.end == "rest" and reach_end)
    if ocp.free_timing:
        ocp = dataclasses.replace(ocp, path=TimedGeometry(problem.geometry, ocp.nominal_speed,
                                                          runup))
    return aligned_to_knots(ocp)



def tail_out(problem: Problem, law, path) -> float:
    """How long [s] the plan is scored past its horizon (``method.tail_out_s``): only where
    the law's last stroke may differ from the others (its parametrisation's ``free_end``: a
    free or varying tail) and the path's continuation is known — an analytic path (circle,
    line, figure-eight, lemniscate) goes on as it is, a free timing's curve along its end
    tangent at the fish's speed; a timed track or waypoints end where their samples do, and
    a continuation guessed for them pulled plans of swimmable tracks off their law.  A run-up
    probe (the path's first seconds, ``path_horizon``) has none either: its end is no end of
    the path, and scored past it the figure-eight's 3 s probe arrived 9.4 mm off where it
    arrives 5.3 mm off without."""
    from .tailparam import law_parametrisation

    if not law_parametrisation(law).free_end or problem.end == "rest":
        return 0.0                   # end: rest: the plan ends at rest, nothing comes after
    if problem.geometry is None and math.isfinite(getattr(path, "t_end", math.inf)):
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
    reproduce the planned θ(t) exactly (see :func:`fishocp.ocp.knot_times`)."""
    return max(2, round(FREE_KNOT_SPACING_S * rate_hz)) / rate_hz


def grid_for(ocp: OcpProblem, method: dict, factor: int = 1) -> Grid:
    n = grid_intervals(ocp, method["intervals_per_s"]) * factor
    return Grid(max(n, 2), method["degree"], method["scheme"])


def solve_problem(problem: Problem, *, verbose=False, progress=True,
                  with_crosscheck=True, should_stop=None, with_suggestion=True,
                  executor=None, workers: int = 1, closest: bool = True,
                  cache: bool = False) -> SolveReport:
    """The feasibility study (:mod:`fishocp.feasibility`) and its report; ``with_crosscheck``
    runs the closed-form method on the desired and the closest path too (`fishocp check`
    skips it: 2.4 of its 4.9 s on circle.yaml, for files it does not write).  A fish put at
    rest is searched in two stages (:mod:`fishocp.runup`), another by the problem's own
    search (:func:`fishocp.runup.direct`); an infeasible
    time-stamped path gets a suggestion, the fastest speed at which it is certified
    (:func:`suggest`), unless ``with_suggestion`` is False.  ``executor`` (a dask Client, or
    anything with ``submit``) runs the whole path's further starts on ``workers`` workers."""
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
    key = C.fingerprint(problem, suggestion=with_suggestion) if cache else None
    kept = _restore(problem, C.load(key)) if key else None
    if kept is not None:
        say("the search of this problem was made before (its verdict kept): continuing from it")
        study, ocp, runup_search, finer, suggestion = kept
    else:
        study, ocp, runup_search, finer, suggestion = _search(
            problem, deadline, say, par, kw, with_suggestion and not geometry)
        if (key and study.status in ("feasible", "infeasible") and study.chosen is not None
                and not study.budget_exhausted and B.now() < deadline
                and not interrupt.pending()):        # a search made to its end, only
            C.store(key, _kept_entry(problem, study, ocp, runup_search, finer, suggestion),
                    study.chosen.sol.w)
    if closest and study.status == "feasible" and B.now() < deadline:
        study = closest_plan(problem, study, deadline, **kw)
    if geometry and study.status != "feasible":
        study.message = geometry + "; " + study.message
    study.elapsed_s = time.monotonic() - t_wall
    study.cpu_s = min(B.now(), deadline) - cpu0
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
    return rep


def _search(problem: Problem, deadline: float, say, par: dict, kw: dict,
            with_suggestion: bool):
    """The search of a problem (its verdict's study, OcpProblem, run-up record, finer-tail
    record, suggestion); "infeasible" only where the search was made to its end within the
    budget, otherwise "undecided" with the best plan."""
    finer = None
    tools = dict(run_study=run_study, build_ocp=build_ocp, export_rate=export_rate,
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
            problem, deadline, say, run_study=run_study, build_ocp=build_ocp,
            export_rate=export_rate, parallel=par,
            evaluate=lambda label, tr, sol: evaluate_plan(problem, tr, sol, label), **kw)
    else:
        study, ocp, _, runup_search = runup.direct(
            problem, deadline, say, run_study=run_study, build_ocp=build_ocp,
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
            return run_study(v, build_ocp(v, None, window), deadline,
                             method={"starts": SUGGEST_STARTS}, **quiet)

        def search(variant):
            return _search(variant, deadline, lambda msg: None, par, quiet, False)[0]

        stages = [(runup_search or {}).get(k) or {} for k in ("swimming", "swimming_fine")]
        devs = [r["max_deviation_resimulated_m"] for r in stages
                if r.get("max_deviation_resimulated_m") is not None]
        own = min(devs) if devs else None
        suggestion = S.suggest(problem, deadline, say, swim=swim, search=search,
                               swim_is_search=not problem.starts_at_rest,
                               own_dev=own if own is not None else runup.executed(study))
        if study.status == "infeasible":
            study.message += "; " + suggestion["message"]
    return study, ocp, runup_search, finer, suggestion


def closest_plan(problem: Problem, study, deadline: float, **kw):
    """``solve`` goes on from the certified plan to the closest one the budget allows
    (:meth:`fishocp.feasibility.Search.closest`: the largest deviation minimised from it); the
    verdict's study with it chosen where it is certified closer."""
    c = study.chosen
    if c is None or not c.certified:
        return study
    ocp = dataclasses.replace(c.tr.ocp, minimax=False)
    search = _search_of(problem, ocp, deadline, **kw)
    search.keep(c.tr)
    search.repeated = True        # its several solves share one expanded solver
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
    """A :class:`~fishocp.feasibility.Search` of ``ocp`` with the problem's options."""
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
    """What :mod:`fishocp.cache` keeps of a search: its verdict, its record and how to build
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


def _restore(problem: Problem, entry: dict | None):
    """The search kept in ``entry`` (:func:`_kept_entry`) rebuilt: its plan's NLP, the plan
    certified again (as every plan is); None where it cannot be rebuilt."""
    if entry is None:
        return None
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
    study = Study(entry["status"], entry["message"], c, [c], entry["grids"], entry["starts"],
                  float(problem.method["time_budget_s"]), kept=entry["record"],
                  best_max_deviation_m=entry["best_max_deviation_m"])
    return study, ocp, entry["runup_search"], entry["finer_tail"], \
        entry["suggestion"]


def geometric_facts(problem: Problem) -> str:
    """What the tank makes impossible before any solve (empty: nothing): a desired path
    that passes more than the tolerance inside an obstacle's margin or beyond a wall's — the
    fish's centre of mass must keep out, so it leaves the path there by at least as much —
    named by its key, with what would fix it.  A fact of geometry, not of a search."""
    if problem.tank is None:
        return ""
    if problem.free_timing:
        s = np.linspace(0.0, problem.geometry.length, 2001)
        X, Y = problem.geometry.point(s)
        t = s
        where = "at s = {:.3f} m along it"
    else:
        t = output_grid(problem.horizon_s, 100.0)
        ps = problem.path(t)
        X, Y, where = ps.X, ps.Y, "at t = {:.2f} s of the path"
    facts = []
    for v in constraint_violations(problem.tank, t, X, Y):
        if v["by_m"] <= problem.tolerance_m:
            continue                         # the fish may keep out within the tolerance
        kind = ("margin" if "obstacles" in v["wall"] else "allowed region (the wall less the "
                "tank's margin)")
        fix = ("move the path, the obstacle, or shrink tank.margin_m" if
               "obstacles" in v["wall"] else "move the path, or the tank's walls")
        facts.append(f"the desired path passes {v['by_m'] * 1e3:.3g} mm inside {v['wall']}'s "
                     f"{kind} ({where.format(v['at_s'])}), more than the tolerance "
                     f"{problem.tolerance_m * 1e3:g} mm: {fix}")
    return "; ".join(facts)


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


def run_study(problem: Problem, ocp: OcpProblem, deadline: float, *, method=None,
              verbose=False, progress=True, should_stop=None, seed=None, executor=None,
              workers: int = 1, until=None) -> Study:
    """The feasibility study of one problem variant ``ocp`` (its run-up fixed), stopping at
    ``deadline`` (on the work clock, :func:`fishocp.budget.now`); ``method`` overrides the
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
    certified as the search does (:meth:`fishocp.feasibility.Search.evaluate`)."""
    search = _search_of(problem, tr.ocp)
    search.keep(tr)
    return search.evaluate(label, tr, sol)


def staged_study(problem: Problem, ocp: OcpProblem, deadline: float, *, method=None,
                 executor=None, workers: int = 1, **kw):
    """:func:`run_study` of ``ocp``; after a run-up from rest on a path longer than
    :data:`fishocp.runup.PROBE_PATH_S`, its first start is the plan of the run-up and the path's first
    seconds (a probe study of its own) extended to the whole path: a single start over the
    whole horizon often settles in a poor local optimum of the run-up (the paper's circle from
    0.1 m behind, 8 s: 23.9 mm from the tool's guess, 9.2 mm and certified so)."""
    seed = None
    T = ocp.score_from
    if ocp.rest_start and T > 0 and problem.horizon_s > runup.PROBE_PATH_S + 1e-9:
        short = run_study(problem, build_ocp(problem, T, runup.PROBE_PATH_S), deadline,
                          method={"starts": 1, "probe": True}, **{**kw, "progress": False})
        best = short.best_converged()
        if best is not None:
            seed = ("the plan of the run-up and the path's first "
                    f"{runup.PROBE_PATH_S:g} s, extended to the whole path",
                    lambda tr, c=best: G.extend_solution(tr, c.tr, c.sol.w))
    return run_study(problem, ocp, deadline, method=method, seed=seed, executor=executor,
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


def active_constraints(rep: SolveReport, problem: Problem) -> list[str]:
    """The limits that bind, by their problem keys: the plan or its servo frames come within
    :data:`ACTIVE_FRACTION` of the limit's scale of the bound the NLP keeps (a lead-in of an
    ``initial_state: free`` is not a limit: :func:`lead_in_at_envelope`)."""
    tr, s = rep.tr, rep.sample
    ocp = tr.ocp
    out = tr.active_limits(rep.nlp.w, ACTIVE_FRACTION)
    cert = rep.certificate
    if cert is not None and cert.margins:          # the frames the servo executes
        scale = ocp.limit_scales()
        for name, margin in cert.margins.items():
            if name in scale and margin - scale[name][1] <= ACTIVE_FRACTION * scale[name][0]:
                out.append(name)
    if ocp.forward_only and s["x"][:, 3].min() <= ACTIVE_FRACTION * ocp.scales["x"][3]:
        out.append("forward_only (v_cx >= 0)")
    XS = tr.split(rep.nlp.w)[0]
    XP = XS[:, tr.in_plan]                             # the plan's points, not its tail-out
    near = WALL_BACKOFF_M + ACTIVE_FRACTION * problem.tolerance_m   # the NLP's wall bound
    for c in ocp.constraints:                          # the walls, the obstacles
        if c.active(XP[0], XP[1], near):
            out.append(c.key)
    box = tr.ubx[tr.slices["x"]].reshape(6, -1, order="F")[3:6] * ocp.scales["x"][3:6, None]
    if np.any(np.abs(XS[3:6, 1:]) >= (1 - ACTIVE_FRACTION) * box[:, 1:]):
        out.append("velocity box (2 x the full-stroke swimming speeds)")
    p = tr.param.stroke(tr, rep.nlp.w)
    if p is not None:                                  # the stroke's parameter bounds
        plo, phi = tr.sinusoid_bounds()
        names = ("offset_deg", "amplitude_deg", "frequency_hz", "phase_deg")
        for i, name in enumerate(names):
            if plo[i] < phi[i]:
                w = ACTIVE_FRACTION * ((phi[i] - plo[i]) if np.isfinite(phi[i] - plo[i])
                                       else max(abs(plo[i]), 1.0))
                if p[i] <= plo[i] + w or p[i] >= phi[i] - w:
                    out.append(f"tail.law.{name} bound")
        rng = tr.parameter_ranges
        half = 0.5 * (ocp.stall[1] - ocp.stall[0])
        for name, q in tr.spline_coefs(rep.nlp.w).items():
            lo_q, hi_q = rng[name]
            if np.any(q <= lo_q + ACTIVE_FRACTION * half) or \
                    np.any(q >= hi_q - ACTIVE_FRACTION * half):
                out.append(f"tail.law.{name}_deg spline bound")
    order = ("tail.stall_deg (max)", "tail.stall_deg (min)", "tail.max_rate_deg_s",
             "tail.max_accel_deg_s2")                  # the tail's limits first, in one order
    out = list(dict.fromkeys(out))
    return sorted(out, key=lambda k: order.index(k) if k in order else len(order))


def lead_in_at_envelope(rep: SolveReport) -> bool | None:
    """For ``initial_state: free``: whether the lead-in's start (the free swimming state the
    plan begins in) reached the swimming envelope it is kept inside (None otherwise)."""
    ocp = rep.tr.ocp
    if not (isinstance(ocp.initial, str) and ocp.initial == "free"):
        return None
    XS = rep.tr.split(rep.nlp.w)[0]
    return bool(np.any(np.abs(XS[3:6, 0]) >= (1 - ACTIVE_FRACTION) * ocp.swim_envelope))


def crosscheck(rep: SolveReport, problem: Problem) -> dict:
    """The paper's closed-form method on the desired path and on the closest feasible path,
    from the collocation's ψ, ω_z where the path starts (after a run-up), on the path's own
    clock; a free timing has no desired timed path: only the closest path is compared."""
    tr, s = rep.tr, rep.sample
    ocp = tr.ocp
    T = ocp.score_from
    on = rep.t >= T - 1e-9
    t = rep.t[on] - T
    theta_plan = s["theta"][on]
    model = FishModel(problem.fish)
    x0 = tr.sample(rep.nlp.w, np.array([T]))["x"][0]
    sign = problem.method["sign"]
    f, ph = problem.tail.frequency, problem.tail.phase
    p = tr.param.stroke(tr, rep.nlp.w)
    if p is not None:
        f = float(p[2])
        ph = float(p[3]) + 2 * math.pi * f * T          # the phase on the path's clock
    if sign == "frequency" and not f:
        sign = "state"
    kw = dict(sign=sign, frequency=f, phase=ph, stall=ocp.stall,
              consistency_rel_tol=problem.method["consistency_rel_tol"])
    out = {"sign_rule": sign, "initial_psi_rad": float(x0[2]),
           "initial_omega_z_rad_s": float(x0[5]), "from_s": T}
    paths = [] if ocp.free_timing else [("desired_path", problem.path)]
    r = rep.resim
    if r is not None and r.success and on.sum() >= 6:
        # the closest feasible path as the direct model swims it with the collocated tail (its
        # derivatives exact), so that both methods see a path that is exactly swimmable
        rt = r.t >= T - 1e-9
        pd = np.array(model.path_derivs.map(int(rt.sum()))(r.x[rt].T, r.theta[rt],
                                                           r.theta_ddot[rt]))
        paths.append(("closest_feasible_path", SplinePath(r.t[rt] - T, r.x[rt, 0],
                                                          r.x[rt, 1], derivs=list(pd),
                                                          kind="resimulated")))
    for name, path in paths:
        inv = closed_form_inverse(model, path, t, x0[2], x0[5], **kw)
        if not inv.success:
            out[name] = {"status": "failed", "message": inv.message}
            continue
        d = inv.diagnostics
        m = inv.trusted & np.isfinite(inv.theta)
        diff = np.abs(inv.theta - theta_plan)[m]
        out[name] = {
            "feasible_by_paper_method": d["feasible_by_paper_method"],
            "failed_conditions": d["failed_conditions"],
            "max_abs_theta_difference_deg": float(np.degrees(diff.max())) if diff.size else None,
            "median_abs_theta_difference_deg": float(np.degrees(np.median(diff))) if diff.size
            else None,
            "max_abs_theta_difference_first_half_deg":
                float(np.degrees(diff[t[m] <= 0.5 * t[-1]].max()))
                if np.any(t[m] <= 0.5 * t[-1]) else None,
            "consistency_rms_rad_s2": d["consistency"]["rms_rad_s2"],
            "consistency_relative_rms": d["consistency"]["relative_rms"],
            "max_abs_theta_deg": d["stall"]["max_abs_theta_deg"],
            "reversals": d["reversals"]["count"],
            "psi_growth_at_end": d["psi_sensitivity"]["growth_at_end"],
        }
    out["collocation_verdict"] = rep.status
    out["note"] = ("the closed-form method integrates (27) forward, so its theta drifts as the "
                   "heading error grows (psi_growth_at_end); compare early times first")
    return out


def _summary(rep: SolveReport, problem: Problem) -> dict:
    tr, s, sol = rep.tr, rep.sample, rep.nlp
    ocp = tr.ocp
    out = problem.header()
    out.update({
        "command": "solve",
        "status": rep.status,
        "feasible": rep.feasible,
        "message": rep.message,
        "max_deviation_m": float(rep.deviation.max()),
        "rms_deviation_m": scored_rms(rep.deviation, rep.desired),
        "time_of_max_deviation_s": float(rep.t[np.argmax(rep.deviation)]),
        "outside_tolerance": _outside(rep.t, rep.deviation, problem.tolerance_m),
        "tolerance_m": problem.tolerance_m,
        "resimulation_error_m": rep.resimulation_error,
        "resimulation_ok": bool(rep.resimulation_error <= REFINE_FRACTION * problem.tolerance_m),
        "max_deviation_resimulated_m": (rep.certificate.max_deviation_m
                                        if rep.certificate is not None else None),
        "certificate": rep.certificate.summary() if rep.certificate is not None else None,
        "search": rep.study.record() if rep.study is not None else None,
        "solver": {"status": sol.status, "iterations": sol.iterations, "time_s": sol.time_s,
                   "success": sol.success, "objective_deviation": sol.cost_deviation,
                   "objective_regularisation": sol.cost_regularisation,
                   "max_constraint_violation": sol.max_constraint_violation,
                   "options": {**problem.solver}},
        "method": {**problem.method, "intervals": tr.N, "lead_in_s": ocp.lead_in},
        "grids": rep.grids,
        "runup_s": ocp.score_from,
        "plan_s": ocp.horizon,
        "starts_from_rest": bool(problem.starts_at_rest),
        "tail_starts_at_rest": bool(ocp.rest_start),
        "runup_search": rep.runup_search,
        "suggestion": rep.suggestion,
        "finer_tail": rep.finer_tail,
        "timing": timing_summary(rep) if ocp.free_timing else None,
        "path": {**ocp.path.describe(), "timing": "free" if ocp.free_timing else "fixed",
                 **({"time_scale": problem.time_scale} if problem.time_scale != 1 else {})},
        "initial_state_mode": problem.initial_state if isinstance(problem.initial_state, str)
        else "given",
        "initial_state": tr.initial_state(sol.w).tolist(),
        "limits": {"stall_deg": [math.degrees(v) for v in ocp.stall],
                   "max_rate_deg_s": None if ocp.max_rate is None else math.degrees(ocp.max_rate),
                   "max_accel_deg_s2": None if ocp.max_accel is None else math.degrees(ocp.max_accel),
                   "forward_only": ocp.forward_only},
        "tail": {"max_abs_deg": float(np.degrees(np.abs(s["theta"]).max())),
                 "range_deg": [float(np.degrees(s["theta"].min())),
                               float(np.degrees(s["theta"].max()))],
                 "max_rate_deg_s": float(np.degrees(np.abs(s["theta_dot"]).max())),
                 "max_accel_deg_s2": float(np.degrees(np.abs(s["theta_ddot"]).max())),
                 "law": _law_summary(rep)},
        "min_v_cx_m_s": float(s["x"][:, 3].min()),
        # how the plan ends (end: swim | rest): the tail's angle, rate and the fish's speed at
        # the plan's last sample
        "end": {"mode": problem.end, "theta_deg": float(np.degrees(s["theta"][-1])),
                "theta_dot_deg_s": float(np.degrees(s["theta_dot"][-1])),
                "speed_m_s": float(np.hypot(s["x"][-1, 3], s["x"][-1, 4]))},
        "max_abs_residual_26_rad_s2": float(np.abs(s["residual_26"]).max()),
        "active_constraints": active_constraints(rep, problem) if sol.success else [],
        "lead_in_at_envelope": lead_in_at_envelope(rep) if sol.success else None,
        "crosscheck": rep.crosscheck,
        "warnings": _warnings(rep, problem),
        "tank": None if ocp.tank is None else {
            **ocp.tank.summary(),
            "desired_path_outside": constraint_violations(ocp.tank, rep.t, rep.desired.X,
                                                          rep.desired.Y),
            "closest_path_outside": (rep.certificate.walls if rep.certificate is not None
                                     else None)},
    })
    return out


#: the fish's start is "far" from the path's when farther than this many tolerances
FAR_START_TOLERANCES = 1.0


def _warnings(rep: SolveReport, problem: Problem) -> list[str]:
    """What a user must know beside the verdict (each names its cause and its key)."""
    tr, ocp, sol = rep.tr, rep.tr.ocp, rep.nlp
    out = []
    chosen = rep.study.chosen if rep.study else None
    by_design = chosen is not None and chosen.objective == "mean-square"   # ACCEPTABLE_IPOPT
    if sol.status == "Solved_To_Acceptable_Level" and (
            not by_design or any(k.startswith("acceptable") for k in problem.solver)):
        out.append("the answer's Ipopt solve stopped at its acceptable level, not its "
                   "tolerance (solver.acceptable_tol)")
    failed = sum(c.sol.failed_evaluations for c in rep.study.candidates) if rep.study else 0
    if failed:
        out.append(f"Ipopt met {failed} trial points where the model is NaN or Inf (CasADi's "
                   "'NaN detected' lines, counted here) and stepped back from them")
    if rep.resimulation_error > REFINE_FRACTION * problem.tolerance_m:
        skipped = next((g["refinement_skipped"] for g in rep.grids[::-1]
                        if "refinement_skipped" in g), None)
        out.append(f"the plan and its re-simulation differ by {rep.resimulation_error * 1e3:.3g} "
                   f"mm, more than {REFINE_FRACTION:g} x tolerance_m " +
                   (f"(not refined: {skipped})" if skipped
                    else "(refine with method.intervals_per_s)"))
    x0 = tr.initial_state(sol.w)
    mode = problem.initial_state if isinstance(problem.initial_state, str) else "given"
    if mode != "free" and ocp.score_from == 0 and not ocp.free_timing:
        p0 = ocp.path(np.array([0.0]))
        gap = float(np.hypot(x0[0] - p0.X[0], x0[1] - p0.Y[0]))
        if gap > FAR_START_TOLERANCES * problem.tolerance_m:
            def xy(a, b):
                return f"({round(a, 3) + 0.0:.3f}, {round(b, 3) + 0.0:.3f}) m"
            out.append(f"the fish starts {gap:.3g} m from the path's start (initial_state "
                       f"{mode}: at {xy(x0[0], x0[1])}; the path starts at "
                       f"{xy(p0.X[0], p0.Y[0])}) with no run-up (runup_s: 0)")
    if mode == "free":
        out.append(f"the servo file assumes the fish already swimming at its first frame "
                   f"(initial_state free: v_cx {x0[3]:.3g} m/s, v_cy {x0[4]:.3g} m/s, omega_z "
                   f"{x0[5]:.3g} rad/s), not at rest")
    elif problem.starts_at_rest and not ocp.rest_start:
        th0 = float(np.degrees(tr.tail_law(sol.w).theta(0.0)))
        if abs(th0) > 0.5:
            out.append(f"the servo file starts the tail at {th0:.3g} deg with the fish at rest "
                       "(runup_s: 0): a step the servo makes at once; runup_s: auto starts it "
                       "from rest")
    speed = getattr(ocp.path, "speed", None)
    if rep.status != "feasible" and speed is not None:
        best = rep.study.best_converged() if rep.study else None
        swum = best is not None and best.executed_deviation <= TOP_SPEED_SWUM * ocp.tolerance
        top, f = stroke_top_speed(ocp)
        sug = rep.suggestion or {}
        faster = (sug.get("key") == "path.speed" and sug.get("value") is not None and
                  top is not None and sug["value"] > top)   # the search swam faster: no claim
        if top is not None and speed > top and not swum and not faster:
            how = (f"the fullest stroke at {f:g} Hz" if not _frequency_free(ocp) else
                   f"the fullest sinusoidal stroke the rate and acceleration limits allow, at "
                   f"{f:g} Hz")
            out.append(f"path.speed {speed:g} m/s is above the fish's top mean speed, "
                       f"{top:.3f} m/s with these limits ({how})")
    return out


#: a plan whose frames come within this many tolerances of the path swims it nearly: no
#: top-speed warning contradicts it
TOP_SPEED_SWUM = 2.0
#: the tail frequencies [Hz] at which the top speed of a free tail (or a free frequency) is
#: looked for: the fullest stroke that the rate and acceleration limits allow at each
TOP_SPEED_FREQUENCIES_HZ = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0)


def _frequency_free(ocp: OcpProblem) -> bool:
    return parametrisation(ocp).start_freedom(ocp)["frequency"]


def stroke_top_speed(ocp: OcpProblem) -> tuple[float | None, float | None]:
    """The fish's top mean progression speed [m/s] with these limits, and the stroke
    frequency [Hz] it is reached at: the fullest stroke at the law's frequency; for a free
    tail or a free frequency, the fastest of the fullest strokes the rate and acceleration
    limits allow at each of :data:`TOP_SPEED_FREQUENCIES_HZ` — (None, None) without a rate
    or acceleration limit (no stroke is fastest then)."""
    if not _frequency_free(ocp):
        return ocp.top_speed, ocp.frequency_guess
    if ocp.max_rate is None and ocp.max_accel is None:
        return None, None
    best = (0.0, None)
    for f in TOP_SPEED_FREQUENCIES_HZ:
        v = dataclasses.replace(ocp, frequency_guess=f).top_speed
        if v > best[0]:
            best = (v, f)
    return best


def scored_rms(dev, desired) -> float:
    """RMS [m] of the deviations ``dev`` over the samples where something is scored (the
    desired point is defined: not the run-up, not a free timing's fish past the end)."""
    m = np.isfinite(np.asarray(desired.X, float)) if desired is not None else \
        np.ones(len(dev), bool)
    return float(np.sqrt(np.mean(dev[m] ** 2))) if m.any() else 0.0


def timing_summary(rep: SolveReport) -> dict:
    """A free timing's outcome: how long the fish takes along the curve (from the run-up's
    end until its progress reaches the curve's end) and its progression speeds."""
    tr, w = rep.tr, rep.nlp.w
    ocp = tr.ocp
    L = ocp.geometry.length
    t = rep.t
    s = tr.progress(w, t)
    v = tr.progress(w, t, 1)
    done = np.flatnonzero((s >= L * (1 - 1e-6)) & (t >= ocp.score_from))
    if done.size:
        i = int(done[0])
        # the crossing, between samples
        if i > 0 and s[i] > s[i - 1]:
            t_end = t[i - 1] + (L - s[i - 1]) / (s[i] - s[i - 1]) * (t[i] - t[i - 1])
        else:
            t_end = float(t[i])
        t_end = min(float(t_end), float(t[-1]))
    else:
        t_end = float(t[-1])
    on = (t >= ocp.score_from) & (t <= t_end)
    dur = float(t_end - ocp.score_from)
    return {"duration_s": dur, "length_m": L,
            "mean_speed_m_s": L / dur if dur > 0 else None,
            "min_speed_m_s": float(v[on].min()) if on.any() else None,
            "max_speed_m_s": float(v[on].max()) if on.any() else None,
            "end_reached_s": float(t_end) if done.size else None,
            "end_point_m": [float(v[0]) for v in ocp.geometry.point([L])],
            "speed_range_m_s": list(ocp.speed_range)}


def _outside(t, dev, tol) -> list[dict]:
    """Time spans where the closest feasible path is farther than ``tol`` from the desired one."""
    out, bad = [], dev > tol
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        out.append({"t_start_s": float(t[a]), "t_end_s": float(t[b - 1]),
                    "max_deviation_m": float(dev[a:b].max())})
    return out


def _law_summary(rep: SolveReport) -> dict:
    """summary.json's ``tail.law``: the solved law in its file form (its parametrisation's
    :meth:`~fishocp.tailparam.TailParametrisation.summary`), read back by
    :func:`fishocp.tail.law_from_dict`."""
    tr = rep.tr
    return tr.param.summary(tr, rep.nlp.w, rep.t[rep.t >= tr.ocp.score_from])

