"""`fishocp solve` / `check` behind :func:`fishocp.api.solve`: from a problem to a verdict.

* :func:`build_ocp` — the problem file's "what to achieve" as an :class:`~fishocp.ocp.OcpProblem`
  (the free tail's breakpoint spacing, the lead-in of a free initial state);
* :func:`solve_problem` — refuses an NLP too large for the machine, runs the study
  (:mod:`fishocp.feasibility`: grids, refinement, minimax, starts, budget, certificates) and
  returns a :class:`SolveReport` with the summary (summary.json's layout, written here once);
* :func:`crosscheck` — the paper's closed-form method on the same desired path and on the path
  the certified tail swims, compared with the collocation;
* :func:`active_constraints` — the limits the chosen plan touches, by their problem keys.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .certificate import Certificate
from .feasibility import REFINE_FRACTION, Search, Study
from .inverse import closed_form_inverse
from .model import FishModel
from .ocp import (WALL_BACKOFF_M, Grid, NlpSolution, OcpProblem, Transcription,
                  variable_sizes)
from .paths import SplinePath
from .problem import Problem
from .spec import FREE, ROUND_EPS, LawSpec
from .simulate import Trajectory, output_grid
from .errors import ProblemError
from .export import DEFAULT_EXPORT

#: when a limit counts as active (``active_constraints``): a tail limit or a spline
#: coefficient bound within ACTIVE_TOL of its scale; the surge v_cx within FORWARD_TOL of its
#: scale of 0; a body velocity within BOX_ACTIVE of the velocity box; the lead-in's start
#: within ENVELOPE_ACTIVE of the swimming envelope; a sinusoid parameter within PARAM_TOL of
#: its range (in its own unit: rad or Hz)
ACTIVE_TOL = 1e-6
FORWARD_TOL = 1e-4
BOX_ACTIVE = 0.999
ENVELOPE_ACTIVE = 1 - 1e-3
PARAM_TOL = 1e-6
#: a wall of the tank is active when the plan's centre of mass comes within this of the NLP's
#: bound for it [m] (Ipopt's bound push leaves ~1e-8 m)
WALL_ACTIVE_M = 1e-5
#: memory per NLP variable [bytes] while Ipopt runs, for the refusal before building: measured
#: 11.6 kB (964 MB resident, 83,336 variables, the figure-eight at 20 intervals/s; 6.6 kB on a
#: 320 s line), with a margin.
#: The estimate cannot see everything a run allocates (a periodogram of the cross-check once
#: took 17.5 GB, and the kernel killed a run at 23.6 GB), so :func:`limit_memory` also caps the
#: address space: an allocation beyond it fails (undecided) instead of the process being killed.
BYTES_PER_VARIABLE = 15e3
#: breakpoint spacing of the free tail's B-spline [s]: ten changes of the jerk per second, which
#: resolves tail motion up to ~5 Hz, above the fish's ~1 Hz stroke and near a hobby servo's
#: small-signal bandwidth; independent of the collocation grid (see :func:`free_knot_spacing`).
FREE_KNOT_SPACING_S = 0.1
MEMORY_FRACTION = 0.85     # address-space cap, as a fraction of physical memory


class NotSolved(Exception):
    """The NLP was not attempted or was abandoned (too large for this machine, out of memory):
    the answer is undecided.  ``summary`` says why, in the layout of a solve summary."""

    def __init__(self, message: str, summary: dict):
        super().__init__(message)
        self.summary = summary


def limit_memory(fraction: float = MEMORY_FRACTION) -> None:
    """Cap this process's address space at ``fraction`` of physical memory (never raising an
    existing lower cap), so that running out of memory is an allocation failure the solver
    reports rather than the kernel's out-of-memory kill."""
    import resource
    phys = machine_memory_bytes()
    if not math.isfinite(phys):
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = int(fraction * phys)
    if soft == resource.RLIM_INFINITY or soft > cap:
        if hard != resource.RLIM_INFINITY:
            cap = min(cap, hard)
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))


def machine_memory_bytes() -> float:
    """Physical memory of this machine [bytes] (inf where the OS does not say)."""
    import os
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def nlp_size(ocp: OcpProblem, grid: Grid) -> int:
    """Number of NLP variables of ``ocp`` on ``grid`` (the Transcription's layout)."""
    return sum(variable_sizes(ocp, grid).values())


