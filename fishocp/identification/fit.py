"""Identification of the fish from a tracked run: output-error least squares.

The paper identified the drag coefficient from the tracked centre-of-mass path of its fish
(C_D 2.44 from CFD, 2.074 identified; Fig. 3).  Here: given the tracked positions (t_i, X_i,
Y_i), the tail profile that was commanded θ(t) and the fish parameters ``names`` to estimate
(the others fixed), find the parameters p and the unknown state x0 at the first sample that
minimise

    Σ_i (X(t_i; p, x0) - X_i)² + (Y(t_i; p, x0) - Y_i)²,

X, Y the centre of mass of the direct model (13)-(16) driven by θ(t).  The model is the same
symbolic one (:meth:`fishocp.model.fish.FishModel.f_with`), transcribed by orthogonal collocation on
the track's own sample times (intervals longer than :data:`MAX_INTERVAL_S` split), and solved by
Ipopt; θ and θ̈ at the collocation points are the commanded law's.

Uncertainty: the Gauss-Newton covariance at the optimum, σ² (JᵀJ)⁻¹ with σ² the residual
variance (RSS / (2n - n_θ)) and J the sensitivities of the residuals to (p, x0), computed by
central differences of a second, independent evaluation — CVODES re-simulating the fitted
motion (:func:`fishocp.sim.simulate.simulate`).  That re-simulation is also the check that the fit
is a motion of the model: its residual RMS must agree with the collocation's.  The interval is
linearised: ``value ± 1.96 std``.  Two parameters whose estimates correlate beyond
:data:`CORRELATION_LIMIT`, or a Fisher matrix whose condition number (of its correlation form)
exceeds :data:`CONDITION_LIMIT`, cannot be told apart from the data: the result says so
(status "not_identifiable") and names the flat direction.
"""
from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from fishocp.transcribe.collocation import Collocation
from fishocp.errors import ProblemError
from fishocp.model.fish import NX, STATE_NAMES, FishModel
from fishocp.model.params import FishParams
from fishocp.model.parts import MAX_BODY_SPEED_M_S, MAX_YAW_RATE_RAD_S
from fishocp.identification.track import Identification, ShiftedLaw, Track, check_names, screen
from fishocp.identification.track import CLOCK_OFFSET

#: the longest collocation interval [s]; a track sampled more sparsely (or with gaps) has its
#: intervals split (30 Hz video: 33 ms intervals, degree 3: a quadrature error far below 1 mm)
MAX_INTERVAL_S = 0.04
#: bounds of a positive parameter: its starting value divided / multiplied by this factor
RANGE_FACTOR = 20.0
#: bounds of an added-mass ratio
ADDED_MASS_RANGE = (0.0, 5.0)
#: two estimates correlated beyond this cannot be told apart
CORRELATION_LIMIT = 0.95
#: condition number of the Fisher matrix in correlation form beyond which the fit is flat
CONDITION_LIMIT = 1e8
#: the fit's budget [CPU s]: Ipopt stops there (the fit fails, "not identified", instead of
#: running on), and `fishocp identify`'s supervisor ends a child stuck past it
FIT_BUDGET_S = 600.0
#: Ipopt for the fit
IPOPT = {"tol": 1e-10, "acceptable_tol": 1e-8, "max_iter": 500, "print_level": 0, "sb": "yes",
         "max_cpu_time": FIT_BUDGET_S}
#: barrier strategies tried in turn (monotone, Ipopt's default, converged on every track tried;
#: adaptive is the second attempt when it does not)
MU_STRATEGIES = ("monotone", "adaptive")
#: central-difference steps of the sensitivities: a relative step for the parameters, and
#: absolute steps for x0 [m, m, rad, m/s, m/s, rad/s]
REL_STEP = 1e-4
X0_STEPS = np.array([1e-4, 1e-4, 1e-4, 1e-5, 1e-5, 1e-4])
#: scales of the states in the NLP [m, m, rad, m/s, m/s, rad/s] and of the residuals [m]
STATE_SCALE = np.array([0.1, 0.1, 1.0, 0.02, 0.02, 1.0])
RESIDUAL_SCALE = 1e-3
#: physical bounds of the states in the fit [m, m, rad, m/s, m/s, rad/s] (those of a problem
#: file's initial_state): without them a stiff transient in the first interval (a yaw rate of
#: hundreds of rad/s damped by K_D) can absorb the initial state
STATE_BOUNDS = np.array([math.inf, math.inf, math.inf, MAX_BODY_SPEED_M_S, MAX_BODY_SPEED_M_S,
                         MAX_YAW_RATE_RAD_S])
