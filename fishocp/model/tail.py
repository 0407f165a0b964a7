"""Tail laws θ(t): the paper's sinusoid (6) and C²-continuous piecewise cubics.

A tail law gives θ(t) [rad], θ̇(t) [rad/s] and θ̈(t) [rad/s²].  The model's thrust (7)-(8)
and moment (12) are driven by θ̈, so a law must have a defined second derivative:

* :class:`Sinusoid` — θ(t) = θ0 + A sin(2π f t + φ), eq. (6) with a phase.
* :class:`ModulatedSinusoid` — (6) with a slowly varying offset θ0(t) and/or amplitude A(t)
  (C² cubic splines on coarse knots): the fish beats at a fixed frequency and steers by biasing
  its stroke, as the paper's θ0 sets the turning radius (Fig. 5), but the bias may change along
  the path (a figure-eight, a corner).
* :class:`PiecewiseCubic` — a cubic spline, C² (θ̈ continuous and piecewise linear).  Tabulated
  laws (CSV ``t,theta_deg``), servo frames and the collocation's tail profile are all of this
  kind.  Tables are interpolated by a *not-a-knot* cubic spline through the samples.

Each law also has a symbolic form ``symbolic(t, u)`` whose parameters ``u`` are constant on each
interval of a time grid (``u_columns``); the simulator feeds these to CasADi's integrator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fishocp.model.parts import ROUND_EPS


class TailLaw:
    """Contract of a tail law.

    1. ``theta(t)``, ``theta_dot(t)``, ``theta_ddot(t)`` evaluate on numpy arrays [rad, rad/s, rad/s²].
    2. ``breakpoints`` are the times where θ''' may jump; the simulator steps onto each.
    3. ``n_u`` and ``symbolic(t, u)`` return CasADi expressions (θ, θ̈) of time and of the
       interval parameters ``u``; ``u_columns(grid)`` returns the parameters of each interval
       [grid[k-1], grid[k]] as column k (column 0 is unused).
    """

    n_u: int = 0
    breakpoints: np.ndarray = np.zeros(0)

    def theta(self, t):
        raise NotImplementedError

    def theta_dot(self, t):
        raise NotImplementedError

    def theta_ddot(self, t):
        raise NotImplementedError

    def symbolic(self, t, u):
        raise NotImplementedError

    def u_columns(self, grid: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def describe(self) -> dict:
        raise NotImplementedError


class _Stroke(TailLaw):
    """A law that beats at ``frequency`` [Hz] with ``phase`` [rad]: both in the units of the
    problem file too."""

    @property
    def frequency_hz(self) -> float:
        """f [Hz]."""
        return self.frequency

    @property
    def phase_deg(self) -> float:
        """φ [deg]."""
        return math.degrees(self.phase)


@dataclass(frozen=True)
class Sinusoid(_Stroke):
    """θ(t) = θ0 + A sin(2π f t + φ), eq. (6).  Angles in rad, f in Hz."""

    offset: float       # θ0 [rad]
    amplitude: float    # A [rad]
    frequency: float    # f [Hz]
    phase: float = 0.0  # φ [rad]

    n_u = 4
    breakpoints = np.zeros(0)

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.frequency

    @property
    def offset_deg(self) -> float:
        """θ0 [deg]."""
        return math.degrees(self.offset)

    @property
    def amplitude_deg(self) -> float:
        """A [deg]."""
        return math.degrees(self.amplitude)

    def theta(self, t):
        return self.offset + self.amplitude * np.sin(self.omega * np.asarray(t) + self.phase)

    def theta_dot(self, t):
        return self.amplitude * self.omega * np.cos(self.omega * np.asarray(t) + self.phase)

    def theta_ddot(self, t):
        return -self.amplitude * self.omega ** 2 * np.sin(self.omega * np.asarray(t) + self.phase)

    def envelope(self, t) -> np.ndarray:
        """(θ0, θ0', θ0'', A, A', A'') at times t, shape (6, len(t)): constants here (see
        :class:`ModulatedSinusoid`)."""
        n = np.atleast_1d(t).size
        return np.outer([self.offset, 0.0, 0.0, self.amplitude, 0.0, 0.0], np.ones(n))

    @staticmethod
    def expr(t, offset, amplitude, frequency, phase):
        """(θ, θ̇, θ̈) of (6) for symbolic or numeric arguments: :func:`modulated_expr` with a
        constant offset and amplitude."""
        return modulated_expr(t, (offset, 0.0, 0.0, amplitude, 0.0, 0.0), frequency, phase)

    def symbolic(self, t, u):
        th, _, thdd = self.expr(t, u[0], u[1], u[2], u[3])
        return th, thdd

    def u_columns(self, grid):
        col = np.array([self.offset, self.amplitude, self.frequency, self.phase])
        return np.tile(col[:, None], (1, len(grid)))

    def describe(self):
        return {"type": "sinusoid", "offset_deg": math.degrees(self.offset),
                "amplitude_deg": math.degrees(self.amplitude), "frequency_hz": self.frequency,
                "phase_deg": math.degrees(self.phase)}


class PiecewiseCubic(TailLaw):
    """A C² cubic spline θ(t) on knots ``t`` [s] with values ``theta`` [rad].

    Built with scipy's ``CubicSpline`` (not-a-knot ends unless ``bc_type`` says otherwise).
    Beyond the last knot the last cubic is continued.
    """

    n_u = 5

    def __init__(self, t, theta, bc_type="not-a-knot", source: str = "table"):
        from scipy.interpolate import CubicSpline

        t = np.asarray(t, dtype=float)
        theta = np.asarray(theta, dtype=float)
        self.spline = CubicSpline(t, theta, bc_type=bc_type, extrapolate=True)
        self.breakpoints = t.copy()
        self.source = source

    @classmethod
    def from_derivatives(cls, t, theta, theta_dot, theta_ddot, source: str):
        """Exact C² cubic through nodes where θ, θ̇, θ̈ are known and θ''' is constant between
        them (the collocation's tail profile).  Natural-style construction via scipy's PPoly."""
        from scipy.interpolate import PPoly

        t = np.asarray(t, float)
        h = np.diff(t)
        thddd = np.diff(theta_ddot) / h
        c = np.vstack([thddd / 6.0, theta_ddot[:-1] / 2.0, theta_dot[:-1], theta[:-1]])
        obj = cls.__new__(cls)
        obj.spline = PPoly(c, t, extrapolate=True)
        obj.breakpoints = t.copy()
        obj.source = source
        return obj

    @classmethod
    def from_bspline(cls, knots, coefs, source: str):
        """The cubic B-spline with breakpoints ``knots`` (ends clamped) and ``len(knots) + 2``
        coefficients ``coefs``, as a piecewise cubic.  Each coefficient moves the spline on at
        most four intervals, and the spline stays within the coefficients' range (convex hull);
        equal coefficients give that constant."""
        from scipy.interpolate import BSpline, PPoly

        k = np.asarray(knots, float)
        tk = np.concatenate([[k[0]] * 3, k, [k[-1]] * 3])
        pp = PPoly.from_spline(BSpline(tk, np.asarray(coefs, float), 3, extrapolate=True))
        idx = np.flatnonzero(np.diff(pp.x) > 0)            # drop the clamped ends' empty pieces
        obj = cls.__new__(cls)
        obj.spline = PPoly(pp.c[:, idx], np.append(pp.x[idx], pp.x[idx[-1] + 1]), extrapolate=True)
        obj.breakpoints = obj.spline.x.copy()
        obj.source = source
        return obj

    def theta(self, t):
        return self.spline(t)

    def theta_dot(self, t):
        return self.spline(t, 1)

    def theta_ddot(self, t):
        return self.spline(t, 2)

    @staticmethod
    def piece(t, u):
        """(value, first, second derivative) of one spline piece u = [x_k, c0, c1, c2, c3]
        (scipy's PPoly coefficients, highest power first), symbolic or numeric."""
        tau = t - u[0]
        val = u[4] + tau * (u[3] + tau * (u[2] + tau * u[1]))
        d1 = u[3] + tau * (2.0 * u[2] + 3.0 * u[1] * tau)
        d2 = 2.0 * u[2] + 6.0 * u[1] * tau
        return val, d1, d2

    def symbolic(self, t, u):
        th, _, thdd = self.piece(t, u)
        return th, thdd

    def u_columns(self, grid):
        grid = np.asarray(grid, float)
        x = self.spline.x
        # interval k of the grid is [grid[k-1], grid[k]]: use the spline piece at its midpoint
        mid = np.concatenate([[grid[0]], 0.5 * (grid[1:] + grid[:-1])])
        idx = np.clip(np.searchsorted(x, mid, side="right") - 1, 0, len(x) - 2)
        c = self.spline.c[:, idx]
        return np.vstack([x[idx], c[0], c[1], c[2], c[3]])

    def describe(self):
        return {"type": "piecewise_cubic", "source": self.source, "knots": int(len(self.breakpoints)),
                "t_start_s": float(self.breakpoints[0]), "t_end_s": float(self.breakpoints[-1])}


def modulated_expr(t, env, frequency, phase):
    """(θ, θ̇, θ̈) of θ = θ0(t) + A(t) sin(2π f t + φ) for symbolic or numeric arguments, where
    ``env`` = (θ0, θ0', θ0'', A, A', A'') at time t."""
    o, o1, o2, a, a1, a2 = (env[i] for i in range(6))
    w = 2.0 * math.pi * frequency
    s, c = ca.sin(w * t + phase), ca.cos(w * t + phase)
    return (o + a * s, o1 + a1 * s + a * w * c,
            o2 + a2 * s + 2.0 * a1 * w * c - a * w ** 2 * s)


class ModulatedSinusoid(_Stroke):
    """θ(t) = θ0(t) + A(t) sin(2π f t + φ): eq. (6) with its offset and amplitude C² cubic
    B-splines on breakpoints ``knots`` [s], with ``len(knots) + 2`` coefficients each
    (``offset``, ``amplitude`` [rad]; see :meth:`PiecewiseCubic.from_bspline`).  Equal
    coefficients give a constant, i.e. (6) itself."""

    n_u = 11

    def __init__(self, knots, offset, amplitude, frequency: float, phase: float = 0.0):
        self.knots = np.asarray(knots, float)
        self.offset_coefs = np.asarray(offset, float)
        self.amplitude_coefs = np.asarray(amplitude, float)
        self.offset_spline = PiecewiseCubic.from_bspline(self.knots, offset, "offset spline")
        self.amplitude_spline = PiecewiseCubic.from_bspline(self.knots, amplitude,
                                                            "amplitude spline")
        self.frequency, self.phase = float(frequency), float(phase)
        self.breakpoints = self.knots.copy()

    def envelope(self, t) -> np.ndarray:
        """(θ0, θ0', θ0'', A, A', A'') at times t, shape (6, len(t))."""
        t = np.atleast_1d(np.asarray(t, float))
        o, a = self.offset_spline.spline, self.amplitude_spline.spline
        return np.vstack([o(t), o(t, 1), o(t, 2), a(t), a(t, 1), a(t, 2)])

    def _eval(self, t, k):
        shape = np.shape(t)
        out = modulated_expr(np.atleast_1d(np.asarray(t, float)), self.envelope(t),
                             self.frequency, self.phase)[k]
        return np.asarray(out, float).reshape(shape)

    def theta(self, t):
        return self._eval(t, 0)

    def theta_dot(self, t):
        return self._eval(t, 1)

    def theta_ddot(self, t):
        return self._eval(t, 2)

    def symbolic(self, t, u):
        env = PiecewiseCubic.piece(t, u[0:5]) + PiecewiseCubic.piece(t, ca.vertcat(u[0], u[5:9]))
        th, _, thdd = modulated_expr(t, env, u[9], u[10])
        return th, thdd

    def u_columns(self, grid):
        o = self.offset_spline.u_columns(grid)
        a = self.amplitude_spline.u_columns(grid)
        fp = np.tile([[self.frequency], [self.phase]], (1, o.shape[1]))
        return np.vstack([o, a[1:], fp])

    def describe(self):
        env = self.envelope(self.knots)
        return {"type": "modulated_sinusoid", "knots_s": self.knots.tolist(),
                "offset_at_knots_deg": np.degrees(env[0]).tolist(),
                "amplitude_at_knots_deg": np.degrees(env[3]).tolist(),
                "offset_coefficients_deg": np.degrees(self.offset_coefs).tolist(),
                "amplitude_coefficients_deg": np.degrees(self.amplitude_coefs).tolist(),
                "frequency_hz": self.frequency, "phase_deg": math.degrees(self.phase)}


def fade_in(t, duration: float, nu: int = 0):
    """A C² step from 0 (t <= 0) to 1 (t >= ``duration`` [s]): 10u³ − 15u⁴ + 6u⁵, u = t/T
    (value, slope and curvature 0 at both ends): a law faded in from rest; ``nu`` = 1, 2 its
    time derivatives [1/s, 1/s²]."""
    T = max(duration, 1e-12)
    u = np.clip(np.asarray(t, float) / T, 0.0, 1.0)
    if nu == 1:
        return 30 * u ** 2 * (1 - u) ** 2 / T
    if nu == 2:
        return 60 * u * (1 - u) * (1 - 2 * u) / T ** 2
    return u ** 3 * (10 - 15 * u + 6 * u ** 2)


class Joined(TailLaw):
    """``first`` before ``t_switch`` [s] and ``then`` from it on: the run-up's tail (a B-spline
    from rest) and the law of the path after it, joined C² (the NLP holds θ, θ̇, θ̈ equal at
    the switch)."""

    def __init__(self, first: TailLaw, then: TailLaw, t_switch: float):
        self.first, self.then, self.t_switch = first, then, float(t_switch)
        bp = [b for b in np.asarray(first.breakpoints, float) if b < self.t_switch]
        bp += [self.t_switch] + [b for b in np.asarray(then.breakpoints, float)
                                  if b > self.t_switch]
        self.breakpoints = np.asarray(bp, float)
        self.n_u = 1 + first.n_u + then.n_u

    def _pick(self, t, name):
        t = np.asarray(t, float)
        a, b = getattr(self.first, name)(t), getattr(self.then, name)(t)
        return np.where(t < self.t_switch, a, b)

    def theta(self, t):
        return self._pick(t, "theta")

    def theta_dot(self, t):
        return self._pick(t, "theta_dot")

    def theta_ddot(self, t):
        return self._pick(t, "theta_ddot")

    def __getattr__(self, name):
        # the law's own parameters (offset_deg, frequency_hz, envelope, ...) are the path's
        if name in ("first", "then", "t_switch"):
            raise AttributeError(name)
        return getattr(self.then, name)

    def symbolic(self, t, u):
        n1 = self.first.n_u
        a = self.first.symbolic(t, u[1:1 + n1])
        b = self.then.symbolic(t, u[1 + n1:])
        return (ca.if_else(u[0] > 0.5, a[0], b[0]), ca.if_else(u[0] > 0.5, a[1], b[1]))

    def u_columns(self, grid):
        grid = np.asarray(grid, float)
        mid = np.concatenate([[grid[0]], 0.5 * (grid[1:] + grid[:-1])])
        flag = (mid < self.t_switch).astype(float)[None, :]
        return np.vstack([flag, self.first.u_columns(grid), self.then.u_columns(grid)])

    def describe(self):
        return {"type": "joined", "t_switch_s": self.t_switch, "runup": self.first.describe(),
                "law": self.then.describe()}


# ============================================================================ B-spline algebra
def clamped_knots(breakpoints) -> np.ndarray:
    """The knot vector of a clamped cubic B-spline with these breakpoints (ends repeated four
    times): ``len(breakpoints) + 2`` coefficients."""
    k = np.asarray(breakpoints, float)
    return np.concatenate([[k[0]] * 3, k, [k[-1]] * 3])


def bspline_design(breakpoints, t, nu: int = 0):
    """Sparse (len(t) × n_coef) matrix of the ``nu``-th derivative (0..3) of the clamped cubic
    B-spline basis on ``breakpoints`` at times ``t``: ``bspline_design(k, t, nu) @ c`` is the
    ``nu``-th derivative of the spline with coefficients ``c``.  Each row has at most four
    non-zeros (a coefficient acts on four intervals).  Derivatives use the B-spline derivative
    recurrence s' = Σ p (c_{i+1} − c_i)/(t_{i+p+1} − t_{i+1}) B_{i+1,p−1}."""
    from scipy import sparse
    from scipy.interpolate import BSpline

    tk = clamped_knots(breakpoints)
    t = np.clip(np.asarray(t, float), tk[0], tk[-1])
    nc = len(tk) - 4
    D = sparse.identity(nc, format="csr")
    p, knots = 3, tk
    for _ in range(nu):
        span = knots[p + 1:-1] - knots[1:-p - 1]            # t_{i+p+1} - t_{i+1}, i = 0..n-2
        n = len(span)
        diff = sparse.diags([-np.ones(n), np.ones(n)], [0, 1], shape=(n, n + 1), format="csr")
        D = sparse.diags(p / span) @ diff @ D
        knots, p = knots[1:-1], p - 1
    return (BSpline.design_matrix(t, knots, p) @ D).tocsr()


def bspline_derivative_matrix(breakpoints):
    """Sparse matrix D mapping the coefficients c of the clamped cubic B-spline on
    ``breakpoints`` to those of its derivative, a quadratic B-spline (``len(c) - 1`` of them):
    the derivative lies within the range of D @ c at every instant (convex hull)."""
    from scipy import sparse

    tk = clamped_knots(breakpoints)
    p = 3
    span = tk[p + 1:-1] - tk[1:-p - 1]
    n = len(span)
    diff = sparse.diags([-np.ones(n), np.ones(n)], [0, 1], shape=(n, n + 1), format="csr")
    return (sparse.diags(p / span) @ diff).tocsr()


def bspline_fit(breakpoints, t, values) -> np.ndarray:
    """Least-squares coefficients of the clamped cubic B-spline on ``breakpoints`` through
    ``values`` at ``t`` (several samples per interval)."""
    from scipy.sparse.linalg import spsolve

    B = bspline_design(breakpoints, t)
    return np.atleast_1d(spsolve((B.T @ B).tocsc(), B.T @ np.asarray(values, float)))


def bernstein_points(breakpoints, max_piece: float, min_split: int = 2):
    """Times at which to evaluate a piecewise cubic on ``breakpoints`` (each interval split into
    pieces of at most ``max_piece`` s, at least ``min_split`` of them), and the sparse matrix
    that maps its values there to the Bernstein coefficients of every piece.

    A cubic on a piece lies within the range of its four Bernstein coefficients (convex hull),
    so bounding the coefficients bounds the polynomial at *every* instant of the piece; the
    bound is tight to O(piece²): for A sin(2π f t) the largest coefficient exceeds A by
    A (2π f h)² / 24 (h the piece length; 0.06° for 15° at 1 Hz on 0.05 s pieces).
    Points are shared between neighbouring pieces (a piece's last coefficient is its value at
    its end), so no coefficient is constrained twice."""
    from scipy import sparse

    k = np.asarray(breakpoints, float)
    ends = [k[0]]
    for a, b in zip(k[:-1], k[1:]):
        m = max(min_split, math.ceil((b - a) / max_piece - ROUND_EPS))
        ends.extend(a + (b - a) * np.arange(1, m + 1) / m)
    ends = np.asarray(ends)
    u = np.array([0.0, 1 / 3, 2 / 3, 1.0])
    M = np.array([[math.comb(3, j) * ui ** j * (1 - ui) ** (3 - j) for j in range(4)] for ui in u])
    Minv = np.linalg.inv(M)                               # values at u -> Bernstein coefficients
    n = len(ends) - 1
    t = np.concatenate([(ends[:-1, None] + np.diff(ends)[:, None] * u[None, :3]).ravel(),
                        ends[-1:]])
    rows, cols, vals = [], [], []
    for j in range(n):
        for r in range(3):                                # coefficients b0, b1, b2 of piece j
            for c in range(4):
                rows.append(3 * j + r)
                cols.append(3 * j + c)
                vals.append(Minv[r, c])
    rows.append(3 * n)                                    # b3 of the last piece: its end value
    cols.append(3 * n)
    vals.append(1.0)
    H = sparse.csr_matrix((vals, (rows, cols)), shape=(3 * n + 1, 3 * n + 1))
    H.data[np.abs(H.data) < 1e-14] = 0.0
    H.eliminate_zeros()
    return t, H


# ============================================================================ the file form
def law_from_dict(law: dict):
    """The tail law that summary.json's ``tail.law`` describes (the one file form of a solved
    tail law: :meth:`fishocp.transcribe.tailparam.TailParametrisation.summary` writes it), the run-up's
    B-spline joined to it where there is one; None if it cannot be read (an older folder)."""
    main = _main_law_from_dict(law)
    up = law.get("runup")
    if main is None or not up:
        return main
    try:
        first = PiecewiseCubic.from_bspline(up["knots_s"], np.radians(up["coefficients_deg"]),
                                            "run-up")
        return Joined(first, main, float(up["t_end_s"]))
    except (KeyError, TypeError, ValueError):
        return None


def _main_law_from_dict(law: dict):
    r = math.radians
    try:
        if law.get("type") == "free" and "knots_s" in law:
            return PiecewiseCubic.from_bspline(law["knots_s"], np.radians(law["coefficients_deg"]),
                                               "solve")
        if law.get("type") == "sinusoid" and law.get("varying"):
            coefs = {}
            for n in ("offset", "amplitude"):
                coefs[n] = (np.radians(law[f"{n}_coefficients_deg"]) if n in law["varying"] else
                            np.full(len(law["knots_s"]) + 2, r(law[f"{n}_deg"])))
            return ModulatedSinusoid(law["knots_s"], coefs["offset"], coefs["amplitude"],
                                     law["frequency_hz"], r(law["phase_deg"]))
        if law.get("type") == "sinusoid":
            return Sinusoid(r(law["offset_deg"]), r(law["amplitude_deg"]), law["frequency_hz"],
                            r(law["phase_deg"]))
    except (KeyError, TypeError, ValueError):
        pass
    return None


def law_text(law: dict) -> str:
    """One line for summary.json's ``tail.law`` (:func:`law_from_dict`'s form), in degrees
    and Hz."""
    if law["type"] != "sinusoid":
        return "free-form tail (C2 piecewise cubic)"
    parts = []
    for key, sym in (("offset", "theta0"), ("amplitude", "A")):
        if key in law.get("varying", ()):
            lo, hi = law[f"{key}_range_deg"]
            parts.append(f"{sym} {lo:.2f} ... {hi:.2f} deg (varying)")
        else:
            parts.append(f"{sym} = {law[key + '_deg']:.2f} deg")
    parts.append(f"f = {law['frequency_hz']:.3f} Hz")
    parts.append(f"phase = {law['phase_deg']:.1f} deg")
    return "sinusoid: " + ", ".join(parts)
