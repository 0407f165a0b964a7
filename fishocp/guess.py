"""Initial guesses for the collocation NLP, built by the tool.

The body states follow the desired path as a fish swimming forwards would: positions on the
path; heading along the path's direction of travel averaged over one tail period (a tracked or
simulated path wiggles at the tail frequency, and its instantaneous tangent swings by tens of
degrees about the heading); body velocities from the path velocity by (28); yaw rate the rate of
change of that heading.  Where the averaged speed is below 20 % of its median (a start from
rest) the heading is held at the given initial heading, or interpolated.  Before t = 0 (the
lead-in of a free initial state) the path is continued along its tangent.  The tail is the
paper's sinusoid (6) at the problem's tail frequency.

A varying offset (and amplitude) starts from a steering feed-forward measured on the model
itself (:func:`steering_guess`): the offset that turns the fish on the path's curvature, the
amplitude that swims at the path's speed.  (Started from the constant sinusoid's optimum
instead, a 108 s figure-eight — a circle-swimming fish on a path turning both ways — crawled
through hundreds of Ipopt iterations with steps of ~1 %.)

A free-form tail is not solved from this guess directly: :mod:`fishocp.feasibility` first solves the
sinusoid problem with constant parameters (offset, amplitude and phase free), which converges
from it, and starts the free-form solve from that optimum — so the free-form optimum is never
worse than the sinusoid's.
"""
from __future__ import annotations

import math

import numpy as np

from .ocp import SIN_PARAMS, Transcription
from .spec import FREE, TIME_EPS_S, VARYING
from .tail import Sinusoid


def default_sinusoid(tr: Transcription) -> np.ndarray:
    """[θ0, A, f, φ] for the guess: fixed values as given, free (or varying) ones at
    θ0 = mid-stall, A = half the stall half-range, f = the tail frequency, φ = 0."""
    ocp = tr.ocp
    lo, hi = ocp.stall
    free_default = {"offset": 0.5 * (lo + hi) if not (lo < 0 < hi) else 0.0,
                    "amplitude": 0.25 * (hi - lo), "frequency": ocp.frequency_guess, "phase": 0.0}
    law = ocp.law
    out = []
    for name in SIN_PARAMS:
        v = getattr(law, name) if law.type == "sinusoid" else FREE
        out.append(free_default[name] if v in (FREE, VARYING) else v)
    return np.array(out)


def moving_average(v, n: int) -> np.ndarray:
    """The centred moving average of ``v`` over ``n`` samples (at most len(v)), same length."""
    n = max(1, min(int(n), len(v)))
    return np.convolve(v, np.ones(n) / n, mode="same")


def travel_heading(ocp, t, psi0=None) -> np.ndarray:
    """Unwrapped heading guess [rad] at times ``t`` (module docstring)."""
    period = 1.0 / ocp.frequency_guess
    fine = np.arange(0.0, ocp.horizon + TIME_EPS_S, min(period / 20, ocp.horizon / 50))
    ps = ocp.path(fine)
    n = max(1, int(round(period / (fine[1] - fine[0]))))
    vx, vy = moving_average(ps.X_dot, n), moving_average(ps.Y_dot, n)
    speed = np.hypot(vx, vy)
    fast = speed > 0.2 * np.median(speed)
    if not fast.any():
        psi = np.full_like(fine, 0.0 if psi0 is None else psi0)
    else:
        head = np.unwrap(np.arctan2(vy[fast], vx[fast]))
        if psi0 is not None:
            head += 2 * math.pi * round((psi0 - head[0]) / (2 * math.pi))
            first = np.argmax(fast)
            psi = np.interp(fine, np.concatenate([fine[:first + 1], fine[fast]]),
                            np.concatenate([np.full(first + 1, psi0), head]))
        else:
            psi = np.interp(fine, fine[fast], head)
    return np.interp(t, fine, psi)


def path_following_guess(tr: Transcription, p: np.ndarray | None = None) -> np.ndarray:
    """Scaled initial guess for ``tr`` (see the module docstring)."""
    ocp = tr.ocp
    t = tr.t_points
    ps = ocp.path(np.maximum(t, 0.0))
    back = np.minimum(t, 0.0)
    X = ps.X + back * ps.X_dot
    Y = ps.Y + back * ps.Y_dot
    init = ocp.initial
    x0 = None
    if not isinstance(init, str) or init == "rest":
        x0 = np.zeros(6) if isinstance(init, str) else np.asarray(init, float)
    psi = travel_heading(ocp, np.maximum(t, 0.0), None if x0 is None else x0[2])
    c, si = np.cos(psi), np.sin(psi)
    vx = ps.X_dot * c + ps.Y_dot * si                                      # (28)
    vy = ps.Y_dot * c - ps.X_dot * si
    turn = np.gradient(psi, np.maximum(t, 0.0) + 1e-9 * np.arange(len(t)))
    XS = np.vstack([X, Y, psi, vx, vy, turn])
    if ocp.forward_only:
        XS[3] = np.maximum(XS[3], 0.0)
    if x0 is not None:
        XS[:, 0] = x0
    if p is None:
        p = default_sinusoid(tr)
    coefs = steering_guess(tr, p) if tr.varying else None
    if ocp.free_tail:
        coefs = {"theta": tr.fit_theta(Sinusoid(*p))}
    return tr.join(XS, p, coefs)


