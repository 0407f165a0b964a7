"""A fish put into the tank at rest: the path first, as if the fish were already swimming, then
from where it is put.

The NLP of a fish that starts at rest is hard where the plan of a fish already swimming is
easy: from rest the tail must build up the stroke and the fish its sway and yaw before the
path begins, and Ipopt, started from the tool's guess, settles in poor local optima (an 8 cm
circle at 0.04 m/s from rest: 18.7 mm; the same circle swum from a free initial state: 7.6 mm,
and from rest, started from that plan, 6.9 mm).  So the search is a continuation in two
stages, the first where the problem is easy:

1. **On the path** (:func:`swimming`): the problem with ``initial_state: free`` — the fish
   already swimming, in any state of its swimming envelope, a lead-in before the path — solved
   by the search of :mod:`fishocp.search.feasibility` (its starts, refinement and minimax).  Its tail
   is the stroke the path asks for.  For a free tail whose plan is not certified and rides the
   tail's limits, it is solved again with breakpoints :data:`FINE_KNOT_S` apart (the fullest
   strokes at ~2 Hz pressed against the stall bound and the servo's rate: an 8 cm circle at
   0.04 m/s, 14.4 mm with 0.1 s breakpoints, 7.6 mm with 0.04 s).
2. **From where the fish is put** (:func:`from_pose`): the problem as asked, a run-up of
   ``runup_s`` from rest at the pose, started from the first stage's plan
   (:func:`fishocp.transcribe.guess.onto_path`: its states and tail on the path, its tail faded in over the
   run-up's last :data:`FADE_S`), each solved for its largest deviation at once (the minimax
   objective: from a seed this near, the mean-square first stage only moved the plan away,
   8 cm circle from rest: 9.2 mm, against 6.7 mm minimax at once).  ``runup_s: auto`` starts at an estimate of the time the fish
   needs to reach the path (:func:`runup_estimate`) and lengthens it while the plan is not
   certified and a longer run-up still brings the fish closer: a longer run-up can only help
   (the fish may wait at rest), so lengthening is the search's only direction.  The certified
   plan of a free tail is then cut to the run-up it uses (:func:`trimmed`: the seconds it waits
   at rest at the start are dropped, exactly, by whole breakpoint intervals).

The second stage's study is the verdict; the first's is its evidence of what the path asks.
"""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from fishocp.runtime import budget as B
from fishocp.transcribe import guess as G
from fishocp.runtime.forked import ChildFailed, Forked, ForkExecutor
from fishocp.spec.problem import Problem, problem_from_document
from fishocp.spec.schema import RUNUP_MAX_AUTO_S, RUNUP_STEP_S
from fishocp.model.parts import TIME_EPS_S

#: the first stage's tail is faded in over this last part of the run-up [s]
FADE_S = 1.0
#: a free tail's finer breakpoints [s] (rounded to a multiple, at least two, of the servo's
#: frame period: 2 frames at 50 Hz), when its plan on the path rides the tail's limits
FINE_KNOT_S = 0.04
#: the second stage first solves the run-up with the path's first seconds only [s]
PROBE_PATH_S = 4.0
#: the first stage solves at most the path's first this many seconds [s] (what the stroke is
#: and how the fish enters the path; after them the second stage starts from the tool's guess)
SWIM_MAX_S = 30.0
#: the first stage's starts (the search's further starts beyond the tool's guess)
SWIM_STARTS = 4
#: a run-up not certified is lengthened by this fraction of itself, at least RUNUP_GROWTH_S
RUNUP_GROWTH = 0.5
RUNUP_GROWTH_S = 1.0
#: the lengthening stops when the longer run-up brings the fish less than this fraction closer
#: (the run-up is then not what fails)
RUNUP_PROGRESS = 0.1
#: an idle start is one where the tail's coefficients and the fish's speed stay below these
IDLE_RAD = 1e-6
IDLE_M_S = 1e-6


def swimming(problem: Problem) -> Problem:
    """The problem with the fish already swimming (``initial_state: free``, no run-up): the
    path as it is, every limit, wall and obstacle as they are."""
    doc = copy.deepcopy(problem.raw)
    doc["initial_state"] = "free"
    doc.pop("runup_s", None)
    return problem_from_document(doc, problem.file)


