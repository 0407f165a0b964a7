"""The problem file's schema: one typed :class:`Key` for every key (its type, its default,
its range and its unit, what it means), the defaults written once, and the schema as a
Markdown table (``fishocp keys``)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from fishocp.io.formats import SERVO_FORMATS
from fishocp.model.params import FishParams
from fishocp.model.parts import (BAND_ENERGY_MAX, CAMERA_NOISE_M, VALIDATED_BAND_HZ,  # noqa: F401
                   DEFAULT_CONSISTENCY_REL_TOL,
                   DEFAULT_ENVELOPE_KNOT_S, DEFAULT_STALL_DEG, FREE, MARGIN_AUTO_CAMERA_SIGMAS,
                   MARGIN_AUTO_RATE_FRACTION, MARGIN_AUTO_TAIL_FRACTION,
                   LIMIT_SLACK, MAX_BODY_SPEED_M_S, MAX_YAW_RATE_RAD_S, NOSE_AHEAD_M,
                   TANK_MIN_ROOM_M, TANK_POINTS, TIME_EPS_S, VARYING, LawSpec, TailSpec,
                   TankSpec)
from fishocp.model.servo import DEFAULT_RATE_HZ, DEFAULT_RESOLUTION_US, MAX_RATE_HZ, MIN_RATE_HZ

#: a key without a default: the problem must give it
REQUIRED = "required"
#: ``runup_s: auto`` tries run-ups in steps of this [s], up to RUNUP_MAX_AUTO_S: a whole
#: number of servo frames at 50 Hz (10) and of a free tail's breakpoints (0.1 and 0.04 s), so
#: that the path starts on a frame and on a breakpoint (run-ups of 1.25 s put the servo file's
#: end between two breakpoints, where the servo's spline through the frames overshot the
#: stall bound by 0.03 deg)
RUNUP_STEP_S = 0.2
RUNUP_MAX_AUTO_S = 10.0
#: the longest run-up a problem may give [s]
RUNUP_MAX_S = 600.0
#: the default bounds of a free timing's progression speed [m/s]
DEFAULT_SPEED_RANGE = (0.0, 0.1)


@dataclass(frozen=True)
class Key:
    """One key of the problem format, which the loader reads as it says (:meth:`_Section.get`).

    ``kind``: "number", "integer", "bool", "choice" (one of ``choices``), "choices" (one of
    them or a list of them), "point" ([x, y]), "interval" ([min, max], min < max), "string"
    (non-empty), or "text" for a structured key whose parts are keys of their own (a list of
    obstacles, a table) or that has a reader of its own.  ``default``: the value the loader
    uses (REQUIRED, or None for none).  A number's range is ``lo``/``hi`` (open or closed);
    ``words`` are accepted in place of a number ("free", "varying", "auto"); ``pair`` (lo, hi)
    also accepts a [min, max] with lo < min < max < hi; ``nonzero`` refuses 0.  ``meaning``
    says what it is, with units.  ``allowed`` and ``default_text`` are written by hand only
    where the derived text would not say it (a "text" key, a default computed from others)."""

    meaning: str
    kind: str = "text"
    default: object = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    words: tuple = ()
    pair: tuple | None = None
    nonzero: bool = False
    allowed: str | None = None
    default_text: str | None = None

    def range_text(self) -> str:
        """The range of a number or an interval's ends: "in [0, 5]", ">= 0", ... or ""."""
        if self.lo is not None and self.hi is not None:
            if self.kind == "integer":
                return f"{int(self.lo)}..{int(self.hi)}"
            return (f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}")
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {self.hi:g}"
        return ""

    def allowed_text(self) -> str:
        if self.allowed is not None:
            return self.allowed
        if self.kind == "bool":
            return "bool"
        if self.kind == "choice":
            return " | ".join(self.choices)
        if self.kind == "choices":
            return " | ".join(self.choices) + ", or a list of them"
        if self.kind == "point":
            return "[x, y]"
        if self.kind == "string":
            return "string"
        if self.kind == "interval":
            rng = self.range_text()
            return "[min, max], min < max" + (f", both {rng}" if rng else "")
        what = "integer" if self.kind == "integer" else "number"
        rng = self.range_text()
        text = f"{what} {rng}".strip() + (" != 0" if self.nonzero else "")
        if self.pair is not None:
            text += f", or [min, max] with {self.pair[0]:g} < min < max < {self.pair[1]:g}"
        if self.words:
            text += (", " if len(self.words) > 1 else " or ") + ", ".join(
                self.words[:-1]) + (" or " if len(self.words) > 1 else "") + self.words[-1]
        return text

    def default_shown(self) -> str:
        if self.default_text is not None:
            return self.default_text
        v = self.default
        if v is None:
            return "none"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return f"{v:g}"
        if isinstance(v, tuple):
            return "[" + ", ".join(f"{c:g}" if isinstance(c, (int, float)) else str(c)
                                   for c in v) + "]"
        return str(v)


