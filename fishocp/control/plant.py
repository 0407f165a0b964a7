"""The simulated tank (:class:`Tank`): the true fish (the plan's fish with its parameters
changed) moved by RK4 under the tail the servo executes, and the camera that sees it.  The one
tank of the closed loop (:func:`fishocp.control.closed_loop.closed_loop`) and of
``fishocp tank-sim`` (:class:`fishocp.control.tanksim.TankSim`)."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from fishocp.model.fish import NX, FishModel
from fishocp.model.params import FishParams


def true_fish(base: FishParams, fish=None) -> FishParams:
    """The true fish: ``base`` (the plan's) with the fields of ``fish`` changed — a
    :class:`FishParams` as it is, or a mapping ``{"C_D": 2.074}`` (keys with or without
    ``fish.``; values numbers > 0); ProblemError naming the key otherwise."""
    import dataclasses

    from fishocp.errors import ProblemError

    if fish is None:
        return base
    if isinstance(fish, FishParams):
        return fish
    names = {f.name for f in dataclasses.fields(FishParams)}
    changes = {}
    for key, value in dict(fish).items():
        name = str(key).removeprefix("fish.")
        if name not in names:
            raise ProblemError(None, "--fish", f"{key}: not a fish parameter; allowed: "
                               f"{', '.join('fish.' + n for n in sorted(names))}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if isinstance(value, bool) or not math.isfinite(v) or v <= 0:
            raise ProblemError(None, "--fish", f"{key}: must be a number > 0, got {value!r}")
        changes[name] = v
    return dataclasses.replace(base, **changes)


def _rk4(f, x, th, thdd, dt):
    """One RK4 step of ẋ = f(x, θ, θ̈) from ``x`` over ``dt``, θ and θ̈ given at t, t + dt/2
    and t + dt (symbolic)."""
    k1 = f(x, th[0], thdd[0])
    k2 = f(x + 0.5 * dt * k1, th[1], thdd[1])
    k3 = f(x + 0.5 * dt * k2, th[1], thdd[1])
    k4 = f(x + dt * k3, th[2], thdd[2])
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _rk4_step(model: FishModel) -> ca.Function:
    """One RK4 step x(t) -> x(t + dt) of the model under θ, θ̈ at t, t + dt/2, t + dt."""
    x = ca.SX.sym("x", NX)
    th, thdd, dt = ca.SX.sym("th", 3), ca.SX.sym("thdd", 3), ca.SX.sym("dt")
    return ca.Function("rk4", [x, th, thdd, dt], [_rk4(model.f, x, th, thdd, dt)])


def _integrate(step, law, x, t0: float, t1: float) -> np.ndarray:
    """The state ``x`` at ``t0`` moved to ``t1`` [s] by RK4 steps of at most
    :data:`RECORD_STEP_S` under the tail ``law``."""
    n = max(1, int(math.ceil((t1 - t0) / RECORD_STEP_S - 1e-9)))
    h = (t1 - t0) / n
    tt = t0 + h * np.arange(2 * n + 1) / 2
    th, thdd = law.theta(tt), law.theta_ddot(tt)
    for k in range(n):
        x = np.array(step(x, th[2 * k:2 * k + 3], thdd[2 * k:2 * k + 3], h)).ravel()
    return x


#: the true fish's integration step [s]: RK4's error at 2 ms on this motion is below 1e-9 m
RECORD_STEP_S = 0.002


class Tank:
    """The true fish at time ``t`` [s] in state ``x`` (X, Y, ψ, v_cx, v_cy, ω_z [SI]) and the
    camera that sees it.

    Parameters
    ----------
    base : FishParams
        The plan's fish.
    fish : FishParams or mapping or None
        What is true of the fish instead (:func:`true_fish`: ``{"C_D": 2.074}``).
    x0 : array_like
        Its state at t = 0.
    camera : fishocp.control.camera.Camera
        Its noise [m, rad] and seed; measurements draw X, Y, ψ in that order from one
        generator seeded with ``camera.seed``.
    """

    def __init__(self, base: FishParams, fish, x0, camera):
        self.fish = true_fish(base, fish)
        self.model = FishModel(self.fish)
        self._step = _rk4_step(self.model)
        self.x = np.asarray(x0, float).copy()
        self.t = 0.0
        self.camera = camera
        self._rng = np.random.default_rng(camera.seed)

    def advance(self, law, t1: float) -> np.ndarray:
        """The fish moved to ``t1`` [s] under the tail ``law`` (its ``theta`` and
        ``theta_ddot`` [rad, rad/s²] at the tank's times), in RK4 steps of at most
        :data:`RECORD_STEP_S`; returns the state (not finite: the true fish blew up)."""
        if t1 > self.t:
            self.x = _integrate(self._step, law, self.x, self.t, t1)
            self.t = float(t1)
        return self.x

    def measure(self, x=None) -> tuple[float, float, float]:
        """What the camera sees of the state ``x`` (default: now): X, Y [m] and ψ [rad] with
        its noise."""
        x = self.x if x is None else x
        cam = self.camera
        return (float(x[0] + self._rng.normal(0, cam.noise_m)),
                float(x[1] + self._rng.normal(0, cam.noise_m)),
                float(x[2] + self._rng.normal(0, cam.psi_noise)))
