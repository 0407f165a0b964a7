"""The direct-collocation NLP: the inverse problem of section III.B made rigorous.

Three things are kept apart, as in rockit:

* :class:`OcpProblem` — what to achieve: the fish, horizon, desired path, tolerance, initial
  state, tail limits and the tail parametrisation.
* :class:`Transcription` — how to discretise: orthogonal collocation (degree, scheme, number of
  intervals) of the body states and of the tail profile, built once as a CasADi NLP.
* :func:`solve_nlp` — how to solve: Ipopt with options.

Decision variables (columns are the interval starts and collocation points, in order):

* body states [X, Y, ψ, v_cx, v_cy, ω_z] (fishocp.model.fish's table);
* for the ``free`` tail law, the coefficients of a clamped cubic B-spline θ(t) whose
  breakpoints are ``knot_spacing`` s apart *independently of the state grid*
  (:func:`knot_times`), so that refining the state grid only buys accuracy and converges to
  one tail; θ(t) is C² (θ̈ continuous, the jerk piecewise constant), exactly what the servo is
  given and what the re-simulation integrates.  For the ``sinusoid`` law (6), its parameters
  [θ0, A, f, φ], each fixed or free; with the offset and/or amplitude ``varying``, the
  coefficients of cubic B-splines θ0(t), A(t) with breakpoints every ``knot_spacing`` s
  (:class:`~fishocp.model.tail.ModulatedSinusoid`).  A spline is linear in its coefficients and
  each coefficient acts on four intervals only, so θ(t), θ0(t) and their derivatives at the
  collocation points are sparse constant matrices times the coefficients (with a global basis,
  an interpolating spline through knot values, every point depends on every knot; that first
  version ran 13 CPU-minutes at 3.7 GB on a 90 s figure-eight without finishing);
* with ``minimax``, the epigraph variable e >= (deviation / tolerance)² at every scored
  collocation point.

Equality constraints at every collocation point, with v̇_cx, v̇_cy, ω̇_z the derivatives of
the collocation polynomials and θ, θ̈ those of the tail the servo executes:

* kinematics (16) and ψ̇ = ω_z;
* (17) g1 = θ̈ sin θ and (18) g2 = θ̈ cos θ;
* the compatibility constraint (26) in the smooth form of (25): (g3 − c5 g2)/c6 = θ̈
  (``FishModel.residual_26``; no ± square root, no sign choice).

Together these are (13)-(15) rearranged: a trajectory of the direct model satisfies them
exactly.  Inequalities: the stall bounds on θ, the servo speed |θ̇|, optionally |θ̈|, and
forward swimming v_cx >= 0.  **The tail limits hold at every instant, not only at the
collocation points**: for the constant sinusoid they are exact (θ0 ± A, A·2πf, A(2πf)²); for
the free law and a varying offset or amplitude every limited quantity is a piecewise cubic
polynomial of time, and the Bernstein coefficients of each piece (at most
:data:`BERNSTEIN_PIECE_S` long, :func:`~fishocp.model.tail.bernstein_points`) are bounded — a
sufficient condition (a cubic lies within the hull of its Bernstein coefficients) that is
tight to O(piece²).  For a varying offset or amplitude the limited quantities are the
envelope bounds |θ̇| <= |θ0'| + |A'| + A·2πf (each sign combination a smooth inequality;
likewise |θ̈|).  The limits are tightened by :data:`LIMIT_BACKOFF` so that Ipopt's
constraint tolerance and the servo's interpolation of its frames stay inside the true limits,
which the certificate (:mod:`fishocp.search.certificate`) checks exactly.

With ``initial_state: free`` the fish "is already swimming": the grid starts ``lead_in``
seconds before t = 0 from a free state inside the fish's swimming envelope (see BOX_FACTOR),
and the deviation is scored from t = 0 on only, so the state at t = 0 is one the fish reaches
by swimming (not an arbitrary, possibly sideways, state chosen to fit the first instants).

Objective: the mean squared distance from the desired path over the horizon, in units of
``tolerance_m``², plus, for the free law, 1e-6 × the mean squared jerk in units of
(2πf)³ × (half the stall range): the regularisation is negligible wherever the deviation is
above ~1e-3 tolerance.  With ``minimax`` the objective is e (the largest squared deviation at
the collocation points, in tolerance² units) plus :data:`MINIMAX_MS_WEIGHT` × the mean
square, so that the verdict (a largest deviation) and the optimum agree, and among paths of
the same largest deviation the closest on average is chosen.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fishocp.model.fish import NX, FishModel
from fishocp.model.parts import TIME_EPS_S
from fishocp.model.paths import PathSample
from fishocp.model.tail import (Joined, PiecewiseCubic, bernstein_points,
                   bspline_derivative_matrix, bspline_design, bspline_fit, fade_in)
from fishocp.transcribe.grids import Grid, progress_knots, runup_knots, variable_sizes
from fishocp.transcribe.ocpproblem import BOX_FACTOR, MINIMAX_MS_WEIGHT, OcpProblem, TAIL_OUT_WEIGHT, WALL_BACKOFF_M
from fishocp.transcribe.tailparam import (BERNSTEIN_PIECE_S, REG_WEIGHT, SIN_PARAMS,  # noqa: F401
                        VARYING_ROWS, _to_dm, parametrisation, spline_limit_rows, spline_rows)


class Transcription:
    """The NLP of an :class:`OcpProblem` on a :class:`Grid`, built once.

    Variables are held in scaled form (value / scale) so that every entry is O(1).
    """

    def __init__(self, ocp: OcpProblem, grid: Grid):
        self.ocp, self.grid = ocp, grid
        N, d = grid.intervals, grid.degree
        self.N, self.d = N, d
        self.t0 = -ocp.lead_in
        self.h = (ocp.grid_end - self.t0) / N      # the horizon and its tail-out
        self.npts = N * (d + 1) + 1
        cl = grid.colloc
        tau = cl.tau
        self.t_nodes = self.t0 + np.arange(N + 1) * self.h
        self.t_points = np.concatenate([self.t0 + (k + tau) * self.h for k in range(N)] +
                                       [[ocp.grid_end]])
        self.t_colloc = np.concatenate([self.t0 + (k + tau[1:]) * self.h for k in range(N)])
        # the points of the plan itself (not its tail-out): where the walls and obstacles
        # hold, as the certificate checks them; past the horizon nothing is asked of the fish
        self.in_plan = np.flatnonzero(self.t_points <= ocp.horizon + TIME_EPS_S)
        self.varying = ocp.varying
        self.param = parametrisation(ocp)      # how the NLP holds the tail law
        self.knots = self.param.knots(ocp)
        self.runup_knots = runup_knots(ocp)
        self.progress_knots = progress_knots(ocp)
        self._build()

    # ----------------------------------------------------------------- layout
    def _layout(self):
        off, self.slices = 0, {}
        for k, n in variable_sizes(self.ocp, self.grid).items():
            self.slices[k] = slice(off, off + n)
            off += n
        self.nw = off

    def split(self, w):
        """Scaled vector -> (XS 6×npts, p 4) in SI units (states; [θ0, A, f, φ])."""
        s = self.ocp.scales
        w = np.asarray(w, float).ravel()
        XS = w[self.slices["x"]].reshape(NX, self.npts, order="F") * s["x"][:, None]
        p = w[self.slices["p"]] * s["p"]
        init = self.ocp.initial
        if not isinstance(init, str) or init == "rest":   # fixed: exactly (Ipopt relaxes
            XS[:, 0] = 0.0 if isinstance(init, str) else np.asarray(init, float)   # by ~1e-8)
        return XS, p

    @property
    def n_coef(self) -> int:
        """Coefficients per B-spline (0 without one)."""
        return len(self.knots) + 2 if len(self.knots) else 0

    def spline_coefs(self, w) -> dict:
        """B-spline coefficients [rad] by name ('theta', 'offset', 'amplitude')."""
        q = np.asarray(w, float).ravel()[self.slices["q"]] * self.ocp.scales["z"][0]
        out = {n: q[i * self.n_coef:(i + 1) * self.n_coef].copy()
               for i, n in enumerate(self.param.spline_names)}
        return self.param.hold(self, out)

    def runup_coefs(self, w) -> np.ndarray:
        """The run-up tail B-spline's coefficients [rad] (empty without one)."""
        r = np.asarray(w, float).ravel()[self.slices["r"]] * self.ocp.scales["z"][0]
        r[:3] = 0.0                      # held at 0 (the tail at rest): exactly
        return r

    def progress_coefs(self, w) -> np.ndarray:
        """The progress B-spline's coefficients [m] (empty for a fixed timing)."""
        return np.asarray(w, float).ravel()[self.slices["s"]] * self.ocp.scales["s"]

    def progress(self, w, t, nu: int = 0) -> np.ndarray:
        """Progress s(t) [m] along a free timing's curve (``nu`` = 1: its speed [m/s]), at
        times ``t`` [s]; before the scored part it is 0, after the horizon (the tail-out) it
        goes on at the horizon's speed."""
        t = np.atleast_1d(np.asarray(t, float))
        H, c = self.ocp.horizon, self.progress_coefs(w)
        tc = np.clip(t, self.ocp.score_from, H)
        v = bspline_design(self.progress_knots, tc, nu) @ c
        speed_end = bspline_design(self.progress_knots, [H], 1) @ c
        v = v + (np.maximum(t - H, 0.0) * speed_end[0] if nu == 0 else 0.0)
        return np.where(t < self.ocp.score_from, 0.0, v)

    def desired(self, w, t):
        """The desired point at times ``t`` [s] as a :class:`~fishocp.model.paths.PathSample`
        whose X, Y are NaN where nothing is scored: the run-up, and for a free timing the
        time after the fish has reached the curve's end (there, ``w`` decides the progress)."""
        t = np.atleast_1d(np.asarray(t, float))
        early = t < self.ocp.score_from - TIME_EPS_S
        if not self.ocp.free_timing:
            ps = self.ocp.path(t)
            X, Y = ps.X.copy(), ps.Y.copy()
        else:
            sv = self.progress(w, t)
            X, Y = self.ocp.geometry.point(sv)
            early = early | (sv > self.ocp.geometry.length * (1 + 1e-9) + 1e-12)
        X[early], Y[early] = np.nan, np.nan
        z = np.zeros_like(t)
        return PathSample(t, X, Y, z, z, z, z)

    def join(self, XS, p, coefs: dict | None = None) -> np.ndarray:
        """SI arrays -> scaled vector (inverse of :meth:`split` and :meth:`spline_coefs`).
        ``p`` = [θ0, A, f, φ]; a varying parameter's coefficients default to its value in
        ``p`` (a constant); the epigraph variable (minimax only) is set to the largest squared
        deviation of the result, so that the start is feasible for its constraints."""
        s = self.ocp.scales
        w = np.zeros(self.nw)
        w[self.slices["x"]] = (np.asarray(XS) / s["x"][:, None]).ravel(order="F")
        p, q = self.param.join(self, p, coefs)
        w[self.slices["p"]] = p / s["p"]
        if q:
            w[self.slices["q"]] = np.concatenate(q) / s["z"][0]
        if self.ocp.runup_spline:
            r = (coefs or {}).get("runup")
            if r is None:
                r = self.fit_runup(self._law(p, dict(zip(self.param.spline_names, q))))
            w[self.slices["r"]] = np.asarray(r, float) / s["z"][0]
        if self.ocp.free_timing:
            sc = (coefs or {}).get("progress")
            if sc is None:
                sc = self.progress_guess()
            w[self.slices["s"]] = np.asarray(sc, float) / s["s"]
        if self.ocp.minimax:
            w[self.slices["e"]] = float(np.max(np.array(self.dev2_fun(w))))
        return w

    def fit_theta(self, law, fade: bool = True) -> np.ndarray:
        """Coefficients [rad] of the free tail's B-spline closest to the tail law ``law``
        (:meth:`fishocp.transcribe.tailparam.FreeSpline.coefs_of`)."""
        return self.param.coefs_of(self, law, fade)["theta"]

    def fit_runup(self, law) -> np.ndarray:
        """Coefficients [rad] of the run-up's tail B-spline: ``law`` faded in from rest over
        the run-up (the first three coefficients 0), the last three matching the law's value,
        slope and curvature at the run-up's end, so that they join C²."""
        k = self.runup_knots
        t = bernstein_points(k, BERNSTEIN_PIECE_S)[0]
        c = bspline_fit(k, t, law.theta(t) * fade_in(t, self.ocp.runup))
        c[:3] = 0.0
        T = self.ocp.runup
        end = np.array([law.theta(T), law.theta_dot(T), law.theta_ddot(T)], float).ravel()
        B = np.vstack([bspline_design(k, [T], nu).toarray() for nu in range(3)])
        # the last three coefficients solve B[:, -3:] c[-3:] = end - B[:, :-3] c[:-3]
        c[-3:] = np.linalg.solve(B[:, -3:], end - B[:, :-3] @ c[:-3])
        return c

    def progress_guess(self) -> np.ndarray:
        """Coefficients [m] of the progress s(t) of the guess: a constant speed (the fish's
        full-stroke top speed times 0.6, at least what reaches the end by the horizon, within
        path.speed_range)."""
        ocp = self.ocp
        v = ocp.nominal_speed
        k = self.progress_knots
        t = bernstein_points(k, BERNSTEIN_PIECE_S)[0]
        c = bspline_fit(k, t, v * (t - ocp.score_from))
        c[0] = 0.0
        return np.maximum.accumulate(c)

    def _law(self, p, coefs: dict):
        """The main tail law of sinusoid parameters ``p`` and B-spline coefficients [rad]."""
        return self.param.law(self, p, coefs)

    # ----------------------------------------------------------------- the tail's splines
    def spline_basis(self, t) -> list:
        """Value, first and second derivative at ``t`` of the B-spline as sparse linear maps
        (len(t) × n_coef) of its coefficients."""
        return [_to_dm(bspline_design(self.knots, np.asarray(t, float), nu)) for nu in range(3)]

    def _free_tail(self, Q, t, knots=None):
        """(θ, θ̇, θ̈) of the free tail (or of the B-spline on ``knots``) at times ``t`` as a
        3 × len(t) expression of its B-spline coefficients Q [rad]."""
        return spline_rows(Q, t, self.knots if knots is None else knots)

    def _law_rows(self, P, Q, t):
        """(θ, θ̇, θ̈) of the main tail law at times ``t`` (3 × len(t) expressions)."""
        return self.param.rows(self, P, Q, t)

    def tail_rows(self, P, Q, R, t):
        """(θ, θ̇, θ̈) of the tail the servo executes at the increasing times ``t``: the
        run-up's B-spline before the run-up's end (a sinusoid law after a run-up), the law
        after."""
        t = np.asarray(t, float)
        if not self.ocp.runup_spline:
            return self._law_rows(P, Q, t)
        early = t < self.ocp.runup
        parts = []
        if early.any():
            parts.append(self._free_tail(R, t[early], self.runup_knots))
        if (~early).any():
            parts.append(self._law_rows(P, Q, t[~early]))
        return ca.horzcat(*parts)

    def limit_rows(self, P, Q, t, knots=None):
        """The limited quantities at times ``t`` (expressions, one row each) with their bounds,
        tightened by :data:`LIMIT_BACKOFF`: a list of (row, lower, upper, name), ``name`` the
        problem key of the limit.  With ``knots``: those of the B-spline of coefficients
        ``Q`` on them (the run-up's tail); else the law's (its parametrisation's rows)."""
        bounds = self.ocp.limit_bounds()
        if knots is not None:
            return spline_limit_rows(spline_rows(Q, t, knots), bounds)
        return self.param.limit_rows(self, P, Q, t, bounds)

    def active_limits(self, w, rel: float, t_from: float = -math.inf,
                      t_to: float = math.inf) -> list[str]:
        """Names of the tail limits whose constraints (at some instant from ``t_from`` to
        ``t_to`` [s]) are within ``rel`` of the NLP's bound, relative to the limit's scale
        (the half stall range, the rate or acceleration limit)."""
        g = np.array(self.g_fun(w)).ravel()
        out = []
        for name, sl, scale, times in self.limit_blocks:
            gi, lo, hi = g[sl], self.lbg[sl], self.ubg[sl]
            when = np.ones(len(gi), bool) if times is None else \
                (times >= t_from - 1e-9) & (times <= t_to + 1e-9)
            at_lo = when & np.isfinite(lo) & (gi <= lo + rel * scale)
            at_hi = when & np.isfinite(hi) & (gi >= hi - rel * scale)
            if name == "tail.stall_deg":           # one row, both bounds
                out += ["tail.stall_deg (max)"] * bool(at_hi.any())
                out += ["tail.stall_deg (min)"] * bool(at_lo.any())
            elif at_lo.any() or at_hi.any():
                out.append(name)
        return list(dict.fromkeys(out))

    # ----------------------------------------------------------------- the interval function
    def _interval_function(self) -> ca.Function:
        ocp, d, h = self.ocp, self.d, self.h
        cl = self.grid.colloc
        m = ocp.model
        s = ocp.scales
        xs = ca.SX.sym("xs", NX, d + 1)
        ref = ca.SX.sym("ref", 3, d)     # desired X, Y [m] and weight (0 where unscored)
        tail = ca.SX.sym("tail", 2, d)   # θ [rad], θ̈ [rad/s²] the servo executes
        Xs = ca.diag(ca.DM(s["x"])) @ xs
        g, cost, wsum, dev2 = [], 0, 0, []
        for j in range(1, d + 1):
            xp = sum(cl.C[r, j] * Xs[:, r] for r in range(d + 1)) / h
            x = Xs[:, j]
            th, thdd = tail[0, j - 1], tail[1, j - 1]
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
            e2 = ((x[0] - ref[0, j - 1]) ** 2 + (x[1] - ref[1, j - 1]) ** 2) / ocp.tolerance ** 2
            dev2.append(ref[2, j - 1] * e2)
            cost = cost + ref[2, j - 1] * cl.B[j] * h * e2
            wsum = wsum + ref[2, j - 1] * cl.B[j] * h
        x_end = sum(cl.D[r] * xs[:, r] for r in range(d + 1))
        return ca.Function("interval", [xs, ref, tail],
                           [ca.vertcat(*g), x_end, cost, wsum, ca.horzcat(*dev2)],
                           ["xs", "ref", "tail"], ["g", "x_end", "cost", "wsum", "dev2"])

    def reference(self, S):
        """The desired X, Y [m] and the weight of each collocation point (3 × points; 1 where
        scored): the path at the points' times (fixed timing), or the curve at the progress S
        (free timing; past the curve's end its continuation, :class:`~fishocp.model.paths.Geometry`,
        which the fish that finishes early follows — the certificate scores only the curve)."""
        ocp = self.ocp
        scored = self.t_colloc >= ocp.score_from - TIME_EPS_S
        if not ocp.free_timing:
            ref = ocp.path(np.where(scored, self.t_colloc, ocp.score_from))
            return ca.DM(np.vstack([ref.X, ref.Y, self.score_weights(scored)]))
        H = ocp.horizon                  # the tail-out goes on at the horizon's speed
        Bs = _to_dm(bspline_design(self.progress_knots,
                                   np.clip(self.t_colloc, ocp.score_from, H)))
        Bv = _to_dm(bspline_design(self.progress_knots, [H], 1))
        past = ca.DM(np.maximum(self.t_colloc - H, 0.0)).T
        sv = (Bs @ S).T + past * (Bv @ S)
        xy = ocp.geometry.function().map(len(self.t_colloc))(sv)
        return ca.vertcat(xy, ca.DM(self.score_weights(scored)).T)

    def score_weights(self, scored) -> np.ndarray:
        """The objective's weight of each collocation point: 1 where scored up to the
        horizon, :data:`TAIL_OUT_WEIGHT` in the tail-out (the path there is a continuation the
        fish need not follow closely: it only keeps the last stroke from a swing whose
        consequence comes after the horizon), 0 before the scored part and in the grid's pad."""
        past = self.t_colloc > self.ocp.horizon + TIME_EPS_S
        pad = self.t_colloc > self.ocp.horizon + self.ocp.tail_out + TIME_EPS_S
        return np.where(pad, 0.0, np.where(past, TAIL_OUT_WEIGHT, 1.0)) * scored

    # ----------------------------------------------------------------- the NLP
    def _build(self):
        self._layout()
        ocp, N, d = self.ocp, self.N, self.d
        w = ca.MX.sym("w", self.nw)
        XS = ca.reshape(w[self.slices["x"]], NX, self.npts)
        p = w[self.slices["p"]]
        P = p * ca.DM(ocp.scales["p"])
        Q = w[self.slices["q"]] * ocp.scales["z"][0]
        R = w[self.slices["r"]] * ocp.scales["z"][0]
        S = w[self.slices["s"]] * ocp.scales["s"]
        F = self._interval_function().map(N, "serial")
        scored = self.t_colloc >= ocp.score_from - TIME_EPS_S
        ref = self.reference(S)
        self.ref = ref if isinstance(ref, ca.DM) else None
        cols = XS[:, : N * (d + 1)]
        tail = self.tail_rows(P, Q, R, self.t_colloc)
        g_col, x_end, cost, wsum, dev2 = F(cols, ref, tail[[0, 2], :])
        nodes = [(k + 1) * (d + 1) for k in range(N)]
        g = [ca.vec(g_col), ca.vec(x_end - XS[:, nodes])]
        z = ocp.scales["z"]
        if ocp.runup_spline:           # the run-up's tail joins the law C² at its end
            T = np.array([ocp.runup])
            g.append((self._free_tail(R, T, self.runup_knots) - self._law_rows(P, Q, T))
                     / ca.DM(z))
        if ocp.end_rest:               # end: rest: the tail straight and still at the horizon
            g.append(self.tail_rows(P, Q, R, np.array([ocp.horizon])) / ca.DM(z))
        self.n_eq = sum(gi.shape[0] for gi in g)
        lbg, ubg = [np.zeros(self.n_eq)], [np.zeros(self.n_eq)]
        self.limit_blocks = []            # (limit name, slice of g, scale, times [s] or None)
        # each limit's own scale, for when it counts as active (solution.ACTIVE_FRACTION)
        scale = {"tail.stall_deg": 0.5 * (ocp.stall[1] - ocp.stall[0]),
                 "tail.max_rate_deg_s": ocp.max_rate or z[1],
                 "tail.max_accel_deg_s2": ocp.max_accel or z[2]}
        at = self.n_eq
        # tail limits at every instant: where the law's parametrisation states them (exact
        # once for a constant sinusoid, else on the Bernstein coefficients of every piece);
        # the run-up's spline on its own
        tb, H = self.param.limit_points(self)
        groups = [(self.limit_rows(P, Q, tb), tb, H)]
        if ocp.runup_spline:
            tr_, Hr = bernstein_points(self.runup_knots, BERNSTEIN_PIECE_S)
            groups.append((self.limit_rows(P, R, tr_, self.runup_knots), tr_, _to_dm(Hr)))
        for rows, tb_, H_ in groups:
            for row, lo, hi, name in rows:
                g.append(row.T if H_ is None else H_ @ row.T)
                lbg.append(np.full(len(tb_), lo))
                ubg.append(np.full(len(tb_), hi))
                self.limit_blocks.append((name, slice(at, at + len(tb_)),
                                          scale.get(name, z[0]), np.asarray(tb_, float)))
                at += len(tb_)
        self.constraint_blocks = []       # (constraint, slice of g)
        pts, n_in = self.in_plan, len(self.in_plan)
        for c in ocp.constraints:          # at every node and collocation point, backed off
            stated = c.rows([XS[i, pts] * ocp.scales["x"][i] for i in range(6)],
                            WALL_BACKOFF_M)
            if stated is None:             # a box bound of a state (a wall): in _bounds
                continue
            rows, lo, hi = stated
            g.append(rows.T)
            lbg.append(np.full(n_in, lo))
            ubg.append(np.full(n_in, hi))
            self.constraint_blocks.append((c, slice(at, at + n_in)))
            at += n_in
        if ocp.free_timing:            # progression speed within path.speed_range
            D = _to_dm(bspline_derivative_matrix(self.progress_knots))
            g.append(D @ S)
            lo_v, hi_v = ocp.speed_range
            lbg.append(np.full(D.shape[0], lo_v))
            ubg.append(np.full(D.shape[0], hi_v))
            self.limit_blocks.append(("path.speed_range", slice(at, at + D.shape[0]),
                                      max(hi_v, 1e-3), None))
            at += D.shape[0]
        span = max(ocp.horizon - ocp.score_from + TAIL_OUT_WEIGHT * ocp.tail_out,
                   TIME_EPS_S)                       # the scored duration, the tail-out weighted
        self.cost_dev = ca.sum2(cost) / span
        self.cost_reg = self.param.regularisation(self, Q, span)   # the free tail's jerk
        f = self.cost_dev + self.cost_reg
        if ocp.minimax:                 # e >= (deviation / tolerance)^2 at every scored point
            e = w[self.slices["e"]]             # over the horizon: the verdict's largest
            sel = np.flatnonzero(scored & (self.t_colloc <= ocp.horizon + TIME_EPS_S))
            g.append(ca.vec(dev2)[sel] - e)
            lbg.append(np.full(len(sel), -np.inf))
            ubg.append(np.zeros(len(sel)))
            f = e + MINIMAX_MS_WEIGHT * self.cost_dev + self.cost_reg
        self.nlp = {"x": w, "f": f, "g": ca.vertcat(*g)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.f_parts = ca.Function("parts", [w], [self.cost_dev, self.cost_reg])
        self.g_fun = ca.Function("g", [w], [self.nlp["g"]])
        self.dev2_fun = ca.Function("dev2", [w], [ca.vec(dev2)])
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
        pts = self.in_plan
        for c in ocp.constraints:      # the walls: box bounds at every node and collocation
            for i, lo, hi in c.state_bounds(WALL_BACKOFF_M):   # point, backed off for the
                lbx[i, pts] = np.maximum(lbx[i, pts], lo)      # re-simulation's certificate
                ubx[i, pts] = np.minimum(ubx[i, pts], hi)
        if isinstance(init, str) and init == "rest":
            lbx[:, 0] = ubx[:, 0] = 0.0
        elif not isinstance(init, str):
            lbx[:, 0] = ubx[:, 0] = np.asarray(init, float)
        lb = [lbx / s["x"][:, None]]
        ub = [ubx / s["x"][:, None]]
        plo, phi = self.sinusoid_bounds()
        lb.append(plo / s["p"])
        ub.append(phi / s["p"])
        for n in self.param.spline_names:
            r = self.parameter_ranges[n]
            lo_q, hi_q = self.param.coef_bounds(self, n, np.full(self.n_coef, r[0]),
                                                np.full(self.n_coef, r[1]))
            lb.append(lo_q / s["z"][0])
            ub.append(hi_q / s["z"][0])
        if ocp.runup_spline:
            r = self.parameter_ranges["theta"]
            n = len(self.runup_knots) + 2
            lo_r, hi_r = np.full(n, r[0]), np.full(n, r[1])
            lo_r[:3] = hi_r[:3] = 0.0                # the run-up starts with the tail at rest
            lb.append(lo_r / s["z"][0])
            ub.append(hi_r / s["z"][0])
        if ocp.free_timing:            # s(start) = 0; s(end) >= the curve's length
            L = ocp.geometry.length
            n = len(self.progress_knots) + 2
            top = L + ocp.speed_range[1] * (ocp.horizon - ocp.score_from)
            lo_s, hi_s = np.zeros(n), np.full(n, top)
            hi_s[0] = 0.0
            if ocp.reach_end:
                lo_s[-1] = L
            lb.append(lo_s / s["s"])
            ub.append(hi_s / s["s"])
        if ocp.minimax:
            lb.append([0.0])
            ub.append([np.inf])
        self.lbx = np.concatenate([np.ravel(a, order="F") for a in lb])
        self.ubx = np.concatenate([np.ravel(a, order="F") for a in ub])

    @property
    def parameter_ranges(self) -> dict:
        """Physical ranges of the sinusoid parameters (SI); for the free tail's B-spline
        coefficients twice the stall range about its middle (a coefficient may lie outside the
        stall bounds while the spline does not: the bounds on θ are the Bernstein limits)."""
        st = self.ocp.stall
        mid, half = 0.5 * (st[0] + st[1]), 0.5 * (st[1] - st[0])
        return {"offset": st, "amplitude": (0.0, half), "theta": (mid - 2 * half, mid + 2 * half),
                "frequency": self.ocp.frequency_bounds, "phase": (-2 * math.pi, 2 * math.pi)}

    def sinusoid_bounds(self):
        """Bounds of [θ0, A, f, φ]: equal for fixed values; physical ranges for free ones; 0 for
        varying ones (their splines hold them) and for the free tail."""
        return self.param.sinusoid_bounds(self)

    # ----------------------------------------------------------------- reading a solution
    def states(self, w) -> "CollocatedStates":
        """The body-state polynomials of the solution ``w`` (plain numbers: picklable)."""
        return CollocatedStates(self.t0, self.h, self.N, self.grid, self.split(w)[0])

    def sample(self, w, t) -> dict:
        """The collocation polynomials evaluated at times ``t`` [s] (SI), with (26)'s residual
        between the nodes; for a free timing the progress ``s`` [m] and its speed [m/s]."""
        out = sample_plan(self.states(w), self.tail_law(w), self.ocp.model, t)
        if self.ocp.free_timing:
            out["s"] = self.progress(w, out["t"])
            out["speed"] = self.progress(w, out["t"], 1)
        return out

    def tail_law(self, w):
        """The optimal tail as a TailLaw: the free law's C² B-spline, (6), or (6) with a
        varying offset/amplitude; after a run-up, the run-up's B-spline joined to it."""
        XS, p = self.split(w)
        law = self._law(p, self.spline_coefs(w))
        if self.ocp.runup_spline:
            first = PiecewiseCubic.from_bspline(self.runup_knots, self.runup_coefs(w), "run-up")
            return Joined(first, law, self.ocp.runup)
        return law

    def initial_state(self, w) -> np.ndarray:
        """The body state at t = 0, where the servo frames start (after the lead-in of a free
        initial state; the fish at rest at its pose before a run-up)."""
        return self.sample(w, np.array([0.0]))["x"][0]


@dataclass(frozen=True)
class CollocatedStates:
    """The body states of a solution as the transcription's piecewise polynomials: ``XS``
    (6 × points) on ``N`` intervals of length ``h`` from ``t0``."""

    t0: float
    h: float
    N: int
    grid: Grid
    XS: np.ndarray

    @property
    def t_end(self) -> float:
        return self.t0 + self.N * self.h

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray]:
        """States and their time derivatives at ``t`` [s] (clipped to the grid), (len(t), 6)."""
        t = np.clip(np.asarray(t, float), self.t0, self.t_end)
        cl, d = self.grid.colloc, self.grid.degree
        k = np.clip(((t - self.t0) / self.h).astype(int), 0, self.N - 1)
        tau = (t - self.t0) / self.h - k
        idx = k[:, None] * (d + 1) + np.arange(d + 1)[None, :]
        x = np.einsum("nr,inr->ni", cl.basis(tau), self.XS[:, idx])
        xdot = np.einsum("nr,inr->ni", cl.basis(tau, 1) / self.h, self.XS[:, idx])
        return x, xdot


def sample_plan(states: CollocatedStates, law, model: FishModel, t) -> dict:
    """A plan (state polynomials and tail law) at times ``t`` [s], with the residual of (26)
    of ``model`` (the NLP's, smoothed) between the nodes."""
    t = np.clip(np.asarray(t, float), states.t0, states.t_end)
    x, xdot = states(t)
    th, thd, thdd = law.theta(t), law.theta_dot(t), law.theta_ddot(t)
    r26 = np.array(model.residual_26.map(len(t))(x[:, 3:6].T, xdot[:, 3:6].T, thdd)).ravel()
    return {"t": t, "x": x, "theta": th, "theta_dot": thd, "theta_ddot": thdd,
            "residual_26": r26}
