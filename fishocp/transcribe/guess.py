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

A free-form tail is not solved from this guess directly: :mod:`fishocp.search.feasibility` first solves the
sinusoid problem with constant parameters (offset, amplitude and phase free), which converges
from it, and starts the free-form solve from that optimum — so the free-form optimum is never
worse than the sinusoid's.
"""
from __future__ import annotations

import math

import numpy as np

from fishocp.transcribe.ocp import SIN_PARAMS, Transcription
from fishocp.model.paths import DesiredPath, PathSample
from fishocp.model.parts import FREE, TIME_EPS_S, VARYING
from fishocp.model.tail import Sinusoid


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


class RunupGuide(DesiredPath):
    """The path the guess follows when the fish starts at rest at a pose before a run-up: a
    cubic Hermite curve from the pose (along its heading) to the path's start (along the
    path's direction there), with tangents as long as the gap (plus a fish length, so that a
    turn-about becomes a loop rather than a cusp), swum from rest (speed 0 at t = 0) to the
    path's speed at the run-up's end; the path itself after it."""

    def __init__(self, path: DesiredPath, x0, runup: float):
        self.inner, self.x0, self.T = path, np.asarray(x0, float), float(runup)
        ps = path(np.array([self.T]))
        self.p0, self.p1 = self.x0[:2], np.array([ps.X[0], ps.Y[0]])
        v1 = np.array([ps.X_dot[0], ps.Y_dot[0]])
        speed = float(np.hypot(*v1))
        d1 = v1 / speed if speed > 0 else np.array([math.cos(self.x0[2]), math.sin(self.x0[2])])
        k = float(np.hypot(*(self.p1 - self.p0))) + RUNUP_GUIDE_REACH_M
        self.m0 = k * np.array([math.cos(self.x0[2]), math.sin(self.x0[2])])
        self.m1 = k * d1
        # the curve's parameter u(t) = σ(t/T): σ(0) = σ'(0) = 0 (from rest), σ(1) = 1 and
        # σ'(1) the path's speed over the curve's length (clipped so that σ stays monotone)
        uu = np.linspace(0.0, 1.0, 201)
        length = float(np.sum(np.hypot(*np.diff(self._curve(uu, 0), axis=1))))
        self.m_end = min(3.0, speed * self.T / max(length, 1e-9))

    def _curve(self, u, nu):
        """The Hermite curve's ``nu``-th derivative with respect to u, shape (2, len(u))."""
        u = np.asarray(u, float)
        h = [(2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u, -2 * u ** 3 + 3 * u ** 2,
              u ** 3 - u ** 2),
             (6 * u ** 2 - 6 * u, 3 * u ** 2 - 4 * u + 1, -6 * u ** 2 + 6 * u, 3 * u ** 2 - 2 * u),
             (12 * u - 6, 6 * u - 4, -12 * u + 6, 6 * u - 2)][nu]
        return (np.outer(self.p0, h[0]) + np.outer(self.m0, h[1]) + np.outer(self.p1, h[2]) +
                np.outer(self.m1, h[3]))

    def __call__(self, t) -> PathSample:
        t = np.atleast_1d(np.asarray(t, float))
        ps = self.inner(t)
        X, Y = ps.X.copy(), ps.Y.copy()
        Xd, Yd, Xdd, Ydd = ps.X_dot.copy(), ps.Y_dot.copy(), ps.X_ddot.copy(), ps.Y_ddot.copy()
        e = t < self.T
        if e.any():
            tau = np.clip(t[e] / self.T, 0.0, 1.0)
            m = self.m_end
            sig = -2 * tau ** 3 + 3 * tau ** 2 + m * (tau ** 3 - tau ** 2)
            sig1 = (-6 * tau ** 2 + 6 * tau + m * (3 * tau ** 2 - 2 * tau)) / self.T
            sig2 = (-12 * tau + 6 + m * (6 * tau - 2)) / self.T ** 2
            c0, c1, c2 = (self._curve(sig, nu) for nu in range(3))
            X[e], Y[e] = c0
            Xd[e], Yd[e] = c1 * sig1
            Xdd[e], Ydd[e] = c2 * sig1 ** 2 + c1 * sig2
        return PathSample(t, X, Y, Xd, Yd, Xdd, Ydd)


#: the run-up guess's tangents are as long as the gap from the pose to the path plus this [m]
#: (about the fish's length: a turn-about is then a loop of a fish's turning size)
RUNUP_GUIDE_REACH_M = 0.25