def with_knots(problem: Problem, spacing: float) -> Problem:
    """The problem with a free tail's breakpoints ``spacing`` [s] apart."""
    doc = copy.deepcopy(problem.raw)
    doc.setdefault("tail", {}).setdefault("law", {})["knot_spacing_s"] = spacing
    return problem_from_document(doc, problem.file)


def fine_spacing(rate_hz: float) -> float:
    """:data:`FINE_KNOT_S` as a multiple (at least two) of the frame period [s]."""
    return max(2, round(FINE_KNOT_S * rate_hz)) / rate_hz


def rides_limits(candidate) -> bool:
    """Whether a plan's tail reaches its stall bounds or its rate limit (within 2 %): where
    finer breakpoints can give the fish more (a plan inside its limits gains nothing)."""
    ocp = candidate.tr.ocp
    s = candidate.sample
    lo, hi = ocp.stall
    span = hi - lo
    at_stall = (s["theta"].max() >= hi - 0.02 * span) or (s["theta"].min() <= lo + 0.02 * span)
    at_rate = ocp.max_rate is not None and np.abs(s["theta_dot"]).max() >= 0.98 * ocp.max_rate
    return bool(at_stall or at_rate)


def runup_estimate(problem: Problem, ocp) -> float:
    """The run-up [s] the second stage starts from: the time the fish needs, from rest with its
    fullest stroke (:attr:`~fishocp.transcribe.ocpproblem.OcpProblem.full_stroke`), to cover the distance from
    its pose to the path's start, plus half a second per 90 deg it must turn and
    :data:`FADE_S`; in :data:`RUNUP_STEP_S` steps, at most :data:`RUNUP_MAX_AUTO_S`."""
    x0 = problem.x0()
    if ocp.free_timing:
        px, py = ocp.geometry.point([0.0, min(0.01, ocp.geometry.length)])
    else:
        ps = problem.path(np.array([0.0, 0.05]))
        px, py = ps.X, ps.Y
    d = math.hypot(px[0] - x0[0], py[0] - x0[1])
    heading = math.atan2(py[1] - py[0], px[1] - px[0])
    turn = abs(math.remainder(heading - x0[2], 2 * math.pi))
    fs = ocp.full_stroke
    covered = np.hypot(fs.x[:, 0], fs.x[:, 1])
    reach = np.flatnonzero(covered >= d)
    t_d = float(fs.t[reach[0]]) if reach.size else float(fs.t[-1])
    T = t_d + 0.5 * turn / (0.5 * math.pi) + (FADE_S if ocp.free_tail else 0.0)
    return min(RUNUP_MAX_AUTO_S, runup_step(ocp) * math.ceil(T / runup_step(ocp) - 1e-9))


def _at_start(problem: Problem, ocp) -> bool:
    """Whether the fish is put within the tolerance of the path's start (a path that may
    start from rest, as the fish does: then no run-up at all is tried first)."""
    x0 = problem.x0()
    if ocp.free_timing:
        px, py = ocp.geometry.point([0.0])
    else:
        p0 = problem.path(np.array([0.0]))
        px, py = p0.X, p0.Y
    return math.hypot(px[0] - x0[0], py[0] - x0[1]) <= problem.tolerance_m


def runup_step(ocp) -> float:
    """:data:`RUNUP_STEP_S` as a whole number of a free tail's breakpoint intervals [s]."""
    if not ocp.free_tail:
        return RUNUP_STEP_S
    s = ocp.knot_spacing
    return s * max(1, round(RUNUP_STEP_S / s))


def executed(study) -> float:
    best = study.best_converged()
    return best.executed_deviation if best is not None else math.inf


class _Context:
    """What the stages share: the deadline, the progress line, the solver's functions and
    options (passed in by :mod:`fishocp.search.pipeline`, which sits above this module)."""

    def __init__(self, deadline, say, run_search, build_ocp, parallel, kw):
        self.deadline, self.say = deadline, say
        self.run_search, self.build_ocp = run_search, build_ocp
        self.parallel, self.kw = parallel, kw
        ex = parallel.get("executor")
        self.width = 1 + (int(parallel.get("workers", 1)) if isinstance(ex, ForkExecutor) else 0)

    def left(self) -> bool:
        return B.now() < self.deadline