def steering_map(ocp, offset: float, amplitude: float) -> tuple[float, float]:
    """(signed path curvature per radian of offset [1/(m rad)], progression speed [m/s]) of the
    steady turn the model swims with (6) at ``offset``, ``amplitude`` [rad] and the tail
    frequency: a 40 s simulation from rest, the circle fitted on its last two thirds."""
    from .analysis import steady_circle
    from .simulate import simulate
    from .tail import Sinusoid

    f = ocp.frequency_guess
    t = np.arange(0.0, 40.0 + TIME_EPS_S, 0.05)
    r = simulate(ocp.model, Sinusoid(offset, amplitude, f), np.zeros(6), t)
    c = steady_circle(t, r.x, period_s=1.0 / f)
    speed = c["progression_speed_m_s"]
    curvature = c["mean_yaw_rate_rad_s"] / max(speed, 1e-9)
    return curvature / offset, speed


def steering_guess(tr: Transcription, p) -> dict:
    """B-spline coefficients of the varying offset (and amplitude) for the guess: the offset
    θ0(t) = κ(t)/k that turns the fish on the path's curvature κ(t) (averaged over a tail
    period), k from :func:`steering_map` (linear in the offset: the map is measured at half the
    offset the stall bounds leave); the amplitude A(t) = A · U(t)/U_A, the path speed U(t) over
    the speed U_A the model swims at amplitude A; both clipped to the stall bounds."""
    ocp = tr.ocp
    lo, hi = ocp.stall
    A = p[1]
    k, speed = steering_map(ocp, -0.5 * (0.5 * (hi - lo) - A), A)
    period = 1.0 / ocp.frequency_guess
    t = np.linspace(tr.t0, ocp.horizon, max(200, int(20 * (ocp.horizon - tr.t0) / period)))
    ps = ocp.path(np.maximum(t, 0.0))
    n = max(1, int(round(period / (t[1] - t[0]))))
    smooth = lambda v: moving_average(v, n)   # noqa: E731
    v = np.hypot(ps.X_dot, ps.Y_dot)
    kappa = smooth((ps.X_dot * ps.Y_ddot - ps.Y_dot * ps.X_ddot) / np.maximum(v, 1e-6) ** 3)
    amp = np.full_like(t, A)
    if "amplitude" in tr.varying:
        amp = np.clip(A * smooth(v) / max(speed, 1e-9), 0.2 * A, 0.5 * (hi - lo))
    off = np.clip(kappa / k, lo + amp, hi - amp)
    B = [np.array(b) for b in tr.spline_basis(t)]
    fit = {"offset": off, "amplitude": amp}
    rng = tr.parameter_ranges
    return {n: np.clip(np.linalg.lstsq(B[0], fit[n], rcond=None)[0], *rng[n]) for n in tr.varying}


def from_solution(tr_new: Transcription, tr_old: Transcription, w_old) -> np.ndarray:
    """Warm start: the old solution's polynomials sampled at the new grid's points (grid
    refinement, a free-form tail started from a sinusoid optimum, or the minimax problem
    started from the mean-square optimum); the tail's coefficients copied where the splines
    are the same, else fitted to the old tail."""
    XS = tr_old.sample(w_old, tr_new.t_points)["x"].T
    p = tr_old.split(w_old)[1]
    coefs = None
    if tr_new.ocp.free_tail:
        same = tr_old.ocp.free_tail and np.array_equal(tr_new.knots, tr_old.knots)
        coefs = {"theta": tr_old.spline_coefs(w_old)["theta"] if same
                 else tr_new.fit_theta(tr_old.tail_law(w_old))}
    elif tr_old.ocp.free_tail:
        p = default_sinusoid(tr_new)
    elif tr_new.varying and tr_old.varying:   # same knots (they do not depend on the grid)
        assert np.array_equal(tr_new.knots, tr_old.knots)
        coefs = tr_old.spline_coefs(w_old)
    return tr_new.join(XS, p, coefs)
