"""The NLP's solver: Ipopt through CasADi with its option table written once
(:data:`DEFAULT_IPOPT`), a solve's monitor (its progress lines, the wall clock and CPU budget,
an interrupt), and the count of the evaluation warnings of a solve."""
from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fishocp.runtime import budget as B
from fishocp.runtime import interrupt
from fishocp.transcribe.ocp import Transcription

# ============================================================================ how to solve
#: Ipopt defaults.  ``relax_bounds`` for the fixed initial state: with Ipopt's default
#: (fixed variables made parameters) MUMPS failed to factorise the KKT system of every problem
#: with a given initial state ("INFO(1) = -9", then emergency mode); relaxing the bounds by
#: Ipopt's bound_relax_factor (1e-8) changes the initial state by ~1e-8 of its scale.
DEFAULT_IPOPT = {"tol": 1e-8, "constr_viol_tol": 1e-8, "max_iter": 1000,
                 "mu_strategy": "adaptive", "print_level": 0,
                 "fixed_variable_treatment": "relax_bounds"}
IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: the largest NLP whose solver the search builds expanded to SX, from its first solve on:
#: ~20 kB per variable to build (800 MB here), ~7 ms per interval of build time, against
#: evaluations several times faster.  A search's solves take tens to hundreds of iterations
#: (corner.yaml, 1,240 intervals, 882 iterations: 0.19 s per iteration expanded, 0.28 s not;
#: s_curve's first solve, 8,796 variables: 4.3 s to build and 15.7 s for 143 iterations
#: expanded, 0.5 s and 39 s for 221 unexpanded).  `fishocp check`, whole processes, three
#: runs each side by side, expanded from the first solve against from the second start on:
#: s_curve 48 s against 58 s, fast_circle 37 s against 43 s, circle 12.3 s against 10.4 s
EXPAND_MAX_VARIABLES = 40_000


@dataclass
class NlpSolution:
    """Outcome of :func:`solve_nlp`.  ``status``: Ipopt's return status string."""

    success: bool
    status: str
    message: str
    w: np.ndarray
    iterations: int
    time_s: float
    cost_deviation: float
    cost_regularisation: float
    max_constraint_violation: float
    stats: dict = field(default_factory=dict)
    failed_evaluations: int = 0           # model evaluations Ipopt met that were NaN or Inf


class Monitor(ca.Callback):
    """Ipopt's iteration callback: stops the solve (``User_Requested_Stop``) when the wall-clock
    ``deadline`` (on the work clock, :func:`fishocp.runtime.budget.now`) has passed or ``should_stop()`` says so (an
    interrupt), and reports each iteration to ``progress(iteration, objective, violation)``
    (the largest constraint violation, scaled, when ``bounds`` are set).  The
    attributes may change between solves of one built solver."""

    def __init__(self, nx: int, ng: int):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.deadline = math.inf
        self.should_stop = lambda: False
        self.progress = None
        self.bounds = None                 # (lbg, ubg): the constraint violation for progress
        self.iterations, self.stopped = 0, None
        self.construct("fishocp_monitor", {"enable_fd": False})

    def reset(self):
        self.iterations, self.stopped = 0, None

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        self.iterations += 1
        try:
            if self.progress is not None:
                names = ca.nlpsol_out()
                g = np.asarray(arg[names.index("g")]).ravel()
                viol = 0.0
                if self.bounds is not None and g.size:
                    lo, hi = self.bounds
                    viol = float(max(0.0, np.max(lo - g), np.max(g - hi)))
                self.progress(self.iterations, float(arg[names.index("f")]), viol)
            if self.should_stop():
                self.stopped = "interrupt"
            elif B.now() > self.deadline:
                self.stopped = "time_budget"
        except KeyboardInterrupt:           # CasADi would swallow it: stop, raise it later
            interrupt.record()
            self.stopped = "interrupt"
        return [1 if self.stopped else 0]


@dataclass
class NlpSolver:
    """A built Ipopt solver of one transcription, with its :class:`Monitor`."""

    function: ca.Function
    monitor: Monitor


def build_solver(tr: Transcription, options: dict | None = None, *, verbose=False,
                 casadi_options: dict | None = None, expand: bool = False) -> NlpSolver:
    """The Ipopt solver of the transcription's NLP.  By default its MX graph is *not*
    expanded to SX: the interval Function (SX) is mapped over the grid and CasADi derives the
    map, not one flat graph of every interval.  Expanding (``expand``) makes evaluations
    several times faster but cost 3.0 s and 240 MB to build for a 40 s line (420 intervals)
    against 0.24 s and 122 MB, and 2.7 GB on the figure-eight; it pays only for many solves
    of one NLP (:data:`EXPAND_MAX_VARIABLES`; benchmarks/run.py, README "Speed").
    ``options``: Ipopt's (over :data:`DEFAULT_IPOPT`); ``casadi_options``: nlpsol's (e.g. jit).
    Ipopt reads no ``ipopt.opt`` file from the working directory (``option_file_name``)."""
    opts = dict(DEFAULT_IPOPT)
    opts.update(options or {})
    if verbose:
        opts["print_level"] = max(opts.get("print_level", 0), 5)
    opts.setdefault("option_file_name", "")
    monitor = Monitor(tr.nw, tr.lbg.size)
    try:
        fn = ca.nlpsol("fishocp", "ipopt", tr.nlp, {"ipopt": {**opts, "sb": "yes"},
                                                    "print_time": False, "error_on_fail": False,
                                                    "expand": expand, "iteration_callback": monitor,
                                                    **(casadi_options or {})})
    except RuntimeError as exc:     # CasADi reports a failed allocation as bad_alloc
        if "bad_alloc" in str(exc):
            raise MemoryError("building the NLP's derivatives ran out of memory") from exc
        raise
    return NlpSolver(fn, monitor)


