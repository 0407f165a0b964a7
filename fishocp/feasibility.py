"""The feasibility study behind `fishocp solve` / `check`: grids, refinement, starts, budget.

A verdict is decided on what the fish will execute, not on what the optimiser says:

1. **First solve.**  The NLP (:mod:`fishocp.ocp`, mean-square objective) on the grid of
   ``method``, from the tool's guess (:mod:`fishocp.guess`; a free tail is started from the
   optimum of the sinusoid (6) with offset, amplitude and phase free).  Its tail is certified
   (:func:`fishocp.certificate.certify`).  While the certificate fails, or the plan and its
   re-simulation differ by more than a tenth of the tolerance, the state grid is doubled
   (``method.refine``, at most ``method.max_refinements`` times), warm-started — unless a
   finer grid cannot help (:meth:`Search.refinement_futile`: the grid's share of the error is
   already small, or the last refinement did not halve it).  The tail's own parametrisation
   does not change with the grid, so refinement only buys accuracy.
2. **Minimax.**  If no tail is certified, the NLP whose objective is the largest deviation
   (epigraph form, ``OcpProblem.minimax``) is solved from the best plan so far: so that
   ``infeasible`` means "the smallest worst-case deviation found exceeds the tolerance".
3. **More starts.**  If still none is certified, up to ``method.starts`` − 1 further starts
   on the final grid: a coarse-grid solution (half the intervals) carried over, then guesses
   with other sinusoid phases, offsets and amplitudes (those the law leaves free), each solved
   with both objectives.  The search stops at the first certified tail.
4. **Budget.**  Every Ipopt call stops at the deadline ``method.time_budget_s`` after the
   study started — counted in work, CPU seconds (:mod:`fishocp.budget`), so that the same
   problem makes the same search on a busy machine and a quiet one; ``method.wall_budget_s``
   caps it in wall-clock seconds too — and no new solve starts after it; the verdict is then
   made from the solves that finished.  A certified tail is never replaced by an uncertified one.

Verdict (:func:`decide`): ``feasible`` — the tail of some converged solve is certified (the
best is reported; the iterate of a failed or stopped solve never makes a verdict);
``infeasible`` — none is, and the best converged plan (smallest worst-case deviation) and its
re-simulation both leave the tolerance: evidence from a *local* search, whose starts are
listed; ``undecided`` — anything else (no converged plan; a plan within the tolerance whose
executed frames are not).
"""
from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import budget as B
from . import guess as G
from .certificate import Certificate, certify
from .ocp import (EXPAND_MAX_VARIABLES, FREQ_BOUNDS_HZ, Grid, NlpSolution, OcpProblem,
                  Transcription, build_solver, full_stroke_amplitude, solve_nlp)
from .spec import TIME_EPS_S
from .simulate import output_grid, simulate
from .tailparam import parametrisation

#: Ipopt options for a warm start from another solution: keep the start where it is (Ipopt's
#: default pushes it 1 % into the bounds).  Measured on corner.yaml refined from 10 to 20
#: intervals/s: 32 -> 21 iterations; a smaller mu_init, monotone or not, did not help.
WARM_IPOPT = {"bound_push": 1e-9, "bound_frac": 1e-9}
#: Ipopt options of the mean-square solves (not the minimax ones, whose optimum is the
#: infeasibility evidence): stop once three iterates in a row are feasible and complementary
#: to 1e-5 (scaled) and change the objective by less than 1e-5 of it — a plan that good is
#: certified or not by re-simulation either way.  The figure-eight's NLP: 26 iterations, 45 s,
#: objective 1e-4 above the 193-iteration, 316 s optimum (the rest are line-search-limited
#: steps at the smallest barrier parameter).
ACCEPTABLE_IPOPT = {"acceptable_tol": 1e-2, "acceptable_iter": 3,
                    "acceptable_constr_viol_tol": 1e-5, "acceptable_compl_inf_tol": 1e-5,
                    "acceptable_obj_change_tol": 1e-5}
#: refine while the plan and its re-simulation differ by more than this fraction of tolerance
REFINE_FRACTION = 0.1
#: the certificate's path samples are at least this dense [Hz]
CERTIFY_RATE_HZ = 100.0
#: when stderr is not a terminal, Ipopt's progress is a line this often [s]
PROGRESS_EVERY_S = 10.0
#: progress shows the objective once the iterate's constraint violation (scaled) is below this
#: (Ipopt's own default constr_viol_tol); before, the objective of an iterate that does not
#: keep the model's equations means nothing
PROGRESS_FEASIBLE = 1e-4
#: when the best tail's executed frames leave the path by more than FAR_FACTOR × tolerance,
#: at most FAR_STARTS starts are made (another local optimum that many times closer is not
#: what the extra starts look for; on a line at 0.15 m/s, 105 x the tolerance, six more starts
#: at 400 intervals took 2 min 40 s and all found the same 1.05 m)
FAR_FACTOR = 3.0
FAR_STARTS = 3
#: a probe (``method["probe"]``: one of several variants of a problem tried in a row, such as
#: the run-ups of ``runup_s: auto``) is refined and minimaxed only when its plan comes within
#: this many tolerances of the path: farther, it is evidence enough that the variant fails
PROBE_NEAR = 3.0


