"""The closed loop's controller (:class:`Controller`): an extended Kalman filter on the
camera that estimates the fish's state, three of its parameters and a disturbance, and a
receding-horizon re-plan that corrects the plan's tail within its limits."""
from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from fishocp.control.camera import Camera, Command, FrameBuffer
from fishocp.control.defaults import ADAPT, CORRECTION_WEIGHT, DISTURBANCE_NOISE, DISTURBANCE_PRIOR, GAIN_RANGE, HEADING_ARM_M, KNOT_S, LEAD_S, MIN_KNOT_S, ND, PARAMETER_NOISE, PARAMETER_PRIOR, PARAMETER_RANGE, PEAK_FACTOR, PROCESS_NOISE, REFERENCE_STEP_S, SOFT_PENALTY, SOFT_UNIT, STEP_S, TERMINAL_S
from fishocp.control.plant import _rk4
from fishocp.control.replan import GaussNewton, _Evaluator
from fishocp.model.fish import NX, FishModel
from fishocp.model.params import FishParams
from fishocp.model.parts import REPLAN_HORIZON_S as HORIZON_S, REPLAN_HZ
from fishocp.model.tail import bspline_design


class Controller:
    """Receding-horizon re-planning of a solved plan from camera measurements (module
    docstring).

    Parameters
    ----------
    result : SolveResult or path-like
        The plan (a solve's result, or its folder: :func:`fishocp.load_result`).
    replan_hz : float
        How often to re-plan [Hz].
    horizon_s : float
        How far each re-plan looks ahead [s].
    lead_s : float
        How long before the new frames start a re-plan begins [s].
    budget_s : float, optional
        The re-plan's compute budget [s] (default ``lead_s`` less a frame period; the live
        loop leaves the network's time out of it).
    latency_s : float
        The camera's latency [s] (measurement stamp to delivery), for the time "now".
    fish : FishParams, optional
        The controller's model (default the plan's fish).
    camera : Camera, optional
        For the measurement noise the estimator assumes (default :class:`Camera`).
    """

    def __init__(self, result, *, replan_hz: float = REPLAN_HZ, horizon_s: float = HORIZON_S,
                 lead_s: float = LEAD_S, latency_s: float | None = None,
                 fish: FishParams | None = None, camera: Camera | None = None,
                 knot_s: float = KNOT_S, step_s: float = STEP_S, adapt=ADAPT,
                 budget_s: float | None = None):
        from fishocp.api import load_result
        from fishocp.errors import ProblemError

        if not hasattr(result, "sample"):
            result = load_result(result)
        if result.tail is None:
            raise ProblemError(result.problem.file, "status", f"the plan is {result.status} "
                               "without a tail: nothing to close the loop on")
        self.check_options(replan_hz=replan_hz, horizon_s=horizon_s, lead_s=lead_s,
                           knot_s=knot_s, step_s=step_s)
        if budget_s is not None and not 0 < budget_s < lead_s:
            raise ProblemError(None, "budget_s", f"must be > 0 and below lead_s ({lead_s:g} s), "
                               f"got {budget_s!r}")
        self._budget = budget_s
        self.result, self.problem = result, result.problem
        self.camera = camera or Camera()
        self.replan_hz, self.horizon_s, self.lead_s = float(replan_hz), float(horizon_s), \
            float(lead_s)
        self.latency_s = self.camera.latency_s if latency_s is None else float(latency_s)
        e = self.problem.export or {}
        self.rate_hz = float(e.get("rate_hz", 50.0))
        self.knot_s = max(1, round(knot_s * self.rate_hz)) / self.rate_hz
        self.step_s = float(step_s)
        self.plan_s = result.plan_s
        m = self.problem.method
        self.fish = fish or self.problem.fish
        self.model = FishModel(self.fish, eps_v=m["eps_v"], eps_w=m["eps_w"])
        import dataclasses

        names = {f.name for f in dataclasses.fields(FishParams)}
        bad = [n for n in adapt if n not in names]
        if bad:
            raise ProblemError(None, "adapt", f"{bad[0]!r} is not a fish parameter; allowed: "
                               f"{', '.join(sorted(names))}")
        self.adapt = tuple(adapt)
        self.tolerance = self.problem.tolerance_m
        self.tank = self.problem.tank
        from fishocp.spec.constraints import of_problem
        # the constraints stated as rows (the obstacles, the keep-out zones, the limits); the
        # walls, box bounds in the plan's NLP, are the re-plan's rows on X, Y below, from the
        # same allowed region
        self._constraints = [c for c in of_problem(self.problem) if not c.state_bounds(0.0)]
        # the reference: the plan's own motion (within the tolerance of the path where it is
        # scored, and the model's own motion before): on the model fish the plan's tail
        # tracks it exactly, so the re-plan corrects only what the model gets wrong
        self._ref_t = np.arange(0.0, self.plan_s + 1e-9, REFERENCE_STEP_S)
        s = result.sample(self._ref_t)
        self._ref = np.vstack([s[k] for k in ("X", "Y", "psi", "v_cx", "v_cy", "omega_z")])
        from fishocp.model.servo import frame_times
        tf = frame_times(self.plan_s, self.rate_hz)
        self.plan_frames = np.asarray(result.tail.theta(tf), float)
        # the plan's tail over the rest of the plan from each frame on (suffix extremes)
        P3 = self._plan3(tf)
        rev = lambda v, op: op.accumulate(v[::-1])[::-1]         # noqa: E731
        self._suffix = (rev(P3[0], np.maximum), rev(P3[0], np.minimum),
                        rev(np.abs(P3[1]), np.maximum), rev(np.abs(P3[2]), np.maximum))
        self._limits(P3)
        self.buffer = FrameBuffer(self.plan_frames, self.rate_hz)
        self.seq = 0
        self.replans = 0
        self.deadline_misses = 0
        self.failures = 0
        self.breaches = 0           # re-plans that broke a soft row (a margin) to steer back
        self.replan_times: list[float] = []
        self.log: list[dict] = []
        self.next_replan = None
        self._x = None              # the estimate and its covariance, at self._t
        self._P = None
        self._t = None
        self._build()

    def _limits(self, P3):
        """The tail limits a re-plan keeps: the problem's, backed off as the plan's NLP does
        (ocp.LIMIT_BACKOFF), and by what the servo's spline can rise above them between the
        points where they are imposed (the frames and the midpoints, Δ = half a frame
        period): Δ²/8 times the next derivative's bound (the acceleration limit, else
        :data:`PEAK_FACTOR` × the plan's largest |θ̈|; for the rate, that factor × the
        plan's largest jerk by differences of its frames)."""
        from fishocp.transcribe.ocpproblem import LIMIT_BACKOFF as back

        tail = self.problem.tail
        d = 0.5 / self.rate_hz
        accel = tail.max_accel if tail.max_accel is not None else \
            PEAK_FACTOR * float(np.max(np.abs(P3[2])))
        jerk = PEAK_FACTOR * float(np.max(np.abs(np.diff(P3[2])))) * self.rate_hz
        b = back["stall"] * 0.5 * (tail.stall_max - tail.stall_min) + accel * d * d / 8
        self.stall = (tail.stall_min + b, tail.stall_max - b)
        self.max_rate = None if tail.max_rate is None else \
            tail.max_rate * (1 - back["rate"]) - jerk * d * d / 8
        self.max_accel = None if tail.max_accel is None else \
            tail.max_accel * (1 - back["accel"])
        self.limit_margins = {"stall_deg": math.degrees(b),
                              "rate_deg_s": None if tail.max_rate is None else
                              math.degrees(tail.max_rate - self.max_rate)}

    @staticmethod
    def check_options(*, replan_hz=REPLAN_HZ, horizon_s=HORIZON_S, lead_s=LEAD_S,
                      knot_s=KNOT_S, step_s=STEP_S) -> None:
        """ProblemError naming the option that a controller cannot take (before any work)."""
        from fishocp.errors import ProblemError

        for name, v, lo in (("replan_hz", replan_hz, 0), ("horizon_s", horizon_s, 0),
                            ("lead_s", lead_s, 0), ("step_s", step_s, 0),
                            ("knot_s", knot_s, MIN_KNOT_S - 1e-12)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > lo:
                raise ProblemError(None, name, f"must be a number > {lo:.3g}, got {v!r}")
        if horizon_s < 3 * knot_s - 1e-9:
            raise ProblemError(None, "horizon_s", f"{horizon_s:g} s: at least three correction "
                               f"intervals, 3 x knot_s = {3 * knot_s:g} s")

    # ------------------------------------------------------------------ the NLP
    def _build(self):
        """The re-plan's NLP and the estimator's step.

        The tail the re-plan chooses is the plan's own tail corrected: θ(t) = θ_p(t) + b(t) +
        a(t) θ_p(t), a bias b (steering, as the paper's offset θ0 sets the turn) and a gain a
        (the stroke's size, which sets the speed), both C² cubic B-splines with breakpoints
        every ``knot_s``.  Their first three coefficients continue the running correction at
        the join (θ, θ̇, θ̈ continuous), their last three are equal (the correction is held
        after the horizon, so that the frames sent cover the rest of the plan with no step).
        Single shooting with RK4 steps of ``step_s``: the variables are the few free
        coefficients, the NLP small and dense.  The limits hold at every frame of the
        horizon (linear in the coefficients)."""
        H, h = self.horizon_s, self.step_s
        self.n_steps = n = int(round(H / h))
        self.knots = self.knot_s * np.arange(int(round(H / self.knot_s)) + 1)
        nc = len(self.knots) + 2
        self.nc = nc
        nf = nc - 5                                # per spline: 3 at the join, 2 at the end
        if nf < 1:
            raise ValueError("horizon_s must hold at least two correction breakpoints")
        self._nf = nf
        na = len(self.adapt)
        self._na = na
        nominal = np.array([getattr(self.fish, n) for n in self.adapt], float)
        f = self.model.f_with(self.adapt) if na else None
        xs = ca.SX.sym("x", NX)
        th, thdd = ca.SX.sym("th", 3), ca.SX.sym("thdd", 3)      # at t, t + h/2, t + h
        dt = ca.SX.sym("dt")
        # the model's error: the adapted parameters' relative errors and accelerations
        e = ca.SX.sym("e", na + ND)

        def fd(x_, th_, thdd_):
            base = f(x_, th_, thdd_, ca.DM(nominal) * (1 + e[:na])) if na else \
                self.model.f(x_, th_, thdd_)
            return base + ca.vertcat(ca.DM.zeros(3), e[na:])

        xn = _rk4(fd, xs, th, thdd, dt)
        self._rk4 = ca.Function("rk4", [xs, th, thdd, dt, e], [xn])
        xa = ca.vertcat(xs, e)
        xan = ca.vertcat(xn, e)                    # the errors: random walks
        self._ekf_step = _Evaluator(ca.Function("ekf", [xa, th, thdd, dt],
                                                [xan, ca.densify(ca.jacobian(xan, xa))]))
        self._ne = na + ND
        # coefficient maps: C = E z + F q, z the free ones, q the join's three
        E = np.zeros((nc, nf))
        E[3:3 + nf, :] = np.eye(nf)
        E[3 + nf:, nf - 1] = 1.0                   # the last three equal the last free one
        self._E = E
        self._Bstart = np.vstack([bspline_design(self.knots, [0.0], nu).toarray()[0][:3]
                                  for nu in range(3)])
        # the stage times of the shooting and the frames of the horizon
        tt = np.concatenate([[k * h, (k + 0.5) * h, (k + 1) * h] for k in range(n)])
        self._stage_t = tt
        self._frame_tau = np.arange(int(round(H * self.rate_hz)) + 1) / self.rate_hz
        # the correction's basis and its derivatives at the frames of a horizon (dense)
        self._design = [bspline_design(self.knots, self._frame_tau, nu).toarray()
                        for nu in range(3)]
        zb, za = ca.SX.sym("zb", nf), ca.SX.sym("za", nf)
        qb, qa = ca.SX.sym("qb", 3), ca.SX.sym("qa", 3)
        x0 = ca.SX.sym("x0", NX)
        dist = ca.SX.sym("dist", self._ne)         # the estimated error, held
        P = ca.SX.sym("P", 3, len(tt))             # θ_p, θ̇_p, θ̈_p at the stage times
        # the limits' points: the frames and the midpoints between them (the servo's
        # spline between two frames peaks there)
        self._limit_tau = np.arange(2 * (len(self._frame_tau) - 1) + 1) / (2 * self.rate_hz)
        PF = ca.SX.sym("PF", 3, len(self._limit_tau))     # ... at the limits' points
        ref = ca.SX.sym("ref", 3, n)               # X, Y, psi of the plan at the nodes
        wt = ca.SX.sym("wt", n)                    # 1 within the plan, 0 after its end
        term = ca.SX.sym("term", 3)                # v_cx, v_cy, omega_z at the horizon's end

        def spline(z, q, t, nu):
            D = ca.DM(bspline_design(self.knots, t, nu).toarray())
            C = ca.mtimes(ca.DM(E), z)
            C = C + ca.vertcat(q, ca.DM.zeros(nc - 3))
            return ca.mtimes(D, C)

        def tail(tq, Pq, zb_, za_):
            b = [spline(zb_, qb, tq, nu) for nu in range(3)]
            a = [spline(za_, qa, tq, nu) for nu in range(3)]
            p0, p1, p2 = Pq[0, :].T, Pq[1, :].T, Pq[2, :].T
            th_ = p0 + b[0] + a[0] * p0
            thd = p1 + b[1] + a[1] * p0 + a[0] * p1
            thdd_ = p2 + b[2] + a[2] * p0 + 2 * a[1] * p1 + a[0] * p2
            return th_, thd, thdd_

        thv, _, thddv = tail(tt, P, zb, za)
        # every row with its kind (-1 hard; else soft, a slack bound and a penalty per kind:
        # GaussNewton): the walls' margin line soft inside the wall itself, each
        # constraint's margin soft inside its own outline; the tail's limits hard
        g, lbg, ubg, kind = [], [], [], []
        slack_max, penalty = [], []

        def new_kind(s_max: float, unit: float) -> int:
            if not s_max > 0:
                return -1
            slack_max.append(s_max)
            penalty.append(SOFT_PENALTY / unit)
            return len(slack_max) - 1

        def add(row, lo, hi, k):
            n_ = row.numel() if hasattr(row, "numel") else 1
            g.append(row)
            lbg.extend(np.broadcast_to(np.asarray(lo, float), (n_,)).tolist())
            ubg.extend(np.broadcast_to(np.asarray(hi, float), (n_,)).tolist())
            kind.extend([k] * n_)

        unit_m = SOFT_UNIT * self.tolerance
        wall = new_kind(self.tank.margin, unit_m) if self.tank is not None else -1
        ckinds = []
        for c in self._constraints:
            _, lo0, hi0 = c.rows(ca.SX.zeros(NX), 0.0)
            _, lo1, hi1 = c.rows(ca.SX.zeros(NX), -self.tank.margin if self.tank else 0.0)
            _, lot, hit = c.rows(ca.SX.zeros(NX), unit_m)
            gap = abs(lo0 - lo1) if math.isfinite(lo0) else abs(hi0 - hi1)
            unit = abs(lot - lo0) if math.isfinite(lo0) else abs(hit - hi0)
            ckinds.append(new_kind(gap, unit) if unit > 0 else -1)
        x = x0
        res, positions = [], []
        for k in range(n):
            x = self._rk4(x, thv[3 * k:3 * k + 3], thddv[3 * k:3 * k + 3], h, dist)
            positions.append(x[:2])
            sc = wt[k] / (self.tolerance * math.sqrt(n))
            res += [(x[0] - ref[0, k]) * sc, (x[1] - ref[1, k]) * sc,
                    (x[2] - ref[2, k]) * HEADING_ARM_M * sc]
            if self.tank is not None:
                a0, a1, b0, b1 = self.tank.allowed
                add(x[0], a0, a1, wall)
                add(x[1], b0, b1, wall)
            for c, ck in zip(self._constraints, ckinds):   # fishocp.spec.constraints
                row, lo, hi = c.rows(x, 0.0)
                add(row, lo, hi, ck)
        # the limits at every frame of the horizon and between them (hard: a plan that
        # uses the whole limit leaves the re-plan no room; the plan is what must be backed
        # off)
        fth, fthd, fthdd = tail(self._limit_tau, PF, zb, za)
        add(fth, self.stall[0], self.stall[1], -1)
        if self.max_rate is not None:
            add(fthd, -self.max_rate, self.max_rate, -1)
        if self.max_accel is not None:
            add(fthdd, -self.max_accel, self.max_accel, -1)
        # the frames after the horizon (the plan's tail with the correction held: what runs
        # if the next re-plans miss) inside the limits too: with ext = [max θ_p, min θ_p,
        # max |θ̇_p|, max |θ̈_p|] over the rest of the plan, linear in the held coefficients
        ext = ca.SX.sym("ext", 4)
        be, ae = zb[nf - 1], za[nf - 1]
        add((1 + ae) * ext[0] + be, -ca.inf, self.stall[1], -1)
        add((1 + ae) * ext[1] + be, self.stall[0], ca.inf, -1)
        if self.max_rate is not None:
            add((1 + ae) * ext[2], -ca.inf, self.max_rate, -1)
        if self.max_accel is not None:
            add((1 + ae) * ext[3], -ca.inf, self.max_accel, -1)
        self._soft_kinds = {"walls": wall,
                            **{c.key: ck for c, ck in zip(self._constraints, ckinds)}}
        half = 0.5 * (self.stall[1] - self.stall[0])
        w = ca.vertcat(zb, za)
        # the terminal state's velocities (the motion the next re-plan inherits)
        sc = wt[n - 1] * TERMINAL_S / self.tolerance
        res += [(x[3] - term[0]) * sc, (x[4] - term[1]) * sc,
                (x[5] - term[2]) * HEADING_ARM_M * sc]
        p = ca.vertcat(x0, dist, qb, qa, ca.vec(P), ca.vec(PF), ca.vec(ref), wt, term, ext)
        r = ca.vertcat(ca.vertcat(*res), math.sqrt(CORRECTION_WEIGHT / nf) *
                       ca.vertcat(zb / half, za))
        gg = ca.vertcat(*g)
        # the re-plan's own prediction of the path (X, Y at the nodes): its deviation
        self._predict = _Evaluator(ca.Function("predict", [w, p],
                                               [ca.densify(ca.horzcat(*positions))]))
        self.budget_s = max(self.lead_s - 1.0 / self.rate_hz, 0.01) if self._budget is None \
            else self._budget
        self._solver = GaussNewton(w, p, r, gg, kind, slack_max, penalty)
        self._lbg, self._ubg = np.array(lbg, float), np.array(ubg, float)
        half = 0.5 * (self.stall[1] - self.stall[0])
        self._lbx = np.concatenate([np.full(nf, -half), np.full(nf, -GAIN_RANGE)])
        self._ubx = np.concatenate([np.full(nf, half), np.full(nf, GAIN_RANGE)])
        self._node_t = h * np.arange(1, n + 1)
        # the running correction: (bias, gain) B-splines from their join (none: zero)
        self._corr = None

    # ------------------------------------------------------------------ the estimator
    def _tail3(self, t, dt):
        law = self.buffer.law
        tt = np.array([t, t + 0.5 * dt, t + dt])
        return law.theta(tt), law.theta_ddot(tt)

    def _propagate(self, t1: float):
        """The estimate moved from its time to ``t1`` [s] under the executed tail (steps of
        at most a camera interval)."""
        if self._t is None or t1 <= self._t:
            return
        n = max(1, int(math.ceil((t1 - self._t) * self.camera.rate_hz - 1e-9)))
        dt = (t1 - self._t) / n
        Q = np.diag(np.concatenate([PROCESS_NOISE, np.full(self._na, PARAMETER_NOISE),
                                    DISTURBANCE_NOISE]) ** 2) * dt
        for _ in range(n):
            th, thdd = self._tail3(self._t, dt)
            xn, A = self._ekf_step(self._x, th, thdd, dt)
            self._x = xn
            self._P = A @ self._P @ A.T + Q
            self._t += dt

    def _measure(self, t: float, X: float, Y: float, psi: float):
        z = np.array([X, Y, psi], float)
        if self._x is None:                       # the first measurement: the fish at rest
            x = np.array(self.result.initial_state, float).copy()
            if not self.problem.starts_at_rest:   # or in the plan's state
                s = self.result.sample(np.array([max(t, 0.0)]))
                x = np.array([s[k][0] for k in ("X", "Y", "psi", "v_cx", "v_cy", "omega_z")])
            x[:3] = z
            self._x, self._t = np.concatenate([x, np.zeros(self._ne)]), float(t)
            self._P = np.diag(np.concatenate([
                [self.camera.noise_m ** 2, self.camera.noise_m ** 2, self.camera.psi_noise ** 2,
                 1e-6, 1e-6, 1e-4], np.full(self._na, PARAMETER_PRIOR) ** 2,
                DISTURBANCE_PRIOR ** 2]))
            return
        self._propagate(t)
        Hm = np.zeros((3, NX + self._ne))
        Hm[0, 0] = Hm[1, 1] = Hm[2, 2] = 1.0
        R = np.diag([self.camera.noise_m ** 2, self.camera.noise_m ** 2,
                     self.camera.psi_noise ** 2])
        y = z - self._x[:3]
        y[2] = (y[2] + math.pi) % (2 * math.pi) - math.pi
        S = Hm @ self._P @ Hm.T + R
        K = self._P @ Hm.T @ np.linalg.inv(S)
        self._x = self._x + K @ y
        self._P = (np.eye(NX + self._ne) - K @ Hm) @ self._P
        na = self._na                             # the relative errors stay plausible
        self._x[NX:NX + na] = np.clip(self._x[NX:NX + na], *PARAMETER_RANGE)

    def estimate(self, t: float) -> np.ndarray:
        """The state [X, Y, ψ, v_cx, v_cy, ω_z] predicted at ``t`` [s] from the measurements so
        far (the estimate itself is not moved)."""
        return self._estimate(t)[:NX]

    @property
    def fish_estimate(self) -> dict:
        """The adapted parameters as estimated so far (the model's before the first
        measurement)."""
        e = np.zeros(self._na) if self._x is None else self._x[NX:NX + self._na]
        return {n: float(getattr(self.fish, n) * (1 + e[i])) for i, n in enumerate(self.adapt)}

    @property
    def disturbance(self) -> np.ndarray:
        """The estimated model error left beside the adapted parameters: accelerations of
        surge, sway [m/s²] and yaw [rad/s²] (zero before the first measurement)."""
        return np.zeros(ND) if self._x is None else self._x[NX + self._na:].copy()

    def _estimate(self, t: float) -> np.ndarray:
        x, P, t0 = self._x.copy(), self._P.copy(), self._t
        self._propagate(t)
        out = self._x.copy()
        self._x, self._P, self._t = x, P, t0
        return out

    # ------------------------------------------------------------------ the loop
    def initial_command(self) -> Command:
        """The plan's own frames from t = 0 (the servo file): what the fish starts on."""
        self.next_replan = 1.0 / self.replan_hz
        return Command(0, 0.0, self.rate_hz, np.degrees(self.plan_frames))

    def update(self, t: float, X: float, Y: float, psi: float, now: float | None = None
               ) -> Command | None:
        """A camera measurement taken at ``t`` [s] (the tank's clock) of X, Y [m] and ψ
        [rad], delivered at ``now`` (default ``t`` + the latency).  When a re-plan is due,
        returns the frames from their start on (None otherwise, and when the re-plan missed
        its deadline or failed: the frames already sent keep running)."""
        now = t + self.latency_s if now is None else float(now)
        if self._x is not None and t < self._t - 1e-9:
            return None                            # out of order: an older measurement
        self._measure(t, X, Y, psi)
        if self.next_replan is None:
            self.next_replan = 1.0 / self.replan_hz
        if now + 1e-9 < self.next_replan or now >= self.plan_s:
            return None
        self.next_replan = now + 1.0 / self.replan_hz
        return self.replan(now)

    def replan(self, now: float) -> Command | None:
        """Re-plan from the estimate for frames that start at the first frame ``lead_s``
        after ``now``; None when it is not ready by then (counted) or fails."""
        t_start = time.perf_counter()
        t0 = math.ceil((now + self.lead_s) * self.rate_hz - 1e-9) / self.rate_hz
        budget = self.budget_s
        xa = self._estimate(t0)
        x0, dist = xa[:NX], xa[NX:]
        qb, qa = self._join(t0)
        ts = t0 + self._stage_t
        tf = t0 + self._frame_tau
        P = self._plan3(ts)
        PF = self._plan3(t0 + self._limit_tau)
        tn = t0 + self._node_t
        ref, wt, term = self._reference(tn)
        p = np.concatenate([x0, dist, qb, qa, P.ravel(order="F"), PF.ravel(order="F"),
                            ref.ravel(order="F"), wt, term, self._after(tf[-1])])
        w0 = self._warm(t0, qb, qa)
        deadline = t_start + budget
        z, status, iterations = self._solver.solve(w0, p, self._lbx, self._ubx, self._lbg,
                                                   self._ubg, deadline)
        elapsed = time.perf_counter() - t_start
        self.replan_times.append(elapsed)
        self.replans += 1
        ok = status in ("converged", "max_iterations")
        record = {"t": now, "t0": t0, "compute_s": elapsed, "status": status,
                  "iterations": iterations, "state": x0.tolist(),
                  "fish": self.fish_estimate, "disturbance": self.disturbance.tolist()}
        breach = {k: float(self._solver.breach[i]) for k, i in self._soft_kinds.items()
                  if i >= 0 and self._solver.breach[i] > 0}
        if breach:                  # soft rows broken to steer back (row units)
            record["breach"] = breach
            self.breaches += 1
        if elapsed > budget or status == "deadline":
            self.deadline_misses += 1
            record["missed"] = True
            self.log.append(record)
            return None
        if not ok:
            self.failures += 1
            self.log.append(record)
            return None
        nf = self._nf
        Cb = self._E @ z[:nf] + np.concatenate([qb, np.zeros(self.nc - 3)])
        Ca = self._E @ z[nf:] + np.concatenate([qa, np.zeros(self.nc - 3)])
        self._corr = (t0, Cb, Ca)
        tf_all = t0 + np.arange(int(round((self.plan_s - t0) * self.rate_hz)) + 1) / \
            self.rate_hz
        theta = np.clip(self.corrected_tail(tf_all), *self.stall)
        self.seq += 1
        cmd = Command(self.seq, float(t0), self.rate_hz, np.degrees(theta), compute_s=elapsed)
        self.buffer.apply(cmd)
        record["predicted_deviation_m"] = self._predicted_deviation(z, p, ref)
        self.log.append(record)
        return cmd

    def _after(self, t: float) -> np.ndarray:
        """[max θ_p, min θ_p, max |θ̇_p|, max |θ̈_p|] of the plan's tail from ``t`` [s] to its
        end (its frames; after the end the tail is held)."""
        k = min(int(math.floor(t * self.rate_hz + 1e-9)), len(self._suffix[0]) - 1)
        return np.array([self._suffix[0][k], self._suffix[1][k], self._suffix[2][k],
                         self._suffix[3][k]])

    def _plan3(self, t) -> np.ndarray:
        """θ_p, θ̇_p, θ̈_p of the plan's tail at ``t`` (3 × len(t)); after the plan's end its
        last value (held)."""
        law = self.result.tail
        tc = np.minimum(t, self.plan_s)
        after = t > self.plan_s
        return np.vstack([law.theta(tc), np.where(after, 0.0, law.theta_dot(tc)),
                          np.where(after, 0.0, law.theta_ddot(tc))])

    def _correction(self, t, nu: int = 0):
        """The running correction's bias and gain (their ``nu``-th derivatives) at ``t``."""
        t = np.atleast_1d(np.asarray(t, float))
        if self._corr is None:
            return np.zeros_like(t), np.zeros_like(t)
        t0, Cb, Ca = self._corr
        tau = np.clip(t - t0, self.knots[0], self.knots[-1])
        k = tau * self.rate_hz
        on_grid = np.abs(k - np.round(k)) < 1e-6
        if on_grid.all():              # on the frame grid (frames, joins): the table's rows
            D = self._design[nu][np.round(k).astype(int)]
        else:
            D = bspline_design(self.knots, tau, nu)
        held = (t - t0) > self.knots[-1]
        if nu > 0:
            return np.where(held, 0.0, D @ Cb), np.where(held, 0.0, D @ Ca)
        return D @ Cb, D @ Ca

    def corrected_tail(self, t) -> np.ndarray:
        """θ(t) [rad] of the plan's tail with the running correction."""
        b, a = self._correction(t)
        p = self._plan3(np.atleast_1d(np.asarray(t, float)))[0]
        return p + b + a * p

    def _join(self, t0: float):
        """The first three coefficients of the new correction's bias and gain: those that
        continue the running correction at ``t0`` (value, slope and curvature)."""
        b = [self._correction(t0, nu)[0][0] for nu in range(3)]
        a = [self._correction(t0, nu)[1][0] for nu in range(3)]
        return (np.linalg.solve(self._Bstart, np.array(b)),
                np.linalg.solve(self._Bstart, np.array(a)))

    def _warm(self, t0: float, qb, qa) -> np.ndarray:
        """The guess of the free coefficients: the running correction, held."""
        b, a = self._correction(t0 + self.knots[3:3 + self._nf])
        return np.concatenate([np.clip(b, self._lbx[0], self._ubx[0]),
                               np.clip(a, -GAIN_RANGE, GAIN_RANGE)])

    def _reference(self, tn):
        """The plan's X, Y, ψ at the nodes ``tn`` [s] (3 × n), their weights (0 past the
        plan's end; during the run-up the fish tracks the plan's motion too: it is what
        brings it onto the path) and its v_cx, v_cy, ω_z at the last node (weighted by the last
        weight)."""
        ref = np.vstack([np.interp(tn, self._ref_t, self._ref[i]) for i in range(3)])
        wt = (tn <= self.plan_s + 1e-9).astype(float)
        term = np.array([np.interp(tn[-1], self._ref_t, self._ref[i]) for i in range(3, 6)])
        return ref, wt, term

    def _predicted_deviation(self, z, p, ref) -> float:
        """The largest distance [m] of the re-plan's own prediction (the model with the
        estimated errors under the corrected tail, from the predicted state) from the plan's
        motion at the nodes."""
        xy = self._predict(z, p)[0]
        return float(np.max(np.hypot(xy[0] - ref[0], xy[1] - ref[1])))

    def stats(self) -> dict:
        """Re-plans, their compute time [s] (median, p95, max), deadline misses, failures
        (made, not sent), breaches (re-plans that broke a soft row to steer back) and the
        largest breach of each kind ("walls" [m], "stall" [rad], "rate" [rad/s], a
        constraint's key: its row's units)."""
        rt = np.array(self.replan_times) if self.replan_times else np.zeros(1)
        worst: dict = {}
        for rec in self.log:
            for k, v in (rec.get("breach") or {}).items():
                worst[k] = max(worst.get(k, 0.0), v)
        return {"replans": self.replans, "deadline_misses": self.deadline_misses,
                "failures": self.failures, "breaches": self.breaches,
                "largest_breach": worst,
                "replan_time_s": {"median": float(np.median(rt)),
                                  "p95": float(np.percentile(rt, 95)), "max": float(rt.max())}}