#: smoothing of |v_c| [m/s] and |ω_z| [rad/s] in the fit and its re-simulation (the model's
#: surrogates (3)-(4), section on numerical traps): a fish starting from rest has v = 0, where
#: the unsmoothed norm's derivatives are unbounded; the bias is below (eps/|v|)² / 2 = 1e-6 at
#: 1 cm/s
EPS_V = 1e-5
EPS_W = 1e-4
#: a fit whose residual RMS exceeds NOISE_FACTOR x the track's own noise (a 2-d distance:
#: sqrt(2) sigma) plus NOISE_SLACK_M does not explain the track: never "identified"
NOISE_FACTOR = 3.0
NOISE_SLACK_M = 0.002
#: the most track samples a fit is built for (55 minutes of 30 Hz video); a longer track is
#: refused before anything is built (a 1e6-row track reached 4.4 GB)
MAX_TRACK_SAMPLES = 100_000
#: the most estimated parameters and track samples together (samples x (parameters + 7)
#: re-simulated residuals for the sensitivities)
MAX_SENSITIVITY_WORK = 2_000_000
#: the clock offset is searched within this range [s] (a camera's time stamps against the
#: servo's: frames of latency, a late start)
CLOCK_OFFSET_RANGE_S = 0.5
#: a residual that a clock offset lowers by more than this fraction is flagged
CLOCK_FLAG_FRACTION = 0.05
#: Gauss-Newton steps of the refinement that includes the clock offset
GN_STEPS = 8


