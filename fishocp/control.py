"""Closing the loop (the paper's future work): re-planning from the camera.

An open-loop plan is as good as the model: the paper's CFD drag coefficient put its simulated
fish about 5 % off the tracked one, and C_D had to be identified again (2.44 -> 2.074).
:class:`Controller` is a receding-horizon re-planner on the same model (13)-(16), built from a
solved plan.  It takes the camera's measurements of X, Y and ψ as they come
(:meth:`Controller.update`) and, at ``replan_hz``:

1. **estimates** the state, velocities included, with an extended Kalman filter on the model
   (13)-(16) driven by the tail the servo executes (one RK4 step per camera interval, the
   Jacobians from CasADi).  The filter also learns the model's error: the relative errors of
   C_D, C_L and K_D (30), (31), (33) (online identification, :data:`ADAPT`) and three
   accelerations beside them (:data:`ND`; what no parameter explains, such as the tank's
   ripples), each a random walk;
2. **predicts** the state to the time the new frames start, the first frame ``lead_s`` after
   the measurement's delivery (across the camera's latency);
3. **re-plans** the tail over the next ``horizon_s``: the plan's tail θ_p corrected, θ = θ_p +
   b + a θ_p, a bias b (the turn, as the paper's offset θ0 sets it) and a gain a (the stroke,
   which sets the speed), C² cubic B-splines with breakpoints every ``knot_s``.  Their first
   three coefficients continue the running correction (θ, θ̇, θ̈ continuous where the new
   frames join the old ones), their last three are equal (the correction held after the
   horizon).  The NLP is a least-squares tracking of the plan's own motion (within the
   tolerance of the path where it is scored, and during the run-up what brings the fish
   onto the path), the heading and, at the horizon's end, the velocities, by
   the model with the estimated errors, single shooting with RK4 steps of ``step_s``.  The
   stall, rate and acceleration limits hold at every frame of the horizon and after it, the
   tank's walls at the shooting nodes.  It is solved by a Gauss-Newton method (a qpOASES QP
   per step), warm-started from the running correction;
4. **returns** the frames from the join on (:class:`Command`).  The solver stops at the
   deadline (``lead_s`` less a frame period): a re-plan that is not ready in time returns
   None, leaves the frames already sent running, and is counted (``deadline_misses``).

:func:`closed_loop` simulates the plan with the controller in the loop on a "true" fish whose
parameters differ from the model's, seen by a :class:`Camera` with its rate, latency and noise,
beside the same fish open loop; :func:`write_closed_loop` writes its folder.
"""
from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from .model import NX, STATE_NAMES, FishModel
from .params import FishParams
from .results import STATE_SAMPLES, Sampled
from .servo import servo_law
from .tail import bspline_design