def search(problem: Problem, deadline: float, say, *, run_search, build_ocp, export_rate,
           evaluate, parallel: dict, **kw):
    """The two stages (module docstring) within ``deadline`` (work clock).  Returns (the study
    that makes the verdict, its problem variant (an OcpProblem), the problem it was solved as
    (the given one, or with finer breakpoints), the record for summary.json).

    A free tail (its breakpoints not given) is solved on the path with finer breakpoints as
    well where its plan there rides the tail's limits and is not certified with
    :data:`FINE_MARGIN` to spare, and the second stage is made with them where the default
    breakpoints fail it: "infeasible" is said after both."""
    ctx = _Context(deadline, say, run_search, build_ocp, parallel,
                   {**kw, "progress": _detail(kw.get("progress"))})
    record = {"method": "the path first, as if the fish were already swimming, then from "
                        "where it is put", "tried": []}
    law = problem.tail.law
    finer = law.type == "free" and not law.knot_spacing      # finer breakpoints may help
    fine = fine_spacing(export_rate(problem))
    s1 = _on_path(problem, None, ctx, finer, record)
    s1f = None
    base, first = problem, s1
    if finer and _wants_finer(s1, problem.tolerance_m) and ctx.left():
        s1f = _on_path(problem, fine, ctx, False, record, seed=s1.best_converged())
        if s1f.status == "feasible" or executed(s1f) < executed(s1):
            base, first = with_knots(problem, fine), s1f
    result = _from_pose(base, first, ctx, record)
    if (result[0].status != "feasible" and finer and base is problem and ctx.left() and
            s1.best_converged() is not None and rides_limits(s1.best_converged())):
        # the default breakpoints failed from the pose: the path with finer ones, then again
        if s1f is None:
            s1f = _on_path(problem, fine, ctx, False, record, seed=s1.best_converged())
        again = _from_pose(with_knots(problem, fine), s1f, ctx, record)
        if again[0].status == "feasible" or executed(again[0]) < executed(result[0]):
            result = again
    study, ocp, base, T = result
    record["knot_spacing_s"] = ocp.knot_spacing if ocp.free_tail else None
    if study.status == "feasible" and problem.runup == "auto" and ocp.free_tail:
        cut = trimmed(study.chosen, lambda T2: build_ocp(base, T2), evaluate)
        if cut is not None and cut.certified:
            say(f"the plan waits {T - cut.tr.ocp.score_from:g} s at rest before it starts: "
                f"a run-up of {cut.tr.ocp.score_from:g} s")
            record["trimmed_s"] = T - cut.tr.ocp.score_from
            study.candidates.append(cut)
            study.chosen, ocp, T = cut, cut.tr.ocp, cut.tr.ocp.score_from
            study.message = (f"max deviation {cut.cert.max_deviation_m:.4g} m <= tolerance "
                             f"{ocp.tolerance:g} m; {cut.cert.message}")
    record["chosen_runup_s"] = T
    if study.status != "feasible":
        study.message = _evidence(record, problem.tolerance_m) + "; " + study.message
    return study, ocp, base, record


def _evidence(record: dict, tol: float) -> str:
    """What the two stages searched, for a verdict that is not a certificate: the path as if
    the fish were already swimming on it (its starts, breakpoints, closest plan), and the
    run-ups from the pose tried on the path's first seconds and on the whole path."""
    def mm(v):
        return "-" if v is None else f"{v * 1e3:.3g} mm"

    parts = []
    for key in ("swimming", "swimming_fine"):
        r = record.get(key)
        if r:
            spacing = (f", breakpoints every {r['knot_spacing_s']:g} s"
                       if r.get("knot_spacing_s") else "")
            parts.append(f"on the path as if already swimming{spacing}: {r['status']} "
                         f"({mm(r['max_deviation_resimulated_m'])}, {r['starts']} "
                         f"start{'s' * (r['starts'] != 1)})")
    probes = record.get("probes") or []
    if probes:
        parts.append("run-ups on the path's first seconds: " + ", ".join(
            f"{p['runup_s']:g} s {mm(p['max_deviation_resimulated_m'])}" for p in probes))
    tried = record.get("tried") or []
    if tried:
        parts.append("from the pose on the whole path: " + ", ".join(
            f"{r['runup_s']:g} s {mm(r['max_deviation_resimulated_m'])}" for r in tried))
    if record.get("stalled"):
        parts.append("a longer run-up did not bring the fish closer")
    return "searched " + "; ".join(parts) if parts else "searched"


