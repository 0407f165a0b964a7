"""The problem's parts that the numerical layers take: the tail law and the tail limits.

These are what :mod:`fishocp.transcribe.ocp`, :mod:`fishocp.transcribe.guess` and the study take from a problem; the
YAML layer (:mod:`fishocp.spec.problem`) builds them and is never imported by those layers.  Angles
in rad, frequencies in Hz, times in s.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path as FsPath

#: two times closer than this [s] are the same instant (t = k / rate rounds): used where a grid
#: must reach the horizon or a table must cover it
TIME_EPS_S = 1e-9
#: relative rounding allowed when a count is a ratio that should be a whole number (intervals,
#: frames, knots: ceil(H / s - ROUND_EPS))
ROUND_EPS = 1e-9
#: a limit counts as kept when a value exceeds it by at most this fraction of the limit (rounding
#: of the root finding and of degree/radian conversions; 1e-9 of 30 deg is 3e-8 deg)
LIMIT_SLACK = 1e-9
#: the stall bounds when a problem gives none: ±30° (the paper's) [deg]
DEFAULT_STALL_DEG = 30.0
#: the band of strokes the model's validation covers [Hz]: the paper validated its model at one
#: stroke, a 1 Hz sinusoid (Fig. 3); the band is widened to that stroke's second harmonic, so
#: that a 1 Hz stroke whose offset and amplitude change along the path (a turn, a run-up from
#: rest) keeps its shape.  Every certificate reports its servo frames' energy above it; a plan
#: is held inside a band only when the problem gives ``tail.bandwidth_hz`` (this value is the
#: one the verdict suggests)
VALIDATED_BAND_HZ = 2.0
#: at most this fraction of a servo file's energy above the band counts as inside it: a plan
#: is certified under ``tail.bandwidth_hz`` only then, and is inside the validated range
#: only then (:func:`fishocp.model.servo.energy_above`)
BAND_ENERGY_MAX = 0.01
#: the stroke the paper validated its model at (Fig. 3: (6) with θ0 = -9.5°, A = 15.5°, f = 1 Hz;
#: 5 % error at C_D 2.44, none at 2.074), and the speed it reached there (the steady circle's
#: progression speed, results/paper_fig3) [deg, deg, Hz, m/s]
VALIDATED_STROKE = {"offset_deg": -9.5, "amplitude_deg": 15.5, "frequency_hz": 1.0,
                    "speed_m_s": 0.0206}
#: the drag coefficient of the fish the paper validated that stroke on (identified, Fig. 3)
VALIDATED_C_D = 2.074
#: the closed-form inverse's consistency test passes when RMS(d²θ/dt² − θ̈) is at most this
#: fraction of RMS(θ̈)
DEFAULT_CONSISTENCY_REL_TOL = 0.05
#: a sinusoid parameter the solver chooses (constant over the horizon)
FREE = "free"
#: a sinusoid offset/amplitude that changes slowly with time (a B-spline the solver chooses)
VARYING = "varying"
#: the default time between the breakpoints of a varying offset's or amplitude's B-spline [s]
DEFAULT_ENVELOPE_KNOT_S = 2.0


@dataclass
class LawSpec:
    """``tail.law``: type sinusoid (each parameter a number in SI/rad or FREE; offset and
    amplitude may be VARYING, B-splines with breakpoints every ``knot_spacing`` s), table or
    free."""

    type: str
    offset: float | str = 0.0      # rad
    amplitude: float | str = 0.0   # rad
    frequency: float | str = 1.0   # Hz
    phase: float | str = 0.0       # rad
    file: FsPath | None = None
    table: dict | None = None
    knot_spacing: float | None = DEFAULT_ENVELOPE_KNOT_S   # s; free law: None = from the servo rate

    @property
    def varying(self) -> tuple[str, ...]:
        """Names of the sinusoid parameters that vary with time ('offset', 'amplitude')."""
        return tuple(n for n in ("offset", "amplitude") if getattr(self, n) == VARYING)

    @property
    def is_fixed(self) -> bool:
        if self.type == "table":
            return True
        vals = (self.offset, self.amplitude, self.frequency, self.phase)
        return self.type == "sinusoid" and FREE not in vals and VARYING not in vals


@dataclass
class TailSpec:
    stall_min: float          # rad
    stall_max: float          # rad
    max_rate: float | None    # rad/s
    max_accel: float | None   # rad/s²
    law: LawSpec | None
    frequency: float | None   # Hz, for the inverse's sign rule and guesses
    phase: float              # rad
    bandwidth: float | None = None   # Hz, tail.bandwidth_hz (None: no band kept)




#: the figure formats fishocp writes (`--figures`)
FIGURE_FORMATS = ("png", "pdf", "svg")
#: the points of the fish a tank's walls apply to: its centre of mass, or its outline
TANK_POINTS = ("center", "outline")
#: the physical range of the body velocities: |v_cx|, |v_cy| [m/s] and |omega_z| [rad/s] (a
#: given initial_state, and the bounds of identification's fit)
MAX_BODY_SPEED_M_S = 1.0
MAX_YAW_RATE_RAD_S = 20.0
#: the least room a tank must leave the centre of mass in each direction [m]
TANK_MIN_ROOM_M = 0.01
#: how far the nose is ahead of the centre of mass [m] (the 30 cm fish of section IV.B)
NOSE_AHEAD_M = 0.13
#: the closed loop's defaults (fishocp.control.closed_loop, `fishocp closed-loop`): the paper's overhead
#: camera (30 fps, its latency [s], its noise of X and Y [m], the heading's noise per metre of
#: it [rad/m]: two markers 10 cm apart), re-plans per second [Hz] and each re-plan's horizon [s]
CAMERA_RATE_HZ = 30.0
CAMERA_LATENCY_S = 0.1
CAMERA_NOISE_M = 1e-3
CAMERA_HEADING_NOISE_PER_M = 10.0
REPLAN_HZ = 2.0
REPLAN_HORIZON_S = 3.0
#: a point this close outside the tank's allowed region counts as on its edge [m] (rounding of
#: the margin's arithmetic: 0.1 + 0.02 is not 0.12); every wall check uses it
TANK_EDGE_SLACK_M = 1e-9


#: ``control.margin: auto``, what a plan reserves for the closed loop's feedback on each
#: constraint it rides: the walls' and the obstacles' margin by this many of the camera's noise
#: (the estimate the re-plan keeps them from is that far off, and the fish then needs room to
#: be steered back) [1]; the stall bounds by this fraction of their half range and the rate
#: limit by this fraction of itself, which the re-plan's corrections may then use above the
#: plan's own tail (the controller's own back-offs, for the servo's spline between frames, are
#: 1-2 % of each: Controller._limits)
MARGIN_AUTO_CAMERA_SIGMAS = 3.0
MARGIN_AUTO_TAIL_FRACTION = 0.05
MARGIN_AUTO_RATE_FRACTION = 0.05


@dataclass(frozen=True)
class ControlMargin:
    """``control.margin``: how much tighter than the problem's own constraints a plan is held,
    to leave the closed loop room for feedback: the walls' and the obstacles' margin by
    ``walls`` [m], the stall bounds by ``tail`` [rad] each side, the rate limit by ``rate``
    [rad/s].  A plan so held is certified against the tightened constraints, so it keeps the
    problem's own as well; the closed loop's re-plan keeps the problem's own."""

    walls: float = 0.0    # m
    tail: float = 0.0     # rad
    rate: float = 0.0     # rad/s
    source: str = "set"   # "auto" (sized from the camera and the limits) or "set"

    @classmethod
    def auto(cls, tail: "TailSpec", camera_noise_m: float = CAMERA_NOISE_M) -> "ControlMargin":
        """The default margin for ``tail``'s limits and a camera of this noise [m]:
        :data:`MARGIN_AUTO_CAMERA_SIGMAS`, :data:`MARGIN_AUTO_TAIL_FRACTION`,
        :data:`MARGIN_AUTO_RATE_FRACTION`."""
        half = 0.5 * (tail.stall_max - tail.stall_min)
        return cls(MARGIN_AUTO_CAMERA_SIGMAS * camera_noise_m, MARGIN_AUTO_TAIL_FRACTION * half,
                   0.0 if tail.max_rate is None else MARGIN_AUTO_RATE_FRACTION * tail.max_rate,
                   "auto")

    def tightened(self, tail: "TailSpec", tank: "TankSpec | None"):
        """``(tail, tank)`` held this much inside: the stall bounds and the rate limit
        narrowed, the tank's margin (its walls', obstacles' and keep-outs') widened."""
        t = dataclasses.replace(
            tail, stall_min=tail.stall_min + self.tail, stall_max=tail.stall_max - self.tail,
            max_rate=None if tail.max_rate is None else tail.max_rate - self.rate)
        k = None if tank is None else dataclasses.replace(tank, margin=tank.margin + self.walls)
        return t, k

    def text(self) -> str:
        """One phrase for the verdict line: "walls 3 mm, tail 1.5 deg, rate 10 deg/s"."""
        parts = [f"walls {self.walls * 1e3:.3g} mm" if self.walls else "",
                 f"tail {math.degrees(self.tail):.3g} deg" if self.tail else "",
                 f"rate {math.degrees(self.rate):.3g} deg/s" if self.rate else ""]
        return ", ".join(p for p in parts if p) or "none"

    def summary(self) -> dict:
        """What summary.json's ``control_margin`` holds [m, deg, deg/s]."""
        return {"source": self.source, "walls_m": self.walls,
                "tail_deg": math.degrees(self.tail), "rate_deg_s": math.degrees(self.rate)}