#: re-planning defaults: how often [Hz] and over how long [s] (fishocp.spec), how far ahead
#: the new frames start [s] (the compute budget and the radio), the correction's breakpoints
#: [s] and the shooting step [s]
from .spec import CAMERA_LATENCY_S, CAMERA_NOISE_M, CAMERA_RATE_HZ  # noqa: E402
from .spec import CAMERA_HEADING_NOISE_PER_M as HEADING_NOISE_PER_M  # noqa: E402
from .spec import REPLAN_HORIZON_S as HORIZON_S, REPLAN_HZ  # noqa: E402
LEAD_S = 0.2
KNOT_S = 0.2
STEP_S = 0.1
#: finer correction breakpoints [s] are refused: 0.1 s was seen to diverge on the paper's
#: case (160-290 mm, where 0.2 s keeps it within 8 mm)
MIN_KNOT_S = 0.2
#: the estimator's process noise on the six states, as a random walk's intensity [per √s of
#: X, Y [m], ψ [rad], v_cx, v_cy [m/s], ω_z [rad/s]]
PROCESS_NOISE = np.array([1e-4, 1e-4, 1e-3, 5e-3, 5e-3, 5e-2])
#: the model's error the estimator learns besides the parameters (offset-free tracking): three
#: accelerations (surge, sway [m/s²], yaw [rad/s²]), each a random walk of this intensity
#: [per √s], from a prior of this size (a drag coefficient 20 % off is ~3e-3 m/s² at 2 cm/s)
ND = 3
DISTURBANCE_NOISE = np.array([1e-3, 1e-3, 1e-2])
DISTURBANCE_PRIOR = np.array([3e-3, 3e-3, 3e-2])
#: the parameters the estimator adapts (online identification): their relative errors are
#: random walks of this intensity [per √s] from a prior of this size, kept in this range
ADAPT = ("C_D", "C_L", "K_D")
PARAMETER_PRIOR = 0.2
PARAMETER_NOISE = 0.01
PARAMETER_RANGE = (-0.6, 1.5)
#: the reference's sampling [s]
REFERENCE_STEP_S = 0.01
#: the heading's lever in the tracking cost [m] (an error of 1 rad counts as this distance);
#: the terminal velocities' weight [s] (a velocity error counts as the distance it makes in
#: this time)
HEADING_ARM_M = 0.05
TERMINAL_S = 1.0
#: the weight of the correction's size (its bias in half stall ranges, its gain as it is)
#: beside the tracking term (in tolerance² units): it keeps a correction that buys nothing at
#: 0, and one that would chase the camera's noise small.  Measured on the circle plan (C_D 2.074
#: true fish): 1e-3 let it chase the noise (13.7 mm with a 15 Hz camera, 9.97 mm on one of six
#: 30 Hz seeds); 0.3 kept 5.2 mm over those six seeds (worst 5.7) and at most 6.5 mm over eight
#: cameras (15 / 30 / 60 Hz, 0.05-0.2 s, 1-2 mm); 0.03-1 all did better than 1e-3, 1 was
#: slower to correct (6.1 mm worst)
CORRECTION_WEIGHT = 0.3
#: the correction's gain stays within ±this (the stroke between 0 and twice the plan's)
GAIN_RANGE = 1.0
#: the re-plan's Gauss-Newton: at most this many steps (warm-started from the running
#: correction, three steps track as well as eight: 5.46 mm against 5.68 mm on the paper's
#: case), stopped earlier when a step changes the squared residual by less than this fraction
GN_MAX_STEPS = 3
GN_RTOL = 1e-4
#: a re-plan's tail may move this many times faster than the plan's (its largest |θ̈| and
#: jerk): what bounds how far the servo's spline rises between the points where the limits
#: are imposed (Controller._limits)
PEAK_FACTOR = 3.0
#: a re-plan's constraints count as kept to this (rad, rad/s, rad/s², m: the QP's accuracy
#: and far below what a servo resolves); else its frames are not sent
GN_FEASIBILITY = 1e-8


@dataclass(frozen=True)
class Camera:
    """An overhead camera: ``rate_hz`` [Hz], ``latency_s`` from exposure to delivery [s], the
    noise of X and Y ``noise_m`` [m] (Gaussian) and of ψ (``noise_psi_rad`` [rad], default
    :data:`HEADING_NOISE_PER_M` × noise_m), ``seed`` of the noise.  The paper's: 30 fps over
    a 5 × 1 m tank."""

    rate_hz: float = CAMERA_RATE_HZ
    latency_s: float = CAMERA_LATENCY_S
    noise_m: float = CAMERA_NOISE_M
    noise_psi_rad: float | None = None
    seed: int = 0

    @property
    def psi_noise(self) -> float:
        return HEADING_NOISE_PER_M * self.noise_m if self.noise_psi_rad is None \
            else self.noise_psi_rad

    def to_dict(self) -> dict:
        return {"rate_hz": self.rate_hz, "latency_s": self.latency_s, "noise_m": self.noise_m,
                "noise_psi_rad": self.psi_noise, "seed": self.seed}


