"""What a solve reports (:class:`SolveReport`): its summary (summary.json's content), the
limits it found active, the cross-check of the plan against its re-simulation, the warnings,
the speeds the stroke reached and the timing."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from fishocp.model.fish import FishModel
from fishocp.model.servo import extremes, servo_law
from fishocp.model.paths import SplinePath
from fishocp.search import validity
from fishocp.search.candidates import SearchRecord
from fishocp.search.certificate import Certificate
from fishocp.search.defaults import REFINE_FRACTION
from fishocp.sim.inverse import closed_form_inverse
from fishocp.sim.simulate import Trajectory
from fishocp.spec.constraints import violations as constraint_violations
from fishocp.spec.problem import Problem
from fishocp.transcribe.nlp import NlpSolution
from fishocp.transcribe.ocp import Transcription
from fishocp.transcribe.ocpproblem import WALL_BACKOFF_M, OcpProblem
from fishocp.transcribe.tailparam import parametrisation

#: when a limit counts as active (``active_constraints``), for every kind of limit: the plan
#: (the NLP's solution) or the servo frames it exports (the certificate's executed profile)
#: come within this fraction of the limit's scale of the bound the NLP keeps (the stated
#: limit tightened by its back-off, ocp.LIMIT_BACKOFF / WALL_BACKOFF_M).  Scales: the half
#: stall range, the rate and acceleration limits, the width of a sinusoid parameter's range,
#: the tolerance for a wall or an obstacle, the velocity box and the surge speed's scale.
ACTIVE_FRACTION = 1e-3


def active_constraints(rep: SolveReport, problem: Problem, part: str = "path") -> list[str]:
    """The limits that bind, by their problem keys: the plan or its servo frames come within
    :data:`ACTIVE_FRACTION` of the limit's scale of the bound the NLP keeps (a lead-in of an
    ``initial_state: free`` is not a limit: :func:`lead_in_at_envelope`).  ``part``: "path"
    (where the path is scored, the run-up's end on) or "runup" (the limits that bind during
    the run-up only, not on the path)."""
    tr, s = rep.tr, rep.sample
    ocp = tr.ocp
    T = ocp.score_from
    if part == "runup":
        if T <= 0:
            return []
        on_path = set(active_constraints(rep, problem, "path"))
        span = (-math.inf, T)
    else:
        span = (T, math.inf)
    out = tr.active_limits(rep.nlp.w, ACTIVE_FRACTION, *span)
    cert = rep.certificate
    if cert is not None and cert.margins:          # the frames the servo executes
        scale = ocp.limit_scales()
        law = servo_law(cert.t_frames, cert.theta_frames)
        t0, t1 = max(span[0], 0.0), min(span[1], float(cert.t_frames[-1]))
        for name, margin in _margins(ocp, extremes(law, t0, t1)).items():
            if name in scale and margin - scale[name][1] <= ACTIVE_FRACTION * scale[name][0]:
                out.append(name)
    t = rep.t
    inside = (t >= span[0] - 1e-9) & (t <= span[1] + 1e-9)
    if ocp.forward_only and inside.any() and \
            s["x"][inside, 3].min() <= ACTIVE_FRACTION * ocp.scales["x"][3]:
        out.append("forward_only (v_cx >= 0)")
    XS = tr.split(rep.nlp.w)[0]
    tp = tr.t_points[tr.in_plan]                       # the plan's points, not its tail-out
    XP = XS[:, tr.in_plan[(tp >= span[0] - 1e-9) & (tp <= span[1] + 1e-9)]]
    near = WALL_BACKOFF_M + ACTIVE_FRACTION * problem.tolerance_m   # the NLP's wall bound
    for c in ocp.constraints:                          # the walls, the obstacles
        if XP.shape[1] and c.touches(XP, near):
            out.append(c.key)
    p = tr.param.stroke(tr, rep.nlp.w)
    if p is not None and part == "path":               # the stroke's parameter bounds
        plo, phi = tr.sinusoid_bounds()
        names = ("offset_deg", "amplitude_deg", "frequency_hz", "phase_deg")
        for i, name in enumerate(names):
            if plo[i] < phi[i]:
                w = ACTIVE_FRACTION * ((phi[i] - plo[i]) if np.isfinite(phi[i] - plo[i])
                                       else max(abs(plo[i]), 1.0))
                if p[i] <= plo[i] + w or p[i] >= phi[i] - w:
                    out.append(f"tail.law.{name} bound")
        rng = tr.parameter_ranges
        half = 0.5 * (ocp.stall[1] - ocp.stall[0])
        for name, q in tr.spline_coefs(rep.nlp.w).items():
            lo_q, hi_q = rng[name]
            if np.any(q <= lo_q + ACTIVE_FRACTION * half) or \
                    np.any(q >= hi_q - ACTIVE_FRACTION * half):
                out.append(f"tail.law.{name}_deg spline bound")
    order = ("tail.stall_deg (max)", "tail.stall_deg (min)", "tail.max_rate_deg_s",
             "tail.max_accel_deg_s2")                  # the tail's limits first, in one order
    out = list(dict.fromkeys(out))
    if part == "runup":
        out = [k for k in out if k not in on_path]
    return sorted(out, key=lambda k: order.index(k) if k in order else len(order))


def _margins(ocp: OcpProblem, ex) -> dict:
    """How far inside each stated tail limit the extremes ``ex`` stay [deg, deg/s, deg/s²],
    as the certificate counts them."""
    lo, hi = ocp.stall
    out = {"tail.stall_deg (max)": math.degrees(hi - ex.theta_max),
           "tail.stall_deg (min)": math.degrees(ex.theta_min - lo)}
    if ocp.max_rate is not None:
        out["tail.max_rate_deg_s"] = math.degrees(ocp.max_rate - ex.max_abs_rate)
    if ocp.max_accel is not None:
        out["tail.max_accel_deg_s2"] = math.degrees(ocp.max_accel - ex.max_abs_accel)
    return out


def velocity_box_reached(rep: SolveReport) -> bool:
    """Whether the plan reached the NLP's own velocity box (2 x the full-stroke swimming
    speeds), a bound of the transcription, not of the fish."""
    tr = rep.tr
    ocp = tr.ocp
    XS = tr.split(rep.nlp.w)[0]
    box = tr.ubx[tr.slices["x"]].reshape(6, -1, order="F")[3:6] * ocp.scales["x"][3:6, None]
    return bool(np.any(np.abs(XS[3:6, 1:]) >= (1 - ACTIVE_FRACTION) * box[:, 1:]))


def lead_in_at_envelope(rep: SolveReport) -> bool | None:
    """For ``initial_state: free``: whether the lead-in's start (the free swimming state the
    plan begins in) reached the swimming envelope it is kept inside (None otherwise)."""
    ocp = rep.tr.ocp
    if not (isinstance(ocp.initial, str) and ocp.initial == "free"):
        return None
    XS = rep.tr.split(rep.nlp.w)[0]
    return bool(np.any(np.abs(XS[3:6, 0]) >= (1 - ACTIVE_FRACTION) * ocp.swim_envelope))


def crosscheck(rep: SolveReport, problem: Problem) -> dict:
    """The paper's closed-form method on the desired path and on the closest feasible path,
    from the collocation's ψ, ω_z where the path starts (after a run-up), on the path's own
    clock; a free timing has no desired timed path: only the closest path is compared."""
    tr, s = rep.tr, rep.sample
    ocp = tr.ocp
    T = ocp.score_from
    on = rep.t >= T - 1e-9
    t = rep.t[on] - T
    theta_plan = s["theta"][on]
    model = FishModel(problem.fish)
    x0 = tr.sample(rep.nlp.w, np.array([T]))["x"][0]
    sign = problem.method["sign"]
    f, ph = problem.tail.frequency, problem.tail.phase
    p = tr.param.stroke(tr, rep.nlp.w)
    if p is not None:
        f = float(p[2])
        ph = float(p[3]) + 2 * math.pi * f * T          # the phase on the path's clock
    if sign == "frequency" and not f:
        sign = "state"
    kw = dict(sign=sign, frequency=f, phase=ph, stall=ocp.stall,
              consistency_rel_tol=problem.method["consistency_rel_tol"])
    out = {"sign_rule": sign, "initial_psi_rad": float(x0[2]),
           "initial_omega_z_rad_s": float(x0[5]), "from_s": T}
    paths = [] if ocp.free_timing else [("desired_path", problem.path)]
    r = rep.resim
    if r is not None and r.success and on.sum() >= 6:
        # the closest feasible path as the direct model swims it with the collocated tail (its
        # derivatives exact), so that both methods see a path that is exactly swimmable
        rt = r.t >= T - 1e-9
        pd = np.array(model.path_derivs.map(int(rt.sum()))(r.x[rt].T, r.theta[rt],
                                                           r.theta_ddot[rt]))
        paths.append(("closest_feasible_path", SplinePath(r.t[rt] - T, r.x[rt, 0],
                                                          r.x[rt, 1], derivs=list(pd),
                                                          kind="resimulated")))
    for name, path in paths:
        inv = closed_form_inverse(model, path, t, x0[2], x0[5], **kw)
        if not inv.success:
            out[name] = {"status": "failed", "message": inv.message}
            continue
        d = inv.diagnostics
        m = inv.trusted & np.isfinite(inv.theta)
        diff = np.abs(inv.theta - theta_plan)[m]
        out[name] = {
            "feasible_by_paper_method": d["feasible_by_paper_method"],
            "failed_conditions": d["failed_conditions"],
            "max_abs_theta_difference_deg": float(np.degrees(diff.max())) if diff.size else None,
            "median_abs_theta_difference_deg": float(np.degrees(np.median(diff))) if diff.size
            else None,
            "max_abs_theta_difference_first_half_deg":
                float(np.degrees(diff[t[m] <= 0.5 * t[-1]].max()))
                if np.any(t[m] <= 0.5 * t[-1]) else None,
            "consistency_rms_rad_s2": d["consistency"]["rms_rad_s2"],
            "consistency_relative_rms": d["consistency"]["relative_rms"],
            "max_abs_theta_deg": d["stall"]["max_abs_theta_deg"],
            "reversals": d["reversals"]["count"],
            "psi_growth_at_end": d["psi_sensitivity"]["growth_at_end"],
        }
    out["collocation_verdict"] = rep.status
    out["note"] = ("the closed-form method integrates (27) forward, so its theta drifts as the "
                   "heading error grows (psi_growth_at_end); compare early times first")
    return out


def _summary(rep: SolveReport, problem: Problem) -> dict:
    tr, s, sol = rep.tr, rep.sample, rep.nlp
    ocp = tr.ocp
    out = problem.header()
    out.update({
        "command": "solve",
        "status": rep.status,
        "feasible": rep.feasible,
        "message": rep.message,
        "max_deviation_m": float(rep.deviation.max()),
        "rms_deviation_m": scored_rms(rep.deviation, rep.desired),
        "time_of_max_deviation_s": float(rep.t[np.argmax(rep.deviation)]),
        "outside_tolerance": _outside(rep.t, rep.deviation, problem.tolerance_m),
        "tolerance_m": problem.tolerance_m,
        "resimulation_error_m": rep.resimulation_error,
        "resimulation_ok": bool(rep.resimulation_error <= REFINE_FRACTION * problem.tolerance_m),
        "max_deviation_resimulated_m": (rep.certificate.max_deviation_m
                                        if rep.certificate is not None else None),
        "certificate": rep.certificate.summary() if rep.certificate is not None else None,
        "model_range": validity.model_range(rep.certificate, rep.sample, ocp.score_from),
        "search": rep.study.record() if rep.study is not None else None,
        "solver": {"status": sol.status, "iterations": sol.iterations, "time_s": sol.time_s,
                   "success": sol.success, "objective_deviation": sol.cost_deviation,
                   "objective_regularisation": sol.cost_regularisation,
                   "max_constraint_violation": sol.max_constraint_violation,
                   "options": {**problem.solver}},
        "method": {**problem.method, "intervals": tr.N, "lead_in_s": ocp.lead_in},
        "grids": rep.grids,
        "runup_s": ocp.score_from,
        "plan_s": ocp.horizon,
        "starts_from_rest": bool(problem.starts_at_rest),
        "tail_starts_at_rest": bool(ocp.rest_start),
        "runup_search": rep.runup_search,
        "suggestion": rep.suggestion,
        "finer_tail": rep.finer_tail,
        "timing": timing_summary(rep) if ocp.free_timing else None,
        "path": {**ocp.path.describe(), "timing": "free" if ocp.free_timing else "fixed",
                 **({"time_scale": problem.time_scale} if problem.time_scale != 1 else {})},
        "initial_state_mode": problem.initial_state if isinstance(problem.initial_state, str)
        else "given",
        "initial_state": tr.initial_state(sol.w).tolist(),
        "limits": {"stall_deg": [math.degrees(v) for v in ocp.stall],
                   "max_rate_deg_s": None if ocp.max_rate is None else math.degrees(ocp.max_rate),
                   "max_accel_deg_s2": None if ocp.max_accel is None else math.degrees(ocp.max_accel),
                   "bandwidth_hz": ocp.bandwidth, "forward_only": ocp.forward_only},
        "tail": {"max_abs_deg": float(np.degrees(np.abs(s["theta"]).max())),
                 "range_deg": [float(np.degrees(s["theta"].min())),
                               float(np.degrees(s["theta"].max()))],
                 "max_rate_deg_s": float(np.degrees(np.abs(s["theta_dot"]).max())),
                 "max_accel_deg_s2": float(np.degrees(np.abs(s["theta_ddot"]).max())),
                 "law": _law_summary(rep)},
        "min_v_cx_m_s": float(s["x"][:, 3].min()),
        # how the plan ends (end: swim | rest): the tail's angle, rate and the fish's speed at
        # the plan's last sample
        "end": {"mode": problem.end, "theta_deg": float(np.degrees(s["theta"][-1])),
                "theta_dot_deg_s": float(np.degrees(s["theta_dot"][-1])),
                "speed_m_s": float(np.hypot(s["x"][-1, 3], s["x"][-1, 4]))},
        "max_abs_residual_26_rad_s2": float(np.abs(s["residual_26"]).max()),
        "active_constraints": active_constraints(rep, problem) if sol.success else [],
        "active_in_runup": active_constraints(rep, problem, "runup") if sol.success else [],
        "lead_in_at_envelope": lead_in_at_envelope(rep) if sol.success else None,
        "crosscheck": rep.crosscheck,
        "warnings": _warnings(rep, problem),
        "tank": None if ocp.tank is None else {
            **ocp.tank.summary(),
            "desired_path_outside": constraint_violations(ocp.tank, rep.t, rep.desired.X,
                                                          rep.desired.Y),
            "closest_path_outside": (rep.certificate.walls if rep.certificate is not None
                                     else None)},
    })
    if problem.margin is not None:        # the plan held inside the problem's own limits
        out["control_margin"] = problem.margin.summary()
    if problem.max_speed is not None:                  # limits: only where a problem has one
        speed = np.hypot(s["x"][:, 3], s["x"][:, 4])
        out["limits"]["max_speed_m_s"] = problem.max_speed
        cert = rep.certificate
        executed = (float(np.hypot(cert.resim.x[:, 3], cert.resim.x[:, 4]).max())
                    if cert is not None and cert.resim.success else None)
        out["body_speed"] = {"plan_max_m_s": float(speed.max()), "executed_max_m_s": executed}
    return out


#: the fish's start is "far" from the path's when farther than this many tolerances
FAR_START_TOLERANCES = 1.0


def _warnings(rep: SolveReport, problem: Problem) -> list[str]:
    """What a user must know beside the verdict (each names its cause and its key)."""
    tr, ocp, sol = rep.tr, rep.tr.ocp, rep.nlp
    out = []
    chosen = rep.study.chosen if rep.study else None
    by_design = chosen is not None and chosen.objective == "mean-square"   # ACCEPTABLE_IPOPT
    if sol.status == "Solved_To_Acceptable_Level" and (
            not by_design or any(k.startswith("acceptable") for k in problem.solver)):
        out.append("the answer's Ipopt solve stopped at its acceptable level, not its "
                   "tolerance (solver.acceptable_tol)")
    if sol.success and velocity_box_reached(rep):
        out.append("the plan reached the NLP's velocity box (2 x the full-stroke swimming "
                   "speeds), a bound of the transcription, not a limit of the fish: a plan "
                   "that needs faster motion is outside what it searches")
    failed = sum(c.sol.failed_evaluations for c in rep.study.candidates) if rep.study else 0
    if failed:
        out.append(f"Ipopt met {failed} trial points where the model is NaN or Inf (CasADi's "
                   "'NaN detected' lines, counted here) and stepped back from them")
    if rep.resimulation_error > REFINE_FRACTION * problem.tolerance_m:
        skipped = next((g["refinement_skipped"] for g in rep.grids[::-1]
                        if "refinement_skipped" in g), None)
        out.append(f"the plan and its re-simulation differ by {rep.resimulation_error * 1e3:.3g} "
                   f"mm, more than {REFINE_FRACTION:g} x tolerance_m " +
                   (f"(not refined: {skipped})" if skipped
                    else "(refine with method.intervals_per_s)"))
    x0 = tr.initial_state(sol.w)
    mode = problem.initial_state if isinstance(problem.initial_state, str) else "given"
    if mode != "free" and ocp.score_from == 0 and not ocp.free_timing:
        p0 = ocp.path(np.array([0.0]))
        gap = float(np.hypot(x0[0] - p0.X[0], x0[1] - p0.Y[0]))
        if gap > FAR_START_TOLERANCES * problem.tolerance_m:
            def xy(a, b):
                return f"({round(a, 3) + 0.0:.3f}, {round(b, 3) + 0.0:.3f}) m"
            out.append(f"the fish starts {gap:.3g} m from the path's start (initial_state "
                       f"{mode}: at {xy(x0[0], x0[1])}; the path starts at "
                       f"{xy(p0.X[0], p0.Y[0])}) with no run-up (runup_s: 0)")
    if mode == "free":
        out.append(f"the servo file assumes the fish already swimming at its first frame "
                   f"(initial_state free: v_cx {x0[3]:.3g} m/s, v_cy {x0[4]:.3g} m/s, omega_z "
                   f"{x0[5]:.3g} rad/s), not at rest")
    elif problem.starts_at_rest and not ocp.rest_start:
        th0 = float(np.degrees(tr.tail_law(sol.w).theta(0.0)))
        if abs(th0) > 0.5:
            out.append(f"the servo file starts the tail at {th0:.3g} deg with the fish at rest "
                       "(runup_s: 0): a step the servo makes at once; runup_s: auto starts it "
                       "from rest")
    speed = getattr(ocp.path, "speed", None)
    if rep.status != "feasible" and speed is not None:
        best = rep.study.best_converged() if rep.study else None
        swum = best is not None and best.executed_deviation <= TOP_SPEED_SWUM * ocp.tolerance
        top, f = stroke_top_speed(ocp)
        sug = rep.suggestion or {}
        faster = (sug.get("key") == "path.speed" and sug.get("value") is not None and
                  top is not None and sug["value"] > top)   # the search swam faster: no claim
        if top is not None and speed > top and not swum and not faster:
            how = (f"the fullest stroke at {f:g} Hz" if not _frequency_free(ocp) else
                   f"the fullest sinusoidal stroke the rate and acceleration limits allow, at "
                   f"{f:g} Hz")
            out.append(f"path.speed {speed:g} m/s is above the fish's top mean speed, "
                       f"{top:.3f} m/s with these limits ({how})")
    return out


#: a plan whose frames come within this many tolerances of the path swims it nearly: no
#: top-speed warning contradicts it
TOP_SPEED_SWUM = 2.0
#: the tail frequencies [Hz] at which the top speed of a free tail (or a free frequency) is
#: looked for: the fullest stroke that the rate and acceleration limits allow at each
TOP_SPEED_FREQUENCIES_HZ = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0)


def _frequency_free(ocp: OcpProblem) -> bool:
    return parametrisation(ocp).start_freedom(ocp)["frequency"]


def stroke_top_speed(ocp: OcpProblem) -> tuple[float | None, float | None]:
    """The fish's top mean progression speed [m/s] with these limits, and the stroke
    frequency [Hz] it is reached at: the fullest stroke at the law's frequency; for a free
    tail or a free frequency, the fastest of the fullest strokes the rate and acceleration
    limits allow at each of :data:`TOP_SPEED_FREQUENCIES_HZ` — (None, None) without a rate
    or acceleration limit (no stroke is fastest then)."""
    if not _frequency_free(ocp):
        return ocp.top_speed, ocp.frequency_guess
    if ocp.max_rate is None and ocp.max_accel is None:
        return None, None
    best = (0.0, None)
    for f in TOP_SPEED_FREQUENCIES_HZ:
        v = dataclasses.replace(ocp, frequency_guess=f).top_speed
        if v > best[0]:
            best = (v, f)
    return best


def scored_rms(dev, desired) -> float:
    """RMS [m] of the deviations ``dev`` over the samples where something is scored (the
    desired point is defined: not the run-up, not a free timing's fish past the end)."""
    m = np.isfinite(np.asarray(desired.X, float)) if desired is not None else \
        np.ones(len(dev), bool)
    return float(np.sqrt(np.mean(dev[m] ** 2))) if m.any() else 0.0


def timing_summary(rep: SolveReport) -> dict:
    """A free timing's outcome: how long the fish takes along the curve (from the run-up's
    end until its progress reaches the curve's end) and its progression speeds."""
    tr, w = rep.tr, rep.nlp.w
    ocp = tr.ocp
    L = ocp.geometry.length
    t = rep.t
    s = tr.progress(w, t)
    v = tr.progress(w, t, 1)
    done = np.flatnonzero((s >= L * (1 - 1e-6)) & (t >= ocp.score_from))
    if done.size:
        i = int(done[0])
        # the crossing, between samples
        if i > 0 and s[i] > s[i - 1]:
            t_end = t[i - 1] + (L - s[i - 1]) / (s[i] - s[i - 1]) * (t[i] - t[i - 1])
        else:
            t_end = float(t[i])
        t_end = min(float(t_end), float(t[-1]))
    else:
        t_end = float(t[-1])
    on = (t >= ocp.score_from) & (t <= t_end)
    dur = float(t_end - ocp.score_from)
    return {"duration_s": dur, "length_m": L,
            "mean_speed_m_s": L / dur if dur > 0 else None,
            "min_speed_m_s": float(v[on].min()) if on.any() else None,
            "max_speed_m_s": float(v[on].max()) if on.any() else None,
            "end_reached_s": float(t_end) if done.size else None,
            "end_point_m": [float(v[0]) for v in ocp.geometry.point([L])],
            "speed_range_m_s": list(ocp.speed_range)}


def _outside(t, dev, tol) -> list[dict]:
    """Time spans where the closest feasible path is farther than ``tol`` from the desired one."""
    out, bad = [], dev > tol
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        out.append({"t_start_s": float(t[a]), "t_end_s": float(t[b - 1]),
                    "max_deviation_m": float(dev[a:b].max())})
    return out


def _law_summary(rep: SolveReport) -> dict:
    """summary.json's ``tail.law``: the solved law in its file form (its parametrisation's
    :meth:`~fishocp.transcribe.tailparam.TailParametrisation.summary`), read back by
    :func:`fishocp.model.tail.law_from_dict`."""
    tr = rep.tr
    return tr.param.summary(tr, rep.nlp.w, rep.t[rep.t >= tr.ocp.score_from])


@dataclass
class SolveReport:
    status: str                         # feasible | infeasible | undecided
    message: str
    tr: Transcription
    nlp: NlpSolution
    t: np.ndarray
    sample: dict
    desired: object
    deviation: np.ndarray
    resim: Trajectory | None
    resimulation_error: float
    grids: list = field(default_factory=list)
    crosscheck: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    certificate: Certificate | None = None
    study: SearchRecord | None = None
    runup_search: dict | None = None
    suggestion: dict | None = None
    finer_tail: dict | None = None      # the search again with finer breakpoints (finer_tail)
    #: an infeasible path's certified plan at the suggested speed: (its problem, its report)
    suggested: tuple | None = None
    #: a certified plan held inside for the closed loop (fishocp.search.tightened): (its
    #: problem, its report), and the record of its search (None: not searched)
    tightened: tuple | None = None
    tightened_record: dict | None = None

    @property
    def feasible(self) -> bool:
        return self.status == "feasible"