#: a free tail's plan on the path certified with less than this fraction of the tolerance to
#: spare, riding the tail's limits, is solved with finer breakpoints too (the run-up from rest
#: then costs some of the margin: an 8 cm circle at 0.04 m/s, 8.9 mm on the path with 0.1 s
#: breakpoints and 10.3 mm from rest; 4.7 mm on the path with 0.04 s)
FINE_MARGIN = 0.2


def _wants_finer(s1, tol: float) -> bool:
    best = s1.best_converged()
    return (best is not None and rides_limits(best) and
            (s1.status != "feasible" or executed(s1) > (1 - FINE_MARGIN) * tol))


def _on_path(problem, spacing, ctx, finer: bool, record, seed=None, swim: bool = True):
    """The first stage: the path as if the fish were already swimming (``swim``; else the
    problem as it is, a fish in a given state), with breakpoints ``spacing`` apart (None: the
    problem's), from ``seed`` (a plan with other breakpoints, refitted) where given.  With
    ``finer``, its starts end early once two ride the tail's limits without a certificate
    (finer breakpoints will be tried)."""
    variant = problem if spacing is None else with_knots(problem, spacing)
    if swim:
        variant = swimming(variant)

    def escalate(search) -> bool:
        best = search.best_converged()
        return finer and search.starts >= 2 and best is not None and rides_limits(best)

    what = "" if spacing is None else f", breakpoints every {spacing:g} s"
    if swim:
        ctx.say(f"on the path, as if the fish were already swimming (initial_state free){what}")
    elif spacing is not None:
        ctx.say(f"the plan rides the tail's limits: again with breakpoints every {spacing:g} s")
    s = (None if seed is None else
         ("the plan with other breakpoints, refitted",
          lambda tr, c=seed: G.from_solution(tr, c.tr, c.sol.w)))
    method = {"starts": SWIM_STARTS} if swim else {}
    if seed is not None:
        method["at_limits"] = True               # finer breakpoints: the first plan rode them
    window = SWIM_MAX_S if swim and problem.horizon_s > SWIM_MAX_S + 1e-9 else None
    study = ctx.run_search(variant, ctx.build_ocp(variant, None, window), ctx.deadline,
                          method=method or None, seed=s,
                          until=escalate if finer else None, **ctx.parallel, **ctx.kw)
    if swim or spacing is not None:
        ctx.say(f"on the path{what}: {_said(study)}")
    key = "swimming" if swim else "search"
    record[key if spacing is None else f"{key}_fine"] = {
        **_stage_record(study), "knot_spacing_s": spacing}
    return study


def direct(problem: Problem, deadline: float, say, *, run_search, build_ocp, export_rate,
           parallel: dict, **kw):
    """A fish that does not start at rest (already swimming, or in a given state): the
    problem's own search (:mod:`fishocp.search.feasibility`); a free tail whose plan rides the tail's
    limits without a certificate is searched again with breakpoints :data:`FINE_KNOT_S`
    apart, from it.  Returns (the study, its OcpProblem, the problem it was solved as, the
    record for summary.json)."""
    ctx = _Context(deadline, say, run_search, build_ocp, parallel,
                   {**kw, "progress": kw.get("progress")})
    record = {"method": "the problem's own search", "tried": []}
    law = problem.tail.law
    finer = law.type == "free" and not law.knot_spacing
    study = _on_path(problem, None, ctx, finer, record, swim=False)
    base = problem
    best = study.best_converged()
    if finer and study.status != "feasible" and best is not None and rides_limits(best) \
            and ctx.left():
        fine = fine_spacing(export_rate(problem))
        again = _on_path(problem, fine, ctx, False, record, seed=best, swim=False)
        if again.status == "feasible" or executed(again) < executed(study):
            again.message += (f" (with breakpoints every {fine:g} s, finer than the default: "
                              f"tail.law.knot_spacing_s {fine:g})")
            study, base = again, with_knots(problem, fine)
    record["knot_spacing_s"] = build_ocp(base).knot_spacing if law.type == "free" else None
    return study, build_ocp(base), base, record


