"""The grid refinement of a search (:class:`_Refinement`, a part of
:class:`fishocp.search.feasibility.Search`): whether a finer grid can still help, the grid's
error, the refined solve and the accurate polish of a plan."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fishocp.search.candidates import Candidate
from fishocp.search.defaults import REFINE_FRACTION
from fishocp.sim.simulate import simulate
from fishocp.transcribe import guess as G


class _Refinement:
    """The grid refinement of :class:`fishocp.search.feasibility.Search` (its base class)."""

    def accurate(self, c: Candidate) -> Candidate:
        """``c`` on grids refined (doubled, warm-started, with its objective) while its plan
        and its re-simulation differ by more than :data:`REFINE_FRACTION` of the tolerance and
        a finer grid can still bring them closer (:meth:`refinement_futile`), as
        ``method.refine`` and ``method.max_refinements`` allow; the most accurate of them that
        is certified where ``c`` is."""
        return self.refined(c, accuracy=True)

    def refinement_futile(self, c: Candidate, before: float | None = None) -> str | None:
        """Why a finer grid would not make the plan of ``c`` more accurate, or None.

        The plan and the re-simulation of its frames differ for three reasons: the grid (the
        collocation error), the model (the NLP's smoothed |v|, |ω| against the fish's, see
        ``method.eps_v``) and the servo frames' interpolation.  Only the first shrinks with the
        grid.  It is the gap between the plan and the NLP's own model driven by the plan's
        exact tail law (one CVODES run); over a long horizon the other two grow with the
        heading's drift (a 320 s line: 1.47 mm after two refinements, 12,880 intervals,
        2.7 GB, 264 s, against one 3,220-interval solve).  Futile: a certified plan whose grid
        share is within the accuracy asked (REFINE_FRACTION x tolerance), or a refinement
        that did not halve the error (degree-3 collocation errors fall >= 16 x)."""
        tol = self.ocp.tolerance
        if before is not None:
            if math.isfinite(before) and c.resimulation_error > 0.5 * before:
                return (f"the last refinement only took it from {before * 1e3:.3g} to "
                        f"{c.resimulation_error * 1e3:.3g} mm: it is not the grid's")
        if not c.certified:
            return None
        grid_err = self.grid_error(c)
        if self.grids:
            self.grids[-1]["grid_error_m"] = grid_err
        if grid_err <= REFINE_FRACTION * tol:
            return (f"the grid's share of the {c.resimulation_error * 1e3:.3g} mm is "
                    f"{grid_err * 1e3:.3g} mm (<= {REFINE_FRACTION * tol * 1e3:.3g} mm); the rest "
                    "is the NLP's smoothed model and the servo frames, which a finer grid does "
                    "not change")
        return None

    def grid_error(self, c: Candidate) -> float:
        """Largest distance [m] between the plan of ``c`` and the NLP's own model (smoothed as
        in the NLP) driven by the plan's tail law from the plan's state at t = 0, over the
        output grid: the collocation's share of the plan's inaccuracy."""
        tr = c.tr
        sim = simulate(tr.ocp.model, tr.tail_law(c.sol.w), tr.initial_state(c.sol.w), self.t)
        if not sim.success:
            return math.inf
        return float(np.max(np.hypot(sim.x[:, 0] - c.sample["x"][:, 0],
                                     sim.x[:, 1] - c.sample["x"][:, 1])))

    def refined(self, c: Candidate, accuracy: bool = False) -> Candidate:
        """``c``, or its plan on grids refined (doubled, warm-started, with its objective)
        while it is within the tolerance, its executed frames are not and its re-simulation
        departs from it by more than :data:`REFINE_FRACTION` of the tolerance: the grid is
        then what keeps it from its certificate (``method.refine``, at most
        ``method.max_refinements`` times, unless a finer grid cannot help,
        :meth:`refinement_futile`)."""
        tol, m = self.ocp.tolerance, self.method
        refinements, before, best = 0, None, c
        while (c.sol.success and (accuracy or not c.certified) and c.max_deviation <= tol
               and not c.resimulation_error <= REFINE_FRACTION * tol and not self.out_of_time()
               and m["refine"] and refinements < m["max_refinements"]):
            why = self.refinement_futile(c, before)
            if why:
                self.say(f"not refining: {why}")
                if self.grids:
                    self.grids[-1]["refinement_skipped"] = why
                break
            factor = 2 * round(c.tr.grid.intervals / self.grid_for(self.ocp, m, 1).intervals)
            grid = self.grid_for(self.ocp, m, max(2, factor))
            ok, why = self.fits(self.ocp, grid)
            if not ok:
                self.say("the refined grid would not fit in memory: not refining")
                if self.grids:
                    self.grids[-1]["refinement_skipped"] = why
                break
            self.say(f"the re-simulation departs {c.resimulation_error:.3g} m from the plan: "
                     f"refining the grid to {grid.intervals} intervals")
            before = c.resimulation_error
            ocp = dataclasses.replace(self.ocp, minimax=c.tr.ocp.minimax)
            tr, sol = self.nlp(ocp, grid, lambda tr, c=c: G.from_solution(tr, c.tr, c.sol.w),
                               warm=True)
            c = self.evaluate(c.label + f", refined to {grid.intervals} intervals", tr, sol)
            self.grids.append({"intervals": grid.intervals, "degree": grid.degree,
                               "scheme": grid.scheme, "ipopt_status": sol.status,
                               "iterations": sol.iterations, "time_s": sol.time_s,
                               "resimulation_error_m": c.resimulation_error,
                               "certified": c.certified})
            refinements += 1
            if c.certified or not best.certified:
                best = c
        return best if accuracy else c