def guide_path(ocp) -> DesiredPath:
    """The path the guess's body states follow: the desired path, blended from the pose at
    rest into it over a run-up (:class:`RunupGuide`)."""
    if ocp.runup > 0 and not isinstance(ocp.initial, str):
        return RunupGuide(ocp.path, ocp.initial, ocp.runup)
    if ocp.runup > 0:
        return RunupGuide(ocp.path, np.zeros(6), ocp.runup)
    return ocp.path


def travel_heading(ocp, t, psi0=None, path=None) -> np.ndarray:
    """Unwrapped heading guess [rad] at times ``t`` (module docstring) along ``path`` (default
    :func:`guide_path`)."""
    period = 1.0 / ocp.frequency_guess
    fine = np.arange(0.0, ocp.horizon + TIME_EPS_S, min(period / 20, ocp.horizon / 50))
    ps = (path or guide_path(ocp))(fine)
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
    guide = guide_path(ocp)
    ps = guide(np.maximum(t, 0.0))
    back = np.minimum(t, 0.0)
    X = ps.X + back * ps.X_dot
    Y = ps.Y + back * ps.Y_dot
    init = ocp.initial
    x0 = None
    if not isinstance(init, str) or init == "rest":
        x0 = np.zeros(6) if isinstance(init, str) else np.asarray(init, float)
    psi = travel_heading(ocp, np.maximum(t, 0.0), None if x0 is None else x0[2], guide)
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
    coefs = steering_guess(tr, p) if tr.param.steered else tr.param.guess_coefs(tr, p)
    return tr.join(XS, p, coefs)


def steering_map(ocp, offset: float, amplitude: float,
                 frequency: float | None = None) -> tuple[float, float]:
    """(signed path curvature per radian of offset [1/(m rad)], progression speed [m/s]) of the
    steady turn the model swims with (6) at ``offset``, ``amplitude`` [rad] and ``frequency``
    [Hz] (default the tail frequency): a 40 s simulation from rest, the circle fitted on its
    last two thirds."""
    from fishocp.sim.analysis import steady_circle
    from fishocp.sim.simulate import simulate

    f = ocp.frequency_guess if frequency is None else frequency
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
    A_map = min(A, 0.8 * 0.5 * (hi - lo))       # leave the map an offset to measure with
    k, speed = steering_map(ocp, -0.5 * (0.5 * (hi - lo) - A_map), A_map)
    period = 1.0 / ocp.frequency_guess
    t = np.linspace(tr.t0, ocp.grid_end, max(200, int(20 * (ocp.grid_end - tr.t0) / period)))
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
    p = tr_old.param.stroke(tr_old, w_old)
    if p is None:                                # the old law has no stroke: the tool's own
        p = default_sinusoid(tr_new)
    if tr_new.param.spline_names == tr_old.param.spline_names and \
            np.array_equal(tr_new.knots, tr_old.knots):
        coefs = dict(tr_old.spline_coefs(w_old))             # the same splines: copied
    else:
        coefs = tr_new.param.fit_coefs(tr_new, tr_old.tail_law(w_old))
    if (tr_new.ocp.runup_spline and tr_old.ocp.runup_spline and
            np.array_equal(tr_new.runup_knots, tr_old.runup_knots)):
        coefs["runup"] = tr_old.runup_coefs(w_old)
    if (tr_new.ocp.free_timing and tr_old.ocp.free_timing and
            np.array_equal(tr_new.progress_knots, tr_old.progress_knots)):
        coefs["progress"] = tr_old.progress_coefs(w_old)
    return tr_new.join(XS, p, coefs or None)