@dataclass
class Command:
    """Servo frames from ``t0`` [s, the tank's clock] on at ``rate_hz``: ``theta_deg`` [deg]
    (``pulse_us`` [µs] with a calibration); ``seq`` counts the commands (0: the plan's)."""

    seq: int
    t0: float
    rate_hz: float
    theta_deg: np.ndarray
    pulse_us: np.ndarray | None = None
    compute_s: float = 0.0

    @property
    def t(self) -> np.ndarray:
        return self.t0 + np.arange(len(self.theta_deg)) / self.rate_hz

    def to_dict(self) -> dict:
        """The command as the live protocol's datagram (README "The live loop")."""
        d = {"seq": self.seq, "t0": self.t0, "rate_hz": self.rate_hz,
             "theta_deg": [round(float(v), 6) for v in self.theta_deg]}
        if self.pulse_us is not None:
            d["pulse_us"] = [int(v) for v in self.pulse_us]
        return d


class FrameBuffer:
    """The frames the servo holds, on its frame grid k / rate: a command replaces those from
    its t0 on (for its length); the executed profile is the servo model's not-a-knot spline
    through them (:func:`fishocp.servo.servo_law`)."""

    def __init__(self, theta_rad, rate_hz: float):
        self.theta = np.asarray(theta_rad, float).copy()
        self.rate = float(rate_hz)
        self._law = None

    @property
    def t(self) -> np.ndarray:
        return np.arange(len(self.theta)) / self.rate

    def apply(self, cmd: Command) -> None:
        k0 = int(round(cmd.t0 * self.rate))
        th = np.radians(cmd.theta_deg)
        end = k0 + len(th)
        if end > len(self.theta):
            self.theta = np.concatenate([self.theta, np.full(end - len(self.theta),
                                                             self.theta[-1])])
        self.theta[k0:end] = th
        self._law = None

    @property
    def law(self) -> "fishocp.tail.PiecewiseCubic":  # noqa: F821 - the servo model's spline
        if self._law is None:
            self._law = servo_law(self.t, self.theta)
        return self._law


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
        from .api import load_result
        from .errors import ProblemError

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
        from .constraints import of_tank
        # the constraints stated as rows (the obstacles); the walls, box bounds in the plan's
        # NLP, are the re-plan's rows on X, Y below, from the same allowed region
        self._constraints = [c for c in of_tank(self.tank) if not c.state_bounds(0.0)]
        # the reference: the plan's own motion (within the tolerance of the path where it is
        # scored, and the model's own motion before): on the model fish the plan's tail
        # tracks it exactly, so the re-plan corrects only what the model gets wrong
        self._ref_t = np.arange(0.0, self.plan_s + 1e-9, REFERENCE_STEP_S)
        s = result.sample(self._ref_t)
        self._ref = np.vstack([s[k] for k in ("X", "Y", "psi", "v_cx", "v_cy", "omega_z")])
        from .servo import frame_times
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
        from .ocp import LIMIT_BACKOFF as back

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
        from .errors import ProblemError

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
        x = x0
        res, positions = [], []
        g, lbg, ubg = [], [], []
        for k in range(n):
            x = self._rk4(x, thv[3 * k:3 * k + 3], thddv[3 * k:3 * k + 3], h, dist)
            positions.append(x[:2])
            sc = wt[k] / (self.tolerance * math.sqrt(n))
            res += [(x[0] - ref[0, k]) * sc, (x[1] - ref[1, k]) * sc,
                    (x[2] - ref[2, k]) * HEADING_ARM_M * sc]
            if self.tank is not None:
                a0, a1, b0, b1 = self.tank.allowed
                g += [x[0], x[1]]
                lbg += [a0, b0]
                ubg += [a1, b1]
                for c in self._constraints:       # the obstacles (fishocp.constraints)
                    row, lo, hi = c.nlp_rows(x[0], x[1], 0.0)
                    g.append(row)
                    lbg.append(lo)
                    ubg.append(hi)
        # the limits at every frame of the horizon and between them
        fth, fthd, fthdd = tail(self._limit_tau, PF, zb, za)
        nfr = len(self._limit_tau)
        g.append(fth)
        lbg += [self.stall[0]] * nfr
        ubg += [self.stall[1]] * nfr
        if self.max_rate is not None:
            g.append(fthd)
            lbg += [-self.max_rate] * nfr
            ubg += [self.max_rate] * nfr
        if self.max_accel is not None:
            g.append(fthdd)
            lbg += [-self.max_accel] * nfr
            ubg += [self.max_accel] * nfr
        # the frames after the horizon (the plan's tail with the correction held: what runs
        # if the next re-plans miss) inside the limits too: with ext = [max θ_p, min θ_p,
        # max |θ̇_p|, max |θ̈_p|] over the rest of the plan, linear in the held coefficients
        ext = ca.SX.sym("ext", 4)
        be, ae = zb[nf - 1], za[nf - 1]
        g += [(1 + ae) * ext[0] + be, (1 + ae) * ext[1] + be]
        lbg += [-ca.inf, self.stall[0]]
        ubg += [self.stall[1], ca.inf]
        if self.max_rate is not None:
            g.append((1 + ae) * ext[2])
            lbg.append(-ca.inf)
            ubg.append(self.max_rate)
        if self.max_accel is not None:
            g.append((1 + ae) * ext[3])
            lbg.append(-ca.inf)
            ubg.append(self.max_accel)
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
        self._solver = GaussNewton(w, p, r, gg)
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
        """Re-plans, their compute time [s] (median, p95, max), deadline misses, failures."""
        rt = np.array(self.replan_times) if self.replan_times else np.zeros(1)
        return {"replans": self.replans, "deadline_misses": self.deadline_misses,
                "failures": self.failures,
                "replan_time_s": {"median": float(np.median(rt)),
                                  "p95": float(np.percentile(rt, 95)), "max": float(rt.max())}}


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


