"""The paper's closed-form inverse (section III.B, eqs (17)-(29)), with honest diagnostics.

For a desired path X(t), Y(t) (with Ẋ, Ẏ, Ẍ, Ÿ), the yaw ODE (27), with (28)-(29) substituted,
is integrated forward for ψ(t), ω_z(t); then θ follows from (23) and θ̈ from (24).

What the method leaves unchecked, and this module measures:

* **Tail reversals.** Wherever θ̈ = 0 (twice per tail period) g1 = g2 = 0 and (23) is 0/0.  The
  samples within ±δ of each reversal (δ = 5 % of the median spacing of reversals), and those where
  sqrt(g1² + g2²) is below 5 % of its RMS, are not trusted:
  θ there is replaced by a cubic spline through the samples outside, and they are left out of
  the consistency statistics.
* **Consistency.** (26) holds by construction ((27) is derived from it), but nothing forces the θ
  of (23) to have the θ̈ of (24) as its second derivative.  The residual d²θ/dt² − θ̈ (d²θ/dt² of
  a cubic spline through the θ samples) is reported; a path the fish cannot swim shows up here.
* **Branch.** sgn θ̈ in (24)/(27) comes either from the tail frequency, as in the paper
  (``sign="frequency"``: sgn θ̈ = sgn(−sin(2πft + φ))), or from the state (``sign="state"``:
  for |θ| < 90°, cos θ > 0, so (18) gives sgn θ̈ = sgn g2).  With the frequency rule,
  θ = atan2(s g1, s g2) is quadrant-correct, so a branch the state contradicts shows as |θ| > 90°.
* **Sensitivity.** The forward integration of (27) amplifies heading errors; the growth of a
  1e-6 rad perturbation of ψ(0) is measured.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fishocp.sim.analysis import fit_sinusoid
from fishocp.model.fish import FishModel
from fishocp.model.paths import DesiredPath
from fishocp.sim.simulate import DEFAULT_ATOL, DEFAULT_RTOL
from fishocp.model.parts import DEFAULT_CONSISTENCY_REL_TOL, DEFAULT_STALL_DEG

PERTURBATION_RAD = 1e-6


@dataclass
class ClosedFormSolution:
    """Outcome of :func:`closed_form_inverse`; arrays on the output grid ``t`` (SI)."""

    status: int                 # 0 integrated, -1 integrator failure
    message: str
    t: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    psi: np.ndarray
    omega_z: np.ndarray
    theta: np.ndarray           # (23), repaired near reversals [rad]
    theta_raw: np.ndarray       # (23) as computed [rad]
    theta_ddot: np.ndarray      # (24) [rad/s²]
    consistency: np.ndarray     # d²θ/dt² − θ̈ [rad/s²], NaN near reversals
    residual_26: np.ndarray     # (26) [rad/s²]
    trusted: np.ndarray         # False within ±δ of a reversal
    diagnostics: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status == 0


#: theta counts as the sinusoid (6) it is fitted with when the fit's RMS residual is at most
#: this fraction of the fitted amplitude (or SINUSOID_FIT_FLOOR_DEG, for a nearly still
#: tail); beyond it the fitted parameters describe nothing the fish does
SINUSOID_FIT_FRACTION = 0.2
SINUSOID_FIT_FLOOR_DEG = 0.5

def _integrate_yaw(model, path: DesiredPath, grid, x0, sign, frequency, phase, rtol, atol, restarts):
    """Integrate (27) on ``grid``; the integrator is restarted at each time in ``restarts``
    (the frequency rule's sign switches, where the right-hand side jumps)."""
    psw = ca.SX.sym("psi_omega", 2)
    t = ca.SX.sym("t")
    up = ca.SX.sym("u_path", path.n_u)
    pd = path.symbolic(t, up)[2:6]
    if sign == "state":
        s = ca.sign(model.inverse_terms(psw[0], psw[1], pd)[1])
        u = up
    else:
        s = ca.SX.sym("s")
        u = ca.vertcat(up, s)
    dae = {"x": psw, "t": t, "u": u, "ode": model.yaw_ode(psw, pd, s)}
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 200_000,
            "disable_internal_warnings": True}   # failures are reported, not printed
    edges = np.concatenate([[grid[0]], restarts, [grid[-1]]])
    out = [np.asarray(x0, float)[None, :]]
    x = np.asarray(x0, float)
    for a, b in zip(edges[:-1], edges[1:]):
        g = grid[(grid >= a) & (grid <= b)]
        U = path.u_columns(g)
        if sign != "state":
            mid = np.concatenate([[g[0]], 0.5 * (g[1:] + g[:-1])])
            U = np.vstack([U, frequency_sign(mid, frequency, phase)[None, :]])
        F = ca.integrator("yaw27", "cvodes", dae, g[0], g, opts)
        xs = np.array(F(x0=x, u=U)["xf"]).T
        out.append(xs[1:])
        x = xs[-1]
    return np.vstack(out)