def solve_nlp(tr: Transcription, w0, options: dict | None = None, *, verbose=False,
              lam_x0=None, lam_g0=None, solver: NlpSolver | None = None,
              deadline: float = math.inf, should_stop=None, progress=None) -> NlpSolution:
    """Solve the transcription's NLP with Ipopt from ``w0`` (scaled); ``solver`` from
    :func:`build_solver` (built here if not given).  The solve stops at ``deadline``
    (on the work clock, :func:`fishocp.runtime.budget.now`; status ``Time_Budget_Exceeded``) or when ``should_stop()``
    (status ``Interrupted``), returning the last iterate."""
    if solver is None:
        solver = build_solver(tr, options, verbose=verbose)
    mon = solver.monitor
    mon.reset()
    mon.deadline = deadline
    mon.should_stop = lambda: interrupt.pending() or bool(should_stop and should_stop())
    mon.progress = progress
    mon.bounds = (tr.lbg, tr.ubg)
    args = {"x0": w0, "lbx": tr.lbx, "ubx": tr.ubx, "lbg": tr.lbg, "ubg": tr.ubg}
    if lam_x0 is not None:
        args.update(lam_x0=lam_x0, lam_g0=lam_g0)
    t0 = time.perf_counter()
    evals = {"failed": 0}
    try:
        with interrupt.deferred(), counted_eval_warnings(evals):
            res = solver.function(**args)     # a signal stops Ipopt, then raises Interrupted
    except RuntimeError as exc:   # evaluation errors that escape Ipopt
        if "bad_alloc" in str(exc):
            raise MemoryError("Ipopt ran out of memory") from exc
        return NlpSolution(False, "Evaluation_Error", str(exc).splitlines()[-1], np.asarray(w0),
                           0, time.perf_counter() - t0, math.nan, math.nan, math.nan)
    elapsed = time.perf_counter() - t0
    st = solver.function.stats()
    w = np.array(res["x"]).ravel()
    status = st.get("return_status", "unknown")
    if status == "User_Requested_Stop" and mon.stopped:
        status = {"time_budget": "Time_Budget_Exceeded", "interrupt": "Interrupted"}[mon.stopped]
    g = np.array(tr.g_fun(w)).ravel()
    viol = float(np.max(np.concatenate([np.maximum(tr.lbg - g, 0), np.maximum(g - tr.ubg, 0),
                                        [0.0]])))
    dev, reg = (float(v) for v in tr.f_parts(w))
    ok = bool(st.get("success", False)) and status in IPOPT_SUCCESS and np.all(np.isfinite(w))
    it = int(st.get("iter_count", 0))
    return NlpSolution(ok, status, f"Ipopt: {status} after {it} iterations", w, it, elapsed, dev,
                       reg, viol, {"lam_x": np.array(res["lam_x"]).ravel(),
                                   "lam_g": np.array(res["lam_g"]).ravel()},
                       failed_evaluations=evals["failed"])


@contextlib.contextmanager
def counted_eval_warnings(counts: dict):
    """Count, instead of printing, CasADi's line per failed model evaluation ("NaN detected
    for output ...": Ipopt tried a point where the model is not finite and stepped back; a
    solve can print hundreds).  CasADi's Python module writes its warnings through
    ``sys.stderr``, which is replaced meanwhile by a stream that counts those lines and passes
    every other one on.  The count is ``counts["failed"]``."""
    import sys

    real = sys.stderr
    sys.stderr = _CountingStream(real, counts)
    try:
        yield
    finally:
        sys.stderr.flush()
        sys.stderr = real


class _CountingStream:
    """A text stream that counts the lines holding "NaN detected" / "Inf detected" and
    writes the others to ``target``.  Only a CasADi message (its lines begin "CasADi") is held
    until its line is complete; anything else, a progress line's carriage returns included,
    passes at once."""

    MARKS = ("NaN detected", "Inf detected")
    PREFIX = "CasADi"

    def __init__(self, target, counts):
        self.target, self.counts, self.buf = target, counts, ""

    def write(self, text):
        self.buf += text
        while "\n" in self.buf:
            line, self.buf = self.buf.split("\n", 1)
            if any(m in line for m in self.MARKS):
                self.counts["failed"] += 1
            else:
                self.target.write(line + "\n")
        held = self.buf
        if held and not (held.startswith(self.PREFIX) or self.PREFIX.startswith(held)):
            self.target.write(held)
            self.buf = ""
        return len(text)

    def flush(self):
        if self.buf and not any(m in self.buf for m in self.MARKS):
            self.target.write(self.buf)
        self.buf = ""
        self.target.flush()

    def isatty(self):
        return self.target.isatty()

    def __getattr__(self, name):
        return getattr(self.target, name)