def identify(track: Track, law, fish: FishParams, names, *, degree: int = 3) -> Identification:
    """Estimate the fish parameters ``names`` (and the state at the first sample; with
    :data:`CLOCK_OFFSET` among the names, the offset of the track's clock from the tail's too)
    from ``track`` driven by the commanded tail ``law`` (a TailLaw covering the track's
    times); ``fish`` gives the starting values and the fixed parameters (module docstring).

    The parameters asked for are identifiable when their own Fisher information — the
    initial state, a nuisance, eliminated (its Schur complement) — is well conditioned and no
    two of them correlate beyond :data:`CORRELATION_LIMIT`; a flat direction among the initial
    state alone is reported (``nuisance_flat_direction``), not held against them.  Whether or
    not the clock offset is asked for, the fit is refined by Gauss-Newton on the CVODES
    re-simulation with the offset free: an offset that lowers the residual by more than
    :data:`CLOCK_FLAG_FRACTION` and differs from 0 by more than two standard deviations is
    flagged."""
    names = check_names(names, track.source)
    want_clock = CLOCK_OFFSET in names
    fnames = [n for n in names if n != CLOCK_OFFSET]
    if len(track.t) > MAX_TRACK_SAMPLES:
        raise ProblemError(track.source, "", f"{len(track.t):,} samples, more than the "
                           f"{MAX_TRACK_SAMPLES:,} a fit is built for; resample the track (30 Hz "
                           "is enough) or cut it")
    if len(track.t) * (len(names) + NX + 1) > MAX_SENSITIVITY_WORK:
        raise ProblemError(track.source, "--estimate", f"{len(names)} parameters on "
                           f"{len(track.t):,} samples: the sensitivities need "
                           f"{len(track.t) * (len(names) + NX + 1):,} re-simulated samples, more "
                           f"than {MAX_SENSITIVITY_WORK:,}; estimate fewer parameters or "
                           "resample the track")
    track, outliers, noise = screen(track)
    t = np.asarray(track.t, float)
    t0_law, t1_law = law_span(law)
    if t[0] < t0_law - 1e-9 or t[-1] > t1_law + 1e-9:
        raise ProblemError(track.source, "t", f"the track covers {t[0]:g} ... {t[-1]:g} s but "
                           f"the tail commands only {t0_law:g} ... {t1_law:g} s; trim the track "
                           "or give the whole tail")
    p0 = np.array([_start(fish, n) for n in fnames])
    lo, hi = _bounds(fnames, p0)
    grid, at_sample = _grid(t)
    fit = _collocation_fit(_model(fish), fnames, law, grid, at_sample, track, p0, lo, hi,
                           degree)
    if not fit["success"]:
        return Identification("failed", f"not identified: Ipopt did not converge "
                              f"({fit['status']}); no estimate", names,
                              iterations=fit["iterations"], solver_status=fit["status"])
    p, x0 = fit["p"], fit["x0"]
    est_fish = dataclasses.replace(fish, **dict(zip(fnames, map(float, p))))
    # the second evaluation: CVODES from x0 with the estimates, and its sensitivities
    theta = np.concatenate([p, x0])
    r = _residuals(est_fish, fnames, law, track, theta)
    if r is None:
        return Identification("failed", "not identified: the fitted motion cannot be "
                              "re-simulated", names, iterations=fit["iterations"],
                              solver_status=fit["status"])
    rms = _rms(r)
    coll_rms = fit["rms"]
    if not math.isclose(rms, coll_rms, rel_tol=0.05, abs_tol=1e-4):
        return Identification("failed", f"not identified: the collocation fit (residual RMS "
                              f"{coll_rms * 1e3:.3g} mm) is not a motion of the model "
                              f"(re-simulated: {rms * 1e3:.3g} mm)", names,
                              iterations=fit["iterations"], solver_status=fit["status"])
    # the clock: Gauss-Newton with the offset free, from the fit at offset 0
    th_c, r_c, J_c = _gauss_newton(est_fish, fnames, law, track, np.append(theta, 0.0), lo, hi)
    clock = None
    if th_c is not None:
        sig2_c = float(r_c @ r_c) / max(r_c.size - th_c.size, 1)
        cov_c = sig2_c * np.linalg.pinv(J_c.T @ J_c)
        sd = float(math.sqrt(max(cov_c[-1, -1], 0.0)))
        rms_c = _rms(r_c)
        clock = {"offset_s": float(th_c[-1]), "std_s": sd, "estimated": want_clock,
                 "residual_rms_m_at_zero": rms, "residual_rms_m_at_offset": rms_c,
                 "flagged": bool(not want_clock and rms_c < (1 - CLOCK_FLAG_FRACTION) * rms
                                 and abs(th_c[-1]) > 2 * sd)}
    if want_clock:
        if th_c is None:
            return Identification("failed", "not identified: the refinement with the clock "
                                  "offset free could not re-simulate the track", names,
                                  iterations=fit["iterations"], solver_status=fit["status"])
        theta, r, J = th_c, r_c, J_c
        rms = _rms(r)
        p, x0 = theta[:len(fnames)], theta[len(fnames):len(fnames) + NX]
        est_fish = dataclasses.replace(fish, **dict(zip(fnames, map(float, p))))
    else:
        J = _jacobian(est_fish, fnames, law, track, theta)
    # the estimates' order: the fish parameters, then the clock offset (if asked), then x0
    k = len(fnames)
    if want_clock:
        order = list(range(k)) + [J.shape[1] - 1] + list(range(k, k + NX))
        J, theta = J[:, order], theta[order]
    labels = fnames + ([CLOCK_OFFSET] if want_clock else [])
    m = len(labels)
    if not np.all(np.isfinite(J)) or not np.any(J[:, :m]):
        return Identification("not_identifiable", "not identifiable from this track: the "
                              "residuals do not change with the estimated parameters", names,
                              dict(zip(labels, map(float, theta[:m]))), x0=x0,
                              residual_rms_m=rms, iterations=fit["iterations"],
                              solver_status=fit["status"], fish=est_fish, clock=clock)
    n_res, n_th = r.size, theta.size
    dof = max(n_res - n_th, 1)
    sigma2 = float(r @ r) / dof
    scale = np.where(np.abs(theta) > 0, np.abs(theta), 1.0)
    if want_clock:
        scale[m - 1] = 0.01                    # the offset's scale: 10 ms, not its value
    Js = J * scale                                         # columns of relative sensitivity
    F = Js.T @ Js
    try:
        cov = sigma2 * np.linalg.pinv(F) * np.outer(scale, scale)
        # the parameters' own information: the initial state (a nuisance) eliminated
        Fpp, Fpx, Fxx = F[:m, :m], F[:m, m:], F[m:, m:]
        Sch = Fpp - Fpx @ np.linalg.pinv(Fxx) @ Fpx.T
        d = np.sqrt(np.maximum(np.diag(Sch), 1e-300))
        cond = float(np.linalg.cond(Sch / np.outer(d, d)))
        dx = np.sqrt(np.maximum(np.diag(Fxx), 1e-300))
        cond_x = float(np.linalg.cond(Fxx / np.outer(dx, dx)))
    except np.linalg.LinAlgError:                           # SVD did not converge
        cond = cond_x = math.inf
        cov, Sch = np.full(F.shape, math.inf), np.full((m, m), math.inf)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr_all = cov / np.outer(np.maximum(std, 1e-300), np.maximum(std, 1e-300))
    values = {n: float(v) for n, v in zip(labels, theta[:m])}
    stds = {n: float(v) for n, v in zip(labels, std[:m])}
    ci = {n: [values[n] - 1.96 * stds[n], values[n] + 1.96 * stds[n]] for n in labels}
    at_bounds = [n for n, v, a, b in zip(fnames, p, lo, hi)
                 if v <= a * (1 + 1e-6) or v >= b * (1 - 1e-6)]
    problems = []
    for i in range(m):
        for j in range(i + 1, m):
            if abs(corr_all[i, j]) > CORRELATION_LIMIT:
                problems.append(f"{labels[i]} and {labels[j]} correlate at "
                                f"{corr_all[i, j]:+.3f}")
    flat = nuisance = None
    if cond > CONDITION_LIMIT:
        flat = _flat(Sch, labels, cond)
        problems.append(f"the data leave a flat direction (condition number {cond:.2g}): "
                        + ", ".join(f"{n} {v:+.2f}" for n, v in flat["direction"].items()))
    if cond_x > CONDITION_LIMIT:
        nuisance = _flat(F[m:, m:], [f"x0.{s_}" for s_ in STATE_NAMES], cond_x)
    if at_bounds:
        problems.append(f"{', '.join(at_bounds)} at the bound of its range: the interval "
                        "means nothing")
    wide = [n for n in labels if n != CLOCK_OFFSET and 1.96 * stds[n] > abs(values[n])]
    if wide:
        problems.append(f"the 95 % interval of {', '.join(wide)} is wider than the estimate")
    shown = ", ".join(f"{n} = {_shown(values[n], 1.96 * stds[n])}" for n in labels)
    far = rms > NOISE_FACTOR * math.sqrt(2) * noise + NOISE_SLACK_M
    if far:
        status = "poor_fit"
        msg = (f"not identified: the fit leaves a residual RMS of {rms * 1e3:.3g} mm, far above "
               f"the track's own noise (~{noise * 1e3:.2g} mm per coordinate): the model with "
               f"these estimates does not explain the track ({shown}, 95 %); check the tail "
               "file, the clock, glitches")
    elif problems:
        status = "not_identifiable"
        msg = f"not identifiable from this track: {'; '.join(problems)} ({shown}, 95 %)"
    else:
        status = "identified"
        msg = (f"identified {shown} (95 %), residual RMS {rms * 1e3:.3g} mm over "
               f"{len(t)} samples")
    if nuisance is not None:
        msg += ("; the initial state has a flat direction of its own (" +
                ", ".join(f"{n} {v:+.2f}" for n, v in nuisance["direction"].items()) +
                "), which the estimates do not depend on")
    if clock is not None and clock["flagged"]:
        msg += (f"; the track's clock appears offset from the tail's by "
                f"{clock['offset_s'] * 1e3:+.0f} ms (± {1.96 * clock['std_s'] * 1e3:.0f} ms): it "
                f"lowers the residual RMS from {clock['residual_rms_m_at_zero'] * 1e3:.3g} to "
                f"{clock['residual_rms_m_at_offset'] * 1e3:.3g} mm; estimate it with "
                f"--estimate {CLOCK_OFFSET}")
    if outliers:
        when = ", ".join(f"{o['t_s']:g}" for o in outliers[:3]) + (" ..." if len(outliers) > 3
                                                                  else "")
        msg += (f"; {len(outliers)} glitch{'es' if len(outliers) > 1 else ''} of the track "
                f"left out of the fit (t = {when} s)")
    fitted = np.column_stack([track.X, track.Y]) + r.reshape(-1, 2)
    return Identification(status, msg, labels, values, outliers, noise, stds, ci,
                          corr_all[:m, :m], x0, std[m:], rms, coll_rms, fit["iterations"],
                          fit["status"], est_fish, t, fitted, r.reshape(-1, 2), at_bounds, flat,
                          nuisance, clock)