# ============================================================================ the study
@dataclass
class ClosedLoopResult(Sampled):
    """What :func:`closed_loop` found: the true fish's motion closed and open loop, the
    frames it executed, the camera's measurements and the controller's record.

    Samples as every result does (:meth:`fishocp.results.Sampled.sample`): the true fish's
    state closed loop and the executed tail (:data:`fishocp.results.STATE_SAMPLES`),
    X_open, Y_open (the same fish open loop), X_desired, Y_desired and deviation_m; exact at
    the record's times ``t``, between them not-a-knot cubic splines through the record (the
    tail: the servo's own spline through the executed frames).
    """

    status: str
    message: str
    summary: dict
    t: np.ndarray                       # [s] the record's times (>= 50 Hz)
    x: np.ndarray                       # true fish closed loop (len(t), 6)
    x_open: np.ndarray                  # the same fish open loop
    desired: tuple                      # (X, Y) desired at t (NaN where unscored)
    theta: np.ndarray                   # executed servo angle at t [rad]
    frames_t: np.ndarray
    frames_theta_deg: np.ndarray
    camera: np.ndarray                  # (n, 5): t, X, Y, psi, delivered at
    replans: list = field(default_factory=list)

    names = STATE_SAMPLES + ("X_open", "Y_open", "X_desired", "Y_desired", "deviation_m")

    @property
    def success(self) -> bool:
        return self.status != "failed"

    @property
    def feasible(self) -> bool:
        return self.status == "within_tolerance"

    def _sample(self, t, extrapolate):
        from scipy.interpolate import CubicSpline

        if self.x is None:
            raise ValueError(f"a failed closed loop has nothing to sample ({self.message})")
        tc = np.clip(t, self.t[0], self.t[-1])
        i = np.clip(np.searchsorted(self.t, tc), 0, len(self.t) - 1)
        exact = self.t[i] == tc
        Xd, Yd = self.desired

        def at(values):
            values = np.asarray(values, float)
            ok = np.isfinite(values)
            between = (CubicSpline(self.t[ok], values[ok])(tc) if ok.sum() >= 4 else
                       np.interp(tc, self.t[ok], values[ok]) if ok.any() else
                       np.full(len(tc), np.nan))
            return np.where(exact, values[i], between)

        out = {n: at(self.x[:, k]) for k, n in enumerate(STATE_NAMES)}
        law = servo_law(self.frames_t, np.radians(self.frames_theta_deg))
        out.update(theta=law.theta(tc), theta_dot=law.theta_dot(tc),
                   theta_ddot=law.theta_ddot(tc), X_open=at(self.x_open[:, 0]),
                   Y_open=at(self.x_open[:, 1]))
        xd, yd = np.asarray(Xd, float)[i], np.asarray(Yd, float)[i]
        out["X_desired"] = np.where(exact, xd, at(Xd))
        out["Y_desired"] = np.where(exact, yd, at(Yd))
        out["deviation_m"] = np.hypot(out["X"] - out["X_desired"], out["Y"] - out["Y_desired"])
        return out

    def to_dict(self) -> dict:
        """The closed loop as plain JSON data (strict), what :meth:`from_dict` rebuilds it
        from: ``result``, ``status``, ``message``, ``summary`` and the record's arrays (the
        true fish closed and open loop, the desired path, the executed frames, the camera's
        measurements, the re-plans' log)."""
        from .folders import to_jsonable

        return to_jsonable({
            "result": "ClosedLoopResult", "status": self.status, "message": self.message,
            "summary": self.summary, "t": self.t, "x": self.x, "x_open": self.x_open,
            "desired": None if self.desired is None else [list(d) for d in self.desired],
            "theta": self.theta, "frames_t": self.frames_t,
            "frames_theta_deg": self.frames_theta_deg,
            "camera": None if self.camera is None else np.asarray(self.camera).tolist(),
            "replans": self.replans})

    @classmethod
    def from_dict(cls, data: dict) -> "ClosedLoopResult":
        """The closed loop :meth:`to_dict` wrote (possibly through JSON); ProblemError for
        a dict that is not one."""
        from .errors import ProblemError

        if not isinstance(data, dict) or data.get("result") != "ClosedLoopResult":
            raise ProblemError(None, "result", "must be a ClosedLoopResult's to_dict()")

        def arr(v):
            return None if v is None else np.array(
                [[np.nan if e is None else e for e in r] if isinstance(r, list) else
                 (np.nan if r is None else r) for r in v], float)

        desired = data.get("desired")
        return cls(data["status"], data["message"], dict(data["summary"]), arr(data["t"]),
                   arr(data["x"]), arr(data["x_open"]),
                   None if desired is None else (arr(desired[0]), arr(desired[1])),
                   arr(data["theta"]), arr(data["frames_t"]), arr(data["frames_theta_deg"]),
                   arr(data["camera"]), list(data.get("replans") or []))