def extend_solution(tr_new: Transcription, tr_old: Transcription, w_old) -> np.ndarray:
    """Warm start of a longer horizon from the solution of its beginning (the same problem on
    the path's first seconds, e.g. a run-up's probe): that plan up to its end, the tool's own
    guess (:func:`path_following_guess`) after it; the tail likewise (the old law, then the
    guess's), fitted to the new transcription's splines."""

    t_end = tr_old.ocp.horizon
    w_g = path_following_guess(tr_new)
    XS_g, p_g = tr_new.split(w_g)
    t = tr_new.t_points
    early = t <= t_end
    XS = XS_g.copy()
    XS[:, early] = tr_old.sample(w_old, t[early])["x"].T
    old_law = tr_old.tail_law(w_old)
    p = tr_old.split(w_old)[1]
    coefs = dict(tr_new.param.extend_coefs(tr_new, old_law, t_end, tr_new.tail_law(w_g)))
    if tr_new.ocp.runup_spline and np.array_equal(tr_new.runup_knots, tr_old.runup_knots):
        coefs["runup"] = tr_old.runup_coefs(w_old)
    if tr_new.ocp.free_timing:
        # the old progress, then on at the guess's nominal speed; the states after the old end
        # are the guess's where its nominal timing is at that progress
        from fishocp.model.tail import bernstein_points, bspline_fit
        v = tr_new.ocp.nominal_speed
        s_end = float(tr_old.progress(w_old, [t_end])[0])
        k = tr_new.progress_knots
        tt = bernstein_points(k, 0.25)[0]
        sv = np.where(tt <= t_end, tr_old.progress(w_old, np.minimum(tt, t_end)),
                      s_end + v * (tt - t_end))
        c = bspline_fit(k, tt, sv)
        c[0] = 0.0
        coefs["progress"] = np.maximum.accumulate(c)
        late = ~early
        if late.any():
            t_guess = tr_new.ocp.score_from + (s_end + v * (t[late] - t_end)) / max(v, 1e-9)
            XS[:, late] = tr_new.sample(w_g, np.minimum(t_guess, tr_new.ocp.horizon))["x"].T
    return tr_new.join(XS, p, coefs or None)


#: the inverse's tail is a start only where it mostly stays inside the stall bounds: at least
#: this fraction of its trusted samples within 1.5 x the larger stall bound
INVERSE_INSIDE_FRACTION = 0.8


def inverse_tail(ocp):
    """The closed-form inverse's tail (23)-(29) on the desired path as a start (a TailLaw on
    the servo's clock, faded in over a run-up), or None where the path does not allow it: no
    time-stamped path, the integration of (27) failed, or θ mostly outside the stall bounds.
    The heading at the path's start is its direction of travel, the yaw rate its rate of turn;
    θ is clipped to the stall bounds."""
    from fishocp.sim.inverse import closed_form_inverse
    from fishocp.model.fish import FishModel
    from fishocp.model.paths import Delayed
    from fishocp.model.tail import PiecewiseCubic

    if ocp.free_timing or ocp.path is None:
        return None
    path = ocp.path.inner if isinstance(ocp.path, Delayed) else ocp.path
    T = ocp.score_from
    H = ocp.horizon - T
    t = np.linspace(0.0, H, max(8, int(round(H * 50)) + 1))
    p0 = path(t[:1])
    v2 = float(p0.X_dot[0] ** 2 + p0.Y_dot[0] ** 2)
    if v2 <= 0:
        return None
    psi0 = math.atan2(p0.Y_dot[0], p0.X_dot[0])
    w0 = float((p0.X_dot[0] * p0.Y_ddot[0] - p0.Y_dot[0] * p0.X_ddot[0]) / v2)
    try:
        inv = closed_form_inverse(FishModel(ocp.model.params), path, t, psi0, w0,
                                  stall=ocp.stall)
    except (RuntimeError, ValueError):
        return None
    if not inv.success:
        return None
    th = np.asarray(inv.theta, float)
    ok = inv.trusted & np.isfinite(th)
    bound = 1.5 * max(abs(ocp.stall[0]), abs(ocp.stall[1]))
    if ok.sum() < 4 or np.mean(np.abs(th[ok]) <= bound) < INVERSE_INSIDE_FRACTION:
        return None
    th = np.clip(np.where(ok, th, np.interp(t, t[ok], th[ok])), *ocp.stall)
    if T > 0:
        tr_ = np.linspace(0.0, T, max(4, int(round(T * 50)) + 1))[:-1]
        from fishocp.model.tail import fade_in
        ts = np.concatenate([tr_, t + T])
        vals = np.concatenate([th[0] * fade_in(tr_, T), th])
    else:
        ts, vals = t, th
    return PiecewiseCubic(ts, vals, source="closed-form inverse")


def from_tail(tr: Transcription, law) -> np.ndarray:
    """The tool's guess (:func:`path_following_guess`) with the tail ``law`` instead of its
    sinusoid: a free tail's B-spline fitted to it; a sinusoid's offset, amplitude and phase
    fitted to it by least squares at the law's frequency (those the law leaves free)."""
    w = path_following_guess(tr)
    XS, p = tr.split(w)
    p, coefs = tr.param.guess_from_law(tr, w, p, law)
    return tr.join(XS, p, coefs or None)


