"""The direct-collocation NLP: the inverse problem of section III.B made rigorous.

Three things are kept apart, as in rockit:

* :class:`OcpProblem` — what to achieve: the fish, horizon, desired path, tolerance, initial
  state, tail limits and the tail parametrisation.
* :class:`Transcription` — how to discretise: orthogonal collocation (degree, scheme, number of
  intervals) of the body states and of the tail profile, built once as a CasADi NLP.
* :func:`solve_nlp` — how to solve: Ipopt with options.

Decision variables (columns are the interval starts and collocation points, in order):

* body states [X, Y, ψ, v_cx, v_cy, ω_z] (fishocp.model's table);
* for the ``free`` tail law, the coefficients of a clamped cubic B-spline θ(t) whose
  breakpoints are ``knot_spacing`` s apart *independently of the state grid*
  (:func:`knot_times`), so that refining the state grid only buys accuracy and converges to
  one tail; θ(t) is C² (θ̈ continuous, the jerk piecewise constant), exactly what the servo is
  given and what the re-simulation integrates.  For the ``sinusoid`` law (6), its parameters
  [θ0, A, f, φ], each fixed or free; with the offset and/or amplitude ``varying``, the
  coefficients of cubic B-splines θ0(t), A(t) with breakpoints every ``knot_spacing`` s
  (:class:`~fishocp.tail.ModulatedSinusoid`).  A spline is linear in its coefficients and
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
:data:`BERNSTEIN_PIECE_S` long, :func:`~fishocp.tail.bernstein_points`) are bounded — a
sufficient condition (a cubic lies within the hull of its Bernstein coefficients) that is
tight to O(piece²).  For a varying offset or amplitude the limited quantities are the
envelope bounds |θ̇| <= |θ0'| + |A'| + A·2πf (each sign combination a smooth inequality;
likewise |θ̈|).  The limits are tightened by :data:`LIMIT_BACKOFF` so that Ipopt's
constraint tolerance and the servo's interpolation of its frames stay inside the true limits,
which the certificate (:mod:`fishocp.certificate`) checks exactly.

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

import contextlib
import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from . import budget as B
from . import interrupt
from .collocation import Collocation
from .model import NX, FishModel
from .paths import Geometry, Path, PathSample
from .spec import ROUND_EPS, TIME_EPS_S, LawSpec, TankSpec
from .tail import (Joined, PiecewiseCubic, Sinusoid, bernstein_points,
                   bspline_derivative_matrix, bspline_design, bspline_fit, fade_in)
# the tail law in the NLP: one class per kind (fishocp.tailparam); its constants are
# fishocp.ocp's too
from .tailparam import (BERNSTEIN_PIECE_S, REG_WEIGHT, SIN_PARAMS,  # noqa: F401
                        VARYING_ROWS, _to_dm, parametrisation, spline_limit_rows, spline_rows)
#: box on the body velocities [v_cx, v_cy, omega_z]: BOX_FACTOR x the largest the fish reaches
#: with its fullest stroke (:attr:`OcpProblem.swim_envelope`).  Without it Ipopt found, in the
#: unscored lead-in of a free initial state, v_cy = 485 m/s (a circle) and 885 m/s (a
#: figure-eight): an ODE stiff far beyond the grid, whose collocation equations have spurious
#: roots.  The start of the lead-in is held inside the envelope itself, so "already swimming"
#: means a state a swimming fish has, not a violent start that 2 s of drag erase.
BOX_FACTOR = 2.0
FREQ_BOUNDS_HZ = (0.2, 5.0)
#: the tail limits the NLP states, tightened from the problem's by these fractions (of half
#: the stall range, of the rate and of the acceleration limit): above Ipopt's constraint
#: tolerance, and above what a not-a-knot spline through 50 Hz frames of a 1 Hz, 15° stroke
#: departs from the plan (θ 2e-7 rad, θ̇ 4e-5 and θ̈ 1.3e-3 of their peaks).
LIMIT_BACKOFF = {"stall": 2e-5, "rate": 1e-3, "accel": 5e-3}
#: how long the fish swims from rest with the fullest stroke to find its envelope [s]
FULL_STROKE_S = 30.0
#: weight of the mean square in the minimax objective (both in tolerance² units)
MINIMAX_MS_WEIGHT = 0.05


#: the weight of the tail-out (OcpProblem.tail_out, method.tail_out_s) in the objective,
#: against 1 over the horizon: enough to keep the last stroke from swinging to a limit or
#: collapsing, little enough that a path continued in a straight line does not pull a plan
#: that follows a swimmable track (0.1: the round trip of a simulated track within 0.1 mm)
TAIL_OUT_WEIGHT = 0.1
#: the tank's walls in the NLP are this much inside the allowed region [m], so that the
#: re-simulated fish (within a tenth of the tolerance of the plan after refinement, 1 mm by
#: default) between the collocation points still keeps the margin the certificate checks
WALL_BACKOFF_M = 1e-3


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
    knot_spacing: float = 0.1          # s between the free tail's B-spline breakpoints
    minimax: bool = False              # objective: the largest deviation (epigraph)
    tank: TankSpec | None = None       # the walls the centre of mass stays inside
    constraints: tuple = ()            # path constraints (fishocp.constraints): obstacles
    score_from: float = 0.0            # s: the deviation is scored from here (after a run-up)
    rest_start: bool = False           # the tail at rest (θ = θ̇ = θ̈ = 0) at the grid start
    geometry: Geometry | None = None   # free timing: the curve, by arc length
    speed_range: tuple = (0.0, 0.1)    # free timing: progression speed bounds [m/s]
    reach_end: bool = True             # free timing: the curve's end is reached by the horizon
    tail_out: float = 0.0              # s scored past the horizon along the path continued
    end_rest: bool = False             # the tail at rest (θ = θ̇ = θ̈ = 0) at the horizon
    grid_pad: float = 0.0              # s of unscored grid after the tail-out (knot alignment)

    @property
    def grid_end(self) -> float:
        """The end of the NLP's grid [s]: the horizon, the tail-out after it (scored, the
        path continued; the plan, its verdict and its servo frames end at the horizon) and the
        pad that ends the grid on a breakpoint of the free tail (unscored,
        :func:`aligned_to_knots`)."""
        return self.horizon + self.tail_out + self.grid_pad

    @property
    def free_tail(self) -> bool:
        return self.law.type == "free"

    def limit_bounds(self) -> tuple:
        """The bounds the NLP keeps on the tail: (stall lower, stall upper, rate or None,
        acceleration or None) [rad, rad/s, rad/s²], each limit tightened by
        :data:`LIMIT_BACKOFF` (the stall's by a fraction of half its range)."""
        lo, hi = self.stall
        b = LIMIT_BACKOFF["stall"] * 0.5 * (hi - lo)
        return (lo + b, hi - b,
                None if self.max_rate is None else self.max_rate * (1 - LIMIT_BACKOFF["rate"]),
                None if self.max_accel is None else
                self.max_accel * (1 - LIMIT_BACKOFF["accel"]))

    def limit_scales(self) -> dict:
        """Each tail limit by its problem key: (its scale, the back-off the NLP keeps from it)
        [deg, deg/s, deg/s²]; the scale: the stall bounds' half range, the rate or the
        acceleration limit itself."""
        lo_b, hi_b, r_b, a_b = self.limit_bounds()
        half = 0.5 * math.degrees(self.stall[1] - self.stall[0])
        stall = (half, math.degrees(lo_b - self.stall[0]))
        out = {"tail.stall_deg (max)": stall, "tail.stall_deg (min)": stall}
        if self.max_rate is not None:
            out["tail.max_rate_deg_s"] = (math.degrees(self.max_rate),
                                          math.degrees(self.max_rate - r_b))
        if self.max_accel is not None:
            out["tail.max_accel_deg_s2"] = (math.degrees(self.max_accel),
                                            math.degrees(self.max_accel - a_b))
        return out

    @property
    def runup(self) -> float:
        """Length [s] of the run-up from rest before the scored path (0: none)."""
        return self.score_from if self.rest_start else 0.0

    @property
    def runup_spline(self) -> bool:
        """A sinusoid law after a run-up: the run-up's tail is a B-spline of its own, starting
        at rest and joining the law C² at :attr:`runup` (a free tail is one B-spline
        throughout, starting at rest)."""
        return self.runup > 0 and not self.free_tail

    @property
    def free_timing(self) -> bool:
        return self.geometry is not None

    @cached_property
    def nominal_speed(self) -> float:
        """Free timing: the constant progression speed [m/s] the initial guess swims the curve
        at: 0.6 × the fish's full-stroke top speed (:attr:`top_speed`), at least what reaches
        the end by the horizon, within ``speed_range``."""
        lo, hi = self.speed_range
        need = (self.geometry.length / max(self.horizon - self.score_from, 1e-9)
                if self.reach_end else 0.0)
        return float(min(hi, max(lo, need, 0.6 * self.top_speed)))

    @property
    def full_stroke(self):
        """The fish swimming from rest for :data:`FULL_STROKE_S` with the fullest stroke the
        limits allow (a Trajectory; :func:`full_stroke`, shared by the problem's variants)."""
        return full_stroke(self.model, tuple(self.stall), self.max_rate, self.max_accel,
                           self.frequency_guess)

    @cached_property
    def swim_envelope(self) -> np.ndarray:
        """Largest |v_cx| [m/s], |v_cy| [m/s], |omega_z| [rad/s] of :attr:`full_stroke`."""
        return np.abs(self.full_stroke.x[:, 3:6]).max(axis=0)

    @cached_property
    def top_speed(self) -> float:
        """The fish's mean progression speed [m/s] with the fullest stroke, once settled: the
        distance its centre of mass covers per stroke period, averaged over the last third of
        :attr:`full_stroke`."""
        r = self.full_stroke
        n = int(round(1.0 / self.frequency_guess / 0.01))
        i0 = int(len(r.t) * 2 / 3)
        d = np.hypot(r.x[i0 + n:, 0] - r.x[i0:-n, 0], r.x[i0 + n:, 1] - r.x[i0:-n, 1])
        return float(d.mean() * self.frequency_guess)

    @property
    def varying(self) -> tuple[str, ...]:
        """Sinusoid parameters that are splines in time ('offset', 'amplitude')."""
        return () if self.free_tail else self.law.varying

    @property
    def spline_names(self) -> tuple[str, ...]:
        """The B-splines among the decision variables: 'theta' (the free tail) or the varying
        sinusoid parameters (:attr:`fishocp.tailparam.TailParametrisation.spline_names`)."""
        return parametrisation(self).spline_names

    @cached_property
    def scales(self) -> dict:
        f = self.frequency_guess
        half = 0.5 * (self.stall[1] - self.stall[0])
        w = 2 * math.pi * f
        if self.free_timing:
            sx, sy = self.geometry.point(np.linspace(0, self.geometry.length, 201))
            extent = float(max(np.ptp(sx), np.ptp(sy), 0.05))
            v = max(min(self.speed_range[1], 0.05), 0.005)
        else:
            ps = self.path(np.linspace(self.score_from, self.horizon, 201))  # the scored part
            speed = float(np.mean(np.hypot(ps.X_dot, ps.Y_dot)))
            extent = float(max(np.ptp(ps.X), np.ptp(ps.Y), 0.05))
            v = max(speed, 0.005)
        return {"x": np.array([extent, extent, 1.0, v, v, 0.5]),
                "z": np.array([half, half * w, half * w ** 2]),
                "jerk": half * w ** 3,
                "p": np.array([half, half, f, 1.0]),
                "acc": half * w ** 2,
                "s": max(self.geometry.length, 0.05) if self.free_timing else 1.0}


def full_stroke_amplitude(half: float, frequency: float, max_rate, max_accel) -> float:
    """The largest amplitude [rad] of (6) at ``frequency`` [Hz] inside half the stall range
    ``half`` [rad], the servo's rate limit [rad/s] (A·2πf) and the acceleration limit
    [rad/s²] (A·(2πf)²); None: no such limit."""
    w = 2 * math.pi * frequency
    A = half
    if max_rate is not None:
        A = min(A, max_rate / w)
    if max_accel is not None:
        A = min(A, max_accel / w ** 2)
    return A


@functools.lru_cache(maxsize=8)
def full_stroke(model: FishModel, stall: tuple, max_rate, max_accel, frequency: float):
    """The fish swimming from rest for :data:`FULL_STROKE_S` with the fullest stroke the
    limits allow: (6) with θ0 at mid-stall, A = half the stall range (or less, for the servo
    speed and acceleration limits) at the tail frequency [Hz] (a Trajectory).  Cached: the
    study's variants of one problem (its sinusoid stage, minimax) share it."""
    from .simulate import simulate

    lo, hi = stall
    A = full_stroke_amplitude(0.5 * (hi - lo), frequency, max_rate, max_accel)
    t = np.arange(0.0, FULL_STROKE_S + TIME_EPS_S, 0.01)
    return simulate(model, Sinusoid(0.5 * (lo + hi), A, frequency), np.zeros(6), t)


def aligned_to_knots(ocp: OcpProblem) -> OcpProblem:
    """A free tail's problem whose NLP grid starts and ends on the tail's breakpoints: the
    lead-in of a free initial state lengthened to a whole number of breakpoint intervals, and
    the grid padded (unscored, :attr:`OcpProblem.grid_pad`) to the breakpoint after the
    tail-out.  With whole breakpoint intervals per collocation interval (:func:`grid_intervals`)
    θ(t) is one cubic on every interval, as the collocation polynomial assumes: with
    breakpoints inside the intervals the optimiser found plans 4.3 mm from an 8 cm circle that
    re-simulated 238 mm off (0.04 s breakpoints on 0.1 s intervals); aligned, the plan and its
    re-simulation agreed to 0.2 mm.  Other laws are returned as they are."""
    if not ocp.free_tail:
        return ocp
    s = ocp.knot_spacing
    lead = s * math.ceil(ocp.lead_in / s - ROUND_EPS) if ocp.lead_in > 0 else 0.0
    end = ocp.horizon + ocp.tail_out
    pad = s * math.ceil(end / s - ROUND_EPS) - end
    return dataclasses.replace(ocp, lead_in=lead, grid_pad=max(pad, 0.0))


def grid_intervals(ocp: OcpProblem, intervals_per_s: float) -> int:
    """Collocation intervals of the NLP's grid at ``intervals_per_s``: for a free tail a whole
    number of them on every breakpoint interval (at least one: the grid is never coarser than
    the tail), else that many per second of the grid."""
    span = ocp.grid_end + ocp.lead_in
    if ocp.free_tail:
        knots = max(1, round(span / ocp.knot_spacing))
        return knots * max(1, math.ceil(intervals_per_s * ocp.knot_spacing - ROUND_EPS))
    return math.ceil(span * intervals_per_s - ROUND_EPS)


# ============================================================================ how to discretise
def knot_times(ocp: OcpProblem) -> np.ndarray:
    """Breakpoints [s] of the decision B-splines (none without one).

    * Free tail: the multiples of ``ocp.knot_spacing`` that cover the grid [−lead_in,
      horizon] — anchored at t = 0 and independent of the state grid, so that servo frames at
      a rate whose period divides the spacing reproduce θ(t) exactly (a not-a-knot spline
      through samples of a cubic spline whose breakpoints are among the samples is that spline).
    * Varying offset/amplitude: every ``law.knot_spacing`` s (or closer) over the whole grid,
      lead-in included.
    """
    return parametrisation(ocp).knots(ocp)


def runup_knots(ocp: OcpProblem) -> np.ndarray:
    """Breakpoints [s] of the run-up's own tail B-spline (a sinusoid law after a run-up):
    [0, runup] split into pieces of at most ``ocp.knot_spacing``; none without one."""
    if not ocp.runup_spline:
        return np.zeros(0)
    n = max(2, math.ceil(ocp.runup / ocp.knot_spacing - ROUND_EPS))
    return np.linspace(0.0, ocp.runup, n + 1)


#: breakpoint spacing of the progress s(t) of a free timing [s]: the speed along the path is
#: a C¹ quadratic spline that changes its slope once a second, far slower than the stroke
PROGRESS_KNOT_S = 1.0


def progress_knots(ocp: OcpProblem) -> np.ndarray:
    """Breakpoints [s] of the progress B-spline s(t) of a free timing over the scored part
    [score_from, horizon]; none for a fixed timing."""
    if not ocp.free_timing:
        return np.zeros(0)
    n = max(2, math.ceil((ocp.horizon - ocp.score_from) / PROGRESS_KNOT_S - ROUND_EPS))
    return np.linspace(ocp.score_from, ocp.horizon, n + 1)


def variable_sizes(ocp: OcpProblem, grid: "Grid") -> dict:
    """Number of NLP variables per block of the layout (the NLP need not be built): body
    states, sinusoid parameters, B-spline coefficients (the law's, the run-up's, the
    progress'), the epigraph variable."""
    npts = grid.intervals * (grid.degree + 1) + 1
    nk = len(knot_times(ocp))
    nr, ns = len(runup_knots(ocp)), len(progress_knots(ocp))
    return {"x": NX * npts, "p": 4, "q": len(ocp.spline_names) * (nk + 2 if nk else 0),
            "r": nr + 2 if nr else 0, "s": ns + 2 if ns else 0,
            "e": 1 if ocp.minimax else 0}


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
        """The desired point at times ``t`` [s] as a :class:`~fishocp.paths.PathSample`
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
        (:meth:`fishocp.tailparam.FreeSpline.coefs_of`)."""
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

    def active_limits(self, w, rel: float) -> list[str]:
        """Names of the tail limits whose constraints (at some instant) are within ``rel`` of
        the NLP's bound, relative to the limit's scale (the half stall range, the rate or
        acceleration limit)."""
        g = np.array(self.g_fun(w)).ravel()
        out = []
        for name, sl, scale in self.limit_blocks:
            gi, lo, hi = g[sl], self.lbg[sl], self.ubg[sl]
            at_lo = np.isfinite(lo) & (gi <= lo + rel * scale)
            at_hi = np.isfinite(hi) & (gi >= hi - rel * scale)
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
        (free timing; past the curve's end its continuation, :class:`~fishocp.paths.Geometry`,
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
        self.limit_blocks = []            # (limit name, slice of g, scale)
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
                                          scale.get(name, z[0])))
                at += len(tb_)
        self.constraint_blocks = []       # (constraint, slice of g)
        pts, n_in = self.in_plan, len(self.in_plan)
        for c in ocp.constraints:          # at every node and collocation point, backed off
            stated = c.nlp_rows(XS[0, pts] * ocp.scales["x"][0],
                                XS[1, pts] * ocp.scales["x"][1], WALL_BACKOFF_M)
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
                                      max(hi_v, 1e-3)))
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
                "frequency": FREQ_BOUNDS_HZ, "phase": (-2 * math.pi, 2 * math.pi)}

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


# ============================================================================ how to solve
#: Ipopt defaults.  ``relax_bounds`` for the fixed initial state: with Ipopt's default
#: (fixed variables made parameters) MUMPS failed to factorise the KKT system of every problem
#: with a given initial state ("INFO(1) = -9", then emergency mode); relaxing the bounds by
#: Ipopt's bound_relax_factor (1e-8) changes the initial state by ~1e-8 of its scale.
DEFAULT_IPOPT = {"tol": 1e-8, "constr_viol_tol": 1e-8, "max_iter": 1000,
                 "mu_strategy": "adaptive", "print_level": 0,
                 "fixed_variable_treatment": "relax_bounds"}

IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: the largest NLP whose solver is expanded to SX for repeated solves (the verdict search's
#: further starts): ~20 kB per variable to build (800 MB here), against ~7 ms per interval of
#: build time saved many times over (corner.yaml, 1,240 intervals, 882 iterations: 0.19 s per
#: iteration expanded, 0.28 s not)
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
    ``deadline`` (on the work clock, :func:`fishocp.budget.now`) has passed or ``should_stop()`` says so (an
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
    (on the work clock, :func:`fishocp.budget.now`; status ``Time_Budget_Exceeded``) or when ``should_stop()``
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