def fits_in_memory(ocp: OcpProblem, grid: Grid) -> tuple[bool, str]:
    n = nlp_size(ocp, grid)
    need, have = n * BYTES_PER_VARIABLE, 0.75 * machine_memory_bytes()
    return need <= have, (f"the NLP has {n:,} variables and needs ~{need / 1e9:.3g} GB, more "
                          f"than 75 % of this machine's {have / 0.75e9:.3g} GB")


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
    study: Study | None = None

    @property
    def feasible(self) -> bool:
        return self.status == "feasible"


def build_ocp(problem: Problem) -> OcpProblem:
    """The problem file's "what to achieve" as an :class:`OcpProblem`."""
    path = problem.require_path()
    law = problem.tail.law or LawSpec("free")
    if law.type == "table":
        raise ProblemError(problem.file, "tail.law.type", "a table law is for `fishocp simulate`; "
                           "to solve, use free or sinusoid")
    f = problem.tail.frequency or (law.frequency if law.type == "sinusoid" and
                                   law.frequency != FREE else 1.0)
    m = problem.method
    model = FishModel(problem.fish, eps_v=m["eps_v"], eps_w=m["eps_w"])
    free_init = isinstance(problem.initial_state, str) and problem.initial_state == "free"
    lead = max(2.0, 2.0 / f) if free_init else 0.0
    spacing = law.knot_spacing if law.type == "free" and law.knot_spacing else \
        free_knot_spacing(export_rate(problem))
    if problem.tank is not None and not free_init:
        X0, Y0 = problem.x0()[:2]
        if problem.tank.outside([0.0], [X0], [Y0]):
            a0, a1, b0, b1 = problem.tank.allowed
            raise ProblemError(problem.file, "initial_state", f"the fish starts at ({X0:g}, "
                               f"{Y0:g}) m, outside the tank's allowed region X in [{a0:g}, "
                               f"{a1:g}], Y in [{b0:g}, {b1:g}] m (tank, less tank.margin_m); "
                               "give a start inside it")
    return OcpProblem(model, problem.horizon_s, path, problem.tolerance_m,
                      problem.initial_state, (problem.tail.stall_min, problem.tail.stall_max),
                      problem.tail.max_rate, problem.tail.max_accel, law, problem.forward_only,
                      f, lead_in=lead, knot_spacing=spacing, tank=problem.tank)


def free_knot_spacing(rate_hz: float) -> float:
    """Default breakpoint spacing [s] of the free tail: the multiple (at least two) of the servo
    frame period 1/``rate_hz`` nearest :data:`FREE_KNOT_SPACING_S`, so that the frames
    reproduce the planned θ(t) exactly (see :func:`fishocp.ocp.knot_times`)."""
    return max(2, round(FREE_KNOT_SPACING_S * rate_hz)) / rate_hz


def grid_for(ocp: OcpProblem, method: dict, factor: int = 1) -> Grid:
    n = math.ceil((ocp.horizon + ocp.lead_in) * method["intervals_per_s"] - ROUND_EPS) * factor
    return Grid(max(n, 2), method["degree"], method["scheme"])


