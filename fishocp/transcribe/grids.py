"""The collocation grids: breakpoints aligned to the tail's knots, the number of intervals
of a horizon, the run-up's and the free timing's knots, and the NLP's variable sizes."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from fishocp.model.fish import NX
from fishocp.model.parts import ROUND_EPS
from fishocp.transcribe.collocation import Collocation
from fishocp.transcribe.ocpproblem import OcpProblem
from fishocp.transcribe.tailparam import parametrisation


def aligned_to_knots(ocp: OcpProblem) -> OcpProblem:
    """A free tail's problem whose NLP grid starts and ends on the tail's breakpoints: the
    lead-in of a free initial state lengthened to a whole number of breakpoint intervals, and
    the grid padded (unscored, :attr:`OcpProblem.grid_pad`) to the breakpoint after the
    tail-out.  With whole breakpoint intervals per collocation interval (:func:`grid_intervals`)
    θ(t) is one cubic on every interval, as the collocation polynomial assumes: with
    breakpoints inside the intervals the optimiser found plans 4.3 mm from an 8 cm circle that
    re-simulated 238 mm off (0.04 s breakpoints on 0.1 s intervals); aligned, the plan and its
    re-simulation agreed to 0.2 mm.  Other laws are returned as they are."""
    if not ocp.free_tail:
        return ocp
    s = ocp.knot_spacing
    lead = s * math.ceil(ocp.lead_in / s - ROUND_EPS) if ocp.lead_in > 0 else 0.0
    end = ocp.horizon + ocp.tail_out
    pad = s * math.ceil(end / s - ROUND_EPS) - end
    return dataclasses.replace(ocp, lead_in=lead, grid_pad=max(pad, 0.0))


def grid_intervals(ocp: OcpProblem, intervals_per_s: float) -> int:
    """Collocation intervals of the NLP's grid at ``intervals_per_s``: for a free tail a whole
    number of them on every breakpoint interval (at least one: the grid is never coarser than
    the tail), else that many per second of the grid."""
    span = ocp.grid_end + ocp.lead_in
    if ocp.free_tail:
        knots = max(1, round(span / ocp.knot_spacing))
        return knots * max(1, math.ceil(intervals_per_s * ocp.knot_spacing - ROUND_EPS))
    return math.ceil(span * intervals_per_s - ROUND_EPS)


# ============================================================================ how to discretise
def knot_times(ocp: OcpProblem) -> np.ndarray:
    """Breakpoints [s] of the decision B-splines (none without one).

    * Free tail: the multiples of ``ocp.knot_spacing`` that cover the grid [−lead_in,
      horizon] — anchored at t = 0 and independent of the state grid, so that servo frames at
      a rate whose period divides the spacing reproduce θ(t) exactly (a not-a-knot spline
      through samples of a cubic spline whose breakpoints are among the samples is that spline).
    * Varying offset/amplitude: every ``law.knot_spacing`` s (or closer) over the whole grid,
      lead-in included.
    """
    return parametrisation(ocp).knots(ocp)


def runup_knots(ocp: OcpProblem) -> np.ndarray:
    """Breakpoints [s] of the run-up's own tail B-spline (a sinusoid law after a run-up):
    [0, runup] split into pieces of at most ``ocp.knot_spacing``; none without one."""
    if not ocp.runup_spline:
        return np.zeros(0)
    n = max(2, math.ceil(ocp.runup / ocp.knot_spacing - ROUND_EPS))
    return np.linspace(0.0, ocp.runup, n + 1)


#: breakpoint spacing of the progress s(t) of a free timing [s]: the speed along the path is
#: a C¹ quadratic spline that changes its slope once a second, far slower than the stroke
PROGRESS_KNOT_S = 1.0


def progress_knots(ocp: OcpProblem) -> np.ndarray:
    """Breakpoints [s] of the progress B-spline s(t) of a free timing over the scored part
    [score_from, horizon]; none for a fixed timing."""
    if not ocp.free_timing:
        return np.zeros(0)
    n = max(2, math.ceil((ocp.horizon - ocp.score_from) / PROGRESS_KNOT_S - ROUND_EPS))
    return np.linspace(ocp.score_from, ocp.horizon, n + 1)


def variable_sizes(ocp: OcpProblem, grid: "Grid") -> dict:
    """Number of NLP variables per block of the layout (the NLP need not be built): body
    states, sinusoid parameters, B-spline coefficients (the law's, the run-up's, the
    progress'), the epigraph variable."""
    npts = grid.intervals * (grid.degree + 1) + 1
    nk = len(knot_times(ocp))
    nr, ns = len(runup_knots(ocp)), len(progress_knots(ocp))
    return {"x": NX * npts, "p": 4, "q": len(ocp.spline_names) * (nk + 2 if nk else 0),
            "r": nr + 2 if nr else 0, "s": ns + 2 if ns else 0,
            "e": 1 if ocp.minimax else 0}


@dataclass(frozen=True)
class Grid:
    intervals: int
    degree: int = 3
    scheme: str = "legendre"

    @cached_property
    def colloc(self) -> Collocation:
        return Collocation(self.degree, self.scheme)