def _rms(r) -> float:
    """RMS distance [m] of interleaved (X, Y) residuals."""
    return float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2)) if r.size else math.nan


def _shown(value: float, half: float) -> str:
    """``value ± half`` with as many digits as the interval warrants (two of the interval)."""
    if not (math.isfinite(half) and half > 0):
        return f"{value:.4g} ± {half:.2g}"
    d = max(0, 1 - math.floor(math.log10(half)))
    return f"{value:.{d}f} ± {half:.{d}f}" if d < 12 else f"{value:.4g} ± {half:.2g}"


def _flat(F, labels, cond) -> dict:
    """The flattest direction of the information ``F`` (its three largest components)."""
    d = np.sqrt(np.maximum(np.diag(F), 1e-300))
    try:
        _, v = np.linalg.eigh(F / np.outer(d, d))
        vec = v[:, 0]
    except np.linalg.LinAlgError:
        vec = np.zeros(len(F))
    big = np.argsort(-np.abs(vec))[:3]
    return {"condition_number": cond, "direction": {labels[i]: float(vec[i]) for i in big}}


def _gauss_newton(fish, names, law, track, theta, lo, hi):
    """Levenberg-Marquardt refinement of (parameters, x0, clock offset) on the CVODES
    residuals, from ``theta``; (theta, residuals, Jacobian) at the end, or (None, None, None)
    when a re-simulation fails."""
    k = len(names)
    r = _residuals(fish, names, law, track, theta, clock=True)
    if r is None:
        return None, None, None
    lam = 1e-3
    J = None
    for _ in range(GN_STEPS):
        J = _jacobian(fish, names, law, track, theta, clock=True)
        if not np.all(np.isfinite(J)):
            return None, None, None
        A, b = J.T @ J, J.T @ r
        D = np.diag(np.maximum(np.diag(A), 1e-300))
        improved = False
        for _ in range(6):
            try:
                step = -np.linalg.solve(A + lam * D, b)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            new = theta + step
            new[:k] = np.clip(new[:k], lo, hi)
            new[-1] = float(np.clip(new[-1], -CLOCK_OFFSET_RANGE_S, CLOCK_OFFSET_RANGE_S))
            rn = _residuals(fish, names, law, track, new, clock=True)
            if rn is not None and rn @ rn < r @ r:
                theta, r, lam, improved = new, rn, max(lam / 10, 1e-9), True
                break
            lam *= 10
        if not improved or abs(step[-1]) < 1e-5:
            break
    J = _jacobian(fish, names, law, track, theta, clock=True)
    return theta, r, J


