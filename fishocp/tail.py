"""Tail laws θ(t): the paper's sinusoid (6) and C²-continuous piecewise cubics.

A tail law gives θ(t) [rad], θ̇(t) [rad/s] and θ̈(t) [rad/s²].  The model's thrust (7)-(8)
and moment (12) are driven by θ̈, so a law must have a defined second derivative:

* :class:`Sinusoid` — θ(t) = θ0 + A sin(2π f t + φ), eq. (6) with a phase.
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


@dataclass(frozen=True)
class Sinusoid(TailLaw):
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

    def theta(self, t):
        return self.offset + self.amplitude * np.sin(self.omega * np.asarray(t) + self.phase)

    def theta_dot(self, t):
        return self.amplitude * self.omega * np.cos(self.omega * np.asarray(t) + self.phase)

    def theta_ddot(self, t):
        return -self.amplitude * self.omega ** 2 * np.sin(self.omega * np.asarray(t) + self.phase)

    @staticmethod
    def expr(t, offset, amplitude, frequency, phase):
        """(θ, θ̇, θ̈) of (6) for symbolic or numeric arguments."""
        w = 2.0 * math.pi * frequency
        s = ca.sin(w * t + phase)
        return offset + amplitude * s, amplitude * w * ca.cos(w * t + phase), -amplitude * w ** 2 * s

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

    def theta(self, t):
        return self.spline(t)

    def theta_dot(self, t):
        return self.spline(t, 1)

    def theta_ddot(self, t):
        return self.spline(t, 2)

    def symbolic(self, t, u):
        tau = t - u[0]
        th = u[4] + tau * (u[3] + tau * (u[2] + tau * u[1]))
        thdd = 2.0 * u[2] + 6.0 * u[1] * tau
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
