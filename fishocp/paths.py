"""Desired planar paths X(t), Y(t) with their first and second time derivatives.

The closed-form inverse needs Ẋ, Ẏ, Ẍ, Ÿ (28)-(29); the collocation needs X, Y.  Analytic
shapes have analytic derivatives.  ``speed`` always means progression along the path [m/s]
(the fish's centre of mass wiggles about it, see MODEL-NOTES).

All paths evaluate ``path(t)`` to a :class:`PathSample` of arrays (SI units).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class PathSample:
    t: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    X_dot: np.ndarray
    Y_dot: np.ndarray
    X_ddot: np.ndarray
    Y_ddot: np.ndarray

    def derivs(self) -> np.ndarray:
        """[Ẋ, Ẏ, Ẍ, Ÿ] stacked as rows (4, n), the ``path_derivs`` input of the model."""
        return np.vstack([self.X_dot, self.Y_dot, self.X_ddot, self.Y_ddot])


class Path:
    """A desired path; subclasses implement ``_eval(t)`` returning the six arrays."""

    t_start: float = 0.0
    t_end: float = math.inf

    def __call__(self, t) -> PathSample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return PathSample(t, *self._eval(t))

    def _eval(self, t):
        raise NotImplementedError

    def describe(self) -> dict:
        raise NotImplementedError


@dataclass
class Circle(Path):
    """Circle of radius ``radius`` [m] about ``center`` [m], travelled at ``speed`` [m/s],
    counter-clockwise (``direction=+1``) or clockwise (-1), from polar angle ``start_angle`` [rad]."""

    center: tuple
    radius: float
    speed: float
    direction: int = 1
    start_angle: float = 0.0

    def _eval(self, t):
        cx, cy = self.center
        R, s = self.radius, self.direction
        w = s * self.speed / R
        a = self.start_angle + w * t
        c, si = np.cos(a), np.sin(a)
        return (cx + R * c, cy + R * si, -R * w * si, R * w * c, -R * w * w * c, -R * w * w * si)

    def describe(self):
        return {"type": "circle", "center": list(self.center), "radius": self.radius,
                "speed": self.speed, "direction": "ccw" if self.direction > 0 else "cw",
                "start_angle_deg": math.degrees(self.start_angle)}


@dataclass
class Line(Path):
    """Straight line from ``start`` [m] along ``heading`` [rad] at ``speed`` [m/s]."""

    start: tuple
    heading: float
    speed: float

    def _eval(self, t):
        ux, uy = math.cos(self.heading), math.sin(self.heading)
        z = np.zeros_like(t)
        return (self.start[0] + self.speed * ux * t, self.start[1] + self.speed * uy * t,
                z + self.speed * ux, z + self.speed * uy, z, z)

    def describe(self):
        return {"type": "line", "start": list(self.start),
                "heading_deg": math.degrees(self.heading), "speed": self.speed}


@dataclass
class Lemniscate(Path):
    """Figure-eight (lemniscate of Gerono) of half-width ``size`` [m] about ``center``,
    one loop pair per ``period`` [s]: X = cx + a sin(Ωt), Y = cy + (a/2) sin(2Ωt), Ω = 2π/T."""

    center: tuple
    size: float
    period: float

    def _eval(self, t):
        a, W = self.size, 2.0 * math.pi / self.period
        s1, c1 = np.sin(W * t), np.cos(W * t)
        s2, c2 = np.sin(2 * W * t), np.cos(2 * W * t)
        return (self.center[0] + a * s1, self.center[1] + 0.5 * a * s2,
                a * W * c1, a * W * c2, -a * W * W * s1, -2.0 * a * W * W * s2)

    def describe(self):
        return {"type": "lemniscate", "center": list(self.center), "size": self.size,
                "period_s": self.period}


class SplinePath(Path):
    """A path through samples (t, X, Y).

    ``smoothing=False``: an interpolating cubic spline (scipy ``CubicSpline``, not-a-knot), for
    waypoints.  ``smoothing=True``: a cubic smoothing spline whose smoothing parameter is chosen by
    generalised cross-validation (scipy ``make_smoothing_spline``), for measured positions without
    derivatives (video tracking); its first and second derivatives are used.  Given derivative
    columns are interpolated by their own cubic splines instead.
    """

    def __init__(self, t, X, Y, *, derivs=None, smoothing=False, kind="waypoints", source=None):
        from scipy.interpolate import CubicSpline, make_smoothing_spline

        t = np.asarray(t, float)
        self.t_start, self.t_end = float(t[0]), float(t[-1])
        self.kind, self.source = kind, source
        self.n_points = len(t)
        self.smoothing = smoothing
        if smoothing:
            sx, sy = make_smoothing_spline(t, X), make_smoothing_spline(t, Y)
        else:
            sx, sy = CubicSpline(t, X), CubicSpline(t, Y)
        self._sx, self._sy = sx, sy
        self._given = None
        if derivs is not None:
            self._given = [CubicSpline(t, d) for d in derivs]

    def _eval(self, t):
        sx, sy = self._sx, self._sy
        if self._given is not None:
            d = [s(t) for s in self._given]
            return (sx(t), sy(t), *d)
        return (sx(t), sy(t), sx(t, 1), sy(t, 1), sx(t, 2), sy(t, 2))

    def describe(self):
        d = {"type": self.kind, "points": self.n_points, "t_start_s": self.t_start,
             "t_end_s": self.t_end,
             "derivatives": "given" if self._given is not None else
             ("smoothing spline (GCV)" if self.smoothing else "interpolating cubic spline")}
        if self.source:
            d["file"] = self.source
        return d