def law_span(law) -> tuple[float, float]:
    """The times a tail law covers: a table's (a PiecewiseCubic's breakpoints), else all."""
    bp = getattr(law, "breakpoints", None)
    if bp is None:
        bp = getattr(law, "t", None)
    if bp is None or len(bp) < 2:
        return -math.inf, math.inf
    return float(bp[0]), float(bp[-1])


def _model(fish: FishParams) -> FishModel:
    return FishModel(fish, eps_v=EPS_V, eps_w=EPS_W)


def _start(fish: FishParams, name: str) -> float:
    v = getattr(fish, name)
    if v is None:                     # the per-axis added-mass ratios default to the common one
        v = fish.added_mass_ratio
    return float(v)


def _bounds(names, p0):
    lo, hi = [], []
    for n, v in zip(names, p0):
        if n.startswith("added_mass_ratio"):
            lo.append(ADDED_MASS_RANGE[0])
            hi.append(ADDED_MASS_RANGE[1])
        else:
            lo.append(v / RANGE_FACTOR)
            hi.append(v * RANGE_FACTOR)
    return np.array(lo), np.array(hi)


def _grid(t: np.ndarray):
    """Collocation nodes: the sample times, long intervals split; the node of each sample."""
    nodes, at = [t[0]], [0]
    for a, b in zip(t[:-1], t[1:]):
        m = max(1, math.ceil((b - a) / MAX_INTERVAL_S - 1e-9))
        nodes.extend(a + (b - a) * np.arange(1, m + 1) / m)
        at.append(len(nodes) - 1)
    nodes = np.array(nodes)
    nodes[np.array(at)] = t                          # exact sample times
    return nodes, np.array(at)