#: the further starts' stroke frequencies [Hz] (a free tail or a free frequency), tried
#: nearest 2 Hz first (the fullest strokes near the stall bound at about 2 Hz are where the
#: fish turns tightest and swims fastest within a 200 deg/s servo)
STROKE_FREQUENCIES_HZ = (0.5, 0.75, 1.5, 2.0, 2.5, 3.0, 4.0)
#: the turning strokes' frequencies [Hz] (the tail frequency among them for a fixed one)
TURNING_FREQUENCIES_HZ = (1.0, 2.0, 1.5, 2.5)
#: a frequency is tried only where the limits leave a stroke of at least this fraction of half
#: the stall range
MIN_STROKE_FRACTION = 0.25
#: a plan "strokes" when its tail sweeps at least this fraction of the stall range, or reaches
#: this fraction of the servo's rate limit: the early stop far outside the tolerance needs it
#: (a tail that barely moves is no evidence that no stroke swims the path)
STROKE_EVIDENCE_FRACTION = 0.4
#: far outside the tolerance, the search goes on while the last starts bring the best plan
#: at least this fraction closer
FAR_IMPROVEMENT = 0.1
#: nearer, the starts end once the last AGREE_STARTS of them (each from another guess) found
#: plans within AGREE_SPREAD of each other, all more than AGREE_MARGIN outside the tolerance:
#: corner.yaml's eight starts all found 11.7-12.4 mm (the old search made all eight, 579 s)
AGREE_STARTS = 4
AGREE_SPREAD = 0.05
AGREE_MARGIN = 0.1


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
class Study:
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
    kept: dict | None = None                   # the record of a search kept (fishocp.cache)
    closest: list = field(default_factory=list)    # the solves after it to the closest plan

    def best_converged(self) -> Candidate | None:
        """The converged candidate whose executed frames come closest to the path."""
        ok = [c for c in self.candidates if c.sol.success]
        return min(ok, key=lambda c: (c.executed_deviation, c.max_deviation)) if ok else None

    def record(self) -> dict:
        if self.kept is not None:          # continued from a search kept for this problem
            return {**self.kept, "cpu_s": self.cpu_s, "elapsed_s": self.elapsed_s,
                    "continued_from_kept_search": True,
                    "closest": [c.record() for c in self.closest]}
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