def solve_problem(problem: Problem, *, verbose=False, progress=True,
                  with_crosscheck=True, should_stop=None) -> SolveReport:
    """The feasibility study (:mod:`fishocp.feasibility`) and its report; ``with_crosscheck``
    runs the closed-form method on the desired and the closest path too (`fishocp check`
    skips it: 2.4 of its 4.9 s on circle.yaml, for files it does not write)."""
    ocp = build_ocp(problem)
    t = output_grid(problem.horizon_s, problem.rate_hz)
    desired = ocp.path(t)
    ok, why = fits_in_memory(ocp, grid_for(ocp, problem.method))
    if not ok:
        _not_solved(problem, f"not solved: {why}; shorten horizon_s or lower "
                    "method.intervals_per_s", "Not_Run_Too_Large")
    search = Search(ocp, t, desired, method=problem.method, options=problem.solver,
                    grid_for=grid_for, fits=fits_in_memory,
                    rate_hz=export_rate(problem), progress=progress, verbose=verbose,
                    should_stop=should_stop)
    try:
        study = search.run()
    except MemoryError:
        _not_solved(problem, "out of memory building or solving the NLP; shorten horizon_s "
                    "or lower method.intervals_per_s", "Out_Of_Memory")
    if ocp.tank is not None:
        leaves = ocp.tank.outside(t, desired.X, desired.Y)
        if leaves:
            w = max(leaves, key=lambda v: v["by_m"])
            study.message += (f"; the desired path leaves the tank's allowed region "
                              f"({w['wall']}, by {w['by_m'] * 1e3:.3g} mm at t = "
                              f"{w['at_s']:.2f} s, first at t = {w['first_s']:.2f} s): the "
                              "closest path inside the walls is planned")
    c = study.chosen
    resim = c.cert.resim if c.cert is not None and c.cert.resim.success else None
    rep = SolveReport(study.status, study.message, c.tr, c.sol, t, c.sample, desired,
                      c.deviation, resim, c.resimulation_error, study.grids,
                      certificate=c.cert, study=study)
    if c.sol.success and with_crosscheck:
        rep.crosscheck = crosscheck(rep, problem)
    rep.summary = _summary(rep, problem)
    return rep


def export_rate(problem: Problem) -> float:
    """The servo frame rate [Hz] the verdict is certified at (``export.rate_hz``)."""
    return (problem.export or DEFAULT_EXPORT)["rate_hz"]


def _not_solved(problem: Problem, message: str, status: str):
    s = problem.header()
    s.update({"command": "solve", "status": "undecided", "feasible": False, "message": message,
              "tolerance_m": problem.tolerance_m,
              "solver": {"status": status, "iterations": 0, "time_s": 0.0, "success": False}})
    raise NotSolved(message, s)


def active_constraints(rep: SolveReport, problem: Problem) -> list[str]:
    """Limits the optimal solution touches (within ACTIVE_TOL of their scale)."""
    tr, s = rep.tr, rep.sample
    ocp = tr.ocp
    out = tr.active_limits(rep.nlp.w, ACTIVE_TOL)
    if ocp.forward_only and s["x"][:, 3].min() <= FORWARD_TOL * ocp.scales["x"][3]:
        out.append("forward_only (v_cx >= 0)")
    XS = tr.split(rep.nlp.w)[0]
    if ocp.tank is not None:
        x0, x1, y0, y1 = ocp.tank.allowed
        tol = WALL_BACKOFF_M + WALL_ACTIVE_M          # the NLP's bound, backed off
        for name, hit in (("tank.x (min wall)", XS[0] <= x0 + tol),
                          ("tank.x (max wall)", XS[0] >= x1 - tol),
                          ("tank.y (min wall)", XS[1] <= y0 + tol),
                          ("tank.y (max wall)", XS[1] >= y1 - tol)):
            if hit.any():
                out.append(name)
    box = tr.ubx[tr.slices["x"]].reshape(6, -1, order="F")[3:6] * ocp.scales["x"][3:6, None]
    if np.any(np.abs(XS[3:6, 1:]) >= BOX_ACTIVE * box[:, 1:]):
        out.append("velocity box (2 x the full-stroke swimming speeds)")
    if isinstance(ocp.initial, str) and ocp.initial == "free" and np.any(
            np.abs(XS[3:6, 0]) >= ENVELOPE_ACTIVE * ocp.swim_envelope):
        out.append("initial_state free: lead-in start at the swimming envelope")
    if not ocp.free_tail:
        p = tr.split(rep.nlp.w)[1]
        plo, phi = tr.sinusoid_bounds()
        names = ("offset_deg", "amplitude_deg", "frequency_hz", "phase_deg")
        for i, name in enumerate(names):
            if plo[i] < phi[i] and (p[i] <= plo[i] + PARAM_TOL or p[i] >= phi[i] - PARAM_TOL):
                out.append(f"tail.law.{name} bound")
        rng = tr.parameter_ranges
        half = 0.5 * (ocp.stall[1] - ocp.stall[0])
        for name, q in tr.spline_coefs(rep.nlp.w).items():
            lo_q, hi_q = rng[name]
            if np.any(q <= lo_q + ACTIVE_TOL * half) or np.any(q >= hi_q - ACTIVE_TOL * half):
                out.append(f"tail.law.{name}_deg spline bound")
    return out


