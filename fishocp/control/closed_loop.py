"""Closing the loop (the paper's future work): re-planning from the camera.

An open-loop plan is as good as the model: the paper's CFD drag coefficient put its simulated
fish about 5 % off the tracked one, and C_D had to be identified again (2.44 -> 2.074).
:class:`Controller` is a receding-horizon re-planner on the same model (13)-(16), built from a
solved plan.  It takes the camera's measurements of X, Y and ψ as they come
(:meth:`Controller.update`) and, at ``replan_hz``:

1. **estimates** the state, velocities included, with an extended Kalman filter on the model
   (13)-(16) driven by the tail the servo executes (one RK4 step per camera interval, the
   Jacobians from CasADi).  The filter also learns the model's error: the relative errors of
   C_D, C_L and K_D (30), (31), (33) (online identification, :data:`ADAPT`) and three
   accelerations beside them (:data:`ND`; what no parameter explains, such as the tank's
   ripples), each a random walk;
2. **predicts** the state to the time the new frames start, the first frame ``lead_s`` after
   the measurement's delivery (across the camera's latency);
3. **re-plans** the tail over the next ``horizon_s``: the plan's tail θ_p corrected, θ = θ_p +
   b + a θ_p, a bias b (the turn, as the paper's offset θ0 sets it) and a gain a (the stroke,
   which sets the speed), C² cubic B-splines with breakpoints every ``knot_s``.  Their first
   three coefficients continue the running correction (θ, θ̇, θ̈ continuous where the new
   frames join the old ones), their last three are equal (the correction held after the
   horizon).  The NLP is a least-squares tracking of the plan's own motion (within the
   tolerance of the path where it is scored, and during the run-up what brings the fish
   onto the path), the heading and, at the horizon's end, the velocities, by
   the model with the estimated errors, single shooting with RK4 steps of ``step_s``.  The
   stall, rate and acceleration limits hold at every frame of the horizon and after it; the
   tank's walls and the obstacles' margins are soft rows at the shooting nodes, inside the
   walls and the obstacles themselves (a re-plan from an estimate past a margin line steers
   back at a cost, :data:`~fishocp.control.defaults.SOFT_PENALTY`, instead of finding no
   step).  It is solved by a Gauss-Newton method (a qpOASES QP
   per step), warm-started from the running correction;
4. **returns** the frames from the join on (:class:`Command`).  The solver stops at the
   deadline (``lead_s`` less a frame period): a re-plan that is not ready in time returns
   None, leaves the frames already sent running, and is counted (``deadline_misses``).

:func:`closed_loop` simulates the plan with the controller in the loop on a "true" fish whose
parameters differ from the model's, seen by a :class:`Camera` with its rate, latency and noise,
beside the same fish open loop; :func:`write_closed_loop` writes its folder.
"""
from __future__ import annotations

import math

import numpy as np

from fishocp.control.camera import Camera
from fishocp.control.controller import Controller
from fishocp.control.defaults import LEAD_S
from fishocp.control.plant import RECORD_STEP_S, Tank
from fishocp.control.record import ClosedLoopResult, _version
from fishocp.model.fish import NX
from fishocp.model.parts import REPLAN_HORIZON_S as HORIZON_S, REPLAN_HZ
from fishocp.model.servo import servo_law


