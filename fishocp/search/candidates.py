"""What a search is made of: a :class:`Start` (a stroke and how to begin from it), a
:class:`Candidate` (one solve, its certificate), the :class:`SearchRecord` that records them all and
its verdict, and the stroke families the starts are drawn from."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fishocp.search.certificate import Certificate
from fishocp.search.defaults import STROKE_EVIDENCE_FRACTION
from fishocp.transcribe.grids import Grid
from fishocp.transcribe.nlp import NlpSolution
from fishocp.transcribe.ocp import Transcription
from fishocp.transcribe.ocpproblem import OcpProblem
from fishocp.transcribe.tailparam import parametrisation


@dataclass(frozen=True)
class Start:
    """One further start of the search: its family and name, the sinusoid parameters of its
    guess ``p`` = (θ0, A, f, φ) [rad, Hz] (None: the coarse grid's, or the inverse's tail),
    ``direct``: a free tail solved from this stroke without the sinusoid first stage;
    ``inverse``: from the closed-form inverse's tail."""

    family: str
    name: str
    p: tuple | None
    direct: bool = False
    inverse: bool = False
    first: bool = False             # the first start: the tool's guess, or the seed
    seed_minimax: bool = False      # the seed again, minimised for its largest deviation

    def stroke(self) -> dict | None:
        """The stroke of the guess, in the units of a problem file."""
        if self.p is None:
            return None
        return {"offset_deg": math.degrees(self.p[0]), "amplitude_deg": math.degrees(self.p[1]),
                "frequency_hz": self.p[2], "phase_deg": math.degrees(self.p[3])}


def strokes(c: "Candidate") -> bool:
    """Whether the plan of ``c`` strokes (:data:`STROKE_EVIDENCE_FRACTION`)."""
    ocp = c.tr.ocp
    th = c.sample["theta"][np.isfinite(c.desired.X)] if c.desired is not None else \
        c.sample["theta"]
    if th.size == 0:
        return False
    span = float(np.ptp(th)) / (ocp.stall[1] - ocp.stall[0])
    rate = (float(np.max(np.abs(c.sample["theta_dot"]))) / ocp.max_rate
            if ocp.max_rate else 0.0)
    return span >= STROKE_EVIDENCE_FRACTION or rate >= STROKE_EVIDENCE_FRACTION


@dataclass
class Candidate:
    """One solve of the study and what its tail does when executed."""

    label: str
    objective: str                      # "mean-square" | "minimax"
    tr: Transcription
    sol: NlpSolution
    sample: dict                        # the plan at the output times
    deviation: np.ndarray               # plan vs desired path [m]
    cert: Certificate | None            # None: the iterate is not finite
    resimulation_error: float           # plan vs its re-simulation [m]
    desired: object = None              # the desired point at the output times (NaN: unscored)
    start_index: int = 1                # the start it belongs to (1: the first)

    @property
    def max_deviation(self) -> float:
        return float(self.deviation.max())

    @property
    def executed_deviation(self) -> float:
        """Largest distance [m] of the re-simulated servo frames from the desired path."""
        return self.cert.max_deviation_m if self.cert is not None else math.inf

    @property
    def certified(self) -> bool:
        return self.cert is not None and self.cert.ok

    def record(self) -> dict:
        return {"start": self.label, "objective": self.objective,
                "intervals": self.tr.N, "ipopt_status": self.sol.status,
                "iterations": self.sol.iterations, "time_s": self.sol.time_s,
                "max_deviation_m": self.max_deviation,
                "max_deviation_resimulated_m": None if self.cert is None
                else self.cert.max_deviation_m,
                "resimulation_error_m": self.resimulation_error,
                "certified": self.certified, "start_index": self.start_index}


@dataclass
class SearchRecord:
    """Everything the search did; ``chosen`` is the candidate the verdict speaks of."""

    status: str
    message: str
    chosen: Candidate | None
    candidates: list = field(default_factory=list)
    grids: list = field(default_factory=list)
    starts: int = 0
    budget_s: float = math.inf
    elapsed_s: float = 0.0                     # wall-clock [s]
    budget_exhausted: bool = False
    best_max_deviation_m: float | None = None   # infeasible: the smallest worst-case deviation
    start_log: list = field(default_factory=list)   # the further starts (Search.start_log)
    workers: int = 1
    cpu_s: float | None = None                 # the budget's clock: CPU seconds of work
    kept: dict | None = None                   # the record of a search kept (fishocp.runtime.cache)
    closest: list = field(default_factory=list)    # the solves after it to the closest plan

    def best_converged(self) -> Candidate | None:
        """The converged candidate whose executed frames come closest to the path."""
        ok = [c for c in self.candidates if c.sol.success]
        return min(ok, key=lambda c: (c.executed_deviation, c.max_deviation)) if ok else None

    def record(self) -> dict:
        if self.kept is not None:          # continued from a search kept for this problem
            return {**self.kept, "cpu_s": self.cpu_s, "elapsed_s": self.elapsed_s,
                    "continued_from_kept_search": True,
                    "closest": ([c.record() for c in self.closest] or
                                self.kept.get("closest", []))}
        devs = [c.max_deviation for c in self.candidates if c.sol.success]
        return {"starts": self.starts, "solves": len(self.candidates),
                "converged": len(devs),
                "certified": sum(c.certified for c in self.candidates),
                "smallest_max_deviation_resimulated_m": self.best_max_deviation_m,
                "best_max_deviation_m": min(devs) if devs else None,
                "spread_max_deviation_m": [min(devs), max(devs)] if devs else None,
                "time_budget_s": self.budget_s, "budget_clock": "CPU seconds (work)",
                "cpu_s": self.cpu_s, "elapsed_s": self.elapsed_s,
                "budget_exhausted": self.budget_exhausted,
                "ipopt_iterations": sum(c.sol.iterations for c in self.candidates),
                "ipopt_time_s": sum(c.sol.time_s for c in self.candidates),
                "local_search": True,
                "workers": self.workers,
                "further_starts": self.start_log,
                "families": families(self.start_log),
                "candidates": [c.record() for c in self.candidates],
                "closest": [c.record() for c in self.closest]}


@dataclass(frozen=True)
class _TrRef:
    """A candidate's transcription by what builds it (shipped from a worker without its
    CasADi objects): the objective and the grid."""

    minimax: bool
    grid: Grid


def families(log: list) -> dict:
    """The further starts by family: how many, the strokes they started from (frequencies and
    amplitudes), and the smallest worst-case deviation re-simulated among each family's plans."""
    out = {}
    for r in log:
        f = out.setdefault(r["family"], {"starts": 0, "frequencies_hz": [], "amplitudes_deg": [],
                                         "best_max_deviation_resimulated_m": None,
                                         "certified": False})
        f["starts"] += 1
        if r["stroke"]:
            for k, key in (("frequencies_hz", "frequency_hz"), ("amplitudes_deg", "amplitude_deg")):
                v = round(r["stroke"][key], 3)
                if v not in f[k]:
                    f[k].append(v)
        b = r["best_max_deviation_resimulated_m"]
        if b is not None and math.isfinite(b) and (f["best_max_deviation_resimulated_m"] is None
                                                    or b < f["best_max_deviation_resimulated_m"]):
            f["best_max_deviation_resimulated_m"] = b
        f["certified"] = f["certified"] or r["certified"]
    return out


def _kind(ocp: OcpProblem) -> str:
    return parametrisation(ocp).text(ocp)
