"""Problem files (YAML): loading and validation.

A problem file says *what to achieve* (fish, horizon, initial state, tail limits and law, desired
path, tolerance), *how to discretise* (``method:``) and *how to solve* (``solver:``), and what to
export (``export:``).  Angles are degrees with keys ending in ``_deg``; everything else is SI.
Unknown keys are errors (with a "did you mean" when a known key is close).  The reference of every
key is :data:`SCHEMA`, from which the README's table is generated (``fishocp keys``).
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import reprlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np
import yaml

from . import paths as P
from .csvio import read_table
from .errors import ProblemError
from .formats import SERVO_FORMATS
from .params import FishParams
from .spec import (DEFAULT_CONSISTENCY_REL_TOL, DEFAULT_ENVELOPE_KNOT_S,  # noqa: F401
                   DEFAULT_STALL_DEG, FREE,
                   LIMIT_SLACK, MAX_BODY_SPEED_M_S, MAX_YAW_RATE_RAD_S, NOSE_AHEAD_M,
                   TANK_MIN_ROOM_M, TANK_POINTS, TIME_EPS_S, VARYING, LawSpec, TailSpec,
                   TankSpec)
from .servo import DEFAULT_RATE_HZ, DEFAULT_RESOLUTION_US, MAX_RATE_HZ, MIN_RATE_HZ, pulse_map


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

class _Loader(yaml.SafeLoader):
    """YAML's safe loader with plain numbers only, and no key twice in a mapping.

    * ``1e-6`` is a number (YAML 1.1 wants ``1.0e-6``; a user writing ``tol: 1e-6`` means it);
    * YAML 1.1's other number forms — sexagesimal ``1:30`` (= 90), ``0x10``, ``0o17``, ``1_0`` —
      are not numbers here but strings, which every numeric key then rejects by name;
    * booleans are ``true``/``false`` only (YAML 1.2): ``yes``, ``on`` are strings, refused;
    * a key that appears twice in one mapping is an error (YAML keeps the last one silently).
    """

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:           # an unhashable key: the base class reports it
                break
            if first is not None:
                raise DuplicateKey(key, first.line + 1, key_node.start_mark.line + 1)
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


class DuplicateKey(Exception):
    def __init__(self, key, first: int, again: int):
        self.key, self.first, self.again = key, first, again


_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float", "tag:yaml.org,2002:bool")
_Loader.yaml_implicit_resolvers = {
    c: [r for r in rs if r[0] not in _NUMBER_TAGS]
    for c, rs in yaml.SafeLoader.yaml_implicit_resolvers.items()}
# booleans are YAML 1.2's true/false only: YAML 1.1's yes/no/on/off are strings here, which
# a boolean key refuses by name like the other 1.1 forms
_Loader.add_implicit_resolver("tag:yaml.org,2002:bool",
                              re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                              list("tTfF"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^[-+]?(?:0|[1-9][0-9]*)$"),
                              list("-+0123456789"))
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?[0-9]+\.[0-9]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?[0-9]+[eE][-+]?[0-9]+
                    |[-+]?\.[0-9]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))
#: the largest magnitude a number in a problem file may have (beyond it float() overflows or
#: the value means nothing physical); integers of hundreds of digits are refused by name
MAX_MAGNITUDE = 1e15
#: the most rows an output table may have (output.rate_hz × horizon_s): 2e6 rows of
#: trajectory.csv are ~300 MB
MAX_OUTPUT_ROWS = 2_000_000
#: the most rows of a tracked path the GCV smoothing fit is run on (a 10-minute track at
#: 200 Hz is 120,000; 1e6 rows make scipy's fit ill-posed)
MAX_SMOOTH_ROWS = 200_000


# ---------------------------------------------------------------------------- validation helpers
class _Section:
    """Reads the keys of one mapping of the YAML document and rejects the ones not read."""

    def __init__(self, data, key: str, file):
        self.file, self.key = file, key
        if not isinstance(data, dict):
            raise ProblemError(file, key or "<document>",
                               f"must be a mapping of keys, got {_show(data)}")
        self.data, self.asked = data, set()

    def path(self, k: str) -> str:
        return f"{self.key}.{k}" if self.key else k

    def error(self, k: str, msg: str) -> ProblemError:
        return ProblemError(self.file, self.path(k), msg)

    def missing(self, k: str, what: str = "") -> ProblemError:
        """A required key is absent; a key of this mapping that no reader asks for and that is
        close to it is named ("sped" for "speed")."""
        unread = [str(u) for u in self.data if u not in self.asked and u != k]
        hint = _did_you_mean(k, unread).replace("did you mean", "found")
        if hint:
            hint = f"{hint[:-2]} — a misspelling of '{k}'?)"
        return self.error(k, f"missing (required){what}{hint}")

    def has(self, k):
        self.asked.add(k)
        return k in self.data

    def raw(self, k, default=None):
        self.asked.add(k)
        return self.data.get(k, default)

    def sub(self, k, required=False) -> "_Section | None":
        if not self.has(k):
            if required:
                raise self.missing(k)
            return None
        return _Section(self.raw(k), self.path(k), self.file)

    def number(self, k, default=None, *, required=False, lo=None, hi=None, lo_open=False,
               hi_open=False, allow_free=False, integer=False, pair=None, nonzero=False):
        """A number in [lo, hi]; ``allow_free`` = True (the word 'free') or a tuple of words
        accepted instead of a number; ``pair`` (plo, phi): a [min, max] with plo < min < max
        < phi accepted too (returned as a tuple); ``nonzero``: 0 refused."""
        if not self.has(k):
            if required:
                raise self.missing(k)
            return default
        v = self.raw(k)
        words = (FREE,) if allow_free is True else tuple(allow_free or ())
        if isinstance(v, str) and v in words:
            return v
        kind = "an integer" if integer else "a number"
        if pair is not None:
            if isinstance(v, (list, tuple)):
                if len(v) != 2 or not all(_is_finite_number(c) for c in v):
                    raise self.error(k, f"must be {kind}{_range(lo, hi, lo_open, hi_open)} or "
                                     f"[min, max], got {_show(v)}")
                if not pair[0] < v[0] < v[1] < pair[1]:
                    raise self.error(k, f"[min, max] must satisfy {pair[0]:g} < min < max < "
                                     f"{pair[1]:g}, got {_show(v)}")
                return (float(v[0]), float(v[1]))
            kind += " or [min, max]"
        if words:
            kind += "".join(f" or '{w}'" for w in words)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise self.error(k, f"must be {kind}, got {_show(v)}")
        if isinstance(v, int) and abs(v) > MAX_MAGNITUDE:
            raise self.error(k, f"must be {kind} of at most {MAX_MAGNITUDE:g} in size, got an "
                             f"integer of {len(str(abs(v)))} digits")
        v = int(v) if integer else float(v)
        if not math.isfinite(v):
            raise self.error(k, f"must be finite, got {v}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.error(k, f"must be {'>' if lo_open else '>='} {lo:g}{_range(lo, hi, lo_open, hi_open)}, got {v:g}")
        if hi is not None and (v > hi or (hi_open and v == hi)):
            raise self.error(k, f"must be {'<' if hi_open else '<='} {hi:g}{_range(lo, hi, lo_open, hi_open)}, got {v:g}")
        if nonzero and v == 0:
            raise self.error(k, "must be non-zero")
        return v

    def get(self, k, variant: str | None = None):
        """The key ``k`` of this mapping, read as :data:`SCHEMA` says (its kind, default and
        range): the value, or the default when ``k`` is absent.  ``variant`` picks the entry
        of a key whose range depends on its context (``path.fit (waypoints)``); an element of
        a list is looked up without its index (``tank.obstacles[].radius``)."""
        name = re.sub(r"\[\d+\]", "[]", self.path(k)) + (f" ({variant})" if variant else "")
        spec = SCHEMA[name]
        required = spec.default == REQUIRED
        default = None if required else spec.default
        if spec.kind in ("number", "integer"):
            return self.number(k, default, required=required, lo=spec.lo, hi=spec.hi,
                               lo_open=spec.lo_open, hi_open=spec.hi_open,
                               allow_free=spec.words, integer=spec.kind == "integer",
                               pair=spec.pair, nonzero=spec.nonzero)
        if spec.kind == "bool":
            return self.boolean(k, default)
        if spec.kind == "choice":
            return self.choice(k, spec.choices, default, required=required)
        if spec.kind == "choices":
            return self.choices(k, spec.choices, default)
        if spec.kind == "point":
            if required and not self.has(k):
                raise self.missing(k, ": [x, y] in m")
            return self.point(k, default)
        if spec.kind == "interval":
            return self.interval(k, spec, default, required=required)
        if spec.kind == "string":
            return self.string(k, default, required=required)
        raise KeyError(f"{name} has a reader of its own")

    def interval(self, k, spec: "Key", default=None, *, required=False):
        """[min, max] with min < max, both within ``spec``'s range."""
        if not self.has(k):
            if required:
                raise self.missing(k, ": [min, max]")
            return default
        v = self.raw(k)
        rng = spec.range_text()

        def inside(c):
            return ((spec.lo is None or c > spec.lo or (not spec.lo_open and c == spec.lo)) and
                    (spec.hi is None or c < spec.hi or (not spec.hi_open and c == spec.hi)))

        if (not isinstance(v, (list, tuple)) or len(v) != 2 or
                not all(_is_finite_number(c) for c in v) or not v[0] < v[1] or
                not all(inside(c) for c in v)):
            unit = re.search(r"\[([^\]]+)\]", spec.meaning)
            raise self.error(k, f"must be [min, max]{f' in {unit.group(1)}' if unit else ''} "
                             f"with min < max{f', both {rng}' if rng else ''}, got {_show(v)}")
        return (float(v[0]), float(v[1]))

    def choices(self, k, options, default):
        """One of ``options`` or a list of them (as a list, each once)."""
        if not self.has(k):
            return list(default)
        v = self.raw(k)
        for c in (v if isinstance(v, list) else [v]):
            if c not in options:
                raise self.error(k, f"must be {', '.join(options[:-1])} or {options[-1]} (or a "
                                 f"list of them), got {_show(c)}")
        return list(dict.fromkeys(v if isinstance(v, list) else [v]))

    def choice(self, k, options, default=None, *, required=False):
        if not self.has(k):
            if required:
                raise self.missing(k, f"; one of {', '.join(options)}")
            return default
        v = self.raw(k)
        if v not in options:
            hint = _did_you_mean(str(v), options)
            raise self.error(k, f"must be one of {', '.join(options)}, got {_show(v)}{hint}")
        return v

    def boolean(self, k, default):
        if not self.has(k):
            return default
        v = self.raw(k)
        if not isinstance(v, bool):
            raise self.error(k, f"must be true or false, got {_show(v)}")
        return v

    def string(self, k, default=None, *, required=False):
        if not self.has(k):
            if required:
                raise self.missing(k)
            return default
        v = self.raw(k)
        if not isinstance(v, str) or not v.strip():
            raise self.error(k, f"must be a non-empty string, got {_show(v)}")
        return v

    def point(self, k, default):
        if not self.has(k):
            return default
        v = self.raw(k)
        if (not isinstance(v, (list, tuple)) or len(v) != 2 or
                not all(_is_finite_number(c) for c in v)):
            raise self.error(k, f"must be a list of two finite numbers [x, y] in m, got {_show(v)}")
        return (float(v[0]), float(v[1]))

    def finish(self, allowed=()):
        for k in self.data:
            if k not in self.asked:
                known = sorted(self.asked | set(allowed))
                raise self.error(str(k), f"unknown key{_did_you_mean(str(k), known)}; allowed: "
                                 f"{', '.join(known) if known else '(none)'}")


