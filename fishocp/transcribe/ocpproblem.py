"""The problem as the NLP takes it (:class:`OcpProblem`): the model, the desired path, the
tail law and its limits, the start, the walls and the method's choices, with the back-offs and
the weights of the transcription written once (angles in rad, lengths in m, times in s)."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from fishocp.model.fish import FishModel
from fishocp.model.parts import TIME_EPS_S, LawSpec, TankSpec
from fishocp.model.paths import Geometry, DesiredPath
from fishocp.model.tail import (Sinusoid)
from fishocp.transcribe.tailparam import parametrisation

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
    path: DesiredPath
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
    constraints: tuple = ()            # path constraints (fishocp.spec.constraints): obstacles
    score_from: float = 0.0            # s: the deviation is scored from here (after a run-up)
    rest_start: bool = False           # the tail at rest (θ = θ̇ = θ̈ = 0) at the grid start
    geometry: Geometry | None = None   # free timing: the curve, by arc length
    speed_range: tuple = (0.0, 0.1)    # free timing: progression speed bounds [m/s]
    reach_end: bool = True             # free timing: the curve's end is reached by the horizon
    tail_out: float = 0.0              # s scored past the horizon along the path continued
    end_rest: bool = False             # the tail at rest (θ = θ̇ = θ̈ = 0) at the horizon
    grid_pad: float = 0.0              # s of unscored grid after the tail-out (knot alignment)
    bandwidth: float | None = None     # Hz: the highest stroke frequency (tail.bandwidth_hz)

    @property
    def grid_end(self) -> float:
        """The end of the NLP's grid [s]: the horizon, the tail-out after it (scored, the
        path continued; the plan, its verdict and its servo frames end at the horizon) and the
        pad that ends the grid on a breakpoint of the free tail (unscored,
        :func:`aligned_to_knots`)."""
        return self.horizon + self.tail_out + self.grid_pad

    @property
    def frequency_bounds(self) -> tuple[float, float]:
        """A sinusoid's frequency range [Hz]: :data:`FREQ_BOUNDS_HZ`, up to the band."""
        hi = FREQ_BOUNDS_HZ[1] if self.bandwidth is None else min(FREQ_BOUNDS_HZ[1],
                                                                   self.bandwidth)
        return FREQ_BOUNDS_HZ[0], hi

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
        sinusoid parameters (:attr:`fishocp.transcribe.tailparam.TailParametrisation.spline_names`)."""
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
    from fishocp.sim.simulate import simulate

    lo, hi = stall
    A = full_stroke_amplitude(0.5 * (hi - lo), frequency, max_rate, max_accel)
    t = np.arange(0.0, FULL_STROKE_S + TIME_EPS_S, 0.01)
    return simulate(model, Sinusoid(0.5 * (lo + hi), A, frequency), np.zeros(6), t)