def _from_pose(base, s1, ctx, record):
    """The second stage (module docstring) of ``base`` from the first stage's study ``s1``:
    (the study that makes the verdict, its OcpProblem, ``base``, its run-up [s])."""
    swim_best = _chosen(s1)
    build_ocp = ctx.build_ocp
    auto = base.runup == "auto"
    ocp0 = build_ocp(base, 0.0)
    T0 = runup_estimate(base, ocp0) if auto else float(base.runup)
    schedule = runup_schedule(T0, runup_step(build_ocp(base, T0))) if auto else [T0]
    if auto and ocp0.free_tail and T0 > 0 and _at_start(base, ocp0):
        schedule = [0.0] + schedule      # a free tail starts at rest by itself: no run-up
    stuck = s1.status != "feasible" and math.isfinite(executed(s1))   # the path itself fails
    probes: dict = {}
    studies = []
    pending = list(schedule)
    probing = swim_best is not None and base.horizon_s > PROBE_PATH_S + 1e-9
    while pending and ctx.left():
        if probing:
            batch = [T for T in pending if T not in probes][:ctx.width]
            if batch:
                for got in _probes(batch, base, swim_best, ctx):
                    probes[got["runup_s"]] = got
                    ctx.say(f"from the pose, a run-up of {got['runup_s']:g} s, on the path's "
                            f"first {PROBE_PATH_S:g} s: {got['said']}")
            ready = [T for T in pending if T in probes]
            ok = [T for T in ready if probes[T]["status"] == "feasible"]
            if not ok:
                devs = [probes[T]["dev"] for T in sorted(probes)]
                pending = [T for T in pending if T not in probes]
                if pending and not _progress(devs):
                    record["stalled"] = True     # a longer run-up no longer brings it closer
                    pending = []
                if pending:
                    continue
                T = min(ready or list(probes), key=lambda T: probes[T]["dev"])
            else:
                T = ok[0]
        else:
            T = pending[0]
        s2, ocp = _whole(base, T, swim_best, probes.get(T), ctx)
        dev = executed(s2)
        record["tried"].append({"runup_s": T, "status": s2.status,
                                "knot_spacing_s": ocp.knot_spacing if ocp.free_tail else None,
                                "max_deviation_resimulated_m": dev if math.isfinite(dev) else None,
                                "ipopt_iterations": sum(c.sol.iterations for c in s2.candidates),
                                "solves": len(s2.candidates)})
        ctx.say(f"from the pose, a run-up of {T:g} s: {_said(s2)}")
        studies.append((T, s2, ocp))
        if s2.status == "feasible":
            break
        if stuck and dev >= (1 - RUNUP_PROGRESS) * executed(s1):
            # as far from the path as the fish already swimming on it: the run-up is not
            # what fails, and a longer one will not bring it closer
            record["stalled"] = True
            break
        pending = [x for x in pending if x > T]
    if not studies:                         # out of time before any whole-path solve
        T = min(probes, key=lambda T: probes[T]["dev"]) if probes else schedule[0]
        s2, ocp = _whole(base, T, swim_best, probes.get(T), ctx)
        studies.append((T, s2, ocp))
    record.setdefault("probes", []).extend(_public(probes[T]) for T in sorted(probes))
    record["searched_up_to_s"] = max([record.get("searched_up_to_s", 0.0)] +
                                     [r[0] for r in studies] + list(probes))
    T, study, ocp = min(studies, key=lambda r: (r[1].status != "feasible", executed(r[1])))
    return study, ocp, base, T