def true_fish(base: FishParams, fish=None) -> FishParams:
    """The true fish: ``base`` (the plan's) with the fields of ``fish`` changed — a
    :class:`FishParams` as it is, or a mapping ``{"C_D": 2.074}`` (keys with or without
    ``fish.``; values numbers > 0); ProblemError naming the key otherwise."""
    import dataclasses

    from .errors import ProblemError

    if fish is None:
        return base
    if isinstance(fish, FishParams):
        return fish
    names = {f.name for f in dataclasses.fields(FishParams)}
    changes = {}
    for key, value in dict(fish).items():
        name = str(key).removeprefix("fish.")
        if name not in names:
            raise ProblemError(None, "--fish", f"{key}: not a fish parameter; allowed: "
                               f"{', '.join('fish.' + n for n in sorted(names))}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if isinstance(value, bool) or not math.isfinite(v) or v <= 0:
            raise ProblemError(None, "--fish", f"{key}: must be a number > 0, got {value!r}")
        changes[name] = v
    return dataclasses.replace(base, **changes)


def closed_loop(result, *, fish=None, camera: Camera | None = None,
                replan_hz: float = REPLAN_HZ, horizon_s: float = HORIZON_S,
                lead_s: float = LEAD_S, record_hz: float = 100.0,
                controller=None) -> ClosedLoopResult:
    """The plan with the controller in the loop, on a "true" fish.

    Parameters
    ----------
    result : SolveResult or path-like
        The plan (its model is the controller's).
    fish : FishParams or dict, optional
        The true fish: its parameters, or the plan's fish with these fields changed (e.g.
        ``{"C_D": 2.074}``).
    camera : Camera, optional
        Its rate, latency and noise (default the paper's 30 Hz, 0.1 s, 1 mm).
    replan_hz, horizon_s, lead_s : float
        The controller's (:class:`Controller`).
    record_hz : float
        The rate of the record [Hz] (at least 50).
    controller : type, optional
        The controller's class (default :class:`Controller`): a subclass that re-plans its
        own way overrides :meth:`Controller.replan` and keeps the estimator, the frame
        buffer, the deadline and the counts (benchmarks/closed_loop.py puts do-mpc there).

    Returns
    -------
    ClosedLoopResult
        status "within_tolerance" | "outside_tolerance" | "failed" (the true fish could not
        be simulated).

    Raises
    ------
    ProblemError
        A plan without a tail, a fish key that is not a parameter or not > 0, controller
        options out of range (:meth:`Controller.check_options`), before any work.
    """
    from .simulate import simulate

    ctrl = (controller or Controller)(result, replan_hz=replan_hz, horizon_s=horizon_s,
                                      lead_s=lead_s, camera=camera)
    cam = ctrl.camera
    res = ctrl.result
    problem = res.problem
    base = problem.fish
    true = true_fish(base, fish)
    model = FishModel(true)
    step = _rk4_step(model)
    T = ctrl.plan_s
    rng = np.random.default_rng(cam.seed)
    t_cam = np.arange(0.0, T + 1e-9, 1.0 / cam.rate_hz)
    deliver = t_cam + cam.latency_s
    x0 = np.asarray(res.initial_state, float)
    record_t = np.arange(0.0, T + 1e-9, 1.0 / max(record_hz, 50.0))
    cmd0 = ctrl.initial_command()
    # events: camera exposures and deliveries; between them the true fish is integrated
    # (RK4, RECORD_STEP_S) under the frames the servo holds at that moment
    events = sorted([(tc, 0, i) for i, tc in enumerate(t_cam)] +
                    [(td, 1, i) for i, td in enumerate(deliver) if td <= T] +
                    [(tr, 2, i) for i, tr in enumerate(record_t)])
    x, t_now = x0.copy(), 0.0
    xr = np.zeros((len(record_t), NX))
    true_at, meas = {}, []
    for te, kind, i in events:
        if te > t_now:
            x = _integrate(step, ctrl.buffer.law, x, t_now, te)
            t_now = te
            if not np.all(np.isfinite(x)):
                return ClosedLoopResult("failed", "the true fish could not be simulated (not "
                                        "finite)", {}, record_t, None, None, None, None, None,
                                        None, None)
        if kind == 2:
            xr[i] = x
        elif kind == 0:
            true_at[i] = x.copy()
        else:
            s_ = true_at[i]
            z = (s_[0] + rng.normal(0, cam.noise_m), s_[1] + rng.normal(0, cam.noise_m),
                 s_[2] + rng.normal(0, cam.psi_noise))
            meas.append((t_cam[i], *z, te))
            ctrl.update(t_cam[i], *z, now=te)       # a re-plan's frames go into the buffer
    # open loop: the plan's frames on the same fish
    open_ = simulate(model, servo_law(np.arange(len(cmd0.theta_deg)) / ctrl.rate_hz,
                                      np.radians(cmd0.theta_deg)), x0, record_t)
    Xd, Yd = res.desired(record_t)
    dev = np.hypot(xr[:, 0] - Xd, xr[:, 1] - Yd)
    dev_open = np.hypot(open_.x[:, 0] - Xd, open_.x[:, 1] - Yd) if open_.success else \
        np.full(len(record_t), np.nan)
    scored = np.isfinite(dev)
    mx = float(np.max(dev[scored])) if scored.any() else 0.0
    rms = float(np.sqrt(np.mean(dev[scored] ** 2))) if scored.any() else 0.0
    mo = float(np.nanmax(dev_open)) if scored.any() else 0.0
    tol = problem.tolerance_m
    within = mx <= tol
    st = ctrl.stats()
    summary = {
        "command": "closed-loop", "plan": problem.name, "fishocp_version": _version(),
        "max_deviation_m": mx, "rms_deviation_m": rms,
        "time_of_max_deviation_s": float(record_t[np.nanargmax(np.where(scored, dev, -1))])
        if scored.any() else None,
        "open_loop_max_deviation_m": mo, "tolerance_m": tol, "within_tolerance": bool(within),
        **st, "replan_hz": ctrl.replan_hz, "horizon_s": ctrl.horizon_s, "lead_s": ctrl.lead_s,
        "camera": cam.to_dict(), "true_fish": true.as_dict(), "model_fish": base.as_dict(),
        "frames": int(len(ctrl.buffer.theta)), "frame_rate_hz": ctrl.rate_hz,
        "runup_s": res.runup_s, "plan_s": T}
    status = "within_tolerance" if within else "outside_tolerance"
    msg = (f"closed loop: largest deviation {mx * 1e3:.3g} mm "
           f"({'within' if within else 'outside'} the {tol * 1e3:g} mm tolerance), open loop "
           f"{mo * 1e3:.3g} mm; {st['replans']} re-plans, {st['deadline_misses']} deadline "
           f"misses")
    if st["failures"]:          # re-plans that were made but not sent: say how many
        msg += (f", {st['failures']} not sent (their constraints, the tail's limits or the "
                "tank's walls, could not be kept from the estimated state)")
    summary.update(status=status, message=msg)
    law = ctrl.buffer.law
    tt = np.linspace(0.0, T, max(2, int(T * 1000) + 1))
    tail = problem.tail
    summary["executed_tail"] = {
        "max_abs_theta_deg": float(np.degrees(np.max(np.abs(law.theta(tt))))),
        "max_abs_theta_dot_deg_s": float(np.degrees(np.max(np.abs(law.theta_dot(tt))))),
        "max_abs_theta_ddot_deg_s2": float(np.degrees(np.max(np.abs(law.theta_ddot(tt))))),
        "limits": {"stall_deg": [math.degrees(tail.stall_min), math.degrees(tail.stall_max)],
                   "max_rate_deg_s": None if tail.max_rate is None else
                   math.degrees(tail.max_rate),
                   "max_accel_deg_s2": None if tail.max_accel is None else
                   math.degrees(tail.max_accel)},
        "margins_kept": ctrl.limit_margins}
    theta = law.theta(record_t)
    return ClosedLoopResult(status, msg, summary, record_t, xr, open_.x, (Xd, Yd), theta,
                            ctrl.buffer.t, np.degrees(ctrl.buffer.theta), np.array(meas),
                            ctrl.log)


#: the true fish's integration step [s]: RK4's error at 2 ms on this motion is below 1e-9 m
RECORD_STEP_S = 0.002


def _rk4(f, x, th, thdd, dt):
    """One RK4 step of ẋ = f(x, θ, θ̈) from ``x`` over ``dt``, θ and θ̈ given at t, t + dt/2
    and t + dt (symbolic)."""
    k1 = f(x, th[0], thdd[0])
    k2 = f(x + 0.5 * dt * k1, th[1], thdd[1])
    k3 = f(x + 0.5 * dt * k2, th[1], thdd[1])
    k4 = f(x + dt * k3, th[2], thdd[2])
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _rk4_step(model: FishModel) -> ca.Function:
    """One RK4 step x(t) -> x(t + dt) of the model under θ, θ̈ at t, t + dt/2, t + dt."""
    x = ca.SX.sym("x", NX)
    th, thdd, dt = ca.SX.sym("th", 3), ca.SX.sym("thdd", 3), ca.SX.sym("dt")
    return ca.Function("rk4", [x, th, thdd, dt], [_rk4(model.f, x, th, thdd, dt)])


def _integrate(step, law, x, t0: float, t1: float) -> np.ndarray:
    """The state ``x`` at ``t0`` moved to ``t1`` [s] by RK4 steps of at most
    :data:`RECORD_STEP_S` under the tail ``law``."""
    n = max(1, int(math.ceil((t1 - t0) / RECORD_STEP_S - 1e-9)))
    h = (t1 - t0) / n
    tt = t0 + h * np.arange(2 * n + 1) / 2
    th, thdd = law.theta(tt), law.theta_ddot(tt)
    for k in range(n):
        x = np.array(step(x, th[2 * k:2 * k + 3], thdd[2 * k:2 * k + 3], h)).ravel()
    return x


def _version() -> str:
    from ._version import __version__
    return __version__


#: closed_loop.csv's columns
CLOSED_LOOP_COLUMNS = ("t", "X", "Y", "psi", "X_desired", "Y_desired", "deviation_m",
                       "theta_deg", "X_open", "Y_open", "deviation_open_m")


def write_closed_loop(cl: ClosedLoopResult, out, *, plots: bool = True,
                      figures=("png",)) -> Path:
    """The closed loop's folder ``out``: closed_loop.csv (the true fish at the record's
    rate, the desired path, the deviation, the executed servo angle, the same fish open
    loop), servo_executed.csv (the frames the servo executed, servo.csv's format),
    camera.csv (the measurements as delivered), replans.csv (each re-plan: when, its
    frames' start, compute time, status, the estimate), closed_loop.json and
    closed_loop.png.  Written atomically (fishocp.folders); returns the folder."""
    from .csvio import write_csv
    from .folders import staged_dir, write_summary

    out = Path(out)
    with staged_dir(out, command="closed-loop") as tmp:
        Xd, Yd = cl.desired
        dev = np.hypot(cl.x[:, 0] - Xd, cl.x[:, 1] - Yd)
        dev_o = np.hypot(cl.x_open[:, 0] - Xd, cl.x_open[:, 1] - Yd)
        write_csv(tmp / "closed_loop.csv", list(CLOSED_LOOP_COLUMNS),
                  [cl.t, cl.x[:, 0], cl.x[:, 1], cl.x[:, 2], Xd, Yd, dev,
                   np.degrees(cl.theta), cl.x_open[:, 0], cl.x_open[:, 1], dev_o])
        write_csv(tmp / "servo_executed.csv", ["t", "theta_deg"],
                  [cl.frames_t, cl.frames_theta_deg])
        cam = cl.camera if len(cl.camera) else np.zeros((0, 5))
        write_csv(tmp / "camera.csv", ["t", "X", "Y", "psi", "received_s"],
                  [cam[:, i] for i in range(5)])
        rows = cl.replans
        # each re-plan's compute time is the machine's: in run.json, not in replans.csv
        names = ["t", "t0", "iterations", "missed", "predicted_deviation_m"]
        cols = [np.array([float(r.get(k, np.nan)) if k != "missed" else float(bool(r.get(k)))
                          for r in rows]) for k in names]
        est = np.array([r["state"] for r in rows]) if rows else np.zeros((0, NX))
        fish_keys = list(rows[0]["fish"]) if rows else []
        fish = [np.array([r["fish"][k] for r in rows]) for k in fish_keys]
        status = [r["status"] for r in rows]
        header = names + ["status"] + [f"{k}_estimated" for k in
                                       ("X", "Y", "psi", "v_cx", "v_cy", "omega_z")] + \
            [f"{k}_estimated" for k in fish_keys]
        lines = [",".join(header)]
        for i in range(len(rows)):
            vals = [c[i] for c in cols]
            lines.append(",".join([*(("" if v != v else f"{v:.9g}") for v in vals), status[i],
                                   *(f"{v:.9g}" for v in est[i]),
                                   *(f"{f[i]:.9g}" for f in fish)]))
        (tmp / "replans.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
        write_summary(tmp, cl.summary, "closed_loop.json",
                      {"replans_compute_s": [float(r.get("compute_s", np.nan)) for r in rows]})
        if plots:
            from . import plots as pl

            pl.save(pl.closed_loop_figure(cl), tmp / "closed_loop.png", figures)
    return out