class Search:
    """Runs the study of one problem (module docstring)."""

    def __init__(self, ocp: OcpProblem, t, desired=None, *, method: dict, options: dict,
                 grid_for, fits, rate_hz: float, calibration: dict | None = None,
                 progress=True, verbose=False, should_stop=None, deadline: float | None = None,
                 seed=None, executor=None, workers: int = 1, until=None):
        """``t`` [s] is the output grid the deviations are reported on (the desired path there
        is each transcription's, :meth:`~fishocp.ocp.Transcription.desired`: NaN where
        nothing is scored; ``desired`` is accepted for compatibility and ignored); ``method``
        the problem's ``method:`` keys, ``options`` Ipopt's; ``rate_hz`` the servo frame rate
        the certificate executes, ``calibration`` the servo's pulse map (the certificate is
        on the frames as the servo receives them, quantised); ``deadline`` (on the work clock,
        :func:`fishocp.budget.now`) ends the search
        before ``method.time_budget_s`` does, when a caller shares that budget; ``seed`` a
        function of a transcription giving the first start's guess in place of the tool's (a
        neighbouring variant's solution, e.g. another run-up's): a pair (what it is, the
        function); ``executor`` (with ``submit``, as a dask Client or a concurrent.futures
        executor) runs the further starts on ``workers`` workers."""
        self.ocp, self.t = ocp, t
        # the certificate samples the path at least at CERTIFY_RATE_HZ: between 100 Hz samples
        # the largest deviation can grow by ~3 µm (the wiggle's curvature), well below any
        # tolerance; measured against DOP853 sampled at 1 kHz: < 10 µm
        if len(t) > 1 and np.max(np.diff(t)) <= 1.0 / CERTIFY_RATE_HZ + TIME_EPS_S:
            self.t_cert = t
        else:
            self.t_cert = output_grid(ocp.horizon, CERTIFY_RATE_HZ)
        self.method, self.options = method, options
        self.grid_for, self.fits = grid_for, fits
        self.rate_hz, self.calibration = rate_hz, calibration
        self.progress, self.verbose = progress, verbose
        self.should_stop = should_stop
        self.budget = float(self.method["time_budget_s"])
        self.t_start = time.monotonic()
        self.deadline = B.now() + self.budget            # CPU seconds: work, not wall time
        if deadline is not None:
            self.deadline = min(self.deadline, deadline)
        self.candidates: list[Candidate] = []
        self.grids: list[dict] = []
        self.starts = 0
        self.far = None            # best executed deviation / tolerance, when starts were cut
        self.agreed = None         # (smallest, largest) deviation of the starts that agreed
        self._transcriptions: dict = {}
        self._solvers: dict = {}
        self.repeated = False      # further starts: solvers expanded (see solver())
        self.probe = bool(method.get("probe", False))
        self.seed = seed
        self.executor, self.workers = executor, workers
        self.start_log: list[dict] = []     # each further start: family, stroke, best
        self.start_index = 1
        self.until = until         # a caller's reason to end the starts early (or None)
        self.ended_by_caller = False

    # ------------------------------------------------------------------ plumbing
    def say(self, msg):
        """Progress: ``progress`` is a callable (given each line), True (lines on stderr) or
        False/None (silent)."""
        if callable(self.progress):
            self.progress(msg)
        elif self.progress:
            print(f"fishocp: {msg}", file=sys.stderr, flush=True)

    def out_of_time(self) -> bool:
        return B.now() >= self.deadline

    def keep(self, tr: Transcription) -> None:
        """Use the transcription ``tr`` (built elsewhere) for its problem and grid."""
        self._transcriptions[(tr.ocp.law.type, str(tr.ocp.law), tr.ocp.minimax, tr.grid)] = tr

    def transcription(self, ocp: OcpProblem, grid: Grid) -> Transcription:
        """The transcription of a problem variant on a grid, built once."""
        key = (ocp.law.type, str(ocp.law), ocp.minimax, grid)
        if key not in self._transcriptions:
            self._transcriptions[key] = Transcription(ocp, grid)
        return self._transcriptions[key]

    def solver(self, ocp: OcpProblem, grid: Grid, warm: bool):
        """Its Ipopt solver, built once; a warm start's options (WARM_IPOPT) are built into a
        solver of their own.  Once the search makes further starts (many solves of the same
        NLPs) solvers are built expanded to SX where the NLP is small enough
        (:data:`~fishocp.ocp.EXPAND_MAX_VARIABLES`)."""
        tr = self.transcription(ocp, grid)
        expand = self.repeated and tr.nw <= EXPAND_MAX_VARIABLES
        key = (warm, ocp.law.type, str(ocp.law), ocp.minimax, grid, expand)
        if key not in self._solvers:
            opts = {**({} if ocp.minimax else ACCEPTABLE_IPOPT),
                    **(WARM_IPOPT if warm else {}), **self.options}
            try:
                self._solvers[key] = build_solver(tr, opts, verbose=self.verbose, expand=expand)
            except MemoryError:
                if not expand:
                    raise
                self.say("expanding the NLP ran out of memory: solving it unexpanded")
                self._solvers[key] = build_solver(tr, opts, verbose=self.verbose)
        return self._solvers[key]

    def nlp(self, ocp: OcpProblem, grid: Grid, w0_fn, *, warm: bool):
        tr = self.transcription(ocp, grid)
        live = self._live(f"{tr.N} intervals, {'minimax' if ocp.minimax else 'mean-square'}")
        sol = solve_nlp(tr, w0_fn(tr), solver=self.solver(ocp, grid, warm),
                        deadline=self.deadline, should_stop=self.should_stop, progress=live)
        if live is not None:
            live(None, None)
        return tr, sol

    def _live(self, stage: str):
        """Ipopt's progress while a solve runs, on stderr when ``progress`` is True: a line
        redrawn at each iteration on a terminal, a plain line every :data:`PROGRESS_EVERY_S`
        otherwise; called with None at the end of the solve."""
        if self.progress is not True:
            return None
        tty = sys.stderr.isatty()
        last = {"t": time.monotonic(), "shown": False}

        def show(iteration, objective, violation=0.0):
            now = time.monotonic()
            if iteration is None:                    # the solve returned
                if tty and last["shown"]:
                    sys.stderr.write("\r\033[K")
                    sys.stderr.flush()
                return
            # the objective means something only once the iterate keeps the model's equations
            state = (f"the model's equations not yet met (violation {violation:.1e})"
                     if violation > PROGRESS_FEASIBLE else
                     f"objective {objective:.4g}")
            line = (f"fishocp:   {stage}: Ipopt iteration {iteration}, {state}, "
                    f"{now - self.t_start:.0f} s elapsed")
            if tty:
                sys.stderr.write("\r\033[K" + line)
                sys.stderr.flush()
                last["shown"] = True
            elif now - last["t"] >= PROGRESS_EVERY_S:
                print(line, file=sys.stderr, flush=True)
                last["t"] = now
        return show

    def evaluate(self, label: str, tr: Transcription, sol: NlpSolution) -> Candidate:
        """Sample the plan and certify its tail."""
        sample = tr.sample(sol.w, self.t)
        desired = tr.desired(sol.w, self.t)
        dev = np.nan_to_num(np.hypot(sample["x"][:, 0] - desired.X,
                                     sample["x"][:, 1] - desired.Y), nan=0.0)
        cert, err = None, math.nan
        if np.all(np.isfinite(sol.w)):
            ocp = tr.ocp
            end = None
            if ocp.free_timing and ocp.reach_end:
                ex, ey = ocp.geometry.point([ocp.geometry.length])
                end = (float(ex[0]), float(ey[0]))
            cert = certify(self.ocp.model.params, tr.tail_law(sol.w), tr.initial_state(sol.w),
                           tr.desired(sol.w, self.t_cert), self.t_cert,
                           tolerance=ocp.tolerance, stall=ocp.stall, max_rate=ocp.max_rate,
                           max_accel=ocp.max_accel, rate_hz=self.rate_hz, tank=ocp.tank,
                           end=end, calibration=self.calibration)
            if cert.resim.success:
                plan = sample if self.t_cert is self.t else tr.sample(sol.w, self.t_cert)
                err = float(np.max(np.hypot(cert.resim.x[:, 0] - plan["x"][:, 0],
                                            cert.resim.x[:, 1] - plan["x"][:, 1])))
        c = Candidate(label, "minimax" if tr.ocp.minimax else "mean-square", tr, sol, sample,
                      dev, cert, err, desired, self.start_index)
        self.candidates.append(c)
        self.say_candidate(c)
        return c

    def say_candidate(self, c: Candidate, where: str = ""):
        """The progress line of one solve: iterations, deviations, certified or not."""
        verdict = ("certified" if c.certified else
                   f"not certified ({'converged' if c.sol.success else c.sol.status})")
        self.say(f"  {c.label}, {c.objective}{where}: {c.sol.iterations} iterations, max "
                 f"deviation {c.max_deviation * 1e3:.3g} mm (re-simulated "
                 f"{c.executed_deviation * 1e3:.3g} mm), {verdict}")

    # ------------------------------------------------------------------ one start
    def solve_start(self, grid: Grid, p=None, label="start 1 (the tool's guess)",
                    warm: Candidate | None = None, seed=None, direct: bool = False,
                    minimax: bool = False) -> Candidate:
        """Mean-square solve on ``grid`` from a guess with sinusoid parameters ``p`` (None:
        the default), warm from ``warm``, or from ``seed(tr)``; a free tail goes through the
        sinusoid first (at the frequency of ``p``), unless ``direct`` (or from a seed)."""
        ocp = self.ocp
        param = parametrisation(ocp)
        first = param.first_stage(ocp, ocp.frequency_guess if p is None else float(p[2]))
        if seed is not None:
            if minimax:                              # a seed near its optimum: minimax at once
                ocp = dataclasses.replace(ocp, minimax=True)
            tr, sol = self.nlp(ocp, grid, seed, warm=True)
            return self.evaluate(label, tr, sol)
        if direct and first is not None:
            tr, sol = self.nlp(ocp, grid, lambda tr: G.path_following_guess(tr, p), warm=False)
            return self.evaluate(label, tr, sol)
        if warm is not None:
            tr, sol = self.nlp(ocp, grid, lambda tr: G.from_solution(tr, warm.tr, warm.sol.w),
                               warm=True)
            return self.evaluate(label, tr, sol)
        if first is not None:
            pre = dataclasses.replace(ocp, law=first)
            tr_s, sol_s = self.nlp(pre, grid, lambda tr: G.path_following_guess(tr, p), warm=False)
            if sol_s.success:
                w0 = lambda tr: G.from_solution(tr, tr_s, sol_s.w)      # noqa: E731
            else:
                w0 = lambda tr: G.path_following_guess(tr, p)            # noqa: E731
            tr, sol = self.nlp(ocp, grid, w0, warm=sol_s.success)
            ps = tr_s.split(sol_s.w)[1]
            sol.stats["presolve"] = {"stage": f"{parametrisation(pre).text(pre)} (offset, "
                                     "amplitude, phase free)",
                                     "status": sol_s.status, "iterations": sol_s.iterations,
                                     "time_s": sol_s.time_s,
                                     "sinusoid_deg_hz": [math.degrees(ps[0]), math.degrees(ps[1]),
                                                         float(ps[2])]}
            return self.evaluate(label, tr, sol)
        tr, sol = self.nlp(ocp, grid, lambda tr: G.path_following_guess(tr, p), warm=False)
        return self.evaluate(label, tr, sol)

    def minimax_from(self, c: Candidate) -> Candidate:
        mm = dataclasses.replace(self.ocp, minimax=True)
        tr, sol = self.nlp(mm, c.tr.grid, lambda tr: G.from_solution(tr, c.tr, c.sol.w), warm=True)
        return self.evaluate(c.label, tr, sol)

    def start_plan(self, tr: Transcription, n: int) -> list[Start]:
        """The further starts, in the order they are made (at most ``n``): the families
        interleaved so that a few starts already span the tail's range (:class:`Start`).

        * ``coarse grid``: the tool's guess on half the intervals, carried over;
        * ``frequency``: the fullest stroke the stall, rate and acceleration limits allow at
          other frequencies (a free tail, or a free frequency), the free tail solved from it
          directly;
        * ``full stroke``: the fullest stroke at the tail frequency (a free tail or a free
          amplitude);
        * ``inverse``: the closed-form inverse's tail (23)-(29) on the desired path, clipped to
          the stall bounds, where it mostly stays inside them;
        * ``phase``, ``offset``, ``amplitude``: other values of the parameters the law leaves
          free (a free tail: those of its sinusoid first stage)."""
        ocp = self.ocp
        param = parametrisation(ocp)
        base = G.default_sinusoid(tr)
        lo, hi = ocp.stall
        half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
        free = param.start_freedom(ocp)
        strokes = free["frequency"]
        # a law solved through a first stage may also be solved from a stroke directly
        direct = param.first_stage(ocp, ocp.frequency_guess) is not None

        def sin(**change):
            p = base.copy()
            for k, v in change.items():
                p[("offset", "amplitude", "frequency", "phase").index(k)] = v
            return tuple(float(v) for v in p)

        def fullest(f):
            return full_stroke_amplitude(half, f, ocp.max_rate, ocp.max_accel)

        fam: dict[str, list[Start]] = {k: [] for k in ("coarse", "turning", "frequency", "full",
                                                        "inverse", "phase", "offset",
                                                        "amplitude")}
        solved = {g["intervals"] for g in self.grids}
        grid = tr.grid
        # a free tail's grid is never coarser than its breakpoints (ocp.grid_intervals)
        coarsest = len(tr.knots) - 1 if ocp.free_tail else 2
        if grid.intervals >= 4 and max(2, grid.intervals // 2) not in solved and \
                grid.intervals // 2 >= coarsest:
            fam["coarse"].append(Start("coarse grid", "coarse grid", None))
        f0 = ocp.frequency_guess
        if strokes:
            for f in sorted(STROKE_FREQUENCIES_HZ, key=lambda f: abs(math.log(f / 2.0))):
                if abs(f - f0) < 1e-9 or not FREQ_BOUNDS_HZ[0] <= f <= FREQ_BOUNDS_HZ[1]:
                    continue
                A = fullest(f)
                if A < MIN_STROKE_FRACTION * half:     # the limits leave no stroke there
                    continue
                fam["frequency"] += [Start("frequency", f"{f:g} Hz, fullest stroke "
                                           f"{math.degrees(A):.3g} deg",
                                           sin(offset=mid, amplitude=A, frequency=f),
                                           direct=direct),
                                     Start("frequency", f"{f:g} Hz, fullest stroke "
                                           f"{math.degrees(A):.3g} deg, phase 180 deg",
                                           sin(offset=mid, amplitude=A, frequency=f,
                                               phase=math.pi), direct=direct)]
        if free["offset"] and abs(G.path_curvature(ocp)) > 1e-9:
            # strokes biased to turn on the path's curvature, at frequencies and amplitudes up
            # to the fullest the limits allow (pressed against a stall bound where they must)
            fs = [f for f in TURNING_FREQUENCIES_HZ if FREQ_BOUNDS_HZ[0] <= f <= FREQ_BOUNDS_HZ[1]
                  and (strokes or abs(f - f0) < 1e-9)]
            for f in fs:
                for frac in (0.75, 1.0) if free["amplitude"] else (None,):
                    A = base[1] if frac is None else frac * fullest(f)
                    if A < MIN_STROKE_FRACTION * half or A > (1 - 1e-6) * half:
                        continue        # no stroke, or no room left to steer with
                    off = G.turning_offset(ocp, A, f)
                    fam["turning"].append(Start(
                        "turning", f"turning stroke {f:g} Hz, {math.degrees(A):.3g} deg about "
                        f"{math.degrees(off):.3g} deg", sin(offset=off, amplitude=A, frequency=f),
                        direct=direct))
        if free["amplitude"]:
            A = fullest(f0)
            fam["full"] += [Start("full stroke", f"fullest stroke {math.degrees(A):.3g} deg at "
                                  f"{f0:g} Hz", sin(offset=mid, amplitude=A), direct=direct)]
            if free["phase"]:
                fam["full"].append(Start("full stroke", f"fullest stroke {math.degrees(A):.3g} "
                                         f"deg at {f0:g} Hz, phase 180 deg",
                                         sin(offset=mid, amplitude=A, phase=math.pi),
                                         direct=direct))
        fam["inverse"] += [Start("inverse", "the closed-form inverse's tail", None, inverse=True)]
        if free["phase"]:
            fam["phase"] += [Start("phase", f"phase {d} deg", sin(phase=math.radians(d)))
                             for d in (180, 90, 270)]
        if free["offset"]:
            for ph in ((None, math.pi) if free["phase"] else (None,)):
                for sgn in (-1, 1):
                    off = mid + 0.5 * sgn * half
                    name = (f"offset {math.degrees(off):+.3g} deg (halfway from the middle, "
                            f"{math.degrees(mid):.3g} deg, to the "
                            f"{'lower' if sgn < 0 else 'upper'} stall bound)" +
                            (", phase 180 deg" if ph else ""))
                    fam["offset"].append(Start("offset", name, sin(offset=off) if ph is None
                                               else sin(offset=off, phase=ph)))
        if free["amplitude"]:
            fam["amplitude"] += [Start("amplitude", f"amplitude {math.degrees(0.75 * half):.3g} "
                                       "deg (3/4 of the way from the middle to a stall bound)",
                                       sin(amplitude=0.75 * half))]
        # interleave: one of each family in turn, the first families first
        order = ["coarse", "turning", "frequency", "full", "phase", "inverse", "offset",
                 "amplitude"]
        if self.method.get("at_limits"):
            # the plans so far ride the tail's limits: the fullest strokes first (near the
            # stall bound at ~2 Hz the fish turns tightest and swims fastest)
            order = ["frequency", "full"] + [k for k in order if k not in ("frequency", "full")]
        out = []
        while len(out) < n and any(fam[k] for k in order):
            for k in order:
                if fam[k] and len(out) < n:
                    out.append(fam[k].pop(0))
        return out

    # ------------------------------------------------------------------ the study
    def run(self) -> Study:
        """The study (module docstring): the starts in their order on the grid of ``method``
        (two or more at a time with an executor, :meth:`run_starts`), each refined while its
        plan is within the tolerance and its frames are not, and minimaxed while it is not
        certified, until one is certified; then, for ``closest`` (``solve``), the closest plan
        from the certified one (:meth:`polish`)."""
        grid = self.grid_for(self.ocp, self.method, 1)
        self.say(f"{grid.intervals} intervals x degree {grid.degree}, {_kind(self.ocp)} tail")
        tr = self.transcription(self.ocp, grid)
        first = Start("first", self.seed[0] if self.seed else "the tool's guess", None,
                      first=True)
        n = int(self.method["starts"])
        if self.seed and self.method.get("seed_pair"):
            # a seed near its optimum, twice: its mean-square solve (enough, where it is
            # certified) and its minimax solve from the seed itself (where the mean-square
            # one moves away from it: an 8 cm circle from rest, 11.2 mm against 7.4 mm)
            plan = [first, Start("seed", self.seed[0] + ", its largest deviation minimised",
                                 None, seed_minimax=True)]
            plan += self.start_plan(tr, n - 2) if n > 2 else []
        else:
            plan = [first] + (self.start_plan(tr, n - 1) if n > 1 else [])
            if self.method.get("at_limits") and len(plan) > 1 and not plan[1].first:
                plan[0], plan[1] = plan[1], plan[0]  # the fullest stroke before the seed
        self.run_starts(plan, grid)
        return decide(self)

    def closest(self, c: Candidate) -> Candidate | None:
        """``solve`` goes on from the certified plan ``c`` to the closest one the budget
        allows: the largest deviation minimised (the minimax objective) from it (unless it is
        a minimax plan), on grids refined while the plan and its re-simulation differ by more
        than :data:`REFINE_FRACTION` of the tolerance (:meth:`accurate`: the plan a user gets
        is the path the fish swims).  None: no time was left."""
        if self.out_of_time():
            return None
        if c.objective != "minimax":
            self.say("certified: minimising the largest deviation from it (the closest plan)")
            c = self.refined(self.minimax_from(c))
        return self.accurate(c)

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

    def run_starts(self, plan: list, grid: Grid):
        """The starts of ``plan`` in order (:meth:`run_start`) until one is certified, the
        budget runs out or far outside the tolerance the starts stop bringing the plan closer
        (:meth:`_stop`).  With an executor they run ``1 + workers`` at a time: the first of
        each batch here, the others on the executor (a forked child shares this search's
        NLPs, :mod:`fishocp.forked`); their results are taken in the plan's order and the same
        rules applied as in one process, a result past the start where those rules stop is
        dropped, so that the verdict and the tail do not depend on the executor."""
        from .forked import ForkExecutor

        width = 1 + (max(1, int(self.workers)) if self.executor is not None else 0)
        i = 0
        while i < len(plan) and (i == 0 or not self._stop()):   # the first is always made
            batch = plan[i:i + width]
            first = self.starts + 1
            if len(batch) > 1:
                self.transcription(self.ocp, grid)     # built once, shared by the fork
            futures = []
            try:
                for k, start in enumerate(batch[1:], 1):
                    if isinstance(self.executor, ForkExecutor):
                        futures.append(self.executor.submit(self._start_here, start, grid,
                                                            first + k))
                    else:
                        futures.append(self.executor.submit(
                            run_start_remote, self.remote_state(), start, grid, first + k,
                            max(0.0, self.deadline - B.now())))
                self._take(batch[0], self.run_start(batch[0], grid, first))
                for start, f in zip(batch[1:], futures):     # in the plan's order
                    if self._stop():
                        break              # one process would not have made this start
                    try:
                        out, cpu_s = f.result()
                    except Exception as exc:              # noqa: BLE001 - a start that failed
                        self.say(f"  a start on a worker failed ({exc})")
                        out, cpu_s = [], 0.0
                    B.charge(cpu_s)        # the workers' work counts against the budget
                    self._take(start, [self.attach(c) for c in out], here=False)
            finally:
                for f in futures:          # those not wanted (or after an interrupt)
                    if hasattr(f, "cancel"):
                        f.cancel()
            i += width

    def _start_here(self, start: "Start", grid: Grid, index: int):
        """:meth:`run_start` in a forked child: its candidates without their transcriptions
        (attached again by the parent, :meth:`attach`)."""
        self.progress = False
        self.candidates = []
        got = self.run_start(start, grid, index)
        return [dataclasses.replace(c, tr=_TrRef(c.tr.ocp.minimax, c.tr.grid)) for c in got]

    def _stop(self) -> bool:
        """Whether the starts end here (certified, out of starts or time, or far on
        evidence)."""
        n = int(self.method["starts"])
        if self.starts >= n or self.any_certified() or self.out_of_time():
            return True
        if self.until is not None and self.until(self):
            self.ended_by_caller = True
            return True
        best = self.best_converged()
        tol = self.ocp.tolerance
        if best is None:
            return False
        if self._agreed(best):
            return True
        if best.executed_deviation <= FAR_FACTOR * tol:
            return False
        if self.starts < FAR_STARTS or not strokes(best):
            return False
        recent = [c.executed_deviation for c in self.candidates
                  if c.sol.success and c.start_index > self.starts - (FAR_STARTS - 1)]
        older = [c.executed_deviation for c in self.candidates
                 if c.sol.success and c.start_index <= self.starts - (FAR_STARTS - 1)]
        if older and recent and min(recent) < (1 - FAR_IMPROVEMENT) * min(older):
            return False
        self.far = best.executed_deviation / tol
        return True

    def _agreed(self, best: Candidate) -> bool:
        """Whether the last :data:`AGREE_STARTS` starts, from as many different guesses, all
        found plans within :data:`AGREE_SPREAD` of each other, every one more than
        :data:`AGREE_MARGIN` outside the tolerance: their local optima agree, and the search
        has its evidence (near the tolerance, where a start may still be certified, it goes
        on)."""
        tol = self.ocp.tolerance
        if self.starts < AGREE_STARTS or best.executed_deviation <= (1 + AGREE_MARGIN) * tol:
            return False
        devs = [min((c.executed_deviation for c in self.candidates
                     if c.start_index == k and c.sol.success), default=math.inf)
                for k in range(self.starts - AGREE_STARTS + 1, self.starts + 1)]
        if not all(math.isfinite(d) for d in devs) or max(devs) > (1 + AGREE_SPREAD) * min(devs):
            return False
        self.agreed = (min(devs), max(devs))
        return True

    def _take(self, start: "Start", got: list, here: bool = True):
        """Record a start's candidates (solved here, already in the list, or on a worker)."""
        self.starts += 1
        if start.first:
            return
        self.start_log.append({"start": self.starts, "family": start.family, "name": start.name,
                               "stroke": start.stroke(),
                               "best_max_deviation_resimulated_m": min(
                                   (c.executed_deviation for c in got if c.sol.success),
                                   default=None),
                               "certified": any(c.certified and c.sol.success for c in got)})
        if not here:
            self.candidates.extend(got)

    def run_start(self, start: "Start", grid: Grid, index: int) -> list:
        """One start on ``grid``: its mean-square solve (the coarse grid's carried over),
        refined while its plan is within the tolerance and its frames are not
        (:meth:`refined`), then the minimax solve from it unless certified (a probe far
        outside the tolerance: none).  Returns its candidates."""
        label = f"start {index} ({start.name})"
        if not start.first:
            self.say(f"{label}, {grid.intervals} intervals")
        before = len(self.candidates)
        self.start_index = index
        # from the second start on, the same NLPs are solved again and again: their solvers
        # are expanded (solver()); by the start's place in the plan, not by the process it
        # runs in, so that the search is the same one at a time and two at a time
        self.repeated = index >= 2
        c = None
        if start.first:
            c = self.solve_start(grid, seed=self.seed[1] if self.seed else None, label=label)
            self.grids.append({"intervals": grid.intervals, "degree": grid.degree,
                               "scheme": grid.scheme, "ipopt_status": c.sol.status,
                               "iterations": c.sol.iterations, "time_s": c.sol.time_s,
                               "resimulation_error_m": c.resimulation_error,
                               "certified": c.certified,
                               **({"presolve": c.sol.stats["presolve"]}
                                  if "presolve" in c.sol.stats else {})})
        elif start.seed_minimax:
            c = self.solve_start(grid, seed=self.seed[1], label=label, minimax=True)
        elif start.p is None and not start.inverse:
            coarse = dataclasses.replace(grid, intervals=max(2, grid.intervals // 2))
            c0 = self.solve_start(coarse, label=label + f", {coarse.intervals} intervals")
            if np.all(np.isfinite(c0.sol.w)) and not c0.certified and not self.out_of_time():
                c = self.solve_start(grid, label=label, warm=c0)
        elif start.inverse:
            law = G.inverse_tail(self.ocp)
            if law is None:
                self.say(f"  {label}: the closed-form inverse gives no tail inside the stall "
                         "bounds on this path")
                return self.candidates[before:]
            c = self.solve_start(grid, label=label, seed=lambda tr: G.from_tail(tr, law))
        else:
            c = self.solve_start(grid, np.array(start.p), label=label, direct=start.direct)
        if c is not None:
            c = self.refined(c)
        tol = self.ocp.tolerance
        far = self.probe and c is not None and c.executed_deviation > PROBE_NEAR * tol
        if far:
            self.far = c.executed_deviation / tol
        paired = start.first and self.seed and self.method.get("seed_pair")
        if (c is not None and c.sol.success and not c.certified and not self.out_of_time()
                and not far and c.objective == "mean-square" and not paired):
            if start.first:
                self.say("no certified tail yet: minimising the largest deviation")
            self.refined(self.minimax_from(c))
        return self.candidates[before:]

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

    def remote_state(self):
        """What a worker needs to run this search's starts: its problem and options (picklable)
        and their fingerprint."""
        if getattr(self, "_remote", None) is None:
            import hashlib
            import pickle

            m = self.ocp.model          # a fresh model: no CasADi objects cached in it
            ocp = dataclasses.replace(self.ocp, model=type(m)(m.params, eps_v=m.eps_v,
                                                               eps_w=m.eps_w))
            kwargs = {"ocp": ocp, "t": self.t, "method": self.method,
                      "options": self.options, "grid_for": self.grid_for, "fits": self.fits,
                      "rate_hz": self.rate_hz, "calibration": self.calibration}
            key = hashlib.sha256(pickle.dumps(kwargs)).hexdigest()
            self._remote = (key, kwargs)
        return self._remote

    def attach(self, c: Candidate) -> Candidate:
        """A candidate from a worker with this process's transcription of it."""
        ref = c.tr
        tr = self.transcription(dataclasses.replace(self.ocp, minimax=ref.minimax), ref.grid)
        c = dataclasses.replace(c, tr=tr)
        self.say_candidate(c, " (on a worker)")
        return c

    def any_certified(self) -> bool:
        """A converged solve whose tail is certified (a failed solve's iterate never makes a
        verdict, certified or not)."""
        return any(c.certified and c.sol.success for c in self.candidates)

    def best_converged(self, grid: Grid | None = None) -> Candidate | None:
        """The converged candidate whose executed frames come closest to the path."""
        ok = [c for c in self.candidates if c.sol.success and
              (grid is None or c.tr.grid == grid)]
        return min(ok, key=lambda c: (c.executed_deviation, c.max_deviation)) if ok else None


@dataclass(frozen=True)
class _TrRef:
    """A candidate's transcription by what builds it (shipped from a worker without its
    CasADi objects): the objective and the grid."""

    minimax: bool
    grid: Grid


#: a worker's searches, by their problem's fingerprint: their transcriptions and solvers are
#: built once per worker and reused by every start it runs
_REMOTE_SEARCHES: dict = {}
_ONE_SOLVE = threading.Lock()


def run_start_remote(state, start: Start, grid: Grid, index: int, remaining_s: float) -> list:
    """One further start on a worker (:meth:`Search.run_start`): its candidates without their
    transcriptions (:class:`_TrRef` instead), to be attached again by the client."""
    key, kwargs = state
    with _ONE_SOLVE:                          # MUMPS is not thread-safe: one solve per process
        search = _REMOTE_SEARCHES.get(key)
        if search is None:
            search = Search(**kwargs, progress=False)
            search.repeated = True
            _REMOTE_SEARCHES.clear()          # one problem at a time per worker
            _REMOTE_SEARCHES[key] = search
        c0 = time.process_time()
        search.deadline = B.now() + remaining_s
        search.candidates = []
        got = search.run_start(start, grid, index)
        cpu_s = time.process_time() - c0
    return [dataclasses.replace(c, tr=_TrRef(c.tr.ocp.minimax, c.tr.grid)) for c in got], cpu_s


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


def decide(s: Search) -> Study:
    """The verdict of a finished search (module docstring)."""
    tol = s.ocp.tolerance
    elapsed = time.monotonic() - s.t_start
    study = Study("undecided", "", None, s.candidates, s.grids, s.starts, s.budget, elapsed,
                  B.now() >= getattr(s, "deadline", math.inf),
                  start_log=list(getattr(s, "start_log", [])),
                  workers=getattr(s, "workers", 1) if getattr(s, "executor", None) else 1)
    searched = (f"{s.starts} start{'s' if s.starts > 1 else ''}"
                + (", stopped by the budget method.time_budget_s = "
                   f"{s.budget:g} CPU s" + (" (or the wall-clock cap method.wall_budget_s)"
                                            if B.now() == math.inf else "")
                   if study.budget_exhausted else "")
                + (("; a probe: no more starts" if getattr(s, "probe", False) else
                    f"; no more starts: the best is {s.far:.0f} x the tolerance with a full "
                    f"stroke, and the last {FAR_STARTS - 1} starts did not bring it "
                    f"{FAR_IMPROVEMENT:.0%} closer") if s.far else "")
                + (f"; no more starts: the last {AGREE_STARTS} found "
                   f"{s.agreed[0] * 1e3:.3g}-{s.agreed[1] * 1e3:.3g} mm, within "
                   f"{AGREE_SPREAD:.0%} of each other" if getattr(s, "agreed", None) else ""))
    certified = [c for c in s.candidates if c.certified and c.sol.success]
    if certified:
        c = min(certified, key=lambda c: c.cert.max_deviation_m)
        study.status, study.chosen = "feasible", c
        study.message = (f"max deviation {c.cert.max_deviation_m:.4g} m <= tolerance {tol:g} m; "
                         f"{c.cert.message}")
        return study
    best = s.best_converged()
    if best is None:
        finite = [c for c in s.candidates if c.cert is not None]
        study.chosen = finite[-1] if finite else (s.candidates[-1] if s.candidates else None)
        statuses = sorted({c.sol.status for c in s.candidates})
        study.message = f"Ipopt did not converge ({', '.join(statuses)}) in {searched}"
        return study
    executed = best.executed_deviation
    if best.max_deviation > tol and executed > tol:
        # evidence: the smallest worst-case deviation found (often a minimax solve, which spreads
        # its deviation up to that level everywhere); what is reported as the closest path is
        # the best mean-square solve, whose deviation stays low where the path is swimmable
        ms = [c for c in s.candidates if c.sol.success and c.objective == "mean-square"]
        # the closest path in the mean among the accurate plans (within a tenth of the
        # tolerance of their re-simulation) where there are some
        shown = min(ms, key=lambda c: (not c.resimulation_error <= REFINE_FRACTION * tol,
                                       c.executed_deviation, c.max_deviation)) if ms else best
        study.status, study.chosen = "infeasible", shown
        worst_t = float(s.t[np.argmax(shown.deviation)])
        study.message = (f"no tail within {tol * 1e3:g} mm in {searched} (local search); the "
                         f"smallest worst-case deviation found is {executed * 1e3:.3g} mm "
                         f"re-simulated ({best.objective}, plan {best.max_deviation * 1e3:.3g} mm)")
        if shown is not best:
            study.message += (f"; the closest path in the mean leaves the desired one by "
                              f"{shown.max_deviation * 1e3:.3g} mm at t = {worst_t:.2f} s")
        else:
            study.message += f", largest at t = {worst_t:.2f} s"
        study.best_max_deviation_m = executed
    else:
        study.chosen = best
        futile = any("refinement_skipped" in g for g in s.grids)
        quantised = best.cert is not None and best.cert.quantisation_deg > 0
        study.message = (f"the best plan stays within {best.max_deviation * 1e3:.3g} mm of the "
                         f"path, but it is {best.cert.message if best.cert else 'not finite'}; "
                         f"searched {searched}: " +
                         ("the frames reach the servo quantised: a finer "
                          "export.calibration.resolution_us or a lower "
                          "export.rate_hz" if quantised else
                          "a finer grid did not bring the re-simulation closer (lower "
                          "method.eps_v / method.eps_w, or raise export.rate_hz)" if futile else
                          "refine the grid (method.intervals_per_s) or raise export.rate_hz"))
    return study