#: the Ipopt options a problem may set, with what is allowed: a type and a range, or the
#: values (checked before anything is built; the linear solvers are those the casadi wheel
#: ships)
IPOPT_OPTIONS = {"max_iter": (int, 0, 2 ** 31 - 1), "tol": (float, 0, 1e10),
                 "acceptable_tol": (float, 0, 1e10), "acceptable_iter": (int, 0, 2 ** 31 - 1),
                 "constr_viol_tol": (float, 0, 1e10), "max_cpu_time": (float, 0, 1e10),
                 "linear_solver": ("mumps",), "mu_strategy": ("monotone", "adaptive"),
                 "print_level": (int, 0, 12),
                 "hessian_approximation": ("exact", "limited-memory")}
#: what each Ipopt option does (for the reference)
IPOPT_MEANINGS = {"max_iter": "iterations at most", "tol": "convergence tolerance",
                  "acceptable_tol": "the 'acceptable' level it may stop at",
                  "acceptable_iter": "iterations at the acceptable level before it stops there",
                  "constr_viol_tol": "constraint violation allowed [scaled]",
                  "max_cpu_time": "CPU seconds of one solve at most [s]",
                  "linear_solver": "the sparse linear solver", "mu_strategy": "barrier update",
                  "print_level": "its log's detail (with --verbose)",
                  "hessian_approximation": "exact second derivatives or L-BFGS"}