def crosscheck(rep: SolveReport, problem: Problem) -> dict:
    """The paper's closed-form method on the desired path and on the closest feasible path,
    from the collocation's ψ(0), ω_z(0)."""
    tr, s, t = rep.tr, rep.sample, rep.t
    ocp = tr.ocp
    model = FishModel(problem.fish)
    x0 = tr.initial_state(rep.nlp.w)
    sign = problem.method["sign"]
    f, ph = problem.tail.frequency, problem.tail.phase
    if not ocp.free_tail:
        p = tr.split(rep.nlp.w)[1]
        f, ph = float(p[2]), float(p[3])
    if sign == "frequency" and not f:
        sign = "state"
    kw = dict(sign=sign, frequency=f, phase=ph, stall=ocp.stall,
              consistency_rel_tol=problem.method["consistency_rel_tol"])
    out = {"sign_rule": sign, "initial_psi_rad": float(x0[2]), "initial_omega_z_rad_s": float(x0[5])}
    paths = [("desired_path", ocp.path)]
    r = rep.resim
    if r is not None and r.success:
        # the closest feasible path as the direct model swims it with the collocated tail (its
        # derivatives exact), so that both methods see a path that is exactly swimmable
        pd = np.array(model.path_derivs.map(len(r.t))(r.x.T, r.theta, r.theta_ddot))
        paths.append(("closest_feasible_path", SplinePath(r.t, r.x[:, 0], r.x[:, 1],
                                                          derivs=list(pd), kind="resimulated")))
    for name, path in paths:
        inv = closed_form_inverse(model, path, t, x0[2], x0[5], **kw)
        if not inv.success:
            out[name] = {"status": "failed", "message": inv.message}
            continue
        d = inv.diagnostics
        m = inv.trusted & np.isfinite(inv.theta)
        diff = np.abs(inv.theta - s["theta"])[m]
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
        "rms_deviation_m": float(np.sqrt(np.mean(rep.deviation ** 2))),
        "time_of_max_deviation_s": float(rep.t[np.argmax(rep.deviation)]),
        "outside_tolerance": _outside(rep.t, rep.deviation, problem.tolerance_m),
        "tolerance_m": problem.tolerance_m,
        "resimulation_error_m": rep.resimulation_error,
        "resimulation_ok": bool(rep.resimulation_error <= REFINE_FRACTION * problem.tolerance_m),
        "max_deviation_resimulated_m": (rep.certificate.max_deviation_m
                                        if rep.certificate is not None else None),
        "certificate": rep.certificate.summary() if rep.certificate is not None else None,
        "search": rep.study.record() if rep.study is not None else None,
        "solver": {"status": sol.status, "iterations": sol.iterations, "time_s": sol.time_s,
                   "success": sol.success, "objective_deviation": sol.cost_deviation,
                   "objective_regularisation": sol.cost_regularisation,
                   "max_constraint_violation": sol.max_constraint_violation,
                   "options": {**problem.solver}},
        "method": {**problem.method, "intervals": tr.N, "lead_in_s": ocp.lead_in},
        "grids": rep.grids,
        "path": ocp.path.describe(),
        "initial_state_mode": problem.initial_state if isinstance(problem.initial_state, str)
        else "given",
        "initial_state": tr.initial_state(sol.w).tolist(),
        "limits": {"stall_deg": [math.degrees(v) for v in ocp.stall],
                   "max_rate_deg_s": None if ocp.max_rate is None else math.degrees(ocp.max_rate),
                   "max_accel_deg_s2": None if ocp.max_accel is None else math.degrees(ocp.max_accel),
                   "forward_only": ocp.forward_only},
        "tail": {"max_abs_deg": float(np.degrees(np.abs(s["theta"]).max())),
                 "range_deg": [float(np.degrees(s["theta"].min())),
                               float(np.degrees(s["theta"].max()))],
                 "max_rate_deg_s": float(np.degrees(np.abs(s["theta_dot"]).max())),
                 "max_accel_deg_s2": float(np.degrees(np.abs(s["theta_ddot"]).max())),
                 "law": _law_summary(rep)},
        "min_v_cx_m_s": float(s["x"][:, 3].min()),
        "max_abs_residual_26_rad_s2": float(np.abs(s["residual_26"]).max()),
        "active_constraints": active_constraints(rep, problem) if sol.success else [],
        "crosscheck": rep.crosscheck,
        "warnings": _warnings(rep, problem),
        "tank": None if ocp.tank is None else {
            **ocp.tank.summary(),
            "desired_path_outside": ocp.tank.outside(rep.t, rep.desired.X, rep.desired.Y),
            "closest_path_outside": (rep.certificate.walls if rep.certificate is not None
                                     else None)},
    })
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
    p0 = ocp.path(np.array([0.0]))
    gap = float(np.hypot(x0[0] - p0.X[0], x0[1] - p0.Y[0]))
    mode = problem.initial_state if isinstance(problem.initial_state, str) else "given"
    if mode != "free" and gap > FAR_START_TOLERANCES * problem.tolerance_m:
        def xy(a, b):
            return f"({round(a, 3) + 0.0:.3f}, {round(b, 3) + 0.0:.3f}) m"
        out.append(f"the fish starts {gap:.3g} m from the path's start (initial_state {mode}: "
                   f"at {xy(x0[0], x0[1])}; the path starts at {xy(p0.X[0], p0.Y[0])})")
    if mode == "free":
        out.append(f"the servo file assumes the fish already swimming at its first frame "
                   f"(initial_state free: v_cx {x0[3]:.3g} m/s, v_cy {x0[4]:.3g} m/s, omega_z "
                   f"{x0[5]:.3g} rad/s), not at rest")
    speed = getattr(ocp.path, "speed", None)
    if rep.status != "feasible" and speed is not None and speed > ocp.top_speed:
        out.append(f"path.speed {speed:g} m/s is above the fish's top mean speed, "
                   f"{ocp.top_speed:.3f} m/s with these limits (the fullest stroke at "
                   f"{ocp.frequency_guess:g} Hz)")
    return out


