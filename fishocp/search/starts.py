"""The starts of a search (:class:`_Starts`, a part of :class:`fishocp.search.feasibility.Search`):
the stroke families and the seed pairs it starts from, their order, two at a time on the
workers, and when the search has seen enough to stop."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fishocp.runtime import budget as B
from fishocp.search.candidates import Candidate, Start, _TrRef, strokes
from fishocp.search.defaults import AGREE_MARGIN, AGREE_SPREAD, AGREE_STARTS, FAR_FACTOR, FAR_IMPROVEMENT, FAR_STARTS, MIN_STROKE_FRACTION, PROBE_NEAR, STROKE_FREQUENCIES_HZ, TURNING_FREQUENCIES_HZ
from fishocp.transcribe import guess as G
from fishocp.transcribe.grids import Grid
from fishocp.transcribe.ocp import Transcription
from fishocp.transcribe.ocpproblem import full_stroke_amplitude
from fishocp.transcribe.tailparam import parametrisation


class _Starts:
    """The starts of :class:`fishocp.search.feasibility.Search` (its base class)."""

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
        flo, fhi = ocp.frequency_bounds
        if strokes:
            for f in sorted(STROKE_FREQUENCIES_HZ, key=lambda f: abs(math.log(f / 2.0))):
                if abs(f - f0) < 1e-9 or not flo <= f <= fhi:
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
            fs = [f for f in TURNING_FREQUENCIES_HZ if flo <= f <= fhi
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

    def run_starts(self, plan: list, grid: Grid):
        """The starts of ``plan`` in order (:meth:`run_start`) until one is certified, the
        budget runs out or far outside the tolerance the starts stop bringing the plan closer
        (:meth:`_stop`).  With an executor they run ``1 + workers`` at a time: the first of
        each batch here, the others on the executor (a forked child shares this search's
        NLPs, :mod:`fishocp.runtime.forked`); their results are taken in the plan's order and the same
        rules applied as in one process, a result past the start where those rules stop is
        dropped, so that the verdict and the tail do not depend on the executor."""
        from fishocp.runtime.forked import ForkExecutor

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
                            self.remote_start, self.remote_state(), start, grid, first + k,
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
        """Whether the last :data:`AGREE_STARTS` starts that found a plan, from as many
        different guesses, all found plans within :data:`AGREE_SPREAD` of each other, every
        one more than :data:`AGREE_MARGIN` outside the tolerance: their local optima agree, and
        the search has its evidence (near the tolerance, where a start may still be certified,
        it goes on).  A start that found no converged plan (the inverse method's tail on a
        path it cannot follow, a solve that failed) is no local optimum: it neither agrees nor
        disagrees, and the starts before it count instead."""
        tol = self.ocp.tolerance
        if self.starts < AGREE_STARTS or best.executed_deviation <= (1 + AGREE_MARGIN) * tol:
            return False
        devs = []
        for k in range(self.starts, 0, -1):          # the latest starts with a plan
            d = min((c.executed_deviation for c in self.candidates
                     if c.start_index == k and c.sol.success), default=math.inf)
            if math.isfinite(d):
                devs.append(d)
            if len(devs) == AGREE_STARTS:
                break
        if len(devs) < AGREE_STARTS or max(devs) > (1 + AGREE_SPREAD) * min(devs):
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