def _guess(track: Track, grid: np.ndarray) -> np.ndarray:
    """States at the nodes from the track: positions, the heading of the smoothed velocity,
    the speed as surge, no sway, the heading's rate as yaw rate."""
    from fishocp.model.paths import SplinePath

    s = SplinePath(track.t, track.X, track.Y, fit="smooth", kind="csv")(grid)
    psi = np.unwrap(np.arctan2(s.Y_dot, s.X_dot))
    speed = np.hypot(s.X_dot, s.Y_dot)
    w = np.gradient(psi, grid)
    return np.column_stack([s.X, s.Y, psi, speed, np.zeros_like(speed), w])


def _collocation_fit(model: FishModel, names, law, grid, at_sample, track, p0, lo, hi,
                     degree) -> dict:
    col = Collocation(degree, "legendre")
    d = degree
    N = len(grid) - 1
    h = np.diff(grid)
    tc = grid[:-1, None] + h[:, None] * col.tau[None, 1:]          # (N, d) collocation times
    th = np.asarray(law.theta(tc.ravel()), float).reshape(N, d)
    thdd = np.asarray(law.theta_ddot(tc.ravel()), float).reshape(N, d)
    f = model.f_with(names)
    S = STATE_SCALE
    # one interval: scaled states z (6 × (d+1)), its tail samples, its length, the parameters
    z = ca.SX.sym("z", NX, d + 1)
    thk, thddk = ca.SX.sym("th", d), ca.SX.sym("thdd", d)
    hk, q = ca.SX.sym("h"), ca.SX.sym("q", len(names))
    x = z * ca.DM(S)
    res = []
    for j in range(1, d + 1):
        xdot = f(x[:, j], thk[j - 1], thddk[j - 1], q * ca.DM(p0))
        slope = sum(col.C[r, j] * x[:, r] for r in range(d + 1))
        res.append((hk * xdot - slope) / ca.DM(S))
    end = sum(col.D[r] * z[:, r] for r in range(d + 1))
    interval = ca.Function("interval", [z, thk, thddk, hk, q], [ca.vertcat(*res), end])
    mapped = interval.map(N, "serial")
    Zn = ca.MX.sym("Zn", NX, N + 1)                 # scaled states at the nodes
    Zc = ca.MX.sym("Zc", NX, d * N)                 # at the collocation points
    Q = ca.MX.sym("Q", len(names))                  # parameters / their starting values
    Zint = ca.horzcat(*[ca.horzcat(Zn[:, k], Zc[:, k * d:(k + 1) * d]) for k in range(N)])
    R, E = mapped(Zint, ca.DM(th.T), ca.DM(thdd.T), ca.DM(h).T, ca.repmat(Q, 1, N))
    g = ca.vertcat(ca.vec(R), ca.vec(E - Zn[:, 1:]))
    pos = Zn[:2, list(at_sample)] * ca.DM(S[:2])
    meas = ca.DM(np.vstack([track.X, track.Y]))
    err = (pos - meas) / RESIDUAL_SCALE
    J = 0.5 * ca.sumsqr(err)
    w = ca.vertcat(ca.vec(Zn), ca.vec(Zc), Q)
    guess = _guess(track, grid) / S                 # (N+1, 6)
    zc0 = np.repeat(guess[:-1], d, axis=0) if d else np.zeros((0, NX))
    w0 = np.concatenate([guess.T.ravel(order="F"), zc0.T.ravel(order="F"), np.ones(len(names))])
    bound = np.tile(STATE_BOUNDS / S, N + 1 + d * N)
    guess = np.clip(guess, -STATE_BOUNDS / S, STATE_BOUNDS / S)
    zc0 = np.clip(zc0, -STATE_BOUNDS / S, STATE_BOUNDS / S)
    w0 = np.concatenate([guess.ravel(), zc0.ravel(), np.ones(len(names))])
    lbw = np.concatenate([-bound, lo / p0])
    ubw = np.concatenate([bound, hi / p0])
    iterations = 0
    from fishocp.runtime import interrupt
    from fishocp.transcribe.nlp import Monitor

    mon = Monitor(w.numel(), g.numel())       # a signal stops Ipopt at its next iteration
    mon.should_stop = interrupt.pending
    for mu in MU_STRATEGIES:
        solver = ca.nlpsol("identify", "ipopt", {"x": w, "f": J, "g": g},
                           {"ipopt": {**IPOPT, "mu_strategy": mu}, "print_time": False,
                            "error_on_fail": False, "iteration_callback": mon})
        mon.reset()
        with interrupt.deferred():            # ... then raises Interrupted (130 / 143)
            sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0, ubg=0)
        st = solver.stats()
        iterations += int(st.get("iter_count", 0))
        if st.get("success"):
            break
    wv = np.asarray(sol["x"]).ravel()
    zn = wv[:NX * (N + 1)].reshape(N + 1, NX) * S
    p = wv[-len(names):] * p0
    dev = zn[at_sample, :2] - np.column_stack([track.X, track.Y])
    return {"success": bool(st.get("success")), "status": st.get("return_status", "?"),
            "iterations": iterations, "p": p, "x0": zn[0],
            "rms": float(np.sqrt(np.mean(np.sum(dev ** 2, axis=1))))}