def path_curvature(ocp) -> float:
    """The desired path's mean signed curvature [1/m] over its scored part, each sample
    averaged over a tail period (a tracked path wiggles): > 0 turning left."""
    if ocp.free_timing or ocp.path is None:
        return 0.0
    t = np.linspace(ocp.score_from, ocp.horizon, 400)
    ps = ocp.path(t)
    v = np.hypot(ps.X_dot, ps.Y_dot)
    k = (ps.X_dot * ps.Y_ddot - ps.Y_dot * ps.X_ddot) / np.maximum(v, 1e-9) ** 3
    ok = v > 0.2 * max(float(np.median(v)), 1e-12)
    return float(np.mean(k[ok])) if ok.any() else 0.0


def turning_offset(ocp, amplitude: float, frequency: float) -> float:
    """The offset θ0 [rad] of (6) that turns the fish, stroking at ``amplitude`` [rad] and
    ``frequency`` [Hz], on the path's mean curvature (:func:`steering_map`, linear in the
    offset), kept inside the stall bounds with that amplitude."""
    lo, hi = ocp.stall
    kappa = path_curvature(ocp)
    room = 0.5 * (hi - lo) - amplitude
    if abs(kappa) < 1e-9 or room <= 0:
        return 0.5 * (lo + hi)
    probe = -0.5 * room if kappa > 0 else 0.5 * room
    if abs(probe) < 1e-6:
        return 0.5 * (lo + hi)
    k, _ = steering_map(ocp, probe, amplitude, frequency)
    off = kappa / k if abs(k) > 1e-12 else 0.5 * (lo + hi)
    return float(np.clip(off, lo + amplitude, hi - amplitude))


def onto_path(tr: Transcription, swim_tr: Transcription, swim_w, runup: float,
              fade_s: float, head=None) -> np.ndarray:
    """The guess of a fish put at rest from the plan of the same path swum as if the fish were
    already swimming (``swim_tr``, ``swim_w``: ``initial_state: free``, on the path's clock):
    that plan's states and tail on the path, ``runup`` seconds later on the servo's clock;
    before it, the run-up the tool's guess makes (:class:`RunupGuide`, from the pose to the
    path's start) with the swimming plan's tail faded in (:func:`fishocp.model.tail.fade_in`) over
    its last ``fade_s`` seconds (a sinusoid law's run-up tail is its own B-spline from rest,
    fitted by the transcription).  The path's part is a plan the fish can swim; the run-up's
    is the NLP's to find (module docstring of :mod:`fishocp.search.runup`).  ``head`` (a
    transcription and its solution on the same servo clock: the run-up and the path's first
    seconds, solved) replaces both up to its horizon."""
    from fishocp.model.tail import PiecewiseCubic, fade_in

    w = path_following_guess(tr)
    XS, p = tr.split(w)
    t = tr.t_points
    lead = swim_tr.ocp.lead_in
    end = runup + swim_tr.ocp.grid_end         # the swimming plan covers the path up to here
    on = (t >= runup - TIME_EPS_S) & (t <= end)
    XS[:, on] = swim_tr.sample(swim_w, t[on] - runup)["x"].T
    law = swim_tr.tail_law(swim_w)
    fade = min(fade_s, runup, lead) if runup > 0 else 0.0
    tt = np.arange(0.0, tr.ocp.grid_end + 0.005 + TIME_EPS_S, 0.005)
    th = np.where(tt <= end, law.theta(np.clip(tt - runup, -lead, end - runup)),
                  tr.tail_law(w).theta(tt))         # after it, the tool's own guess
    if fade > 0:
        th = th * fade_in(tt - (runup - fade), fade)
    if head is not None:
        h_tr, h_w = head
        t_end = h_tr.ocp.horizon
        early = t <= t_end
        XS[:, early] = h_tr.sample(h_w, t[early])["x"].T
        th = np.where(tt <= t_end, h_tr.tail_law(h_w).theta(np.minimum(tt, t_end)), th)
    stroke = swim_tr.param.stroke(swim_tr, swim_w)
    if stroke is not None:                       # the stroke on the servo's clock
        p = np.array(stroke, float)
        p[3] = p[3] - 2 * math.pi * p[2] * runup
    p, coefs = tr.param.guess_from_law(tr, w, p, PiecewiseCubic(tt, th, source="swimming"))
    if tr.ocp.law.type == "sinusoid":            # what the problem fixes stays as it is
        given = default_sinusoid(tr)
        for i, name in enumerate(SIN_PARAMS):
            if getattr(tr.ocp.law, name) not in (FREE, VARYING):
                p[i] = given[i]
    return tr.join(XS, p, coefs or None)
