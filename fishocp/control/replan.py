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
    of iterations.

    Rows may be **soft** (``kind[i] >= 0``): a row of kind k may be broken by up to
    ``slack_max[k]`` (its hard outer limit lies that far beyond) at a cost of ``penalty[k]``
    per unit of the largest breach of its kind, an exact ℓ∞ penalty (one slack variable per
    kind, relaxing each row on the side it is nearest).  A re-plan from an estimate past a
    margin then steers back at the least breach instead of finding no step at all."""

    def __init__(self, w, p, r, g, kind=None, slack_max=(), penalty=()):
        self.nw, self.ng = w.numel(), g.numel()
        self.kind = np.full(self.ng, -1) if kind is None else np.asarray(kind, int)
        self.slack_max = np.asarray(slack_max, float)
        self.penalty = np.asarray(penalty, float)
        self.nk = len(self.slack_max)
        if len(self.kind) != self.ng or len(self.penalty) != self.nk or \
                (self.nk and self.kind.max() >= self.nk):
            raise ValueError("one kind per row, and a slack bound and a penalty per kind")
        # evaluated in place (_Evaluator): dense outputs, no conversions to and from DM
        dense = ca.densify
        fJ = _Evaluator(ca.Function("gn_rJ", [w, p], [dense(r), dense(ca.jacobian(r, w))]))
        fG = _Evaluator(ca.Function("gn_gG", [w, p], [dense(g), dense(ca.jacobian(g, w))]))
        nw, ng = self.nw, self.ng
        # values and Jacobians as vectors and matrices whatever their sizes (one variable:
        # a column)
        self.fJ = lambda w_, p_: (lambda v: (v[0], v[1].reshape(len(v[0]), nw)))(fJ(w_, p_))
        self.fG = lambda w_, p_: (lambda v: (v[0], v[1].reshape(ng, nw)))(fG(w_, p_))
        self.fr = _Evaluator(ca.Function("gn_r", [w, p], [dense(r)]))
        self.fg = _Evaluator(ca.Function("gn_g", [w, p], [dense(g)]))
        # constraints linear in w (the tail's limits; not the walls): their Jacobian is
        # evaluated once a solve and g follows the steps exactly
        self.linear = not ca.depends_on(ca.jacobian(g, w), w)
        self.qp = _DenseQP(self.nw + self.nk, self.ng)
        #: the largest breach of each soft kind at the last solve's answer (row units)
        self.breach = np.zeros(self.nk)

    def _breaches(self, g_, lbg, ubg):
        """(largest breach of the hard rows, of each soft kind) at the row values ``g_``."""
        v = np.maximum(np.maximum(lbg - g_, g_ - ubg), 0.0)
        hard = float(np.max(v[self.kind < 0], initial=0.0))
        soft = np.zeros(self.nk)
        if self.nk:
            np.maximum.at(soft, self.kind[self.kind >= 0], v[self.kind >= 0])
        return hard, soft

    def solve(self, w, p, lbx, ubx, lbg, ubg, deadline: float):
        """(w, status, steps): status "converged", "max_iterations" (both with every hard
        constraint kept, and every soft one within its outer limit, to
        :data:`GN_FEASIBILITY`), "deadline", "infeasible" (no step found that keeps them:
        the frames must not be sent) or "failed".  :attr:`breach` holds the soft kinds'
        breaches at the answer."""
        def violation(w_, g_):
            hard, soft = self._breaches(g_, lbg, ubg)
            return max(hard, float(np.max(soft - self.slack_max, initial=0.0)),
                       float(np.max(lbx - w_)), float(np.max(w_ - ubx)))

        def merit(r_, g_):
            return 0.5 * float(r_ @ r_) + float(self.penalty @ self._breaches(g_, lbg, ubg)[1])

        nk = self.nk
        w = np.asarray(w, float).copy()
        lam = 1e-6
        r, J = self.fJ(w, p)
        g, G = self.fG(w, p)
        phi = merit(r, g)
        status, steps = "max_iterations", GN_MAX_STEPS
        soft_rows = self.kind >= 0
        for k in range(GN_MAX_STEPS):
            if time.perf_counter() > deadline:
                return w, "deadline", k
            Hm = np.zeros((self.nw + nk, self.nw + nk))
            Hm[:self.nw, :self.nw] = J.T @ J + lam * np.eye(self.nw)
            # the slacks in units of their bounds (0 ... 1), so that the QP is as well
            # scaled in them as in the coefficients
            Hm[self.nw:, self.nw:] = 1e-6 * np.eye(nk)
            q = np.concatenate([J.T @ r, self.penalty * self.slack_max])
            A = np.zeros((self.ng, self.nw + nk))
            A[:, :self.nw] = G
            if nk:               # each soft row relaxed on the side it is nearest
                side = np.where(g - lbg <= ubg - g, 1.0, -1.0)
                k_ = self.kind[soft_rows]
                A[np.flatnonzero(soft_rows), self.nw + k_] = side[soft_rows] * self.slack_max[k_]
            x_qp, ok = self.qp(h=Hm, g=q, a=A, lba=lbg - g, uba=ubg - g,
                               lbx=np.concatenate([lbx - w, np.zeros(nk)]),
                               ubx=np.concatenate([ubx - w, np.ones(nk)]))
            if not ok:
                lam *= 100
                continue
            d = x_qp[:self.nw]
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
                    if nk:
                        gn = g + G @ (wn - w) if self.linear else self.fg(wn, p)[0]
                        mn = merit(rn, gn)
                    else:
                        mn = 0.5 * float(rn @ rn)
                    if mn < phi * (1 - 1e-4 * step) or mn <= phi:
                        break
                    step *= 0.5
                else:
                    status, steps = "converged", k       # no descent: a stationary point
                    break
            if self.linear:
                g = g + G @ (wn - w)
            else:
                g, G = self.fG(wn, p)
            w, r = wn, rn
            new = merit(r, g)
            done = phi - new <= GN_RTOL * max(phi, 1e-12)
            phi = new
            if not done and k + 1 < GN_MAX_STEPS:   # the Jacobian only for a next step
                r, J = self.fJ(w, p)
            if done:
                status, steps = "converged", k + 1
                break
        g_end = self.fg(w, p)[0]
        self.breach = self._breaches(g_end, lbg, ubg)[1]
        if violation(w, g_end) > GN_FEASIBILITY:     # as evaluated
            return w, "infeasible", steps
        return w, status, steps


class _DenseQP:
    """The Gauss-Newton step's QP, dense (qpOASES through CasADi's conic interface), evaluated
    in place (:class:`_Evaluator`): the conversions of the numpy arrays to ``DM`` in an
    ordinary call took 1.1 ms of its 1.4 ms (605 rows, 26 variables).  A call takes the
    conic's inputs by name (h, g, a, lba, uba, lbx, ubx; the rest zero) and returns (x,
    success)."""

    def __init__(self, n: int, m: int):
        with _silenced_stdout(True):      # qpOASES prints its banner when its memory is made
            f = ca.conic("gn_qp", "qpoases", {"h": ca.Sparsity.dense(n, n),
                                              "a": ca.Sparsity.dense(m, n)},
                         {"printLevel": "none", "error_on_fail": False, "verbose": False,
                          "sparse": False})
            self._eval = _Evaluator(f)
        self.function = f
        self._zeros = [np.zeros(f.nnz_in(k)) for k in range(f.n_in())]
        self._index = {name: k for k, name in enumerate(f.name_in())}
        self._x = f.name_out().index("x")

    def __call__(self, **inputs):
        args = list(self._zeros)
        for name, v in inputs.items():
            args[self._index[name]] = v
        out = self._eval(*args)
        return out[self._x].ravel(), bool(self._eval.stats().get("success", False))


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

    def stats(self) -> dict:
        """The last evaluation's statistics (a solver's ``success``, ...)."""
        return self._buf.stats()

    def __call__(self, *args):
        for a, v in zip(self._args, args, strict=True):
            a[:] = np.ravel(v, order="F")
        self._eval()
        return [r.copy() if shape[1] == 1 else r.reshape(shape, order="F").copy()
                for r, shape in zip(self._res, self._shapes)]


@contextlib.contextmanager
def _silenced_stdout(on: bool):
    """File descriptor 1 sent to the null device while ``on`` (a C library's banner), and
    Python's sys.stdout too (CasADi prints through it where it is not the terminal's)."""
    if not on:
        yield
        return
    import io
    import os
    import sys

    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:                      # no stdout at all: nothing to silence
        with contextlib.redirect_stdout(io.StringIO()):
            yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)