def closed_loop(result, *, fish=None, camera: Camera | None = None,
                replan_hz: float = REPLAN_HZ, horizon_s: float = HORIZON_S,
                lead_s: float = LEAD_S, record_hz: float = 100.0,
                controller=None) -> ClosedLoopResult:
    """The plan with the controller in the loop, on a "true" fish.

    Parameters
    ----------
    result : SolveResult or path-like
        The plan (its model is the controller's).
    fish : FishParams or dict, optional
        The true fish: its parameters, or the plan's fish with these fields changed (e.g.
        ``{"C_D": 2.074}``).
    camera : Camera, optional
        Its rate, latency and noise (default the paper's 30 Hz, 0.1 s, 1 mm).
    replan_hz, horizon_s, lead_s : float
        The controller's (:class:`Controller`).
    record_hz : float
        The rate of the record [Hz] (at least 50).
    controller : type, optional
        The controller's class (default :class:`Controller`): a subclass that re-plans its
        own way overrides :meth:`Controller.replan` and keeps the estimator, the frame
        buffer, the deadline and the counts (benchmarks/closed_loop.py puts do-mpc there).

    Returns
    -------
    ClosedLoopResult
        status "within_tolerance" | "outside_tolerance" | "failed" (the true fish could not
        be simulated).

    Raises
    ------
    ProblemError
        A plan without a tail, a fish key that is not a parameter or not > 0, controller
        options out of range (:meth:`Controller.check_options`), before any work.
    """
    from fishocp.sim.simulate import simulate

    ctrl = (controller or Controller)(result, replan_hz=replan_hz, horizon_s=horizon_s,
                                      lead_s=lead_s, camera=camera)
    cam = ctrl.camera
    res = ctrl.result
    problem = res.problem
    base = problem.fish
    x0 = np.asarray(res.initial_state, float)
    tank = Tank(base, fish, x0, cam)             # the true fish and the camera that sees it
    true, model = tank.fish, tank.model
    T = ctrl.plan_s
    t_cam = np.arange(0.0, T + 1e-9, 1.0 / cam.rate_hz)
    deliver = t_cam + cam.latency_s
    record_t = np.arange(0.0, T + 1e-9, 1.0 / max(record_hz, 50.0))
    cmd0 = ctrl.initial_command()
    # events: camera exposures and deliveries; between them the true fish is integrated
    # (RK4, RECORD_STEP_S) under the frames the servo holds at that moment
    events = sorted([(tc, 0, i) for i, tc in enumerate(t_cam)] +
                    [(td, 1, i) for i, td in enumerate(deliver) if td <= T] +
                    [(tr, 2, i) for i, tr in enumerate(record_t)])
    x, t_now = tank.x, 0.0
    xr = np.zeros((len(record_t), NX))
    true_at, meas = {}, []
    for te, kind, i in events:
        if te > t_now:
            x = tank.advance(ctrl.buffer.law, te)
            t_now = te
            if not np.all(np.isfinite(x)):
                changed = ", ".join(f"fish.{k} = {v:g}" for k, v in true.as_dict().items()
                                    if v != base.as_dict().get(k)) or "the plan's fish"
                return ClosedLoopResult(
                    "failed", f"the true fish ({changed}) could not be "
                    f"simulated past t = {te:.3f} s: its state is not finite (RK4 steps of "
                    f"{RECORD_STEP_S * 1e3:g} ms); a fish so far from the model is outside what "
                    "it can simulate", {"status": "failed", "failed_at_s": float(te)},
                    record_t, None, None, None, None, None, None, None)
        if kind == 2:
            xr[i] = x
        elif kind == 0:
            true_at[i] = x.copy()
        else:
            s_ = true_at[i]
            z = tank.measure(s_)
            meas.append((t_cam[i], *z, te))
            ctrl.update(t_cam[i], *z, now=te)       # a re-plan's frames go into the buffer
    # open loop: the plan's frames on the same fish
    open_ = simulate(model, servo_law(np.arange(len(cmd0.theta_deg)) / ctrl.rate_hz,
                                      np.radians(cmd0.theta_deg)), x0, record_t)
    # a free timing: the path is the curve, its timing the plan's choice, which the re-plan
    # does not re-time; scored from the nearest point of the curve (SolveResult.scored_desired)
    Xd, Yd = res.scored_desired(record_t, xr[:, 0], xr[:, 1])
    Xo, Yo = res.scored_desired(record_t, open_.x[:, 0], open_.x[:, 1]) if open_.success \
        else (Xd, Yd)
    timed = None
    if res.progress is not None:
        Xt, Yt = res.desired(record_t)
        timed = float(np.nanmax(np.hypot(xr[:, 0] - Xt, xr[:, 1] - Yt)))
    dev = np.hypot(xr[:, 0] - Xd, xr[:, 1] - Yd)
    dev_open = np.hypot(open_.x[:, 0] - Xo, open_.x[:, 1] - Yo) if open_.success else \
        np.full(len(record_t), np.nan)
    scored = np.isfinite(dev)
    mx = float(np.max(dev[scored])) if scored.any() else 0.0
    rms = float(np.sqrt(np.mean(dev[scored] ** 2))) if scored.any() else 0.0
    mo = float(np.nanmax(dev_open)) if scored.any() else 0.0
    tol = problem.tolerance_m
    within = mx <= tol
    st = ctrl.stats()
    summary = {
        "command": "closed-loop", "plan": problem.name, "fishocp_version": _version(),
        "max_deviation_m": mx, "rms_deviation_m": rms,
        "time_of_max_deviation_s": float(record_t[np.nanargmax(np.where(scored, dev, -1))])
        if scored.any() else None,
        "open_loop_max_deviation_m": mo, "tolerance_m": tol, "within_tolerance": bool(within),
        **st, "replan_hz": ctrl.replan_hz, "horizon_s": ctrl.horizon_s, "lead_s": ctrl.lead_s,
        "camera": cam.to_dict(), "true_fish": true.as_dict(), "model_fish": base.as_dict(),
        "frames": int(len(ctrl.buffer.theta)), "frame_rate_hz": ctrl.rate_hz,
        "runup_s": res.runup_s, "plan_s": T,
        "tank": problem.tank.summary() if problem.tank is not None else None,
        "scored": "from the curve (free timing)" if timed is not None else
                  "against the plan's timing",
        **({"max_deviation_timed_m": timed} if timed is not None else {})}
    # the true fish against the problem's own constraint list (the walls' and the obstacles'
    # margins, the keep-out zones, the speed limit), as the certificate checks a plan
    from fishocp.spec.constraints import of_problem

    breaches = [v for c in of_problem(problem)
                for v in c.check(record_t, [xr[:, i] for i in range(NX)])]
    summary.update(constraint_breaches=breaches, constraints_kept=not breaches)
    status = "within_tolerance" if within else "outside_tolerance"
    msg = (f"closed loop: largest deviation {mx * 1e3:.3g} mm"
           f"{' from the curve' if timed is not None else ''} "
           f"({'within' if within else 'outside'} the {tol * 1e3:g} mm tolerance), open loop "
           f"{mo * 1e3:.3g} mm; {st['replans']} re-plans, {st['deadline_misses']} deadline "
           f"misses")
    if timed is not None:
        msg += (f" (free timing: {timed * 1e3:.3g} mm against the plan's own timing, which the "
                "re-plan does not re-time)")
    if st["breaches"]:          # re-plans that steered back across a margin
        wb = st["largest_breach"]
        worst = "; ".join(f"{k} by {v * 1e3:.2g} mm" if k == "walls" else
                          f"{k} by {math.degrees(v):.2g} deg{'/s' if k == 'rate' else ''}"
                          if k in ("stall", "rate") else f"{k}" for k, v in wb.items())
        msg += (f", {st['breaches']} re-plans steered back across a margin the estimate "
                f"had crossed (at most: {worst})")
    if breaches:
        w = max(breaches, key=lambda v: v["by_m"])
        msg += (f"; the true fish broke {len(breaches)} constraint(s), worst {w['wall']} by "
                f"{w['by_m'] * 1e3:.3g} mm at t = {w['at_s']:.2f} s")
    if st["failures"]:          # re-plans that were made but not sent: say how many
        msg += (f", {st['failures']} not sent (their constraints, the tail's limits or the "
                "tank's walls, could not be kept from the estimated state)")
    summary.update(status=status, message=msg)
    law = ctrl.buffer.law
    tt = np.linspace(0.0, T, max(2, int(T * 1000) + 1))
    tail = problem.tail
    th, thd, thdd = law.theta(tt), law.theta_dot(tt), law.theta_ddot(tt)
    rate_ok = tail.max_rate is None or np.max(np.abs(thd)) <= tail.max_rate * (1 + 1e-6)
    accel_ok = tail.max_accel is None or np.max(np.abs(thdd)) <= tail.max_accel * (1 + 1e-6)
    summary.update(executed_tail={
        "max_abs_theta_deg": float(np.degrees(np.max(np.abs(th)))),
        "range_deg": [float(np.degrees(th.min())), float(np.degrees(th.max()))],
        "max_abs_theta_dot_deg_s": float(np.degrees(np.max(np.abs(thd)))),
        "max_abs_theta_ddot_deg_s2": float(np.degrees(np.max(np.abs(thdd)))),
        "limits": {"stall_deg": [math.degrees(tail.stall_min), math.degrees(tail.stall_max)],
                   "max_rate_deg_s": None if tail.max_rate is None else
                   math.degrees(tail.max_rate),
                   "max_accel_deg_s2": None if tail.max_accel is None else
                   math.degrees(tail.max_accel)},
        "margins_kept": ctrl.limit_margins,
        # the stall bounds each side (an asymmetric [min, max] too), to a micro-degree
        "within_limits": bool(th.min() >= tail.stall_min - math.radians(1e-6) and
                              th.max() <= tail.stall_max + math.radians(1e-6) and
                              rate_ok and accel_ok)})
    theta = law.theta(record_t)
    return ClosedLoopResult(status, msg, summary, record_t, xr, open_.x, (Xd, Yd), theta,
                            ctrl.buffer.t, np.degrees(ctrl.buffer.theta), np.array(meas),
                            ctrl.log, desired_open=None if timed is None else (Xo, Yo))
