"""The feasibility study behind `fishocp solve` / `check`: grids, refinement, starts, budget.

A verdict is decided on what the fish will execute, not on what the optimiser says:

1. **First solve.**  The NLP (:mod:`fishocp.transcribe.ocp`, mean-square objective) on the grid of
   ``method``, from the tool's guess (:mod:`fishocp.transcribe.guess`; a free tail is started from the
   optimum of the sinusoid (6) with offset, amplitude and phase free).  Its tail is certified
   (:func:`fishocp.search.certificate.certify`).  While the certificate fails, or the plan and its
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
   study started — counted in work, CPU seconds (:mod:`fishocp.runtime.budget`), so that the same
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

import numpy as np

from fishocp.model.parts import TIME_EPS_S
from fishocp.runtime import budget as B
from fishocp.search.candidates import Candidate, Start, SearchRecord, _TrRef, _kind
from fishocp.search.certificate import certify
from fishocp.search.defaults import ACCEPTABLE_IPOPT, AGREE_SPREAD, AGREE_STARTS, CERTIFY_RATE_HZ, FAR_IMPROVEMENT, FAR_STARTS, PROGRESS_EVERY_S, PROGRESS_FEASIBLE, REFINE_FRACTION, REPAIR_MAX_FRACTION, WARM_IPOPT
from fishocp.search.refine import _Refinement
from fishocp.search.starts import _Starts
from fishocp.sim.simulate import output_grid
from fishocp.transcribe.grids import Grid
from fishocp.transcribe.nlp import EXPAND_MAX_VARIABLES, NlpSolution, build_solver, solve_nlp
from fishocp.transcribe.ocp import Transcription
from fishocp.transcribe.ocpproblem import OcpProblem


class Search(_Refinement, _Starts):
    """Runs the study of one problem (module docstring)."""

    def __init__(self, ocp: OcpProblem, t, desired=None, *, method: dict, options: dict,
                 grid_for, fits, rate_hz: float, calibration: dict | None = None,
                 progress=True, verbose=False, should_stop=None, deadline: float | None = None,
                 seed=None, executor=None, workers: int = 1, until=None):
        """``t`` [s] is the output grid the deviations are reported on (the desired path there
        is each transcription's, :meth:`~fishocp.transcribe.ocp.Transcription.desired`: NaN where
        nothing is scored; ``desired`` is accepted for compatibility and ignored); ``method``
        the problem's ``method:`` keys, ``options`` Ipopt's; ``rate_hz`` the servo frame rate
        the certificate executes, ``calibration`` the servo's pulse map (the certificate is
        on the frames as the servo receives them, quantised); ``deadline`` (on the work clock,
        :func:`fishocp.runtime.budget.now`) ends the search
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
        self._repairing = False    # a limit repair is solving (_repair): none inside it
        self.grids: list[dict] = []
        self.starts = 0
        self.far = None            # best executed deviation / tolerance, when starts were cut
        self.agreed = None         # (smallest, largest) deviation of the starts that agreed
        self._transcriptions: dict = {}
        self._solvers: dict = {}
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
        solver of their own.  Solvers are built expanded to SX where the NLP is small enough
        (:data:`~fishocp.transcribe.nlp.EXPAND_MAX_VARIABLES`), from the first solve on."""
        tr = self.transcription(ocp, grid)
        expand = tr.nw <= EXPAND_MAX_VARIABLES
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
                           end=end, calibration=self.calibration,
                           constraints=ocp.constraints, bandwidth=ocp.bandwidth)
            if cert.resim.success:
                plan = sample if self.t_cert is self.t else tr.sample(sol.w, self.t_cert)
                err = float(np.max(np.hypot(cert.resim.x[:, 0] - plan["x"][:, 0],
                                            cert.resim.x[:, 1] - plan["x"][:, 1])))
        c = Candidate(label, "minimax" if tr.ocp.minimax else "mean-square", tr, sol, sample,
                      dev, cert, err, desired, self.start_index)
        self.candidates.append(c)
        self.say_candidate(c)
        shrink = self._spline_overshoot(tr, cert)
        if shrink and not self.out_of_time():
            return self._repair(label, tr, sol, c, shrink)
        return c

    def _spline_overshoot(self, tr: Transcription, cert) -> dict:
        """The tail limits [rad, rad/s, rad/s²] that the servo's spline between the frames
        oversteps where nothing else fails (the re-simulation within the tolerance, inside every
        wall and the band), each by at most :data:`REPAIR_MAX_FRACTION` of its limit: the
        NLP keeps its limits at its own points and the frames' spline passes a little beyond
        them.  ``{limit name: twice the overshoot}``; empty when the certificate fails for
        anything else, or not at all."""
        if cert is None or cert.ok or not cert.resim.success or not cert.within_tolerance or \
                self._repairing:
            return {}
        ocp = tr.ocp
        limit = {"tail.stall_deg": 0.5 * (ocp.stall[1] - ocp.stall[0]),
                 "tail.max_rate_deg_s": ocp.max_rate, "tail.max_accel_deg_s2": ocp.max_accel}
        if not cert.violations or not all(v.split(":")[0].split(" (")[0] in limit
                                          for v in cert.violations):
            return {}
        out = {}
        for key, margin_deg in cert.margins.items():
            name, over = key.split(" (")[0], -math.radians(margin_deg)
            if over > 0:
                if limit.get(name) is None or over > REPAIR_MAX_FRACTION * abs(limit[name]):
                    return {}
                out[name] = max(out.get(name, 0.0), 2.0 * over)
        return out

    def _repair(self, label: str, tr: Transcription, sol: NlpSolution, c: Candidate,
                shrink: dict) -> Candidate:
        """``c``'s plan solved again, warm, with each tail limit of ``shrink`` tightened in the
        NLP by twice what the servo's spline overstepped it (:meth:`_spline_overshoot`), once;
        the repaired plan if it is certified, else ``c`` (both are in the record)."""
        lbg, ubg = tr.lbg, tr.ubg
        new_lo, new_hi = lbg.copy(), ubg.copy()
        for name, sl, _, _ in tr.limit_blocks:
            if name in shrink:
                d = shrink[name]
                new_lo[sl] = np.where(np.isfinite(lbg[sl]), lbg[sl] + d, lbg[sl])
                new_hi[sl] = np.where(np.isfinite(ubg[sl]), ubg[sl] - d, ubg[sl])
        self.say(f"  {label}: the servo's spline oversteps {', '.join(shrink)} between the "
                 "frames: solved again with the limit tightened by twice that")
        self._repairing = True
        try:
            tr.lbg, tr.ubg = new_lo, new_hi
            again = solve_nlp(tr, sol.w, solver=self.solver(tr.ocp, tr.grid, True),
                              deadline=self.deadline, should_stop=self.should_stop)
            fixed = self.evaluate(f"{label}, limits tightened for the servo's spline", tr, again)
        finally:
            tr.lbg, tr.ubg = lbg, ubg
            self._repairing = False
        return fixed if fixed.certified else c

    def say_candidate(self, c: Candidate, where: str = ""):
        """The progress line of one solve: iterations, deviations, certified or not."""
        verdict = ("certified" if c.certified else
                   f"not certified ({'converged' if c.sol.success else c.sol.status})")
        self.say(f"  {c.label}, {c.objective}{where}: {c.sol.iterations} iterations, max "
                 f"deviation {c.max_deviation * 1e3:.3g} mm (re-simulated "
                 f"{c.executed_deviation * 1e3:.3g} mm), {verdict}")


    # ------------------------------------------------------------------ the study
    def run(self) -> SearchRecord:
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


    @property
    def remote_start(self):
        """The function a worker runs for one start (:func:`run_start_remote`: a module's
        function, so that it pickles by name)."""
        return run_start_remote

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
            _REMOTE_SEARCHES.clear()          # one problem at a time per worker
            _REMOTE_SEARCHES[key] = search
        c0 = time.process_time()
        search.deadline = B.now() + remaining_s
        search.candidates = []
        got = search.run_start(start, grid, index)
        cpu_s = time.process_time() - c0
    return [dataclasses.replace(c, tr=_TrRef(c.tr.ocp.minimax, c.tr.grid)) for c in got], cpu_s


def decide(s: Search) -> SearchRecord:
    """The verdict of a finished search (module docstring)."""
    tol = s.ocp.tolerance
    elapsed = time.monotonic() - s.t_start
    study = SearchRecord("undecided", "", None, s.candidates, s.grids, s.starts, s.budget, elapsed,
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
        # its deviation up to that level everywhere); it is the plan the verdict gives, its
        # servo file and figures.  The best mean-square solve, whose deviation stays low where
        # the path is swimmable, says where the path is hard
        ms = [c for c in s.candidates if c.sol.success and c.objective == "mean-square"]
        # the closest path in the mean among the accurate plans (within a tenth of the
        # tolerance of their re-simulation) where there are some
        shown = min(ms, key=lambda c: (not c.resimulation_error <= REFINE_FRACTION * tol,
                                       c.executed_deviation, c.max_deviation)) if ms else best
        study.status, study.chosen = "infeasible", best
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