@dataclass(frozen=True)
class TankSpec:
    """``tank:``: the walls x = x[0], x[1] and y = y[0], y[1] [m] of the tank, and the margin
    [m] the chosen points of the fish keep from them (``points``: "center" — the centre of
    mass — or "outline" — the nose and the tail tip as well); ``obstacles``: discs
    ((x, y), r) [m] in the tank, which the same points keep the margin from
    (:class:`fishocp.spec.constraints.CircularObstacle`); ``keep_out``: convex polygons
    (fixtures) they keep the margin from as well
    (:class:`fishocp.spec.constraints.PolygonKeepOut`)."""

    x: tuple[float, float]
    y: tuple[float, float]
    margin: float
    points: str = "center"
    reach: float = 0.0         # m: the farthest point of the outline from the centre of mass
    obstacles: tuple = ()      # ((x, y), radius) [m]
    keep_out: tuple = ()       # convex polygons, each ((x, y), ...) [m] counter-clockwise

    @property
    def inset(self) -> float:
        """How far inside the walls the centre of mass must stay [m]."""
        return self.margin + (self.reach if self.points == "outline" else 0.0)

    @property
    def allowed(self) -> tuple[float, float, float, float]:
        """The region the centre of mass must stay in: (x_min, x_max, y_min, y_max) [m], the
        walls less the margin and, for "outline", less the fish's reach as well — sufficient
        for every point of the outline (nose, tail tip), whatever the heading and θ."""
        m = self.inset
        return self.x[0] + m, self.x[1] - m, self.y[0] + m, self.y[1] - m

    def summary(self) -> dict:
        """What summary.json's ``tank`` holds (and :meth:`from_summary` reads back)."""
        return {"x_m": list(self.x), "y_m": list(self.y), "margin_m": self.margin,
                "points": self.points, "reach_m": self.reach, "allowed_m": list(self.allowed),
                "obstacles": [{"center_m": list(c), "radius_m": r, "key": f"tank.obstacles[{i}]"}
                              for i, (c, r) in enumerate(self.obstacles)],
                **({"keep_out": [{"vertices_m": [list(v) for v in poly],
                                  "key": f"tank.keep_out[{i}]"}
                                 for i, poly in enumerate(self.keep_out)]}
                   if self.keep_out else {})}

    @classmethod
    def from_summary(cls, s: dict | None) -> "TankSpec | None":
        if not s:
            return None
        return cls(tuple(s["x_m"]), tuple(s["y_m"]), float(s["margin_m"]), s["points"],
                   float(s.get("reach_m", 0.0)),
                   tuple((tuple(o["center_m"]), float(o["radius_m"]))
                         for o in s.get("obstacles") or ()),
                   tuple(tuple(tuple(float(c) for c in v) for v in k["vertices_m"])
                         for k in s.get("keep_out") or ()))