def _outside(t, dev, tol) -> list[dict]:
    """Time spans where the closest feasible path is farther than ``tol`` from the desired one."""
    out, bad = [], dev > tol
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        out.append({"t_start_s": float(t[a]), "t_end_s": float(t[b - 1]),
                    "max_deviation_m": float(dev[a:b].max())})
    return out


def _law_summary(rep: SolveReport) -> dict:
    tr = rep.tr
    if tr.ocp.free_tail:
        law = tr.tail_law(rep.nlp.w)
        return {"type": "free", "representation": "C2 cubic B-spline (clamped), jerk constant "
                "between breakpoints", "knot_spacing_s": tr.ocp.knot_spacing,
                "knots_s": tr.knots.tolist(),
                "coefficients_deg": np.degrees(tr.spline_coefs(rep.nlp.w)["theta"]).tolist(),
                "breakpoints": int(len(law.breakpoints))}
    p = tr.split(rep.nlp.w)[1]
    law = tr.ocp.law
    out = {"type": "sinusoid", "offset_deg": math.degrees(p[0]),
           "amplitude_deg": math.degrees(p[1]), "frequency_hz": float(p[2]),
           "phase_deg": math.degrees(p[3]),
           "free": [n for n in ("offset", "amplitude", "frequency", "phase")
                    if getattr(law, n) == FREE]}
    if tr.varying:       # a varying parameter: its spline, and its range over the horizon
        out["varying"] = list(tr.varying)
        out["knots_s"] = tr.knots.tolist()
        env = tr.tail_law(rep.nlp.w).envelope(rep.t)
        at_knots = tr.tail_law(rep.nlp.w).envelope(tr.knots)
        for name, q in tr.spline_coefs(rep.nlp.w).items():
            r = 0 if name == "offset" else 3
            row = np.degrees(env[r])
            out[f"{name}_deg"] = float(np.mean(row))
            out[f"{name}_range_deg"] = [float(row.min()), float(row.max())]
            out[f"{name}_at_knots_deg"] = np.degrees(at_knots[r]).tolist()
            out[f"{name}_coefficients_deg"] = np.degrees(q).tolist()
    return out