#: the longest problem name (it names a folder; most file systems allow 255 bytes, and the
#: staging folder adds a prefix and a suffix)
MAX_NAME_BYTES = 200
#: the kinds of path.type
PATH_TYPES = ("circle", "line", "lemniscate", "figure_eight", "waypoints", "csv")
#: the servo file formats of export.format
EXPORT_FORMATS = tuple(SERVO_FORMATS)
_FISH_FIELDS = tuple(dataclasses.fields(FishParams))
#: the shortest horizon [s]: a tenth of a second holds five 50 Hz servo frames and several
#: collocation intervals; shorter horizons (1e-9 s) say nothing about a path and broke the grid
MIN_HORIZON_S = 0.1
#: the fewest and the most corners a keep-out polygon may have
KEEP_OUT_VERTICES = (3, 64)
#: The single reference of the problem format: key path -> :class:`Key` (what is allowed, the
#: default, the meaning with units).  The loader reads the typed keys' defaults and ranges from
#: here (:meth:`_Section.get`); the README's table and `fishocp keys` are generated from it.
SCHEMA: dict[str, Key] = {
    'name': Key(kind='string', default=None, default_text='file stem',
                allowed=f'a plain folder name: printable, no / or \\, not starting with ., at '
                        f'most {MAX_NAME_BYTES} bytes',
                meaning='names the results folder results/<name>/'),
    'description': Key(kind='string', default='', default_text='-', meaning='free text'),
    'horizon_s': Key(kind='number', default=REQUIRED, lo=MIN_HORIZON_S, hi=3600,
                     meaning='time horizon [s]; at least five frames of the fastest servo '
                             'rate that makes sense (0.1 s)'),
    'tolerance_m': Key(kind='number', default=0.01, lo=0, hi=10, lo_open=True,
                       meaning='largest deviation from the desired path still counted as followed'
                               " [m]; ~3 camera pixels of the paper's 720p view of a 5 m tank"),
    'end': Key(kind='choice', default='swim', choices=('swim', 'rest'),
               meaning='how the plan ends: swim: the tail beats on to the last frame (the fish '
                       'swims on); rest: the tail comes to rest, straight and still (theta = '
                       'theta_dot = theta_ddot = 0 at horizon_s), so the servo file ends at the '
                       'rest angle and the fish glides on (solve, check; a free tail, or a '
                       'sinusoid whose amplitude_deg is varying)'),
    'forward_only': Key(kind='bool', default=True,
                        meaning='collocation: constrain surge v_cx >= 0 (no backwards swimming)'),
    **{f'fish.{f.name}': Key(kind='number', default=f.default, lo=0,
                             lo_open=f.metadata['positive'],
                             hi=None if f.metadata['positive'] else 10,
                             hi_open=not f.metadata['positive'],
                             default_text=(None if f.default is None else f'{f.default:g} (Table I)')
                             if f.name != 'added_mass_ratio_x' and f.name != 'added_mass_ratio_y'
                             else 'fish.added_mass_ratio',
                             meaning=f"{f.metadata['text']} [{f.metadata['unit']}]")
       for f in _FISH_FIELDS},
    'initial_state': Key(allowed='rest | free | map', default_text='rest',
                         meaning='where the fish is put: rest: at rest at the origin, heading '
                                 '+X; a map: X, Y [m], psi_deg (a pose, at rest), or with '
                                 'v_cx, v_cy [m/s], omega_z [rad/s] a moving fish (missing '
                                 'entries are 0); free: chosen by the solver (the fish is '
                                 'already swimming)'),
    'initial_state.X': Key(kind='number', default=0.0, meaning='where the fish is put [m]'),
    'initial_state.Y': Key(kind='number', default=0.0, meaning='where the fish is put [m]'),
    'initial_state.psi_deg': Key(kind='number', default=0.0,
                                 meaning='its heading, from +X counter-clockwise [deg]'),
    'initial_state.v_cx': Key(kind='number', default=0.0, lo=-MAX_BODY_SPEED_M_S,
                              hi=MAX_BODY_SPEED_M_S, meaning='a moving fish: its surge speed '
                                                             '[m/s]'),
    'initial_state.v_cy': Key(kind='number', default=0.0, lo=-MAX_BODY_SPEED_M_S,
                              hi=MAX_BODY_SPEED_M_S, meaning='a moving fish: its sway speed '
                                                             '[m/s]'),
    'initial_state.omega_z': Key(kind='number', default=0.0, lo=-MAX_YAW_RATE_RAD_S,
                                 hi=MAX_YAW_RATE_RAD_S, meaning='a moving fish: its yaw rate '
                                                                '[rad/s]'),
    'runup_s': Key(kind='number', lo=0, hi=RUNUP_MAX_S, words=('auto',),
                   default_text='auto (a start at rest), 0 (free or moving)',
                   meaning='the run-up [s]: from rest at initial_state onto the path, not '
                           'scored; the path (its own t = 0) starts at t = runup_s, the servo '
                           'file at t = 0 with the tail at rest.  auto: the shortest, to '
                           f'{RUNUP_STEP_S:g} s, whose plan is certified (up to '
                           f'{RUNUP_MAX_AUTO_S:g} s); 0: no run-up, the tail law as it is '
                           'from t = 0'),
    'tail.stall_deg': Key(kind='number', default=DEFAULT_STALL_DEG, lo=0, hi=90, lo_open=True,
                          hi_open=True, pair=(-90, 90),
                          meaning='stall bounds on theta [deg]: a number s is [-s, s]'),
    'tail.max_rate_deg_s': Key(kind='number', default=None, lo=0, lo_open=True,
                               meaning='servo speed limit |theta_dot| [deg/s]'),
    'tail.max_accel_deg_s2': Key(kind='number', default=None, lo=0, lo_open=True,
                                 meaning='limit on |theta_ddot| [deg/s^2]'),
    'tail.bandwidth_hz': Key(kind='number', default=None, lo=0, lo_open=True, hi=50,
                             default_text='none (no band kept; every certificate reports the '
                                          f'energy above the validated {VALIDATED_BAND_HZ:g} Hz)',
                             meaning='the highest stroke frequency a plan may use [Hz]: the free '
                                     "tail's band (a penalty on what lies above it) and a "
                                     'sinusoid\'s frequency; a plan is certified only with at most '
                                     f'{100 * BAND_ENERGY_MAX:g} % of its servo frames\' energy '
                                     f'above it.  {VALIDATED_BAND_HZ:g} Hz is the paper\'s '
                                     'validated 1 Hz stroke and its second harmonic; a plan above '
                                     'it is outside the model\'s validated range, which '
                                     'summary.json\'s model_range and report.md state'),
    'tail.frequency_hz': Key(kind='number', default=None, lo=0, hi=50, lo_open=True,
                             meaning="tail frequency for the inverse's sign rule and the initial "
                                     'guess [Hz]'),
    'tail.phase_deg': Key(kind='number', default=None,
                          meaning="tail phase for the inverse's sign rule [deg]"),
    'tail.law.type': Key(kind='choice', choices=('sinusoid', 'table', 'free'), default=REQUIRED,
                         default_text='required (simulate, solve, check)',
                         meaning='sinusoid: eq. (6); table: CSV t,theta_deg; free: any C2 profile'
                                 ' within the limits (solve only)'),
    'tail.law.offset_deg': Key(kind='number', default=0.0, lo=-90, hi=90,
                               words=(FREE, VARYING),
                               meaning='sinusoid offset theta0 [deg]; varying (solve only): a C2 '
                                       'cubic B-spline theta0(t) with free coefficients'),
    'tail.law.amplitude_deg': Key(kind='number', default=REQUIRED, lo=0, hi=90,
                                  words=(FREE, VARYING),
                                  meaning='sinusoid amplitude A [deg]; varying as for the offset'),
    'tail.law.frequency_hz': Key(kind='number', default=REQUIRED, lo=0, lo_open=True, hi=50,
                                 words=(FREE,),
                                 meaning='sinusoid frequency f [Hz]'),
    'tail.law.phase_deg': Key(kind='number', default=0.0, lo=-360, hi=360, words=(FREE,),
                              meaning='sinusoid phase [deg]'),
    'tail.law.knot_spacing_s': Key(kind='number', default=None, lo=0, lo_open=True, hi=1e4,
                                   default_text=f'{DEFAULT_ENVELOPE_KNOT_S:g}',
                                   meaning='sinusoid with offset_deg or amplitude_deg varying '
                                           '(only then): time between the breakpoints of the '
                                           'B-spline of the varying offset or amplitude [s]'),
    'tail.law.knot_spacing_s (free)': Key(kind='number', default=None, lo=0.01, hi=10,
                                          default_text='the multiple of the servo frame period '
                                                       'nearest 0.1 s',
                                          meaning='a free tail: time between the breakpoints '
                                                  'of its B-spline theta(t) [s], independent of '
                                                  'the collocation grid'),
    'tail.law.file': Key(kind='string', default=REQUIRED, default_text='required for table',
                         meaning='CSV t,theta_deg, relative to the YAML file; interpolated by a '
                                 'not-a-knot cubic spline (theta_ddot piecewise linear)'),
    'tank.x': Key(kind='interval', default=REQUIRED, default_text='required in tank',
                  meaning="the tank's walls along X [m] (the paper's tank: 5 m)"),
    'tank.y': Key(kind='interval', default=REQUIRED, default_text='required in tank',
                  meaning="the tank's walls along Y [m] (the paper's: 1 m)"),
    'tank.margin_m': Key(kind='number', default=None, lo=0, default_text='fish l1 + l2',
                         meaning='distance the points keep from the walls [m]; the default is the'
                                 " tail's reach behind the centre of mass (0.12 m)"),
    'tank.obstacles': Key(allowed='[{center: [x, y], radius: r}, ...]', default_text='none',
                          meaning='circular obstacles in the tank [m]: the centre of mass keeps '
                                  'margin_m (and the reach, for points: outline) from each, at '
                                  'every collocation point and in the certificate'),
    'tank.obstacles[].center': Key(kind='point', default=REQUIRED, default_text='required',
                                   meaning="an obstacle's centre, inside the tank [m]"),
    'tank.obstacles[].radius': Key(kind='number', default=REQUIRED, lo=0, lo_open=True, hi=10,
                                   meaning="an obstacle's radius [m]"),
    'tank.keep_out': Key(allowed='[{polygon: [[x, y], ...]}, ...]', default_text='none',
                         meaning='keep-out zones in the tank, convex polygons (a fixture) [m]: the'
                                 ' centre of mass keeps margin_m (and the reach, for points: '
                                 'outline) from each, at every collocation point, in the '
                                 "certificate and in the closed loop's re-plan"),
    'tank.keep_out[].polygon': Key(default=REQUIRED, default_text='required',
                                   allowed=f'[[x, y], ...]: {KEEP_OUT_VERTICES[0]} to '
                                           f'{KEEP_OUT_VERTICES[1]} vertices, convex, inside '
                                           'the tank, in either order',
                                   meaning="a keep-out zone's corners [m]"),
    'limits.max_speed_m_s': Key(kind='number', default=None, lo=0, lo_open=True, hi=10,
                                default_text='none',
                                meaning="the body's largest speed, the norm of (v_cx, v_cy) "
                                        '[m/s], kept at every collocation point, in the '
                                        "certificate and in the closed loop's re-plan"),
    'control.margin': Key(allowed='none | auto | map', default_text='none',
                          meaning="what the plan reserves for the closed loop's feedback on "
                                  'each constraint: the plan is held that much inside the walls '
                                  "and obstacles' margin and the tail's stall and rate limits, "
                                  'and certified so (a verdict of its own: "feasible with the '
                                  'closed loop\'s margin"); the closed loop then corrects within '
                                  "the problem's own limits.  auto: walls "
                                  f'{MARGIN_AUTO_CAMERA_SIGMAS:g} x the camera\'s noise '
                                  f'({MARGIN_AUTO_CAMERA_SIGMAS * CAMERA_NOISE_M * 1e3:g} mm), '
                                  f'tail {MARGIN_AUTO_TAIL_FRACTION:.0%} of the stall half range, '
                                  f'rate {MARGIN_AUTO_RATE_FRACTION:.0%} of tail.max_rate_deg_s; '
                                  'a map: walls_m, tail_deg, rate_deg_s (missing entries are 0)'),
    'control.tightened_plan': Key(kind='bool', default=True,
                                  meaning='beside a certified plan, the plan again held inside '
                                          'by control.margin auto, from it, certified against '
                                          "the tightened constraints: the result folder's "
                                          'tightened/, which closed-loop, live and tank-sim run '
                                          "by default (--plain: the plan itself); not made "
                                          'where control.margin is given (the plan is held '
                                          'inside already), nor for a free timing (the closed '
                                          'loop does not re-time a plan)'),
    'control.margin.walls_m': Key(kind='number', default=0.0, lo=0, hi=1,
                                  meaning="added to the walls', obstacles' and keep-outs' "
                                          'margin for the plan [m]'),
    'control.margin.tail_deg': Key(kind='number', default=0.0, lo=0, hi=45,
                                   meaning='taken off each stall bound for the plan [deg]'),
    'control.margin.rate_deg_s': Key(kind='number', default=0.0, lo=0,
                                     meaning='taken off tail.max_rate_deg_s for the plan '
                                             '[deg/s]'),
    'tank.points': Key(kind='choice', default='center', choices=TANK_POINTS,
                       meaning='which points keep the margin: the centre of mass, or the whole '
                               "outline (the centre of mass then keeps margin_m plus the fish's "
                               'reach, max(0.13 m nose, l1 + l2), from each wall)'),
    'output.rate_hz': Key(kind='number', default=100.0, lo=0, hi=10000, lo_open=True,
                          meaning='sample rate of trajectory.csv and inverse.csv [Hz]'),
    'path.type': Key(kind='choice', choices=PATH_TYPES, default=REQUIRED,
                     meaning='desired path; figure_eight: two circles of path.radius touching at '
                             'path.center, swum at path.speed'),
    'path.center': Key(kind='point', default=(0.0, 0.0),
                       meaning='circle/lemniscate centre, figure_eight crossing [m]'),
    'path.radius': Key(kind='number', default=REQUIRED, lo=0, lo_open=True,
                       meaning='circle (figure_eight lobe) radius [m]'),
    'path.speed': Key(kind='number', default=REQUIRED, lo=0, hi=5, lo_open=True,
                      meaning='progression speed along a circle, line or figure_eight [m/s] '
                              '(timing fixed)'),
    'path.timing': Key(kind='choice', default='fixed', choices=('fixed', 'free'),
                       meaning='fixed: the path says where the fish is when (speed or time '
                               'stamps); free: only the curve is given (circle: radius, laps; '
                               'line: length_m; waypoints [[x, y], ...]; csv X,Y) and the tool '
                               'chooses how fast the fish goes along it, within '
                               'path.speed_range, reaching its end by horizon_s'),
    'path.speed_range': Key(kind='interval', default=DEFAULT_SPEED_RANGE, lo=0, hi=5,
                            meaning='timing free: bounds of the progression speed along the '
                                    'curve [m/s]'),
    'path.time_scale': Key(kind='number', default=1.0, lo=0, hi=1000, lo_open=True,
                           meaning="stretches a fixed timing's clock: 2 swims the path in "
                                   'twice the time (for circle, line and figure_eight the same '
                                   'as dividing path.speed; waypoints and csv: their times '
                                   'multiplied)'),
    'path.laps': Key(kind='number', default=1.0, lo=0, hi=1000, lo_open=True,
                     meaning='timing free: laps of the circle'),
    'path.length_m': Key(kind='number', default=REQUIRED, lo=0, hi=1000, lo_open=True,
                         meaning='timing free: length of the line [m]'),
    'path.direction': Key(kind='choice', default='ccw', choices=('ccw', 'cw'),
                          meaning='circle direction, seen from above'),
    'path.start_angle_deg': Key(kind='number', default=-90.0,
                                meaning='circle: polar angle of the start point [deg]'),
    'path.start': Key(kind='point', default=(0.0, 0.0), meaning='line start [m]'),
    'path.heading_deg': Key(kind='number', default=0.0, meaning='line heading [deg]'),
    'path.size': Key(kind='number', default=REQUIRED, lo=0, lo_open=True,
                     meaning='lemniscate half-width [m]'),
    'path.period_s': Key(kind='number', default=REQUIRED, lo=0, lo_open=True,
                         meaning='lemniscate period [s]'),
    'path.points': Key(allowed='[[t, x, y], ...] or (timing free) [[x, y], ...]',
                       default_text='required',
                       meaning='waypoints, t increasing [s, m, m]; >= 4 for fit cubic, >= 2 for '
                               'linear'),
    'path.file': Key(kind='string', default=REQUIRED, default_text='required for csv',
                     meaning='CSV t,X,Y[,X_dot,Y_dot,X_ddot,Y_ddot] (timing free: X,Y), '
                             'relative to the YAML file'),
    'path.fit (csv)': Key(kind='choice', choices=('smooth', 'interpolate'), default='smooth',
                          meaning='csv without derivative columns: GCV cubic smoothing spline '
                                  '(measured data) or interpolating quintic spline (noise-free)'),
    'path.fit (csv, timing free)': Key(kind='choice', choices=('smooth', 'interpolate'),
                                       default='interpolate',
                                       meaning='csv of a free timing (X, Y): the curve through '
                                               'the points, or smoothed'),
    'path.fit (waypoints)': Key(kind='choice', choices=('cubic', 'linear'), default='cubic',
                                meaning='waypoints: interpolating cubic spline, or straight '
                                        'segments at constant speed (a polyline with corners)'),
    'method.sign': Key(kind='choice', default='state', choices=('frequency', 'state'),
                       meaning='inverse: sgn(theta_ddot) from the tail frequency (the paper) or '
                               'from sgn g2 (18)'),
    'method.consistency_rel_tol': Key(kind='number', default=DEFAULT_CONSISTENCY_REL_TOL, lo=0,
                                      lo_open=True,
                                      meaning='inverse: the consistency test passes when '
                                              'RMS(d2theta/dt2 - theta_ddot) <= this x '
                                              'RMS(theta_ddot)'),
    'method.scheme': Key(kind='choice', default='legendre', choices=('legendre', 'radau'),
                         meaning='collocation points'),
    'method.degree': Key(kind='integer', default=3, lo=1, hi=9,
                         meaning='collocation polynomial degree'),
    'method.intervals_per_s': Key(kind='number', default=10.0, lo=0, hi=1000, lo_open=True,
                                  meaning='collocation intervals per second (before refinement)'),
    'method.refine': Key(kind='bool', default=True,
                         meaning='double the grid until the re-simulation error is below a tenth '
                                 'of tolerance_m, while a finer grid can lower it (at most '
                                 'method.max_refinements times)'),
    'method.max_refinements': Key(kind='integer', default=2, lo=0, hi=4,
                                  meaning='grid doublings allowed by method.refine'),
    'method.starts': Key(kind='integer', default=8, lo=1, hi=32,
                         meaning="solve/check: at most this many initial guesses (the tool's, a "
                                 'coarse-grid solution, other sinusoid phases, offsets and '
                                 'amplitudes) before a path is called infeasible; the search '
                                 'stops at the first certified tail'),
    'method.time_budget_s': Key(kind='number', default=600.0, lo=0, hi=604800, lo_open=True,
                                meaning='solve/check: budget of the whole search in work, CPU '
                                        'seconds (the same search on a busy machine and a quiet '
                                        'one); when it runs out the best answer so far is '
                                        'returned (a certified tail is kept; nothing certified '
                                        'and nothing converged is undecided)'),
    'method.wall_budget_s': Key(kind='number', default=None, lo=0, hi=604800, lo_open=True,
                                meaning='solve/check: a wall-clock cap on the search [s] as well '
                                        '(none by default: the verdict then does not depend on '
                                        "the machine's load)"),
    'method.tail_out_s': Key(kind='number', default=1.0, lo=0, hi=10,
                             meaning='solve/check, a free or varying tail (whose last stroke '
                                     'may differ from the others) on a path whose continuation '
                                     'is known (circle, line, figure_eight, lemniscate; a free '
                                     "timing's curve along its end tangent; not csv or timed "
                                     'waypoints): the plan is scored this long past horizon_s, '
                                     'weighted 0.1, so that its last stroke is chosen for what '
                                     'comes after it, not for the last samples alone [s]; the '
                                     'verdict, the servo file and the certificate end at '
                                     'horizon_s; 0: none'),
    'method.eps_v': Key(kind='number', default=0.001, lo=0, hi=1, lo_open=True,
                        meaning='smoothing of |v_c| in the NLP [m/s]'),
    'method.eps_w': Key(kind='number', default=0.01, lo=0, hi=1, lo_open=True,
                        meaning='smoothing of |omega_z| in the NLP [rad/s]'),
    **{f'solver.{k}': Key(kind='integer' if a[0] is int else 'number' if a[0] is float
                          else 'choice', default=None, default_text="Ipopt's",
                          lo=a[1] if a[0] in (int, float) else None,
                          hi=a[2] if a[0] in (int, float) else None, lo_open=a[0] is float,
                          choices=a if a[0] not in (int, float) else (),
                          meaning=f'passed to Ipopt ({IPOPT_MEANINGS[k]})')
       for k, a in IPOPT_OPTIONS.items()},
    'export.rate_hz': Key(kind='number', default=DEFAULT_RATE_HZ, lo=MIN_RATE_HZ, hi=MAX_RATE_HZ,
                          meaning='servo frame rate [Hz]; the verdict is certified on the frames '
                                  'at this rate'),
    'export.format': Key(kind='choices', choices=EXPORT_FORMATS, default=('csv',),
                         meaning='servo file formats'),
    'export.clip': Key(kind='bool', default=False,
                       meaning='clip samples to the limits (and report each) instead of failing'),
    'export.calibration': Key(allowed='map or [[theta_deg, pulse_us], ...]', default_text='none',
                              meaning='center_us, us_per_deg, min_us, max_us, trim_deg, '
                                      'resolution_us (the firmware\'s pulse step, default 1 us: '
                                      'the verdict is certified on the frames so quantised); or '
                                      'a monotone table (1 us steps)'),
    'export.calibration.center_us': Key(kind='number', default=1500.0, lo=0, lo_open=True,
                                        meaning='the pulse at theta = 0 [us]'),
    'export.calibration.us_per_deg': Key(kind='number', default=10.0, nonzero=True,
                                         meaning='pulse per degree of theta [us/deg] (negative: '
                                                 'the servo turns the other way)'),
    'export.calibration.min_us': Key(kind='number', default=1000.0, lo=0,
                                     meaning="the servo's shortest pulse [us], < max_us"),
    'export.calibration.max_us': Key(kind='number', default=2000.0, lo=0,
                                     meaning="the servo's longest pulse [us]"),
    'export.calibration.trim_deg': Key(kind='number', default=0.0, lo=-90, hi=90,
                                       meaning="the servo horn's trim, added to theta [deg]"),
    'export.calibration.resolution_us': Key(kind='number', default=DEFAULT_RESOLUTION_US, lo=0,
                                            lo_open=True, hi=100,
                                            meaning="the firmware's pulse step [us]: the verdict "
                                                    'is certified on the frames so quantised'),
}
#: the keys of ``method:`` (each typed in SCHEMA)
METHOD_KEYS = tuple(k.split(".", 1)[1] for k in SCHEMA if k.startswith("method."))
#: the keys of a linear ``export.calibration`` (each typed in SCHEMA)
CALIBRATION_KEYS = ("center_us", "us_per_deg", "min_us", "max_us", "trim_deg", "resolution_us")


def schema_markdown() -> str:
    """The problem-file reference as a Markdown table (kept in README.md; a test compares)."""
    rows = ["| key | allowed | default | meaning |", "|---|---|---|---|"]
    for key, spec in SCHEMA.items():
        cells = [c.replace("|", "\\|") for c in (spec.allowed_text(), spec.default_shown(),
                                                  spec.meaning)]                # Markdown
        rows.append(f"| `{key}` | {cells[0]} | {cells[1]} | {cells[2]} |")
    return "\n".join(rows) + "\n"
