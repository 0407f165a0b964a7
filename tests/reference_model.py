"""A reference model of the fish written from the paper with numpy and scipy alone: it imports
nothing of fishocp, so that a certificate, an export or a closed loop checked against it is
checked against an independent computation.

Equation numbers are the paper's (Makrodimitris, Nanos, Papadopoulos, "A Novel Trajectory
Planning Method for a Robotic Fish"): the coefficients (30)-(38) from Table I, the direct
dynamics (13)-(15) with the angle of attack β = atan2(v_cy, v_cx) (3) and ‖v_c‖ exact (no
smoothing: at rest every β term is multiplied by ‖v_c‖ = 0), the kinematics (16).  The servo
executes a not-a-knot cubic spline through its frames (servo.csv's documented servo model).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

#: Table I of the paper (SI)
TABLE_I = {"m_b": 0.3, "m_star": 4.42, "l1": 0.07, "l2": 0.05, "J": 0.0005, "S_A": 0.011,
           "C_D": 2.44, "C_L": 3.41, "K_D": 0.00065, "rho": 1000.0, "added_mass_ratio": 0.1}


def coefficients(fish: dict) -> dict:
    """c1 ... c6, m1, m2, J of (30)-(38); added masses 10 % of m_b in every direction
    (section II) unless the fish says otherwise."""
    p = {**TABLE_I, **{k: v for k, v in fish.items() if v is not None}}
    rx = p.get("added_mass_ratio_x", p["added_mass_ratio"])
    ry = p.get("added_mass_ratio_y", p["added_mass_ratio"])
    return {"c1": 0.5 * p["rho"] * p["S_A"] * p["C_D"],                      # (30)
            "c2": 0.5 * p["rho"] * p["S_A"] * p["C_L"],                      # (31)
            "c3": 0.5 * p["m_star"] * p["l2"] ** 2,                          # (32)
            "c4": p["K_D"] / p["J"],                                         # (33)
            "c5": p["l2"] ** 2 * p["m_star"] * p["l1"] / (2 * p["J"]),       # (34)
            "c6": p["m_star"] * p["l2"] ** 3 / (3 * p["J"]),                 # (35)
            "m1": (1 + rx) * p["m_b"], "m2": (1 + ry) * p["m_b"],            # (36), (37)
            "J": p["J"]}                                                     # (38)


def rhs(x, theta, theta_ddot, k: dict) -> np.ndarray:
    """ẋ of the state [X, Y, ψ, v_cx, v_cy, ω_z]: (13)-(16)."""
    _, _, psi, vx, vy, w = x
    n = math.hypot(vx, vy)
    beta = math.atan2(vy, vx) if n > 0 else 0.0                              # (3)
    s, c = math.sin(theta), math.cos(theta)
    m1, m2 = k["m1"], k["m2"]
    vx_dot = (m2 * vy * w - k["c1"] * vx * n + k["c2"] * vy * n * beta
              - k["c3"] * theta_ddot * s) / m1                               # (13)
    vy_dot = (k["c3"] * theta_ddot * c - m1 * vx * w - k["c1"] * vy * n
              - k["c2"] * vx * n * beta) / m2                                # (14)
    w_dot = ((m1 - m2) / k["J"] * vx * vy - k["c4"] * w * abs(w)
             - k["c5"] * theta_ddot * c - k["c6"] * theta_ddot)              # (15)
    return np.array([math.cos(psi) * vx - math.sin(psi) * vy,                # (16)
                     math.sin(psi) * vx + math.cos(psi) * vy, w, vx_dot, vy_dot, w_dot])


def servo_spline(t_frames, theta_deg) -> CubicSpline:
    """The profile the servo executes: a not-a-knot cubic spline through its frames [rad]."""
    return CubicSpline(np.asarray(t_frames, float), np.radians(theta_deg), bc_type="not-a-knot")


def simulate(spline: CubicSpline, x0, t, fish: dict | None = None) -> np.ndarray:
    """The fish driven by ``spline`` from the state ``x0`` at ``t[0]``, by scipy's DOP853
    (rtol 1e-10, atol 1e-12, no step longer than a frame), sampled at ``t`` [s]: (6, len(t))."""
    k = coefficients(fish or {})
    t = np.asarray(t, float)
    step = float(np.min(np.diff(spline.x))) if len(spline.x) > 1 else 0.02
    sol = solve_ivp(lambda tt, x: rhs(x, float(spline(tt)), float(spline(tt, 2)), k),
                    (float(t[0]), float(t[-1])), np.asarray(x0, float), method="DOP853",
                    t_eval=t, rtol=1e-10, atol=1e-12, max_step=step)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y


def result_run(folder: Path, t, x0=None, fish: dict | None = None) -> np.ndarray:
    """A result folder's servo.csv executed by the reference fish: its fish from
    summary.json (``fish`` overrides), from the state ``x0`` (default summary.json's initial
    state: the pose at rest where the fish is put), sampled at ``t``: (6, len(t))."""
    folder = Path(folder)
    s = json.loads((folder / "summary.json").read_text())
    data = np.loadtxt(folder / "servo.csv", delimiter=",", skiprows=1, comments="#")
    x0 = s["initial_state"] if x0 is None else x0
    return simulate(servo_spline(data[:, 0], data[:, 1]), x0, t, {**s["fish"], **(fish or {})})


def circle_point(t, center, radius, speed, start_angle_deg=-90.0, ccw=True):
    """The desired point of a circle path at its own clock ``t`` [s] (X, Y) [m]."""
    a = math.radians(start_angle_deg) + (1 if ccw else -1) * speed / radius * np.asarray(t)
    return center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)
