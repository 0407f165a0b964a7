"""The direct-collocation NLP: the inverse problem of section III.B made rigorous.

Three things are kept apart, as in rockit:

* :class:`OcpProblem` — what to achieve: the fish, horizon, desired path, tolerance, initial
  state, tail limits and the tail parametrisation.
* :class:`Transcription` — how to discretise: orthogonal collocation (degree, scheme, number of
  intervals) of the body states and of the tail profile, built once as a CasADi NLP.
* :func:`solve_nlp` — how to solve: Ipopt with options.

Decision variables (columns are the interval starts and collocation points, in order):

* body states [X, Y, ψ, v_cx, v_cy, ω_z] (fishocp.model's table);
* for the ``free`` tail law, the tail chain [θ, θ̇, θ̈] with the jerk θ''' constant on each
  interval, so the collocated θ(t) is a C² piecewise cubic — exactly what the servo is given and
  what the re-simulation integrates; for the ``sinusoid`` law (6), its parameters
  [θ0, A, f, φ], each fixed or free; with the offset and/or amplitude ``varying``, the
  coefficients of cubic B-splines θ0(t), A(t) with breakpoints every ``knot_spacing`` s
  (:class:`~fishocp.tail.ModulatedSinusoid`).  The spline is linear in its coefficients and
  each coefficient acts on four intervals only, so θ0(t) and its derivatives at the
  collocation points are sparse constant matrices times the coefficients (with a global basis,
  an interpolating spline through knot values, every point depends on every knot; that first
  version ran 13 CPU-minutes at 3.7 GB on a 90 s figure-eight without finishing).

Equality constraints at every collocation point, with v̇_cx, v̇_cy, ω̇_z the derivatives of
the collocation polynomials and θ, θ̈ those of the tail the servo executes:

* kinematics (16) and ψ̇ = ω_z;
* (17) g1 = θ̈ sin θ and (18) g2 = θ̈ cos θ;
* the compatibility constraint (26) in the smooth form of (25): (g3 − c5 g2)/c6 = θ̈
  (``FishModel.residual_26``; no ± square root, no sign choice).

Together these are (13)-(15) rearranged: a trajectory of the direct model satisfies them
exactly.  Inequalities: the stall bounds on θ, the servo speed |θ̇|, optionally |θ̈|, and
forward swimming v_cx ≥ 0.  For the sinusoid they are stated on its envelope, which makes them
exact for (6) (θ0 ± A, A·2πf, A(2πf)²) and, for a varying offset or amplitude, sufficient at
every collocation point and node (|θ̇| ≤ |θ0'| + |A'| + A·2πf, each sign combination a smooth
inequality; likewise |θ̈|).

With ``initial_state: free`` the fish "is already swimming": the grid starts ``lead_in``
seconds before t = 0 from a free state inside the fish's swimming envelope (see BOX_FACTOR),
and the deviation is scored from t = 0 on only, so the state at t = 0 is one the fish reaches
by swimming (not an arbitrary, possibly sideways, state chosen to fit the first instants).

Objective: the mean squared distance from the desired path over the horizon, in units of
``tolerance_m``², plus, for the free law, 1e-6 × the mean squared jerk in units of
(2πf)³ × (half the stall range): the regularisation is negligible wherever the deviation is
above ~1e-3 tolerance.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from .collocation import Collocation
from .model import NX, FishModel
from .paths import Path
from .problem import FREE, LawSpec
from .tail import ModulatedSinusoid, PiecewiseCubic, Sinusoid, modulated_expr

NZ = 3            # tail chain [θ, θ̇, θ̈] of the free law
SIN_PARAMS = ("offset", "amplitude", "frequency", "phase")
VARYING_ROWS = {"offset": 0, "amplitude": 3}   # rows of the envelope (θ0, θ0', θ0'', A, A', A'')
REG_WEIGHT = 1e-6
#: box on the body velocities [v_cx, v_cy, omega_z]: BOX_FACTOR x the largest the fish reaches
#: with its fullest stroke (:attr:`OcpProblem.swim_envelope`).  Without it Ipopt found, in the
#: unscored lead-in of a free initial state, v_cy = 485 m/s (a circle) and 885 m/s (a
#: figure-eight): an ODE stiff far beyond the grid, whose collocation equations have spurious
#: roots.  The start of the lead-in is held inside the envelope itself, so "already swimming"
#: means a state a swimming fish has, not a violent start that 2 s of drag erase.
BOX_FACTOR = 2.0
FREQ_BOUNDS_HZ = (0.2, 5.0)


# ============================================================================ what to achieve
@dataclass
class OcpProblem:
    """What to achieve.  SI units, radians."""

    model: FishModel
    horizon: float
    path: Path
    tolerance: float
    initial: str | np.ndarray          # 'rest', 'free' or a state (6,)
    stall: tuple[float, float]
    max_rate: float | None
    max_accel: float | None
    law: LawSpec                       # type 'free' or 'sinusoid' (values or FREE)
    forward_only: bool = True
    frequency_guess: float = 1.0       # Hz, tail frequency for scales and guesses
    lead_in: float = 0.0               # s of unscored swimming before t = 0 (initial 'free')

    @property
    def free_tail(self) -> bool:
        return self.law.type == "free"

    @cached_property
    def swim_envelope(self) -> np.ndarray:
        """Largest |v_cx| [m/s], |v_cy| [m/s], |omega_z| [rad/s] of the fish swimming from rest
        for 30 s with the fullest stroke the limits allow: (6) with θ0 at mid-stall,
        A = half the stall range (or less, for the servo speed limit) at the tail frequency."""
        from .simulate import simulate

        lo, hi = self.stall
        w = 2 * math.pi * self.frequency_guess
        A = 0.5 * (hi - lo)
        if self.max_rate is not None:
            A = min(A, self.max_rate / w)
        if self.max_accel is not None:
            A = min(A, self.max_accel / w ** 2)
        t = np.arange(0.0, 30.0 + 1e-9, 0.01)
        r = simulate(self.model, Sinusoid(0.5 * (lo + hi), A, self.frequency_guess), np.zeros(6),
                     t)
        return np.abs(r.x[:, 3:6]).max(axis=0)

    @property
    def varying(self) -> tuple[str, ...]:
        """Sinusoid parameters that are splines in time ('offset', 'amplitude')."""
        return () if self.free_tail else self.law.varying

    @cached_property
    def scales(self) -> dict:
        f = self.frequency_guess
        half = 0.5 * (self.stall[1] - self.stall[0])
        w = 2 * math.pi * f
        ps = self.path(np.linspace(0, self.horizon, 201))  # the scored part only
        speed = float(np.mean(np.hypot(ps.X_dot, ps.Y_dot)))
        extent = float(max(np.ptp(ps.X), np.ptp(ps.Y), 0.05))
        v = max(speed, 0.005)
        return {"x": np.array([extent, extent, 1.0, v, v, 0.5]),
                "z": np.array([half, half * w, half * w ** 2]),
                "jerk": half * w ** 3,
                "p": np.array([half, half, f, 1.0]),
                "acc": half * w ** 2}


# ============================================================================ how to discretise
def knot_times(ocp: OcpProblem) -> np.ndarray:
    """Breakpoints [s] of the varying offset/amplitude B-spline: every ``law.knot_spacing`` s
    (or closer) over the whole grid, lead-in included; none without a varying parameter."""
    if not ocp.varying:
        return np.zeros(0)
    t0 = -ocp.lead_in
    nk = max(2, math.ceil((ocp.horizon - t0) / ocp.law.knot_spacing - 1e-9) + 1)
    return np.linspace(t0, ocp.horizon, nk)


def variable_sizes(ocp: OcpProblem, grid: "Grid") -> dict:
    """Number of NLP variables per block of the layout (the NLP need not be built): body
    states, free tail chain, jerks, sinusoid parameters, B-spline coefficients."""
    npts = grid.intervals * (grid.degree + 1) + 1
    free = ocp.free_tail
    nk = len(knot_times(ocp))
    return {"x": NX * npts, "z": (NZ if free else 0) * npts, "jerk": grid.intervals if free else 0,
            "p": 4, "q": len(ocp.varying) * (nk + 2 if nk else 0)}


@dataclass(frozen=True)
class Grid:
    intervals: int
    degree: int = 3
    scheme: str = "legendre"

    @cached_property
    def colloc(self) -> Collocation:
        return Collocation(self.degree, self.scheme)


class Transcription:
    """The NLP of an :class:`OcpProblem` on a :class:`Grid`, built once.

    Variables are held in scaled form (value / scale) so that every entry is O(1).
    """

    def __init__(self, ocp: OcpProblem, grid: Grid):
        self.ocp, self.grid = ocp, grid
        N, d = grid.intervals, grid.degree
        self.N, self.d = N, d
        self.t0 = -ocp.lead_in
        self.h = (ocp.horizon - self.t0) / N
        self.npts = N * (d + 1) + 1
        cl = grid.colloc
        tau = cl.tau
        self.t_nodes = self.t0 + np.arange(N + 1) * self.h
        self.t_points = np.concatenate([self.t0 + (k + tau) * self.h for k in range(N)] +
                                       [[ocp.horizon]])
        self.t_colloc = np.concatenate([self.t0 + (k + tau[1:]) * self.h for k in range(N)])
        self.varying = ocp.varying
        self.knots = knot_times(ocp)
        self._build()

    # ----------------------------------------------------------------- layout
    def _layout(self):
        off, self.slices = 0, {}
        for k, n in variable_sizes(self.ocp, self.grid).items():
            self.slices[k] = slice(off, off + n)
            off += n
        self.nw = off

    def split(self, w):
        """Scaled vector -> (XS 6×npts, ZS 3×npts or None, jerk N, p 4) in SI units."""
        s = self.ocp.scales
        w = np.asarray(w, float).ravel()
        XS = w[self.slices["x"]].reshape(NX, self.npts, order="F") * s["x"][:, None]
        ZS = None
        if self.ocp.free_tail:
            ZS = w[self.slices["z"]].reshape(NZ, self.npts, order="F") * s["z"][:, None]
        jerk = w[self.slices["jerk"]] * s["jerk"]
        p = w[self.slices["p"]] * s["p"]
        return XS, ZS, jerk, p

    @property
    def n_coef(self) -> int:
        """B-spline coefficients per varying parameter (0 without one)."""
        return len(self.knots) + 2 if self.varying else 0

    def spline_coefs(self, w) -> dict:
        """B-spline coefficients [rad] of the varying offset/amplitude, by name."""
        q = np.asarray(w, float).ravel()[self.slices["q"]] * self.ocp.scales["z"][0]
        return {n: q[i * self.n_coef:(i + 1) * self.n_coef] for i, n in enumerate(self.varying)}

    def join(self, XS, ZS, jerk, p, coefs: dict | None = None) -> np.ndarray:
        """SI arrays -> scaled vector (inverse of :meth:`split` and :meth:`spline_coefs`).
        ``p`` = [θ0, A, f, φ]; a varying parameter's coefficients default to its value in
        ``p`` (a constant)."""
        s = self.ocp.scales
        w = np.zeros(self.nw)
        w[self.slices["x"]] = (np.asarray(XS) / s["x"][:, None]).ravel(order="F")
        if self.ocp.free_tail:
            w[self.slices["z"]] = (np.asarray(ZS) / s["z"][:, None]).ravel(order="F")
            w[self.slices["jerk"]] = np.asarray(jerk) / s["jerk"]
        p = np.array(p, float)
        q = []
        for n in self.varying:
            i = SIN_PARAMS.index(n)
            q.append(np.broadcast_to((coefs or {}).get(n, p[i]), (self.n_coef,)))
            p[i] = 0.0                      # unused: the spline holds it
        w[self.slices["p"]] = p / s["p"]
        if q:
            w[self.slices["q"]] = np.concatenate(q) / s["z"][0]
        return w

    # ----------------------------------------------------------------- the tail's envelope
    def spline_basis(self, t) -> list:
        """Value, first and second derivative at ``t`` of the B-spline as sparse linear maps
        (len(t) × n_coef) of its coefficients (the spline of ModulatedSinusoid)."""
        nc = self.n_coef
        B = np.zeros((3, len(t), nc))
        for i in range(nc):
            sp = PiecewiseCubic.from_bspline(self.knots, np.eye(nc)[i], "basis").spline
            B[:, :, i] = [sp(t), sp(t, 1), sp(t, 2)]
        B[np.abs(B) < 1e-14] = 0.0
        return [ca.sparsify(ca.DM(b)) for b in B]

    def _envelope(self, P, Q, t):
        """(θ0, θ0', θ0'', A, A', A'') at times ``t`` as a 6 × len(t) expression of the
        sinusoid parameters P and the knot values Q (both SI)."""
        B = self.spline_basis(np.asarray(t, float)) if self.varying else None
        rows, nc = [], self.n_coef
        for n in VARYING_ROWS:
            if n in self.varying:
                i = self.varying.index(n)
                q = Q[i * nc:(i + 1) * nc]
                rows += [(B[k] @ q).T for k in range(3)]
            else:
                rows += [ca.repmat(P[SIN_PARAMS.index(n)], 1, len(t)),
                         ca.MX(1, len(t)), ca.MX(1, len(t))]
        return ca.vertcat(*rows)

    def envelope_limits(self, E, f):
        """The sinusoid's limits as expressions of its envelope E (6 × n, symbolic or numeric)
        and frequency f [Hz]: {'stall_max', 'stall_min', 'rate', 'accel'}, each a list of rows
        (the largest value of each limited quantity is the largest of its rows).  Exact for (6);
        for varying parameters an upper bound from every sign combination of their derivatives."""
        w = 2 * math.pi * f
        d1 = [E[1, :]] if "offset" in self.varying else []
        d2 = [E[2, :]] if "offset" in self.varying else []
        if "amplitude" in self.varying:
            d1 = d1 + [E[4, :]]
            d2 = d2 + [E[5, :], 2 * w * E[4, :]]

        def combos(terms, base):
            out = [base]
            for term in terms:
                out = [o + sgn * term for o in out for sgn in (1, -1)]
            return out
        return {"stall_max": [E[0, :] + E[3, :]], "stall_min": [E[0, :] - E[3, :]],
                "amplitude": [E[3, :]],
                "rate": combos(d1, E[3, :] * w), "accel": combos(d2, E[3, :] * w ** 2)}

    # ----------------------------------------------------------------- the interval function
    def _tail_at(self, t, z, p, env):
        """(θ, θ̇, θ̈) at time t, from the free chain z or the sinusoid's frequency and phase
        p[2:4] and envelope ``env`` (θ0, θ0', θ0'', A, A', A'')."""
        if self.ocp.free_tail:
            return z[0], z[1], z[2]
        return modulated_expr(t, env, p[2], p[3])

    def _interval_function(self) -> ca.Function:
        ocp, d, h = self.ocp, self.d, self.h
        cl = self.grid.colloc
        m = ocp.model
        s = ocp.scales
        xs = ca.SX.sym("xs", NX, d + 1)
        nz = NZ if ocp.free_tail else 0
        zs = ca.SX.sym("zs", nz, d + 1)
        jerk = ca.SX.sym("jerk", 1 if ocp.free_tail else 0)
        p = ca.SX.sym("p", 4)
        t0 = ca.SX.sym("t0")
        ref = ca.SX.sym("ref", 3, d)     # desired X, Y [m] and weight (0 in the lead-in)
        env = ca.SX.sym("env", 0 if nz else 6, d)   # sinusoid envelope at the points (SI)
        Xs = ca.diag(ca.DM(s["x"])) @ xs
        Zs = ca.diag(ca.DM(s["z"])) @ zs if nz else zs
        J = jerk * s["jerk"] if ocp.free_tail else jerk
        P = p * ca.DM(s["p"])
        g, cost = [], 0
        for j in range(1, d + 1):
            tj = t0 + cl.tau[j] * h
            xp = sum(cl.C[r, j] * Xs[:, r] for r in range(d + 1)) / h
            x = Xs[:, j]
            th, thd, thdd = self._tail_at(tj, Zs[:, j] if nz else None, P,
                                          None if nz else env[:, j - 1])
            psi, vx, vy, w = x[2], x[3], x[4], x[5]
            vel = ca.vertcat(vx, vy, w)
            acc = xp[3:6]
            g1g2g3 = m.g(vel, acc)
            kin = ca.vertcat(xp[0] - (ca.cos(psi) * vx - ca.sin(psi) * vy),       # (16)
                             xp[1] - (ca.sin(psi) * vx + ca.cos(psi) * vy),
                             xp[2] - w)
            dyn = ca.vertcat(g1g2g3[0] - thdd * ca.sin(th),                        # (17)
                             g1g2g3[1] - thdd * ca.cos(th),                        # (18)
                             m.residual_26(vel, acc, thdd))                        # (26)
            g.append(kin / ca.DM(s["x"][[3, 3, 5]]))
            g.append(dyn / s["acc"])
            if nz:
                zp = sum(cl.C[r, j] * Zs[:, r] for r in range(d + 1)) / h
                g.append((zp - ca.vertcat(Zs[1, j], Zs[2, j], J)) / ca.DM(s["z"][[1, 2, 2]]))
            dev2 = (x[0] - ref[0, j - 1]) ** 2 + (x[1] - ref[1, j - 1]) ** 2
            cost = cost + ref[2, j - 1] * cl.B[j] * h * dev2 / (ocp.tolerance ** 2 * ocp.horizon)
        x_end = sum(cl.D[r] * xs[:, r] for r in range(d + 1))
        z_end = sum(cl.D[r] * zs[:, r] for r in range(d + 1)) if nz else zs[:, 0]
        reg = (REG_WEIGHT * h * jerk[0] ** 2 / ocp.horizon) if ocp.free_tail else ca.SX(0)
        return ca.Function("interval", [xs, zs, jerk, p, t0, ref, env],
                           [ca.vertcat(*g), x_end, z_end, cost, reg],
                           ["xs", "zs", "jerk", "p", "t0", "ref", "env"],
                           ["g", "x_end", "z_end", "cost", "reg"])

    # ----------------------------------------------------------------- the NLP
    def _build(self):
        self._layout()
        ocp, N, d = self.ocp, self.N, self.d
        w = ca.MX.sym("w", self.nw)
        XS = ca.reshape(w[self.slices["x"]], NX, self.npts)
        nz = NZ if ocp.free_tail else 0
        ZS = ca.reshape(w[self.slices["z"]], nz, self.npts) if nz else ca.MX(0, self.npts)
        JK = ca.reshape(w[self.slices["jerk"]], 1, N) if nz else ca.MX(0, N)
        p = w[self.slices["p"]]
        P = p * ca.DM(ocp.scales["p"])
        Q = w[self.slices["q"]] * ocp.scales["z"][0]
        F = self._interval_function().map(N, "serial")
        scored = self.t_colloc >= 0
        ref = self.ocp.path(np.where(scored, self.t_colloc, 0.0))
        self.ref = np.vstack([ref.X, ref.Y, scored.astype(float)])
        cols = XS[:, : N * (d + 1)]
        zcols = ZS[:, : N * (d + 1)] if nz else ca.MX(0, N * (d + 1))
        env = ca.MX(0, N * d) if nz else self._envelope(P, Q, self.t_colloc)
        out = F(cols, zcols, JK, ca.repmat(p, 1, N), ca.DM(self.t_nodes[:-1]).T, ca.DM(self.ref),
                env)
        g_col, x_end, z_end, cost, reg = out
        nodes = [(k + 1) * (d + 1) for k in range(N)]
        g = [ca.vec(g_col), ca.vec(x_end - XS[:, nodes])]
        if nz:
            g.append(ca.vec(z_end - ZS[:, nodes]))
        self.n_eq = sum(gi.shape[0] for gi in g)
        lbg, ubg = [np.zeros(self.n_eq)], [np.zeros(self.n_eq)]
        # sinusoid limits on its envelope: once for constant parameters, else at every point
        if not nz:
            tb = self.t_points if self.varying else np.zeros(1)
            lim = self.envelope_limits(self._envelope(P, Q, tb), P[2])
            bounds = {"stall_max": (-np.inf, ocp.stall[1]), "stall_min": (ocp.stall[0], np.inf),
                      "rate": (-np.inf, ocp.max_rate), "accel": (-np.inf, ocp.max_accel)}
            if "amplitude" in self.varying:
                bounds["amplitude"] = (0.0, np.inf)
            for key, (lo, hi) in bounds.items():
                if hi is None:
                    continue
                for row in lim[key]:
                    g.append(row.T)
                    lbg.append(np.full(len(tb), lo))
                    ubg.append(np.full(len(tb), hi))
        self.cost_dev = ca.sum2(cost)
        self.cost_reg = ca.sum2(reg)
        self.nlp = {"x": w, "f": self.cost_dev + self.cost_reg, "g": ca.vertcat(*g)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.f_parts = ca.Function("parts", [w], [self.cost_dev, self.cost_reg])
        self.g_fun = ca.Function("g", [w], [self.nlp["g"]])
        self._bounds()

    def _bounds(self):
        ocp = self.ocp
        s = ocp.scales
        lbx = np.full((NX, self.npts), -np.inf)
        ubx = np.full((NX, self.npts), np.inf)
        env = ocp.swim_envelope
        ubx[3:6, :] = BOX_FACTOR * env[:, None]
        lbx[3:6, :] = -BOX_FACTOR * env[:, None]
        init = ocp.initial
        if isinstance(init, str) and init == "free":
            ubx[3:6, 0], lbx[3:6, 0] = env, -env
        if ocp.forward_only:
            lbx[3, :] = 0.0
        if isinstance(init, str) and init == "rest":
            lbx[:, 0] = ubx[:, 0] = 0.0
        elif not isinstance(init, str):
            lbx[:, 0] = ubx[:, 0] = np.asarray(init, float)
        lb = [lbx / s["x"][:, None]]
        ub = [ubx / s["x"][:, None]]
        if ocp.free_tail:
            lbz = np.empty((NZ, self.npts))
            ubz = np.empty((NZ, self.npts))
            lbz[0], ubz[0] = ocp.stall
            r = np.inf if ocp.max_rate is None else ocp.max_rate
            a = np.inf if ocp.max_accel is None else ocp.max_accel
            lbz[1], ubz[1] = -r, r
            lbz[2], ubz[2] = -a, a
            lb.append(lbz / s["z"][:, None])
            ub.append(ubz / s["z"][:, None])
            lb.append(np.full(self.N, -np.inf))
            ub.append(np.full(self.N, np.inf))
        plo, phi = self.sinusoid_bounds()
        lb.append(plo / s["p"])
        ub.append(phi / s["p"])
        for n in self.varying:
            r = self.parameter_ranges[n]
            lb.append(np.full(self.n_coef, r[0] / s["z"][0]))
            ub.append(np.full(self.n_coef, r[1] / s["z"][0]))
        self.lbx = np.concatenate([np.ravel(a, order="F") for a in lb])
        self.ubx = np.concatenate([np.ravel(a, order="F") for a in ub])

    @property
    def parameter_ranges(self) -> dict:
        """Physical ranges of the sinusoid parameters (SI)."""
        st = self.ocp.stall
        return {"offset": st, "amplitude": (0.0, 0.5 * (st[1] - st[0])),
                "frequency": FREQ_BOUNDS_HZ, "phase": (-2 * math.pi, 2 * math.pi)}

    def sinusoid_bounds(self):
        """Bounds of [θ0, A, f, φ]: equal for fixed values; physical ranges for free ones; 0 for
        varying ones (their knots hold them)."""
        ocp = self.ocp
        lo = np.zeros(4)
        hi = np.zeros(4)
        if ocp.free_tail:
            return lo, hi
        for i, name in enumerate(SIN_PARAMS):
            v = getattr(ocp.law, name)
            if name in self.varying:
                continue
            lo[i], hi[i] = self.parameter_ranges[name] if v == FREE else (v, v)
        return lo, hi

    # ----------------------------------------------------------------- reading a solution
    def sample(self, w, t) -> dict:
        """The collocation polynomials evaluated at times ``t`` [s] (SI), with (26)'s residual
        between the nodes."""
        XS, ZS, jerk, p = self.split(w)
        t = np.clip(np.asarray(t, float), self.t0, self.ocp.horizon)
        cl, d = self.grid.colloc, self.d
        k = np.clip(((t - self.t0) / self.h).astype(int), 0, self.N - 1)
        tau = (t - self.t0) / self.h - k
        L = cl.basis(tau)
        dL = cl.basis(tau, 1) / self.h
        idx = k[:, None] * (d + 1) + np.arange(d + 1)[None, :]
        x = np.einsum("nr,inr->ni", L, XS[:, idx])
        xdot = np.einsum("nr,inr->ni", dL, XS[:, idx])
        law = self.tail_law(w)
        th, thd, thdd = law.theta(t), law.theta_dot(t), law.theta_ddot(t)
        m = self.ocp.model
        vel = x[:, 3:6].T
        r26 = np.array(m.residual_26.map(len(t))(vel, xdot[:, 3:6].T, thdd)).ravel()
        return {"t": t, "x": x, "theta": th, "theta_dot": thd, "theta_ddot": thdd,
                "residual_26": r26}

    def tail_law(self, w):
        """The optimal tail as a TailLaw: the C² piecewise cubic of the free chain, (6), or (6)
        with a varying offset/amplitude."""
        XS, ZS, jerk, p = self.split(w)
        if self.ocp.free_tail:
            nodes = np.arange(self.N + 1) * (self.d + 1)
            return PiecewiseCubic.from_derivatives(self.t_nodes, ZS[0, nodes], ZS[1, nodes],
                                                   ZS[2, nodes], source="collocation")
        if not self.varying:
            return Sinusoid(*p)
        q = self.spline_coefs(w)
        full = {n: q.get(n, np.full(self.n_coef, p[i])) for i, n in enumerate(SIN_PARAMS[:2])}
        return ModulatedSinusoid(self.knots, full["offset"], full["amplitude"], p[2], p[3])

    def initial_state(self, w) -> np.ndarray:
        """The body state at t = 0 (after the lead-in, if any)."""
        return self.sample(w, np.array([0.0]))["x"][0]


# ============================================================================ how to solve
#: Ipopt defaults.  ``relax_bounds`` for the fixed initial state: with Ipopt's default
#: (fixed variables made parameters) MUMPS failed to factorise the KKT system of every problem
#: with a given initial state ("INFO(1) = -9", then emergency mode); relaxing the bounds by
#: Ipopt's bound_relax_factor (1e-8) changes the initial state by ~1e-8 of its scale.
DEFAULT_IPOPT = {"tol": 1e-8, "constr_viol_tol": 1e-8, "max_iter": 1000,
                 "mu_strategy": "adaptive", "print_level": 0,
                 "fixed_variable_treatment": "relax_bounds"}

IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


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


def build_solver(tr: Transcription, options: dict | None = None, *, verbose=False,
                 casadi_options: dict | None = None) -> ca.Function:
    """The Ipopt solver of the transcription's NLP, its MX graph expanded to SX (one flat
    expression graph: evaluations several times faster than MX function calls).
    ``options``: Ipopt's (over :data:`DEFAULT_IPOPT`); ``casadi_options``: nlpsol's (e.g. jit)."""
    opts = dict(DEFAULT_IPOPT)
    opts.update(options or {})
    if verbose:
        opts["print_level"] = max(opts.get("print_level", 0), 5)
    return ca.nlpsol("fishocp", "ipopt", tr.nlp, {"ipopt": {**opts, "sb": "yes"},
                                                  "print_time": False, "error_on_fail": False,
                                                  "expand": True, **(casadi_options or {})})


def solve_nlp(tr: Transcription, w0, options: dict | None = None, *, verbose=False,
              lam_x0=None, lam_g0=None, solver: ca.Function | None = None) -> NlpSolution:
    """Solve the transcription's NLP with Ipopt from ``w0`` (scaled); ``solver`` from
    :func:`build_solver` (built here if not given)."""
    if solver is None:
        try:
            solver = build_solver(tr, options, verbose=verbose)
        except RuntimeError as exc:     # CasADi reports a failed allocation as bad_alloc
            if "bad_alloc" in str(exc):
                raise MemoryError("building the NLP's derivatives ran out of memory") from exc
            raise
    args = {"x0": w0, "lbx": tr.lbx, "ubx": tr.ubx, "lbg": tr.lbg, "ubg": tr.ubg}
    if lam_x0 is not None:
        args.update(lam_x0=lam_x0, lam_g0=lam_g0)
    t0 = time.perf_counter()
    try:
        res = solver(**args)
    except RuntimeError as exc:   # evaluation errors that escape Ipopt
        if "bad_alloc" in str(exc):
            raise MemoryError("Ipopt ran out of memory") from exc
        return NlpSolution(False, "Evaluation_Error", str(exc).splitlines()[-1], np.asarray(w0),
                           0, time.perf_counter() - t0, math.nan, math.nan, math.nan)
    elapsed = time.perf_counter() - t0
    st = solver.stats()
    w = np.array(res["x"]).ravel()
    status = st.get("return_status", "unknown")
    g = np.array(tr.g_fun(w)).ravel()
    viol = float(np.max(np.concatenate([np.maximum(tr.lbg - g, 0), np.maximum(g - tr.ubg, 0),
                                        [0.0]])))
    dev, reg = (float(v) for v in tr.f_parts(w))
    ok = bool(st.get("success", False)) and status in IPOPT_SUCCESS and np.all(np.isfinite(w))
    it = int(st.get("iter_count", 0))
    return NlpSolution(ok, status, f"Ipopt: {status} after {it} iterations", w, it, elapsed, dev,
                       reg, viol, {"lam_x": np.array(res["lam_x"]).ravel(),
                                   "lam_g": np.array(res["lam_g"]).ravel()})