def frequency_sign(t, frequency, phase):
    """sgn θ̈ for θ = θ0 + A sin(2πft + φ): sgn(−sin(2πft + φ))."""
    return np.sign(-np.sin(2 * math.pi * frequency * np.asarray(t) + phase))


def frequency_switch_times(t0, t1, frequency, phase):
    """Zeros of sin(2πft + φ) in (t0, t1): the reversals the frequency rule imposes [s]."""
    k0 = math.ceil((2 * math.pi * frequency * t0 + phase) / math.pi)
    k1 = math.floor((2 * math.pi * frequency * t1 + phase) / math.pi)
    ts = (np.arange(k0, k1 + 1) * math.pi - phase) / (2 * math.pi * frequency)
    return ts[(ts > t0) & (ts < t1)]


def closed_form_inverse(model: FishModel, path: DesiredPath, t_out, psi0: float, omega0: float, *,
                        sign: str = "state", frequency: float | None = None, phase: float = 0.0,
                        stall=(-math.radians(DEFAULT_STALL_DEG), math.radians(DEFAULT_STALL_DEG)),
                        consistency_rel_tol: float = DEFAULT_CONSISTENCY_REL_TOL,
                        rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL
                        ) -> ClosedFormSolution:
    """Run the closed-form method of section III.B on ``path``.

    Parameters
    ----------
    model : FishModel
    path : DesiredPath
        Desired path (SI), covering ``t_out``.
    t_out : array_like
        Output times [s], equally spaced.
    psi0, omega0 : float
        Initial heading [rad] and yaw rate [rad/s] for (27).
    sign : {"state", "frequency"}
        Rule for sgn θ̈ (module docstring); "frequency" needs ``frequency`` [Hz] and ``phase`` [rad].
    stall : (float, float)
        Bounds on θ [rad].
    consistency_rel_tol : float
        The consistency test passes when RMS(d²θ/dt² − θ̈) ≤ this × RMS(θ̈).
    """
    if sign == "frequency" and not frequency:
        raise ValueError("sign='frequency' needs the tail frequency")
    t_out = np.asarray(t_out, float)
    switches = (frequency_switch_times(t_out[0], t_out[-1], frequency, phase)
                if sign == "frequency" else np.zeros(0))
    inner = np.concatenate([path.breakpoints, switches])
    grid = np.union1d(t_out, inner[(inner > t_out[0]) & (inner < t_out[-1])])
    keep = np.isin(grid, t_out)
    ps = path(t_out)
    try:
        sol = _integrate_yaw(model, path, grid, [psi0, omega0], sign, frequency, phase, rtol,
                             atol, switches)
        pert = _integrate_yaw(model, path, grid, [psi0 + PERTURBATION_RAD, omega0], sign,
                              frequency, phase, rtol, atol, switches)
    except RuntimeError as exc:
        msg = str(exc).strip().splitlines()[-1]
        nan = np.full_like(t_out, np.nan)
        return ClosedFormSolution(-1, f"integration of (27) failed: {msg}", t_out, ps.X, ps.Y, nan,
                             nan, nan, nan, nan, nan, nan, np.zeros_like(t_out, bool),
                             {"status": "failed", "message": msg})
    sol, pert = sol[keep], pert[keep]
    psi, omega = sol[:, 0], sol[:, 1]

    terms = np.array(model.inverse_terms.map(len(t_out))(psi, omega, ps.derivs()))
    g1, g2, base, root = terms[0], terms[1], terms[2], terms[3]
    vx, vy, vx_dot, vy_dot = terms[4], terms[5], terms[6], terms[7]
    if sign == "state":
        # g2 = 0 with g1 != 0 (a straight line at constant speed: no lateral force) is cos θ = 0,
        # θ = ±90°, not the 0/0 of a reversal: sgn θ̈ = +1 there puts θ = atan2(g1, 0)
        s = np.where(g2 == 0.0, 1.0, np.sign(g2))
    else:
        s = frequency_sign(t_out, frequency, phase)
    theta_ddot = s * root                                               # (24)
    theta_raw = np.arctan2(s * g1, s * g2)                              # (23), quadrant-correct
    omega_dot = base - s * model.coef.c6 * root                         # (27)
    vel = np.vstack([vx, vy, omega])
    acc = np.vstack([vx_dot, vy_dot, omega_dot])
    r26 = np.array(model.residual_26.map(len(t_out))(vel, acc, theta_ddot)).ravel()

    # -------- reversals: where sgn θ̈ changes
    change = np.nonzero(np.diff(s) != 0)[0]
    if sign == "frequency":
        rev_t = switches
    else:
        rev_t = np.array([_zero_crossing(t_out, g2, i) for i in change])
        rev_t = rev_t[(rev_t > t_out[0]) & (rev_t < t_out[-1])]   # as the frequency rule counts
    trusted = np.ones_like(t_out, bool)
    delta = 0.0
    if len(rev_t) >= 2:
        delta = 0.05 * float(np.median(np.diff(rev_t)))
    elif len(rev_t) == 1:
        delta = 0.05 * (t_out[-1] - t_out[0])
    delta = max(delta, 1.5 * float(np.median(np.diff(t_out))))
    for tr in rev_t:
        trusted &= np.abs(t_out - tr) > delta
    # samples where g1 and g2 both (nearly) vanish are 0/0 too, e.g. at the ends of the horizon
    trusted &= root > 0.05 * np.sqrt(np.mean(root ** 2))
    theta = theta_raw.copy()
    if trusted.sum() >= 4 and not trusted.all():
        from scipy.interpolate import CubicSpline

        theta[~trusted] = CubicSpline(t_out[trusted], np.unwrap(theta_raw[trusted]))(t_out[~trusted])

    # -------- consistency: d²θ/dt² of the θ samples against θ̈ of (24)
    from scipy.interpolate import CubicSpline

    d2 = CubicSpline(t_out, np.unwrap(theta))(t_out, 2)
    consistency = np.where(trusted, d2 - theta_ddot, np.nan)
    # the spline's end conditions spoil its second derivative over the first/last samples
    consistency[:3] = np.nan
    consistency[-3:] = np.nan
    ok = np.isfinite(consistency)
    rms_c = float(np.sqrt(np.mean(consistency[ok] ** 2))) if ok.any() else math.nan
    max_c = float(np.max(np.abs(consistency[ok]))) if ok.any() else math.nan
    rms_tdd = float(np.sqrt(np.mean(theta_ddot[ok] ** 2))) if ok.any() else math.nan

    # -------- stall, branch, (26), sensitivity
    lo, hi = stall
    outside = (theta < lo) | (theta > hi)
    dt = float(np.median(np.diff(t_out)))
    state_sign = np.sign(g2)
    disagree = trusted & (s != state_sign) & (state_sign != 0)
    dpsi = np.abs(pert[:, 0] - psi)
    growth = dpsi / PERTURBATION_RAD
    diag = {
        "status": "integrated",
        "sign_rule": sign,
        "reversals": {
            "count": int(len(rev_t)),
            "times_s": [float(v) for v in rev_t],
            "window_half_width_s": delta,
            "untrusted_time_fraction": float(1 - trusted.mean()),
            "resolution": "theta from (23) replaced, within the windows, by a cubic spline "
                          "through the samples outside; those samples are left out of the "
                          "consistency statistics",
            "max_abs_theta_jump_deg": float(np.degrees(np.max(np.abs(theta - theta_raw)))),
        },
        "consistency": {
            "rms_rad_s2": rms_c, "max_rad_s2": max_c, "rms_theta_ddot_rad_s2": rms_tdd,
            "relative_rms": rms_c / rms_tdd if rms_tdd and math.isfinite(rms_tdd) else math.nan,
            "tolerance_relative_rms": consistency_rel_tol,
        },
        "stall": {
            "bounds_deg": [math.degrees(lo), math.degrees(hi)],
            "max_abs_theta_deg": float(np.degrees(np.max(np.abs(theta)))),
            "theta_range_deg": [float(np.degrees(theta.min())), float(np.degrees(theta.max()))],
            "time_outside_s": float(outside.sum() * dt),
        },
        "residual_26": {"max_abs_rad_s2": float(np.max(np.abs(r26))),
                        "note": "zero by construction: (27) is derived from (26)"},
        "branch": {
            "samples_where_rules_disagree": int(disagree.sum()),
            "time_where_rules_disagree_s": float(disagree.sum() * dt),
            "note": "sgn(theta_ddot) of the chosen rule against sgn g2 (18), trusted samples",
        },
        "psi_sensitivity": _sensitivity(t_out, growth),
    }
    fit_mask = trusted & np.isfinite(theta)
    if fit_mask.sum() > 10:
        fit = fit_sinusoid(t_out, theta, mask=fit_mask)
        diag["theta_fit"] = {"offset_deg": math.degrees(fit["offset"]),
                             "amplitude_deg": math.degrees(fit["amplitude"]),
                             "frequency_hz": fit["frequency_hz"],
                             "phase_deg": math.degrees(fit["phase"]),
                             "rms_residual_deg": math.degrees(fit["rms_residual"])}
        diag["theta_fit"]["is_sinusoid"] = bool(fit["rms_residual"] <= max(
            SINUSOID_FIT_FRACTION * fit["amplitude"], math.radians(SINUSOID_FIT_FLOOR_DEG)))
    failed = []
    if diag["stall"]["time_outside_s"] > 0:
        failed.append("stall: theta leaves the stall bounds")
    if not (rms_c <= consistency_rel_tol * rms_tdd):
        failed.append("consistency: d2theta/dt2 of (23) differs from theta_ddot of (24)")
    if diag["residual_26"]["max_abs_rad_s2"] > 1e-6 * max(1.0, rms_tdd):
        failed.append("compatibility (26) residual not zero")
    diag["feasible_by_paper_method"] = not failed
    diag["failed_conditions"] = failed
    return ClosedFormSolution(0, "integrated", t_out, ps.X, ps.Y, psi, omega, theta, theta_raw,
                         theta_ddot, consistency, r26, trusted, diag)


def _zero_crossing(t, y, i):
    """Linear interpolation of the zero of y between samples i and i+1."""
    if y[i + 1] == y[i]:
        return float(t[i])
    return float(t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i]))


def _sensitivity(t, growth) -> dict:
    """Growth of a 1e-6 rad perturbation of ψ(0) along the forward integration of (27)."""
    out = {"perturbation_rad": PERTURBATION_RAD, "growth_at_end": float(growth[-1]),
           "max_growth": float(np.max(growth))}
    for level in (1e2, 1e4, 1e6):
        hit = np.nonzero(growth >= level)[0]
        out[f"time_to_growth_{level:.0e}_s"] = float(t[hit[0]]) if hit.size else None
    pos = growth > 1.0
    if pos.sum() > 10 and growth[-1] > 10:
        sl = np.polyfit(t[pos], np.log(growth[pos]), 1)[0]
        out["e_folding_time_s"] = float(1.0 / sl) if sl > 0 else None
    else:
        out["e_folding_time_s"] = None
    out["note"] = ("an error of ψ of size e at t = 0 is of size e × growth later; "
                   "trust θ(t) only while the integration error (~1e-10) × growth stays small")
    return out
