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


class DesiredPath:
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
class Circle(DesiredPath):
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
class Line(DesiredPath):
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
class Lemniscate(DesiredPath):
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
class FigureEight(DesiredPath):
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


class SplinePath(DesiredPath):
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
    times.  Past the last sample, waypoints go on along their end tangent at their end speed (as
    a free timing's curve does, :attr:`continues`): what a plan's tail-out is scored against.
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
        t = np.asarray(t, float)
        out = [p(t) for p in self.polys]
        past = t > self.t_end
        if self.continues and np.any(past):   # the end tangent at the end speed
            X, Y, dX, dY = self._end
            tau = t - self.t_end
            out = [np.where(past, v, o) for v, o in
                   zip((X + dX * tau, Y + dY * tau, dX + 0 * tau, dY + 0 * tau, 0 * tau, 0 * tau),
                       out)]
        return tuple(out)

    @property
    def continues(self) -> bool:
        """Whether the path goes on past its last sample along its end tangent at its end
        speed: time-stamped waypoints do.  A CSV track does not: the Fig. 3 track
        (problems/tracked.yaml, a circle) so continued pulled its plan's last second to 29.9
        deg against at most 29.0 before it; its samples end where the track does."""
        return self.kind == "waypoints"

    @property
    def _end(self):
        """(X, Y, Ẋ, Ẏ) at the last sample."""
        return tuple(float(p(self.t_end)) for p in self.polys[:4])

    def _continuation_coefs(self) -> np.ndarray:
        """The continuation past the last sample as one more piece (PPoly order, highest power
        first, padded): X = X_end + Ẋ_end (t - t_end), Ẋ = Ẋ_end, Ẍ = 0 (and Y alike)."""
        X, Y, dX, dY = self._end
        c = np.zeros((self.ncoef, 6))
        c[-1, :4] = X, Y, dX, dY
        c[-2, 0], c[-2, 1] = dX, dY
        return c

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
        past = mid > self.t_end            # intervals after the last sample: the continuation
        if self.continues and np.any(past):
            c = self._continuation_coefs()
            rows[0] = np.where(past, self.t_end, rows[0])
            for k in range(6):
                rows[1 + k] = np.where(past[None, :], c[:, k:k + 1], rows[1 + k])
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


class Delayed(DesiredPath):
    """``path`` on a clock that starts ``delay`` [s] later: its value at t is path(t − delay),
    so that a run-up of ``delay`` seconds comes before the path's own t = 0.  Before that (the
    run-up, never scored) the start is continued backwards along its tangent, which only the
    initial guesses see."""

    def __init__(self, path: DesiredPath, delay: float):
        self.inner, self.delay = path, float(delay)
        self.t_start = path.t_start + self.delay
        self.t_end = path.t_end + self.delay
        self.n_u = path.n_u
        self.breakpoints = np.asarray(path.breakpoints, float) + self.delay
        self.speed = getattr(path, "speed", None)

    def __call__(self, t) -> PathSample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = t - self.delay
        ps = self.inner(np.maximum(tau, 0.0))
        back = np.minimum(tau, 0.0)
        return PathSample(t, ps.X + back * ps.X_dot, ps.Y + back * ps.Y_dot,
                          ps.X_dot, ps.Y_dot, np.where(back < 0, 0.0, ps.X_ddot),
                          np.where(back < 0, 0.0, ps.Y_ddot))

    def symbolic(self, t, u):
        return self.inner.symbolic(t - self.delay, u)

    def u_columns(self, grid):
        return self.inner.u_columns(np.asarray(grid, float) - self.delay)

    def describe(self):
        return self.inner.describe()


# ============================================================================ free timing
#: a free timing is scored from the nearest point of the curve within this much arc length [m]
#: of where the plan is at that time (the closed loop, a robustness study): ten tolerances of
#: along-track lag, and a curve that crosses itself is matched on its own branch
CURVE_WINDOW_M = 0.1


def nearest_on_curve(s_grid, px, py, s_near, X, Y, window_m: float):
    """The points of a curve, given as points (``px``, ``py``) [m] at increasing arc lengths
    ``s_grid`` [m], nearest to the points (X, Y) [m], each searched only within ``window_m``
    [m] of arc length of ``s_near`` [m], where that point is planned: a curve that crosses
    itself (a figure-eight) is matched on its own branch.  The scoring of a free timing, whose
    path is the curve and whose timing is the plan's choice.  Returns (X, Y) of the nearest
    points; NaN where ``s_near`` or the point is not finite."""
    s_grid, px, py = (np.asarray(v, float) for v in (s_grid, px, py))
    s_near, X, Y = (np.atleast_1d(np.asarray(v, float)) for v in (s_near, X, Y))
    Xn, Yn = np.full(len(s_near), np.nan), np.full(len(s_near), np.nan)
    ok = np.flatnonzero(np.isfinite(s_near) & np.isfinite(X) & np.isfinite(Y))
    lo = np.searchsorted(s_grid, s_near[ok] - window_m)
    hi = np.searchsorted(s_grid, s_near[ok] + window_m, side="right")
    for i, a, b in zip(ok, lo, hi):
        a = min(a, len(s_grid) - 1)
        b = max(b, a + 1)
        k = a + int(np.argmin((px[a:b] - X[i]) ** 2 + (py[a:b] - Y[i]) ** 2))
        Xn[i], Yn[i] = px[k], py[k]
    return Xn, Yn


class Geometry:
    """A path drawn without its timing: the curve (X(s), Y(s)) by its arc length s in
    [0, ``length``] [m].  ``point(s)`` evaluates it with numpy, ``symbolic(s)`` as CasADi
    expressions (for the NLP of a free timing).  Beyond its ends the curve goes on (a circle
    keeps circling, a line and a drawn curve along their end tangents), so that a fish that
    has reached the end may swim on; that part is never scored."""

    length: float = 0.0
    kind: str = "geometry"

    def point(self, s) -> tuple[np.ndarray, np.ndarray]:
        f = self.function()
        s = np.atleast_1d(np.asarray(s, float))
        xy = np.array(f(s[None, :]))
        return xy[0], xy[1]

    def symbolic(self, s):
        return self.function()(s)

    def nearest(self, s_near, X, Y, window_m: float, step_m: float = 5e-4):
        """The points of the curve nearest to (X, Y) [m], each searched within ``window_m``
        [m] of arc length of ``s_near`` [m] (where that point is planned), on a grid of
        ``step_m`` [m] (:func:`nearest_on_curve`)."""
        sg = np.linspace(0.0, self.length, max(2, int(math.ceil(self.length / step_m)) + 1))
        px, py = self.point(sg)
        return nearest_on_curve(sg, px, py, s_near, X, Y, window_m)

    def function(self) -> ca.Function:
        """(X, Y) [m] of s [m] as a CasADi Function (row vectors in, 2 rows out)."""
        raise NotImplementedError

    def describe(self) -> dict:
        raise NotImplementedError


@dataclass
class CircleGeometry(Geometry):
    """``laps`` laps of a circle of ``radius`` [m] about ``center`` from the polar angle
    ``start_angle`` [rad], counter-clockwise (``direction`` +1) or clockwise (−1)."""

    center: tuple
    radius: float
    direction: int = 1
    start_angle: float = 0.0
    laps: float = 1.0
    kind: str = "circle"

    @property
    def length(self) -> float:
        return 2 * math.pi * self.radius * self.laps

    def function(self):
        s = ca.MX.sym("s", 1, 1)
        a = self.start_angle + self.direction * s / self.radius
        f = ca.Function("circle", [s], [ca.vertcat(self.center[0] + self.radius * ca.cos(a),
                                                   self.center[1] + self.radius * ca.sin(a))])
        return f

    def describe(self):
        return {"type": "circle", "center": list(self.center), "radius": self.radius,
                "direction": "ccw" if self.direction > 0 else "cw",
                "start_angle_deg": math.degrees(self.start_angle), "laps": self.laps,
                "length_m": self.length}


@dataclass
class LineGeometry(Geometry):
    """A straight line of ``length_m`` from ``start`` [m] along ``heading`` [rad]."""

    start: tuple
    heading: float
    length_m: float
    kind: str = "line"

    @property
    def length(self) -> float:
        return self.length_m

    def function(self):
        s = ca.MX.sym("s", 1, 1)
        return ca.Function("line", [s], [ca.vertcat(self.start[0] + s * math.cos(self.heading),
                                                    self.start[1] + s * math.sin(self.heading))])

    def describe(self):
        return {"type": "line", "start": list(self.start),
                "heading_deg": math.degrees(self.heading), "length_m": self.length}


#: the spacing of the arc-length table of a drawn curve [m]: its cubic interpolation is
#: within ~kappa^2 ds^4 / 384 of the curve (far below a micrometre for curvatures of a fish's
#: turn, kappa < 100 1/m)
TABLE_DS_M = 2e-3


class DrawnGeometry(Geometry):
    """A curve drawn through points (x, y) [m] without times: an interpolating cubic spline
    (``fit`` "cubic", chord-length parametrised) or straight segments ("linear"); tabulated by
    arc length every :data:`TABLE_DS_M` and interpolated by a cubic B-spline (CasADi's
    ``interpolant``), continued along the end tangents."""

    def __init__(self, x, y, *, fit: str = "cubic", kind: str = "waypoints", source=None,
                 smooth: bool = False):
        from scipy.interpolate import CubicSpline, make_interp_spline, make_smoothing_spline

        x, y = np.asarray(x, float), np.asarray(y, float)
        chord = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
        if np.any(np.diff(chord) <= 0):
            raise ValueError("two consecutive points are the same")
        if smooth:
            sx = make_smoothing_spline(chord, x, lam=gcv_lambda(chord, x))
            sy = make_smoothing_spline(chord, y, lam=gcv_lambda(chord, y))
        elif fit == "linear":
            sx, sy = make_interp_spline(chord, x, k=1), make_interp_spline(chord, y, k=1)
        else:
            sx, sy = CubicSpline(chord, x), CubicSpline(chord, y)
        if fit == "linear" and not smooth:          # straight segments: u is the arc length
            u = chord.copy()
            arc = chord.copy()
        else:
            u = np.linspace(0.0, chord[-1], max(4000, 80 * len(x)))
            du = np.hypot(sx(u, 1), sy(u, 1))
            arc = np.concatenate([[0.0], np.cumsum(0.5 * (du[1:] + du[:-1]) * np.diff(u))])
        self.length = float(arc[-1])
        n = max(8, int(math.ceil(self.length / TABLE_DS_M)))
        s = np.linspace(0.0, self.length, n + 1)
        uu = np.interp(s, arc, u)
        X, Y = sx(uu), sy(uu)
        # the end tangents, continued for as long as the curve itself (a fish finishing early)
        ext = max(self.length, 0.5)
        m = max(1, int(math.ceil(ext / (s[1] - s[0]))))
        ds = s[1] - s[0]
        if fit == "linear" and not smooth:
            t0 = np.array([x[1] - x[0], y[1] - y[0]])
            t1 = np.array([x[-1] - x[-2], y[-1] - y[-2]])
        else:                                    # the spline's own end tangents
            t0 = np.array([sx(u[0], 1), sy(u[0], 1)], float)
            t1 = np.array([sx(u[-1], 1), sy(u[-1], 1)], float)
        t0, t1 = t0 / np.hypot(*t0), t1 / np.hypot(*t1)
        k = np.arange(1, m + 1) * ds
        self.s_table = np.concatenate([-k[::-1], s, self.length + k])
        self.x_table = np.concatenate([X[0] - k[::-1] * t0[0], X, X[-1] + k * t1[0]])
        self.y_table = np.concatenate([Y[0] - k[::-1] * t0[1], Y, Y[-1] + k * t1[1]])
        self.kind, self.source, self.fit, self.n_points = kind, source, fit, len(x)
        self.points = np.column_stack([x, y])
        self._f = None

    def function(self):
        if self._f is None:
            grid = [self.s_table.tolist()]
            gx = ca.interpolant("gx", "bspline", grid, self.x_table.tolist())
            gy = ca.interpolant("gy", "bspline", grid, self.y_table.tolist())
            s = ca.MX.sym("s", 1, 1)
            self._f = ca.Function("drawn", [s], [ca.vertcat(gx(s), gy(s))])
        return self._f

    def __getstate__(self):               # CasADi Functions are rebuilt after unpickling
        d = dict(self.__dict__)
        d["_f"] = None
        return d

    def describe(self):
        d = {"type": self.kind, "points": self.n_points, "length_m": self.length,
             "fit": self.fit}
        if self.source:
            d["file"] = self.source
        return d


class TimedGeometry(DesiredPath):
    """A curve swum at a constant ``speed`` [m/s] from ``t0`` [s] (before it, its start
    continued backwards): the nominal timing the initial guesses of a free timing follow."""

    def __init__(self, geometry: Geometry, speed: float, t0: float = 0.0):
        self.geometry, self.speed, self.t0 = geometry, float(speed), float(t0)

    def __call__(self, t) -> PathSample:
        t = np.atleast_1d(np.asarray(t, float))
        s = self.speed * (t - self.t0)
        ds = 1e-4
        X, Y = self.geometry.point(s)
        Xp, Yp = self.geometry.point(s + ds)
        Xm, Ym = self.geometry.point(s - ds)
        v = self.speed
        return PathSample(t, X, Y, (Xp - Xm) / (2 * ds) * v, (Yp - Ym) / (2 * ds) * v,
                          (Xp - 2 * X + Xm) / ds ** 2 * v * v, (Yp - 2 * Y + Ym) / ds ** 2 * v * v)

    def describe(self):
        return self.geometry.describe()