def _is_finite_number(v) -> bool:
    """A bool-free int or float that is finite and at most :data:`MAX_MAGNITUDE` in size
    (an int of hundreds of digits is not: float() of it overflows)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    if isinstance(v, int):
        return abs(v) <= MAX_MAGNITUDE
    return math.isfinite(v) and abs(v) <= MAX_MAGNITUDE


def _range(lo, hi, lo_open, hi_open):
    if lo is None or hi is None:
        return ""
    return f" (allowed {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'})"


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother = 2, 4, 4, 40, 40
_REPR.maxlong = 20


def _show(v) -> str:
    """A short repr of a user's value: bounded work however large or nested it is (a YAML
    alias bomb is a few lines that expand to billions of elements)."""
    s = _REPR.repr(v)
    s = "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)
    return s if len(s) <= 60 else s[:57] + "..."


def _did_you_mean(word: str, options) -> str:
    close = difflib.get_close_matches(word, [str(o) for o in options], n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


# ---------------------------------------------------------------------------- problem objects
@dataclass
class Problem:
    file: FsPath
    name: str
    description: str
    fish: FishParams
    horizon_s: float
    initial_state: str | np.ndarray   # 'rest', 'free' or 6 numbers (SI, rad)
    tail: TailSpec
    rate_hz: float
    path: P.Path | None
    tolerance_m: float
    forward_only: bool
    method: dict
    solver: dict
    export: dict | None
    tank: TankSpec | None = None
    raw: dict = field(default_factory=dict, repr=False)
    runup: float | str = 0.0          # s, or "auto" (a start at rest)
    geometry: P.Geometry | None = None   # timing free: the curve
    speed_range: tuple = DEFAULT_SPEED_RANGE
    time_scale: float = 1.0
    end: str = "swim"                 # 'swim' or 'rest': the tail at rest at horizon_s

    @property
    def starts_at_rest(self) -> bool:
        """The fish is put into the tank at rest (``initial_state`` rest or a pose)."""
        if isinstance(self.initial_state, str):
            return self.initial_state == "rest"
        return bool(np.all(np.asarray(self.initial_state)[3:] == 0.0))

    @property
    def free_timing(self) -> bool:
        return self.geometry is not None

    def x0(self) -> np.ndarray:
        if isinstance(self.initial_state, str):
            if self.initial_state == "rest":
                return np.zeros(6)
            raise ProblemError(self.file, "initial_state", "'free' is only allowed for "
                               "`fishocp solve`/`check`; give rest or a state for this command")
        return np.asarray(self.initial_state, float)

    def fixed_law(self):
        """The tail law as a :class:`~fishocp.tail.TailLaw` (simulate): no 'free' values."""
        from .tail import PiecewiseCubic, Sinusoid

        law = self.tail.law
        if law is None:
            raise ProblemError(self.file, "tail.law", "missing (required for this command)")
        if not law.is_fixed:
            raise ProblemError(self.file, "tail.law", "has 'free' or 'varying' entries, which only "
                               "`fishocp solve`/`check` can choose; give numbers to simulate")
        if law.type == "table":
            return PiecewiseCubic(law.table["t"], np.radians(law.table["theta_deg"]),
                                  source=str(law.file))
        return Sinusoid(law.offset, law.amplitude, law.frequency, law.phase)

    def require_path(self) -> P.Path:
        if self.path is None:
            if self.geometry is not None:
                raise ProblemError(self.file, "path.timing", "free: this command needs a "
                                   "time-stamped path (path.timing fixed); only "
                                   "`fishocp solve`/`check` choose the timing")
            raise ProblemError(self.file, "path", "missing (required for this command)")
        return self.path

    def referenced_files(self) -> dict:
        """The files this problem reads besides itself (``path.file``, ``tail.law.file``): key
        -> the SHA-256 of the file's bytes (None when it cannot be read), so that a study's
        fingerprint changes when one of them is edited."""
        import hashlib

        out = {}
        for key, where in (("path.file", ("path", "file")),
                           ("tail.law.file", ("tail", "law", "file"))):
            v = self.raw
            for k in where:
                v = v.get(k) if isinstance(v, dict) else None
            if isinstance(v, str):
                try:
                    out[key] = hashlib.sha256((self.file.parent / v).read_bytes()).hexdigest()
                except OSError:
                    out[key] = None
        return out

    def header(self) -> dict:
        """What was run: the problem, its fish parameters and the derived coefficients."""
        from ._version import __version__

        return {"fishocp_version": __version__, "problem": self.name,
                "problem_file": self.file.name,
                # the document itself and where its relative file names point: what
                # fishocp.load_result rebuilds the problem from
                "problem_document": self.raw, "problem_dir": str(self.file.parent),
                "description": self.description,
                "horizon_s": self.horizon_s, "runup_s": self.runup if isinstance(self.runup, float)
                else None, "fish": self.fish.as_dict(),
                "coefficients": self.fish.coefficients.as_dict()}

    def results_dir(self, root: FsPath | None = None, suffix: str = "") -> FsPath:
        return (root or FsPath("results")) / (self.name + suffix)


#: what names a problem given as a dict (files it names are relative to the working folder)
DICT_SOURCE = FsPath("<dict>")


def load_problem(file) -> Problem:
    """Load and validate a problem: a YAML file's path, or a dict with the same keys (its
    ``name`` defaults to "problem"; relative file paths are taken from the working folder).
    Raises :class:`ProblemError` (a ValueError naming the key) on any bad input."""
    if isinstance(file, Mapping):
        doc = dict(file)
        doc.setdefault("name", "problem")
        return problem_from_document(doc, DICT_SOURCE)
    if not isinstance(file, (str, os.PathLike)):
        raise ProblemError(None, "", f"a problem is a YAML file's path or a dict, got "
                           f"{type(file).__name__}")
    file = FsPath(file)
    if not file.is_file():
        raise ProblemError(file, "", "file not found")
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(file, "", f"cannot read: {exc}") from None
    return parse_problem(text, file)


def parse_problem(text: str, file) -> Problem:
    """Validate the YAML document ``text`` (``file`` names it and anchors relative paths)."""
    return problem_from_document(read_document(text, file), file)


def read_document(text: str, file):
    """The YAML document ``text`` as this format reads it (:class:`_Loader`); a syntax
    error, a key twice, a pathological document: a ProblemError naming ``file``."""
    file = FsPath(file)
    try:
        doc = yaml.load(text, Loader=_Loader)
    except DuplicateKey as exc:
        raise ProblemError(file, _show(exc.key).strip("'"), f"appears twice in one mapping (lines "
                           f"{exc.first} and {exc.again}); give it once") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ProblemError(file, "", f"YAML syntax error at {where}{what}") from None
    except (ValueError, TypeError, RecursionError) as exc:  # pathological documents
        raise ProblemError(file, "", f"unreadable YAML: {exc}") from None
    return doc


def problem_from_document(doc, file) -> Problem:
    """Validate a parsed problem document (``file`` names it and anchors relative paths)."""
    file = FsPath(file)
    top = _Section(doc, "", file)
    name = top.get("name") or file.stem
    if (any(c in name for c in "/\\") or name.startswith(".") or
            not all(c.isprintable() for c in name) or len(name.encode("utf-8")) > MAX_NAME_BYTES):
        raise top.error("name", f"must be a plain folder name: printable characters, no '/' or "
                        f"'\\', not starting with '.', at most {MAX_NAME_BYTES} bytes; got "
                        f"{_show(name)}")
    description = top.get("description")
    fish = _fish(top.sub("fish"), file)
    horizon = top.get("horizon_s")
    init = _initial_state(top, file)
    tail = _tail(top.sub("tail"), file, horizon)
    out = top.sub("output")
    rate = SCHEMA["output.rate_hz"].default
    if out is not None:
        rate = out.get("rate_hz")
        if rate * horizon > MAX_OUTPUT_ROWS:
            raise out.error("rate_hz", f"{rate:g} Hz over horizon_s = {horizon:g} s is "
                            f"{rate * horizon:.3g} output rows, more than {MAX_OUTPUT_ROWS:,}; "
                            "lower the rate")
        out.finish()
    runup = _runup(top, init)
    path_sec = top.sub("path")
    path, geometry, speed_range, time_scale = (_path(path_sec, file, horizon)
                                               if path_sec is not None else
                                               (None, None, DEFAULT_SPEED_RANGE, 1.0))
    tol = top.get("tolerance_m")
    end = top.get("end")
    if end == "rest":
        _check_law_can_stop(tail.law, file)
    forward = top.get("forward_only")
    method = _method(top.sub("method"))
    solver = _solver(top.sub("solver"))
    export = _export(top.sub("export"))
    tank_sec = top.sub("tank")
    tank = _tank(tank_sec, fish) if tank_sec is not None else None
    top.finish()
    if export is not None and export["calibration"] is not None:
        _check_calibration_covers_stall(export["calibration"], tail, file)
    return Problem(file, name, description, fish, horizon, init, tail, rate, path, tol, forward,
                   method, solver, export, tank=tank, raw=doc, runup=runup, geometry=geometry,
                   speed_range=speed_range, time_scale=time_scale, end=end)


def _runup(top: _Section, init):
    """``runup_s``: 'auto' or seconds; the default 'auto' for a start at rest, 0 otherwise."""
    at_rest = (init == "rest") if isinstance(init, str) else bool(np.all(init[3:] == 0.0))
    if not top.has("runup_s"):
        return "auto" if at_rest else 0.0
    v = top.get("runup_s")
    if v == "auto" or v > 0:
        if not at_rest:
            what = "free (already swimming)" if isinstance(init, str) else "a moving state"
            raise top.error("runup_s", f"a run-up starts the fish from rest; initial_state is "
                            f"{what}: give initial_state rest or a pose {{X, Y, psi_deg}}, or "
                            "runup_s: 0")
    return v


def _fish(sec: _Section | None, file) -> FishParams:
    if sec is None:
        return FishParams()
    kwargs = {f.name: sec.get(f.name) for f in _FISH_FIELDS}      # the schema's ranges
    sec.finish()
    return FishParams(**kwargs)


def _tank(sec: _Section, fish: FishParams) -> TankSpec:
    x, y = sec.get("x"), sec.get("y")
    margin = sec.get("margin_m")
    if margin is None:                          # the tail's reach behind the centre of mass
        margin = fish.l1 + fish.l2
    points = sec.get("points")
    obstacles = _obstacles(sec, x, y)
    sec.finish()
    tank = TankSpec(x, y, margin, points, reach=max(NOSE_AHEAD_M, fish.l1 + fish.l2),
                    obstacles=obstacles)
    x0, x1, y0, y1 = tank.allowed
    if x1 - x0 < TANK_MIN_ROOM_M or y1 - y0 < TANK_MIN_ROOM_M:
        what = " plus the fish's reach" if points == "outline" else ""
        raise sec.error("margin_m", f"{margin:g} m{what} from each wall leaves no room (less "
                        f"than {TANK_MIN_ROOM_M * 100:g} cm) in a tank of {x[1] - x[0]:g} m x "
                        f"{y[1] - y[0]:g} m")
    return tank


def _obstacles(sec: _Section, x, y) -> tuple:
    """``tank.obstacles``: a list of discs ``{center: [x, y], radius: r}`` [m] inside the tank."""
    v = sec.raw("obstacles", [])
    if not isinstance(v, list):
        raise sec.error("obstacles", f"must be a list of {{center: [x, y], radius: r}}, got "
                        f"{_show(v)}")
    out = []
    for i, o in enumerate(v):
        key = f"obstacles[{i}]"
        if not isinstance(o, dict):
            raise sec.error(key, f"must be {{center: [x, y], radius: r}} [m], got {_show(o)}")
        o_sec = _Section(o, sec.path(key), sec.file)
        c, r = o_sec.get("center"), o_sec.get("radius")
        o_sec.finish()
        if not (x[0] < c[0] < x[1] and y[0] < c[1] < y[1]):
            raise o_sec.error("center", f"({c[0]:g}, {c[1]:g}) m is outside the tank "
                              f"x {list(x)}, y {list(y)}")
        out.append(((float(c[0]), float(c[1])), float(r)))
    return tuple(out)


def _initial_state(top: _Section, file):
    if not top.has("initial_state"):
        return "rest"
    v = top.raw("initial_state")
    if isinstance(v, str):
        if v not in ("rest", "free"):
            raise top.error("initial_state", f"must be rest, free or a mapping of X, Y, psi_deg, "
                            f"v_cx, v_cy, omega_z, got {v!r}{_did_you_mean(v, ['rest', 'free'])}")
        return v
    sec = _Section(v, "initial_state", file)
    x = [sec.get("X"), sec.get("Y"), math.radians(sec.get("psi_deg")), sec.get("v_cx"),
         sec.get("v_cy"), sec.get("omega_z")]
    sec.finish()
    return np.array(x)


def _check_law_can_stop(law, file) -> None:
    """``end: rest`` needs a law the solver can bring to rest at the horizon: a free tail, or
    a sinusoid whose amplitude varies (and whose offset varies or is 0)."""
    if law is None or law.type == "free":
        return
    if law.type == "sinusoid" and "amplitude" in law.varying and (
            "offset" in law.varying or law.offset == 0.0):
        return
    what = ("a table law is played as it is" if law.type == "table" else
            "a sinusoid of constant amplitude never stops" if "amplitude" not in law.varying
            else "a constant offset other than 0 holds the tail bent")
    raise ProblemError(file, "end", f"rest needs a tail the solver can bring to rest: "
                       f"tail.law.type: free, or a sinusoid with amplitude_deg: varying (and "
                       f"offset_deg: varying or 0); {what}")


def _tail(sec: _Section | None, file, horizon) -> TailSpec:
    if sec is None:
        s = math.radians(DEFAULT_STALL_DEG)
        return TailSpec(-s, s, None, None, None, None, 0.0)
    v = sec.get("stall_deg")                   # a number s: [-s, s]; or [min, max]
    lo, hi = v if isinstance(v, tuple) else (-v, v)
    rate, acc = sec.get("max_rate_deg_s"), sec.get("max_accel_deg_s2")
    freq, phase = sec.get("frequency_hz"), sec.get("phase_deg")
    law_sec = sec.sub("law")
    law = _law(law_sec, file) if law_sec is not None else None
    sec.finish()
    if law is not None and law.type == "sinusoid":
        if freq is None and law.frequency != FREE:
            freq = law.frequency
        if phase is None and law.phase != FREE:
            phase = math.degrees(law.phase)
        _check_sinusoid_in_stall(law, lo, hi, file)
    if law is not None and law.type == "table":
        th = law.table["theta_deg"]
        bad = np.nonzero((th < lo) | (th > hi))[0]
        if bad.size:
            raise ProblemError(file, "tail.law.file", f"row {bad[0] + 2}: theta_deg = {th[bad[0]]:g} "
                               f"is outside the stall bounds [{lo:g}, {hi:g}] deg")
        if law.table["t"][-1] < horizon - TIME_EPS_S or law.table["t"][0] > TIME_EPS_S:
            raise ProblemError(file, "tail.law.file", f"covers t = {law.table['t'][0]:g}..."
                               f"{law.table['t'][-1]:g} s; it must cover 0...horizon_s = {horizon:g} s")
    return TailSpec(math.radians(lo), math.radians(hi),
                    None if rate is None else math.radians(rate),
                    None if acc is None else math.radians(acc), law, freq,
                    math.radians(phase or 0.0))


def _check_sinusoid_in_stall(law: LawSpec, lo, hi, file):
    if {FREE, VARYING} & {law.offset, law.amplitude}:
        return
    top = math.degrees(law.offset + law.amplitude)
    bot = math.degrees(law.offset - law.amplitude)
    slack = LIMIT_SLACK * max(abs(lo), abs(hi), 1.0)
    if top > hi + slack or bot < lo - slack:
        raise ProblemError(file, "tail.law", f"offset ± amplitude spans [{bot:g}, {top:g}] deg, "
                           f"outside the stall bounds [{lo:g}, {hi:g}] deg (tail.stall_deg)")


def _law(sec: _Section, file) -> LawSpec:
    kind = sec.get("type")
    if kind == "free":
        spacing = sec.get("knot_spacing_s", "free")
        sec.finish(["type", "knot_spacing_s"])
        return LawSpec("free", knot_spacing=spacing)
    if kind == "table":
        rel = sec.get("file")
        path = (file.parent / rel)
        sec.finish(["type", "file"])
        table = read_table(path, key="tail.law.file", problem_file=file, required=("t", "theta_deg"),
                           min_rows=4)
        return LawSpec("table", file=path, table=table)

    def ang(k):
        v = sec.get(k)
        return v if isinstance(v, str) else math.radians(v)     # a word, or degrees

    law = LawSpec("sinusoid", offset=ang("offset_deg"), amplitude=ang("amplitude_deg"),
                  frequency=sec.get("frequency_hz"), phase=ang("phase_deg"))
    if sec.has("knot_spacing_s"):
        if not law.varying:
            raise sec.error("knot_spacing_s", "is only allowed with offset_deg or amplitude_deg "
                            "set to 'varying'")
        law.knot_spacing = sec.get("knot_spacing_s")
    sec.finish(["type", "offset_deg", "amplitude_deg", "frequency_hz", "phase_deg",
                "knot_spacing_s"])
    return law


def _path(sec: _Section, file, horizon):
    """The desired path: (timed path or None, curve or None, speed range, time scale)."""
    kind = sec.get("type")
    timing = sec.get("timing")
    if timing == "free":
        geom, rng = _free_path(sec, file, kind, horizon)
        return None, geom, rng, 1.0
    for k in ("speed_range", "laps", "length_m"):
        if sec.has(k):
            raise sec.error(k, "is for path.timing: free (the tool chooses the timing); with "
                            "a fixed timing the path gives its speed or time stamps")
    k = sec.get("time_scale")
    if kind == "circle":
        p = P.Circle(center=sec.get("center"), radius=sec.get("radius"),
                     speed=sec.get("speed") / k,
                     direction=1 if sec.get("direction") == "ccw" else -1,
                     start_angle=math.radians(sec.get("start_angle_deg")))
    elif kind == "line":
        p = P.Line(start=sec.get("start"), heading=math.radians(sec.get("heading_deg")),
                   speed=sec.get("speed") / k)
    elif kind == "figure_eight":
        p = P.FigureEight(center=sec.get("center"), radius=sec.get("radius"),
                          speed=sec.get("speed") / k)
    elif kind == "lemniscate":
        p = P.Lemniscate(center=sec.get("center"), size=sec.get("size"),
                         period=sec.get("period_s") * k)
    elif kind == "waypoints":
        arr, fit = _points(sec, 3, "[t, x, y]")
        arr[:, 0] *= k
        bad = np.nonzero(np.diff(arr[:, 0]) <= 0)[0]
        if bad.size:
            raise sec.error(f"points[{bad[0] + 1}]", f"t = {arr[bad[0] + 1, 0] / k:g} s does "
                            "not increase; t must be strictly increasing")
        p = P.SplinePath(arr[:, 0], arr[:, 1], arr[:, 2], fit=fit, kind="waypoints")
    else:
        rel = sec.get("file")
        path = file.parent / rel
        cols = read_table(path, key="path.file", problem_file=file, required=("t", "X", "Y"),
                          optional=("X_dot", "Y_dot", "X_ddot", "Y_ddot"), min_rows=6)
        dnames = ("X_dot", "Y_dot", "X_ddot", "Y_ddot")
        present = [d in cols for d in dnames]
        if any(present) and not all(present):
            raise ProblemError(file, f"path.file ({path})", "give all of X_dot,Y_dot,X_ddot,Y_ddot "
                               "or none")
        derivs = ([cols[d] / k ** (1 + i // 2) for i, d in enumerate(dnames)]
                  if all(present) else None)
        fit = sec.get("fit", "csv")
        if fit == "smooth" and derivs is None and len(cols["t"]) > MAX_SMOOTH_ROWS:
            raise ProblemError(file, "path.fit", f"{rel} has {len(cols['t']):,} rows, more than "
                               f"the {MAX_SMOOTH_ROWS:,} the smoothing fit takes; resample the "
                               "track, or use fit: interpolate for noise-free data")
        try:
            p = P.SplinePath(cols["t"] * k, cols["X"], cols["Y"], derivs=derivs, fit=fit,
                             kind="csv", source=rel)
        except (ValueError, np.linalg.LinAlgError) as exc:    # scipy's fit refused the data
            raise ProblemError(file, "path.fit", f"the {fit} fit of {rel} "
                               f"({len(cols['t'])} rows) failed: {exc}; try fit: interpolate, "
                               "or fewer rows") from None
    sec.finish()
    if p.t_start > TIME_EPS_S or p.t_end < horizon - TIME_EPS_S:
        scaled = f" (path.time_scale {k:g})" if k != 1 else ""
        raise ProblemError(file, "path", f"covers t = {p.t_start:g}...{p.t_end:g} s{scaled}; "
                           f"it must cover 0...horizon_s = {horizon:g} s")
    p.time_scale = k
    return p, None, DEFAULT_SPEED_RANGE, k


def _points(sec: _Section, width: int, what: str):
    """``path.points`` as an array of rows of ``width`` numbers, and ``path.fit``."""
    pts = sec.raw("points")
    if pts is None:
        raise sec.error("points", f"missing (required): a list of {what} in s and m"
                        if width == 3 else f"missing (required): a list of {what} in m")
    if (not isinstance(pts, list) or
            not all(isinstance(r, (list, tuple)) and len(r) == width for r in pts)):
        other = ("; [x, y] pairs are for path.timing: free" if width == 3 and
                 isinstance(pts, list) and pts and all(isinstance(r, (list, tuple)) and
                                                       len(r) == 2 for r in pts) else
                 "; [t, x, y] triples are for path.timing: fixed" if width == 2 and
                 isinstance(pts, list) and pts and all(isinstance(r, (list, tuple)) and
                                                       len(r) == 3 for r in pts) else "")
        raise sec.error("points", f"must be a list of {what}, got {_show(pts)}{other}")
    for i, r in enumerate(pts):
        if not all(_is_finite_number(c) for c in r):
            raise sec.error(f"points[{i}]", f"must be {width} finite numbers, got {_show(r)}")
    arr = np.array(pts, float)
    fit = sec.get("fit", "waypoints")
    need = 4 if fit == "cubic" else 2
    if len(arr) < need:
        raise sec.error("points", f"{len(arr)} point(s); a {fit} fit needs at least {need}")
    return arr, fit


def _free_path(sec: _Section, file, kind, horizon):
    """A path without its timing (``path.timing: free``): the curve and the speed range."""
    if kind in ("figure_eight", "lemniscate"):
        raise sec.error("timing", f"free is for circle, line, waypoints and csv paths, not "
                        f"{kind}")
    for k in ("speed", "time_scale", "period_s"):
        if sec.has(k):
            raise sec.error(k, "is for path.timing: fixed; with timing free the tool chooses "
                            "the speed (bound it with path.speed_range: [min, max] m/s)")
    rng = sec.get("speed_range")
    try:
        if kind == "circle":
            g = P.CircleGeometry(center=sec.get("center"), radius=sec.get("radius"),
                                 direction=1 if sec.get("direction") == "ccw" else -1,
                                 start_angle=math.radians(sec.get("start_angle_deg")),
                                 laps=sec.get("laps"))
        elif kind == "line":
            g = P.LineGeometry(start=sec.get("start"),
                               heading=math.radians(sec.get("heading_deg")),
                               length_m=sec.get("length_m"))
        elif kind == "waypoints":
            arr, fit = _points(sec, 2, "[x, y]")
            g = P.DrawnGeometry(arr[:, 0], arr[:, 1], fit=fit, kind="waypoints")
        else:
            rel = sec.get("file")
            cols = read_table(file.parent / rel, key="path.file", problem_file=file,
                              required=("X", "Y"), min_rows=2)
            fit = sec.get("fit", "csv, timing free")
            g = P.DrawnGeometry(cols["X"], cols["Y"], fit="cubic", kind="csv", source=rel,
                                smooth=fit == "smooth")
    except ProblemError:                      # a key of its own: named as it is
        raise
    except ValueError as exc:
        key = "points" if kind == "waypoints" else "file"
        raise sec.error(key, f"cannot make a curve of it: {exc}") from None
    sec.finish()
    if g.length > rng[1] * horizon:
        raise sec.error("speed_range", f"the curve is {g.length:.3g} m long: at most "
                        f"{rng[1]:g} m/s over horizon_s = {horizon:g} s does not reach its end "
                        f"({rng[1] * horizon:.3g} m); raise horizon_s or the speed range")
    return g, rng


#: the keys of ``method:`` (each typed in SCHEMA)
METHOD_KEYS = tuple(k.split(".", 1)[1] for k in SCHEMA if k.startswith("method."))


def _method(sec: _Section | None) -> dict:
    if sec is None:
        return {k: SCHEMA[f"method.{k}"].default for k in METHOD_KEYS}
    m = {k: sec.get(k) for k in METHOD_KEYS}
    sec.finish()
    return m


def _solver(sec: _Section | None) -> dict:
    if sec is None:
        return {}
    out = {k: sec.get(k) for k in IPOPT_OPTIONS if sec.has(k)}     # the schema's solver.*
    sec.finish(list(IPOPT_OPTIONS))
    return out


def _export(sec: _Section | None) -> dict | None:
    if sec is None:
        return None
    e = {"rate_hz": sec.get("rate_hz")}
    e["format"] = sec.get("format")
    e["clip"] = sec.get("clip")
    cal = sec.raw("calibration")
    e["calibration"] = None if cal is None else parse_calibration(cal, sec.file,
                                                                  sec.path("calibration"))
    sec.finish()
    return e


def _check_calibration_covers_stall(cal: dict, tail: TailSpec, file):
    """The servo calibration must map the whole stall range into its pulse range: otherwise a
    plan that uses the stall range could not be exported (found now, not after the solve)."""
    th = np.linspace(math.degrees(tail.stall_min), math.degrees(tail.stall_max), 181)
    us = pulse_map(cal)(th)
    if us.min() < cal["min_us"] * (1 - LIMIT_SLACK) or us.max() > cal["max_us"] * (1 + LIMIT_SLACK):
        raise ProblemError(file, "export.calibration", f"maps the stall bounds "
                           f"[{th[0]:g}, {th[-1]:g}] deg to pulses {us.min():.0f}...{us.max():.0f} "
                           f"us, outside its range [{cal['min_us']:g}, {cal['max_us']:g}] us; "
                           "narrow tail.stall_deg or widen min_us/max_us")


#: the keys of a linear ``export.calibration`` (each typed in SCHEMA)
CALIBRATION_KEYS = ("center_us", "us_per_deg", "min_us", "max_us", "trim_deg", "resolution_us")


def parse_calibration(cal, file, key="export.calibration") -> dict:
    """A linear servo map (center_us, us_per_deg, min_us, max_us, trim_deg) or a monotone
    table [[theta_deg, pulse_us], ...]."""
    if isinstance(cal, list):
        ok = all(isinstance(r, (list, tuple)) and len(r) == 2 and
                 all(_is_finite_number(c) for c in r) for r in cal)
        if not ok or len(cal) < 2:
            raise ProblemError(file, key, "a table must be >= 2 pairs [theta_deg, pulse_us]")
        arr = np.array(cal, float)
        d_th, d_us = np.diff(arr[:, 0]), np.diff(arr[:, 1])
        if np.any(d_th <= 0):
            raise ProblemError(file, key, "table theta_deg must be strictly increasing")
        if not (np.all(d_us > 0) or np.all(d_us < 0)):
            raise ProblemError(file, key, "table pulse_us must be strictly monotone in theta_deg")
        return {"type": "table", "theta_deg": arr[:, 0].tolist(), "pulse_us": arr[:, 1].tolist(),
                "min_us": float(arr[:, 1].min()), "max_us": float(arr[:, 1].max())}
    sec = _Section(cal, key, file)
    c = {"type": "linear", **{k: sec.get(k) for k in CALIBRATION_KEYS}}
    if c["min_us"] >= c["max_us"]:
        raise sec.error("min_us", f"must be < max_us ({c['max_us']:g}), got {c['min_us']:g}")
    sec.finish()
    return c


def schema_markdown() -> str:
    """The problem-file reference as a Markdown table (kept in README.md; a test compares)."""
    rows = ["| key | allowed | default | meaning |", "|---|---|---|---|"]
    for key, spec in SCHEMA.items():
        cells = [c.replace("|", "\\|") for c in (spec.allowed_text(), spec.default_shown(),
                                                  spec.meaning)]                # Markdown
        rows.append(f"| `{key}` | {cells[0]} | {cells[1]} | {cells[2]} |")
    return "\n".join(rows) + "\n"
