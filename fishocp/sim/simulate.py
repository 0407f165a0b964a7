"""Direct dynamics (section III.A): a tail law θ(t) in, the fish's motion out.

Integrates (13)-(16) with SUNDIALS CVODES through CasADi: variable-order, variable-step, with
BDF (stiff-capable, the default) or Adams methods, at tight tolerances.  The integrator steps
onto every output time and every breakpoint of the tail law, so piecewise laws are followed
exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fishocp.model.parts import ROUND_EPS, TIME_EPS_S
from fishocp.model.fish import NX, FishModel
from fishocp.model.tail import TailLaw

DEFAULT_RTOL = 1e-10
DEFAULT_ATOL = 1e-12


@dataclass
class Trajectory:
    """Outcome of :func:`simulate`.  ``status`` 0 success, -1 integrator failure."""

    status: int
    message: str
    t: np.ndarray                      # [s]
    x: np.ndarray                      # [len(t), 6], see fishocp.model.fish
    theta: np.ndarray                  # [rad]
    theta_ddot: np.ndarray             # [rad/s²]
    stats: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status == 0

    def column(self, name: str) -> np.ndarray:
        from fishocp.model.fish import STATE_NAMES

        return self.x[:, STATE_NAMES.index(name)]


def output_grid(horizon_s: float, rate_hz: float) -> np.ndarray:
    """Sample times 0, 1/rate, ..., horizon [s] (the horizon itself always included)."""
    n = int(np.floor(horizon_s * rate_hz + ROUND_EPS))
    t = np.arange(n + 1) / rate_hz
    if horizon_s - t[-1] > TIME_EPS_S:
        t = np.append(t, horizon_s)
    return t


def simulate(model: FishModel, law: TailLaw, x0, t_out, *, rtol: float = DEFAULT_RTOL,
             atol: float = DEFAULT_ATOL, method: str = "bdf",
             max_steps: int = 1_000_000) -> Trajectory:
    """Integrate the direct model from ``x0`` (6 states, SI) and sample it at ``t_out`` [s].

    Parameters
    ----------
    model : FishModel
    law : TailLaw
        θ(t) and θ̈(t) drive (13)-(15).
    x0 : array_like, shape (6,)
        Initial state [X, Y, ψ, v_cx, v_cy, ω_z] at ``t_out[0]``.
    t_out : array_like
        Increasing output times [s].
    rtol, atol : float
        CVODES relative and absolute tolerances.
    method : {"bdf", "adams"}
        CVODES linear multistep method.
    max_steps : int
        Step limit between two output times; exceeding it is a failed result (status -1).
    """
    t_out = np.asarray(t_out, dtype=float)
    x0 = np.asarray(x0, dtype=float).reshape(NX)
    inner = law.breakpoints[(law.breakpoints > t_out[0]) & (law.breakpoints < t_out[-1])]
    grid = np.union1d(t_out, inner)
    keep = np.isin(grid, t_out)

    x = ca.SX.sym("x", NX)
    t = ca.SX.sym("t")
    u = ca.SX.sym("u", law.n_u)
    th, thdd = law.symbolic(t, u)
    ode = model.f(x, th, thdd)
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": max_steps,
            "linear_multistep_method": method,
            "disable_internal_warnings": True}   # a failure is the result's status, not a print
    if method == "adams":
        opts["nonlinear_solver_iteration"] = "functional"
    F = ca.integrator("sim", "cvodes", {"x": x, "t": t, "u": u, "ode": ode}, grid[0], grid, opts)
    theta = law.theta(t_out)
    theta_ddot = law.theta_ddot(t_out)
    from fishocp.runtime import interrupt

    try:
        res = F(x0=x0, u=law.u_columns(grid))
    except RuntimeError as exc:  # CVODES failure: a result, not an exception
        interrupt.check(str(exc))        # ... unless it was a signal CVODES swallowed
        msg = str(exc).strip().splitlines()[-1]
        nan = np.full((len(t_out), NX), np.nan)
        return Trajectory(-1, f"integrator failed: {msg}", t_out, nan, theta, theta_ddot)
    interrupt.check()
    xs = np.array(res["xf"]).T[keep]
    st = F.stats()
    stats = {k: int(st[k]) for k in ("nsteps", "nfevals", "netfails") if k in st}
    return Trajectory(0, "integration successful", t_out, xs, theta, theta_ddot, stats)
