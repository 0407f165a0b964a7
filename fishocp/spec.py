"""The problem's parts that the numerical layers take: the tail law and the tail limits.

These are what :mod:`fishocp.ocp`, :mod:`fishocp.guess` and the study take from a problem; the
YAML layer (:mod:`fishocp.problem`) builds them and is never imported by those layers.  Angles
in rad, frequencies in Hz, times in s.
"""
from __future__ import annotations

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

#: a sinusoid parameter the solver chooses (constant over the horizon)
FREE = "free"
#: a sinusoid offset/amplitude that changes slowly with time (a B-spline the solver chooses)
VARYING = "varying"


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
    knot_spacing: float | None = 2.0   # s; free law: None = from the servo frame rate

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


