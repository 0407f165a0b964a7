"""A plan that leaves the closed loop room for feedback, beside the certified one.

A certified plan may ride its constraints: the stall bounds, the servo's rate, a wall's margin
line.  The plan is certified open loop; the closed loop that runs it in the tank corrects the
fish from a camera with noise and latency, and a correction needs room that such a plan does
not leave (the closed loop's re-plan keeps the problem's own limits).  So, once the plan is
certified, the search solves the same problem once more held inside by the margin
``control.margin: auto`` sizes (:meth:`fishocp.model.parts.ControlMargin.auto`: the walls
3 × the camera's noise, the stall bounds and the rate by 5 % each), from the certified plan,
with its run-up and breakpoints, and certifies it against the tightened constraints (so it
keeps the problem's own too).  In a tank, where the wider margin moves a plan off its walls,
and wherever that start is not certified, the tightened problem is searched as any problem is
(its own starts and run-ups).  `fishocp solve` makes it; `fishocp check` only with
``--closed-loop`` (the solve after a check makes it from the check's kept search).  The
certified plan stays the verdict; this one is a named plan
of its own (the result folder's ``tightened/``), which the closed loop, the live loop and
tank-sim run by default.

It is the mean-square plan, not carried on to the largest deviation minimised as the verdict's
plan is: the closed loop tracks the plan's own motion, so the deviation it adds comes on top of
the plan's, and a minimax plan is that far from the path nearly everywhere.  Measured on
circle.yaml, the C_D 2.074 fish, the paper's camera, seeds 0-5: the mean-square tightened plan
(certified 6.32 mm) 4.76-5.54 mm closed loop; carried on to minimax (5.33 mm) 6.17-8.03 mm;
the plain plan (minimax, 4.40 mm) 6.31 mm on seed 0.

Skipped where the problem already has ``control.margin`` (its plan is held inside already),
where ``control.tightened_plan`` is false, where no time is left, and for a free timing: the
closed loop tracks the plan's own progress s(t) and does not re-time it, and there the held
plan did worse (s_curve, the C_D 2.074 fish, camera seeds 0-9: the tightened plan, certified
5.03 mm, 3 of 10 within the tolerance, two of them lost by 180 mm and more; the plan itself
6 of 10).
"""
from __future__ import annotations

import copy
import math

from fishocp.runtime import budget as B
from fishocp.spec.problem import Problem, problem_from_document
from fishocp.transcribe import guess as G

#: the tightened plan's starts: the certified plan, then its largest deviation minimised
TIGHTENED_STARTS = 2


def wanted(problem: Problem) -> bool:
    """Whether a certified plan of ``problem`` gets a tightened plan beside it."""
    return problem.margin is None and problem.tightened_plan and not problem.free_timing


def variant(problem: Problem, ocp=None) -> Problem:
    """``problem`` with ``control.margin: auto``; with ``ocp`` (the certified plan's
    OcpProblem) its run-up and a free tail's breakpoints fixed at that plan's (the tightened
    plan starts from that plan, on the same grid of breakpoints)."""
    doc = copy.deepcopy(problem.raw)
    doc["control"] = {**(doc.get("control") or {}), "margin": "auto"}
    doc["control"].pop("tightened_plan", None)
    if ocp is None:
        return problem_from_document(doc, problem.file)
    if problem.starts_at_rest:
        doc["runup_s"] = float(ocp.score_from)
    law = problem.tail.law
    if ocp.free_tail and law is not None and law.type == "free" and not (
            law.knot_spacing and math.isclose(law.knot_spacing, ocp.knot_spacing)):
        doc.setdefault("tail", {}).setdefault("law", {})["knot_spacing_s"] = ocp.knot_spacing
    return problem_from_document(doc, problem.file)


def plan(problem: Problem, study, deadline: float, say, *, run_search, build_ocp, search,
         kw: dict):
    """The tightened plan of ``problem`` from the certified plan of ``study`` (module
    docstring), within ``deadline`` (work clock); in a tank, or where that start is not
    certified, the tightened problem's own whole search, ``search(problem)`` (its run-up as
    the problem has it).  Returns (the tightened problem, (its study, its OcpProblem, ...))
    where it is certified, else None; and a record for summary.json (None: no time left)."""
    c = study.chosen
    held = variant(problem, c.tr.ocp).planned()
    say(f"certified: the plan again, held inside for the closed loop (control.margin auto: "
        f"{held.margin.text()})")
    how, rest, st, ocp = "from the certified plan", (None, None), None, None
    if problem.tank is None:
        # in a tank the wider margin moves the plan off its walls: the certified plan is no
        # start (tank_wall: 15.5 mm, 250 iterations), the problem's own search is
        ocp = build_ocp(held, c.tr.ocp.score_from if problem.starts_at_rest else None)
        seed = ("the certified plan", lambda tr: G.from_solution(tr, c.tr, c.sol.w))
        st = run_search(held, ocp, deadline,
                        method={"starts": TIGHTENED_STARTS, "seed_pair": True}, seed=seed, **kw)
    if (st is None or st.status != "feasible") and B.now() < deadline:
        say("held inside for the closed loop: the tightened problem's own search")
        whole = variant(problem).planned()
        found = search(whole)
        if st is None or found[0].status == "feasible":
            held, (st, ocp), rest = whole, found[:2], found[2:4]
            how = "its own search"
    if st is None:
        return None, None                          # no time was left
    best = st.chosen if st.status == "feasible" else st.best_converged()
    dev = None if best is None or not math.isfinite(best.executed_deviation) else \
        best.executed_deviation
    record = {"status": st.status, "margin": held.margin.summary(), "found_by": how,
              "max_deviation_resimulated_m": dev,
              "ipopt_iterations": sum(x.sol.iterations for x in st.candidates)}
    record["message"] = "held inside for the closed loop (control.margin auto: " + \
        held.margin.text() + "): " + (
            f"certified {dev * 1e3:.3g} mm ({how}), the plan closed-loop, live and tank-sim "
            "run" if st.status == "feasible" else st.status +
            (f" ({dev * 1e3:.3g} mm)" if dev is not None else "") +
            ": the closed loop runs the plan itself")
    shown = "certified" if st.status == "feasible" else st.status
    say(f"held inside for the closed loop: {shown}"
        + (f" ({dev * 1e3:.3g} mm)" if dev is not None else ""))
    if st.status != "feasible":
        return None, record
    return (held, (st, ocp, *rest, None)), record

