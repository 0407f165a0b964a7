"""The re-plan's solver: a Gauss-Newton on the shooting residuals whose steps are QPs with
the tail's limits as rows (CasADi's conic interface), and the compiled functions it evaluates."""
from __future__ import annotations

import contextlib
import time

import casadi as ca
import numpy as np

from fishocp.control.defaults import GN_FEASIBILITY, GN_MAX_STEPS, GN_RTOL


class GaussNewton:
    """A Gauss-Newton solver of min ½‖r(w, p)‖² s.t. lbx <= w <= ubx, lbg <= g(w, p) <= ubg
    for the re-plan: each step a convex QP (qpOASES, warm-started) of the linearised
    residuals and constraints, with Levenberg damping and a backtracking line search; the
    residual's Jacobian by CasADi's forward mode (the variables are few).  Tracking problems
    converge in a few steps from the last solution, where an interior point method needs tens
    of iterations."""

    def __init__(self, w, p, r, g):
        self.nw, self.ng = w.numel(), g.numel()
        # evaluated in place (_Evaluator): dense outputs, no conversions to and from DM
        dense = ca.densify
        self.fJ = _Evaluator(ca.Function("gn_rJ", [w, p], [dense(r), dense(ca.jacobian(r, w))]))
        self.fG = _Evaluator(ca.Function("gn_gG", [w, p], [dense(g), dense(ca.jacobian(g, w))]))
        self.fr = _Evaluator(ca.Function("gn_r", [w, p], [dense(r)]))
        self.fg = _Evaluator(ca.Function("gn_g", [w, p], [dense(g)]))
        # constraints linear in w (the tail's limits; not the walls): their Jacobian is
        # evaluated once a solve and g follows the steps exactly
        self.linear = not ca.depends_on(ca.jacobian(g, w), w)
        H = ca.Sparsity.dense(self.nw, self.nw)
        A = ca.Sparsity.dense(self.ng, self.nw)
        with _silenced_stdout(True):      # qpOASES prints its banner when it is made
            self.qp = ca.conic("gn_qp", "qpoases", {"h": H, "a": A},
                               {"printLevel": "none", "error_on_fail": False,
                                "verbose": False, "sparse": False})

    def solve(self, w, p, lbx, ubx, lbg, ubg, deadline: float):
        """(w, status, steps): status "converged", "max_iterations" (both with every
        constraint kept, to :data:`GN_FEASIBILITY`), "deadline", "infeasible" (no step
        found that keeps the constraints: the frames must not be sent) or "failed"."""
        def violation(w_, g_):
            return max(0.0, float(np.max(lbg - g_, initial=0.0)),
                       float(np.max(g_ - ubg, initial=0.0)), float(np.max(lbx - w_)),
                       float(np.max(w_ - ubx)))

        w = np.asarray(w, float).copy()
        lam = 1e-6
        r, J = self.fJ(w, p)
        g, G = self.fG(w, p)
        phi = float(r @ r)
        status, steps = "max_iterations", GN_MAX_STEPS
        for k in range(GN_MAX_STEPS):
            if time.perf_counter() > deadline:
                return w, "deadline", k
            Hm = J.T @ J + lam * np.eye(self.nw)
            q = J.T @ r
            sol = self.qp(h=Hm, g=q, a=G, lba=lbg - g, uba=ubg - g, lbx=lbx - w, ubx=ubx - w)
            if not self.qp.stats().get("success", False):
                lam *= 100
                continue
            d = np.array(sol["x"]).ravel()
            step = 1.0
            if violation(w, g) > GN_FEASIBILITY:
                # from a point that breaks a constraint (the warm start after a new join)
                # the full step restores the linear ones: no line search
                wn = w + d
                rn = self.fr(wn, p)[0]
            else:
                while step > 1e-3:
                    wn = w + step * d
                    rn = self.fr(wn, p)[0]
                    if float(rn @ rn) < phi * (1 - 1e-4 * step) or float(rn @ rn) <= phi:
                        break
                    step *= 0.5
                else:
                    status, steps = "converged", k       # no descent: a stationary point
                    break
            if self.linear:
                g = g + G @ (wn - w)
            else:
                g, G = self.fG(wn, p)
            w = wn
            new = float(rn @ rn)
            done = phi - new <= GN_RTOL * max(phi, 1e-12)
            r, J = self.fJ(w, p)
            phi = float(r @ r)
            if done:
                status, steps = "converged", k + 1
                break
        if violation(w, self.fg(w, p)[0]) > GN_FEASIBILITY:     # as evaluated
            return w, "infeasible", steps
        return w, status, steps


class _Evaluator:
    """A CasADi function of dense inputs and outputs evaluated in place, through its buffer
    interface (``Function.buffer``): a call copies the arguments into the function's own
    arrays and returns copies of its outputs as numpy arrays (vectors 1-D, matrices 2-D),
    with none of the conversions to and from ``DM`` of an ordinary call (they took about a
    third of a re-plan's time).

    Parameters
    ----------
    f : casadi.Function
        Every input and output dense (``casadi.densify``).

    Raises
    ------
    ValueError
        An input or output that is not dense.
    """

    def __init__(self, f: ca.Function):
        self.function = f
        for k in range(f.n_in()):
            if not f.sparsity_in(k).is_dense():
                raise ValueError(f"{f.name()}: input {k} is not dense")
        for k in range(f.n_out()):
            if not f.sparsity_out(k).is_dense():
                raise ValueError(f"{f.name()}: output {k} is not dense")
        self._buf, self._eval = f.buffer()
        self._args = [np.zeros(f.nnz_in(k)) for k in range(f.n_in())]
        self._res = [np.zeros(f.nnz_out(k)) for k in range(f.n_out())]
        self._shapes = [f.size_out(k) for k in range(f.n_out())]
        for k, a in enumerate(self._args):
            self._buf.set_arg(k, memoryview(a))
        for k, a in enumerate(self._res):
            self._buf.set_res(k, memoryview(a))

    def __call__(self, *args):
        for a, v in zip(self._args, args, strict=True):
            a[:] = np.ravel(v, order="F")
        self._eval()
        return [r.copy() if shape[1] == 1 else r.reshape(shape, order="F").copy()
                for r, shape in zip(self._res, self._shapes)]


@contextlib.contextmanager
def _silenced_stdout(on: bool):
    """File descriptor 1 sent to the null device while ``on`` (a C library's banner)."""
    if not on:
        yield
        return
    import os
    import sys

    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:                      # no stdout at all: nothing to silence
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)