def trimmed(c, build, evaluate):
    """The certified plan ``c`` of a free tail from rest with the seconds it waits at rest
    before the tail first moves cut off (whole breakpoint intervals, so that the B-spline is
    the same one shifted: its coefficients before the first that moves are zero, and the
    fish at rest with its tail at rest stays so); re-certified by ``evaluate(label, tr, sol)``
    on the problem ``build(runup)`` of the shorter run-up.  None: nothing to cut."""
    tr, w = c.tr, c.sol.w
    ocp = tr.ocp
    q = tr.spline_coefs(w)["theta"]
    moving = np.flatnonzero(np.abs(q) > IDLE_RAD)
    if not moving.size:
        return None
    s = ocp.knot_spacing
    XS = tr.split(w)[0]
    still = np.flatnonzero(np.any(np.abs(XS[3:6]) > IDLE_M_S, axis=0))
    t_move = tr.t_points[still[0]] if still.size else ocp.horizon
    d = int(moving[0]) - 3                      # coefficients 0 .. d + 2 are zero
    d = min(d, int(math.floor(t_move / s + 1e-9)), int(math.floor(ocp.score_from / s + 1e-9)))
    if d < 1:
        return None
    cut = d * s
    new = build(ocp.score_from - cut)
    from fishocp.transcribe.ocp import Transcription
    tr2 = Transcription(dataclasses.replace(new, minimax=ocp.minimax), tr.grid.__class__(
        round(tr.grid.intervals * (new.grid_end + new.lead_in) / (ocp.grid_end + ocp.lead_in)),
        tr.grid.degree, tr.grid.scheme))
    X2 = tr.sample(w, tr2.t_points + cut)["x"].T
    q2 = np.concatenate([np.zeros(3), q[d + 3:]])
    if len(q2) != tr2.n_coef:
        return None
    w2 = tr2.join(X2, np.zeros(4), {"theta": q2})
    sol2 = dataclasses.replace(c.sol, w=w2)
    return evaluate(c.label + f", {cut:g} s at rest cut off", tr2, sol2)


def runup_schedule(T0: float, step: float) -> list:
    """The run-ups ``runup_s: auto`` tries [s], in order: ``T0``, each the last lengthened by
    :data:`RUNUP_GROWTH` of itself (at least :data:`RUNUP_GROWTH_S`), in ``step`` steps, up to
    :data:`RUNUP_MAX_AUTO_S`."""
    out = [T0]
    while out[-1] < RUNUP_MAX_AUTO_S - 1e-9:
        T = out[-1]
        out.append(min(RUNUP_MAX_AUTO_S, step * math.ceil(
            (T + max(RUNUP_GROWTH_S, RUNUP_GROWTH * T)) / step - 1e-9)))
    return out


def _progress(devs: list) -> bool:
    """Whether the last of the run-ups tried (in order) still brought the fish closer than
    the one before by :data:`RUNUP_PROGRESS`."""
    if len(devs) < 2 or not math.isfinite(devs[-2]):
        return True
    return devs[-1] < (1 - RUNUP_PROGRESS) * devs[-2]


def _probe(problem, T, swim, ctx) -> dict:
    """The run-up of ``T`` seconds and the path's first :data:`PROBE_PATH_S` solved on their
    own, from the first stage's plan ``swim`` (a short horizon: where the run-up is found;
    over the whole path, the path's later seconds hold the run-up to its guess).  Returns its
    verdict and its closest plan (picklable: it may come from a forked child)."""
    ocp = ctx.build_ocp(problem, T, PROBE_PATH_S)
    seed = ("the plan on the path as if already swimming, a run-up of "
            f"{T:g} s before it", lambda tr: G.onto_path(tr, swim.tr, swim.sol.w, T, FADE_S))
    st = ctx.run_search(problem, ocp, ctx.deadline,
                       method={"starts": 2, "probe": True, "seed_pair": True},
                       seed=seed, **{**ctx.kw, "progress": False})
    best = st.best_converged()
    return {"runup_s": T, "status": st.status, "dev": executed(st), "said": _said(st),
            "ipopt_iterations": sum(c.sol.iterations for c in st.candidates),
            "solves": len(st.candidates),
            "plan": None if best is None else (best.sol.w, best.tr.grid, best.tr.ocp.minimax)}


