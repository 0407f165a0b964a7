"""Desired planar paths X(t), Y(t) with their first and second time derivatives.

The closed-form inverse needs Ẋ, Ẏ, Ẍ, Ÿ (28)-(29); the collocation needs X, Y.  Analytic
shapes have analytic derivatives.  ``speed`` always means progression along the path [m/s]
(the fish's centre of mass wiggles about it, see MODEL-NOTES).

All paths evaluate ``path(t)`` to a :class:`PathSample` of arrays (SI units), and give the same
six quantities as CasADi expressions (``symbolic(t, u)``, with per-interval parameters ``u`` as
for tail laws) for the yaw-ODE integration of the closed-form inverse.  Analytic shapes write
their formulas once, for a module ``lib`` that is numpy or casadi.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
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
    """A desired path; analytic subclasses implement ``_eval(t, lib)`` returning
    (X, Y, Ẋ, Ẏ, Ẍ, Ÿ) with ``lib`` numpy or casadi."""

    t_start: float = 0.0
    t_end: float = math.inf
    n_u: int = 0
    breakpoints = np.zeros(0)

    def __call__(self, t) -> PathSample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return PathSample(t, *(np.broadcast_to(v, t.shape) + 0.0 for v in self._eval(t, np)))

    def symbolic(self, t, u):
        """(X, Y, Ẋ, Ẏ, Ẍ, Ÿ) as a CasADi column."""
        return ca.vertcat(*self._eval(t, ca))

    def u_columns(self, grid) -> np.ndarray:
        return np.zeros((0, len(grid)))

    def _eval(self, t, lib):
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

    def _eval(self, t, lib):
        cx, cy = self.center
        R, s = self.radius, self.direction
        w = s * self.speed / R
        a = self.start_angle + w * t
        c, si = lib.cos(a), lib.sin(a)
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

    def _eval(self, t, lib):
        ux, uy = math.cos(self.heading), math.sin(self.heading)
        z = 0.0 * t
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

    def _eval(self, t, lib):
        a, W = self.size, 2.0 * math.pi / self.period
        s1, c1 = lib.sin(W * t), lib.cos(W * t)
        s2, c2 = lib.sin(2 * W * t), lib.cos(2 * W * t)
        return (self.center[0] + a * s1, self.center[1] + 0.5 * a * s2,
                a * W * c1, a * W * c2, -a * W * W * s1, -2.0 * a * W * W * s2)

    def describe(self):
        return {"type": "lemniscate", "center": list(self.center), "size": self.size,
                "period_s": self.period}


@dataclass
class FigureEight(Path):
    """Figure-eight of two circles of radius ``radius`` [m] touching at ``center`` [m], swum at
    constant ``speed`` [m/s]: from the crossing along +X, a counter-clockwise lap of the circle
    about (cx, cy + R), then a clockwise lap of the one about (cx, cy − R), and again.  Constant
    curvature on each lobe (a fish's natural turn, unlike a lemniscate, whose curvature peaks at
    several times its mean); the curvature flips sign at the crossing, which no fish can do
    instantly."""

    center: tuple
    radius: float
    speed: float

    def _eval(self, t, lib):
        R, U = self.radius, self.speed
        lap = 2.0 * math.pi * R / U
        tm = lib.fmod(lib.fmod(t, 2 * lap) + 2 * lap, 2 * lap)      # in [0, 2 lap)
        phi = U * tm / R
        sgn = (lib.where if lib is np else ca.if_else)(tm < lap, 1.0, -1.0)
        s, c = lib.sin(phi), lib.cos(phi)
        k = U * U / R
        return (self.center[0] + R * s, self.center[1] + sgn * R * (1 - c),
                U * c, sgn * U * s, -k * s, sgn * k * c)

    def describe(self):
        return {"type": "figure_eight", "center": list(self.center), "radius": self.radius,
                "speed": self.speed, "lap_s": 2 * math.pi * self.radius / self.speed}


class SplinePath(Path):
    """A path through samples (t, X, Y).

    ``fit`` chooses how positions become a differentiable curve:

    * ``"cubic"``: interpolating cubic spline (scipy ``CubicSpline``, not-a-knot): waypoints.
    * ``"linear"``: straight segments between waypoints at constant speed each: a polyline with
      corners, where the velocity jumps (its second derivative, zero between the waypoints,
      does not see the corners: the closed-form method cannot follow them, nor can a fish).
    * ``"interpolate"``: interpolating quintic spline (scipy ``make_interp_spline``, k = 5), for
      noise-free samples such as a simulation's output: Ẍ errors O(h⁴) instead of O(h²)
      (4e-8 against 1e-4 m/s² on the Fig. 3 path at 100 Hz).
    * ``"smooth"``: cubic smoothing spline (scipy ``make_smoothing_spline``), smoothing
      parameter by generalised cross-validation (:func:`gcv_lambda`), for measured positions
      (video tracking).  Its second derivative is poor within a few samples of the ends.

    Given derivative columns (Ẋ, Ẏ, Ẍ, Ÿ) are interpolated by cubic splines of their own
    instead.  All six series are held as piecewise polynomials (scipy ``PPoly``) on the sample
    times.
    """

    def __init__(self, t, X, Y, *, derivs=None, fit="cubic", kind="waypoints", source=None):
        from scipy.interpolate import CubicSpline, PPoly, make_interp_spline, make_smoothing_spline

        t = np.asarray(t, float)
        self.t_start, self.t_end = float(t[0]), float(t[-1])
        self.kind, self.source = kind, source
        self.n_points = len(t)
        self.fit = fit
        self.given = derivs is not None
        if fit == "smooth":
            sx = PPoly.from_spline(make_smoothing_spline(t, X, lam=gcv_lambda(t, X)))
            sy = PPoly.from_spline(make_smoothing_spline(t, Y, lam=gcv_lambda(t, Y)))
        elif fit == "interpolate":
            sx = PPoly.from_spline(make_interp_spline(t, X, k=5))
            sy = PPoly.from_spline(make_interp_spline(t, Y, k=5))
        elif fit == "linear":
            sx = _padded(PPoly.from_spline(make_interp_spline(t, X, k=1)), 4)
            sy = _padded(PPoly.from_spline(make_interp_spline(t, Y, k=1)), 4)
        else:
            sx, sy = CubicSpline(t, X), CubicSpline(t, Y)
        if derivs is not None:
            polys = [sx, sy] + [CubicSpline(t, d) for d in derivs]
        else:
            polys = [sx, sy, sx.derivative(1), sy.derivative(1), sx.derivative(2), sy.derivative(2)]
        self.ncoef = max(p.c.shape[0] for p in polys)
        self.polys = [_padded(p, self.ncoef) for p in polys]
        self.breakpoints = self.polys[0].x.copy()
        if any(not np.array_equal(p.x, self.breakpoints) for p in self.polys):
            raise ValueError("the six spline series must share their knots")
        self.n_u = 1 + self.ncoef * 6

    def _eval(self, t, lib):
        return tuple(p(t) for p in self.polys)

    def symbolic(self, t, u):
        tau = t - u[0]
        n = self.ncoef
        out = []
        for k in range(6):
            c = u[1 + n * k: 1 + n * (k + 1)]
            v = c[0]
            for j in range(1, n):
                v = v * tau + c[j]          # Horner, highest power first (PPoly's order)
            out.append(v)
        return ca.vertcat(*out)

    def u_columns(self, grid):
        grid = np.asarray(grid, float)
        x = self.breakpoints
        mid = np.concatenate([[grid[0]], 0.5 * (grid[1:] + grid[:-1])])
        idx = np.clip(np.searchsorted(x, mid, side="right") - 1, 0, len(x) - 2)
        rows = [x[idx]] + [p.c[:, idx] for p in self.polys]
        return np.vstack(rows)

    def describe(self):
        d = {"type": self.kind, "points": self.n_points, "t_start_s": self.t_start,
             "t_end_s": self.t_end,
             "derivatives": "given (cubic splines)" if self.given else
             {"smooth": "cubic smoothing spline (GCV)", "interpolate": "interpolating quintic spline",
              "cubic": "interpolating cubic spline", "linear": "straight segments"}[self.fit]}
        if self.source:
            d["file"] = self.source
        return d


#: samples whose spacing departs from their mean spacing by at most this fraction count as
#: equally spaced (a tracker's time stamps rounded to 0.1 ms at 30 Hz depart by 0.3 %)
EVEN_SPACING = 0.05


def gcv_lambda(t, y) -> float | None:
    """The smoothing parameter λ [s³] of the cubic smoothing spline
    min Σ (y_i − f(t_i))² + λ ∫ f''(t)² dt of samples ``y`` at times ``t``, chosen by
    generalised cross-validation (GCV, Craven & Wahba 1979), in O(n log n).

    For equally spaced samples (spacing h, within :data:`EVEN_SPACING`) the spline is, at the
    frequencies the smoothing acts on, the discrete smoother min Σ (y_i − z_i)² + s Σ (Δ²z_i)²
    with s = λ / h³ (∫ f''² ≈ Σ (Δ²z / h²)² h).  With reflecting ends the DCT-II diagonalises
    it (Garcia 2010, "Robust smoothing of gridded data in one and higher dimensions"): the
    influence matrix has eigenvalues 1 / (1 + s μ_k), μ_k = (2 − 2 cos(kπ/n))², so the GCV
    score n·RSS / (n − tr H)² of every s costs O(n).  It is minimised over log s on a grid,
    then by golden section.  scipy's own GCV (``lam=None``) evaluates the trace by a recursion
    in Python (2.4 s for two coordinates of a 2001-row track, 40× this; and on a 30 Hz track
    of the Fig. 3 fish it chose a spline 6× farther from the truth than this choice).
    Unequally spaced samples (gaps in a track): None, i.e. scipy's own GCV."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    n = len(y)
    dt = np.diff(t)
    h = (t[-1] - t[0]) / (n - 1)
    if n < 8 or np.max(np.abs(dt - h)) > EVEN_SPACING * h:
        return None
    from scipy.fft import dct

    yh2 = dct(y - y.mean(), norm="ortho") ** 2
    mu = (2.0 - 2.0 * np.cos(np.pi * np.arange(n) / n)) ** 2

    def score(log_s):
        s = 10.0 ** log_s
        keep = 1.0 / (1.0 + s * mu)
        return n * np.sum(((1.0 - keep) ** 2) * yh2) / (n - np.sum(keep)) ** 2

    grid = np.linspace(-6.0, 18.0, 97)
    i = int(np.argmin([score(g) for g in grid]))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(40):                      # golden section: the bracket shrinks 1e-8 times
        c, d = b - ratio * (b - a), a + ratio * (b - a)
        if score(c) < score(d):
            b = d
        else:
            a = c
    return float(10.0 ** (0.5 * (a + b)) * h ** 3)


def _padded(p, ncoef):
    """The PPoly ``p`` without zero-length intervals (B-spline conversions repeat the end knots)
    and with exactly ``ncoef`` coefficient rows (degree padded with zeros)."""
    from scipy.interpolate import PPoly

    keep = np.diff(p.x) > 0
    x = np.append(p.x[:-1][keep], p.x[-1])
    c = p.c[:, keep]
    if c.shape[0] < ncoef:
        c = np.vstack([np.zeros((ncoef - c.shape[0], c.shape[1])), c])
    return PPoly(c, x, extrapolate=True)