def _residuals(fish: FishParams, names, law, track: Track, theta,
               clock: bool = False) -> np.ndarray | None:
    """Fitted minus tracked positions [m], (X, Y) interleaved: CVODES from the state
    theta[k:k+6] at the first sample with the parameters theta[:k] (and with ``clock`` the
    tail read theta[-1] s ahead); None if it fails."""
    from fishocp.sim.simulate import simulate

    k = len(names)
    try:
        f = dataclasses.replace(fish, **dict(zip(names, map(float, theta[:k]))))
    except (TypeError, ValueError):          # a step outside the parameter's range
        return None
    if clock:
        law = ShiftedLaw(law, float(theta[-1]))
    sim = simulate(_model(f), law, np.asarray(theta[k:k + NX], float),
                   np.asarray(track.t, float))
    if not sim.success:
        return None
    return (sim.x[:, :2] - np.column_stack([track.X, track.Y])).ravel()


#: the clock offset's central-difference step [s]
CLOCK_STEP_S = 1e-3


def _jacobian(fish, names, law, track, theta, clock: bool = False) -> np.ndarray:
    k = len(names)
    steps = np.concatenate([REL_STEP * np.maximum(np.abs(theta[:k]), 1e-12), X0_STEPS] +
                           ([[CLOCK_STEP_S]] if clock else []))
    cols = []
    for j in range(theta.size):
        up, dn = theta.copy(), theta.copy()
        up[j] += steps[j]
        dn[j] -= steps[j]
        ru, rd = (_residuals(fish, names, law, track, v, clock) for v in (up, dn))
        if ru is None or rd is None:
            raise ProblemError(track.source, "", "the sensitivities could not be computed "
                               "(a re-simulation failed near the estimate)")
        cols.append((ru - rd) / (2 * steps[j]))
    return np.column_stack(cols)