def _probes(batch: list, problem, swim, ctx) -> list:
    """:func:`_probe` of each run-up of ``batch``: the first here, the others in forked
    children at the same time (:mod:`fishocp.runtime.forked`)."""
    futures = [Forked(_probe, problem, T, swim, ctx) for T in batch[1:]]
    try:
        out = [_probe(problem, batch[0], swim, ctx)]
        for T, f in zip(batch[1:], futures):
            try:
                got, cpu_s = f.result()
            except ChildFailed as exc:
                got, cpu_s = {"runup_s": T, "status": "undecided", "dev": math.inf,
                              "said": f"failed ({exc})", "plan": None}, 0.0
            B.charge(cpu_s)
            out.append(got)
    finally:
        for f in futures:
            f.cancel()
    return out


def _whole(problem, T, swim, probe, ctx):
    """The whole path with a run-up of ``T`` seconds, from the probe's plan of its first
    seconds (where there is one) and the first stage's plan after it: (its study, its
    OcpProblem)."""
    from fishocp.transcribe.ocp import Transcription

    build_ocp = ctx.build_ocp
    ocp = build_ocp(problem, T)
    seed = None
    if swim is not None:
        head = None
        if probe is not None and probe.get("plan") is not None:
            w, grid, minimax = probe["plan"]
            short = dataclasses.replace(build_ocp(problem, T, PROBE_PATH_S), minimax=minimax)
            head = (Transcription(short, grid), w)
        what = ("the run-up and the path's first " f"{PROBE_PATH_S:g} s, then " if head else
                f"a run-up of {T:g} s, then ")
        seed = (what + "the plan on the path as if already swimming",
                lambda tr: G.onto_path(tr, swim.tr, swim.sol.w, T, FADE_S, head=head))
    if swim is not None and swim.tr.ocp.grid_end < problem.horizon_s - TIME_EPS_S:
        # the plan as if already swimming covers only the path's first SWIM_MAX_S: a seed
        # stitched from it jumps at its end to the tool's guess, a start Ipopt was not seen
        # to recover from.  Measured on figure_eight (171 s, the swim window 32 s): seeded,
        # 229-255 iterations and not converged in the 600 CPU s budget, three times; from
        # the tool's guess with the probed run-up, 90 iterations, certified 7.19 mm
        seed = None
    return ctx.run_search(problem, ocp, ctx.deadline,
                         method={"starts": 2, "seed_pair": True}, seed=seed,
                         **ctx.parallel, **ctx.kw), ocp


def _public(probe: dict) -> dict:
    """A probe's record for summary.json."""
    dev = probe.get("dev", math.inf)
    return {"runup_s": probe["runup_s"], "path_s": PROBE_PATH_S, "status": probe["status"],
            "max_deviation_resimulated_m": dev if math.isfinite(dev) else None,
            "ipopt_iterations": probe.get("ipopt_iterations", 0),
            "solves": probe.get("solves", 0)}


def _detail(progress):
    """The stages' own progress lines (each solve's), indented under the stage's line; none
    where there is no progress."""
    if not progress:
        return False
    if callable(progress):
        return progress

    def show(msg):
        import sys
        print(f"fishocp:   {msg}", file=sys.stderr, flush=True)
    return show


def _chosen(study):
    """The first stage's plan the second starts from: its certified one, else its closest."""
    if study.status == "feasible" and study.chosen is not None:
        return study.chosen
    return study.best_converged()


def _stage_record(study) -> dict:
    dev = executed(study)
    return {"status": study.status, "starts": study.starts, "solves": len(study.candidates),
            "max_deviation_resimulated_m": dev if math.isfinite(dev) else None,
            "ipopt_iterations": sum(c.sol.iterations for c in study.candidates)}


def _said(study) -> str:
    dev = executed(study)
    return (("certified" if study.status == "feasible" else study.status) +
            (f" ({dev * 1e3:.3g} mm)" if math.isfinite(dev) else ""))
