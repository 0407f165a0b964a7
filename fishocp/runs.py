"""The jobs behind the CLI commands: each takes a validated :class:`~fishocp.problem.Problem`,
computes, and writes one result folder atomically.  They return the summary dictionary."""
from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .analysis import steady_circle
from .csvio import write_csv
from .model import FishModel
from .problem import Problem
from .results import staged_dir, write_json
from .simulate import output_grid, simulate
from .tail import Sinusoid


@contextmanager
def _result_dir(out: Path):
    """A staged result folder (moved into place only when complete) whose report.md, the
    one-page view of its summary.json, is written last."""
    from .report import write_report

    with staged_dir(out) as tmp:
        yield tmp
        write_report(tmp)

TRAJECTORY_HEADER = ["t", "X", "Y", "psi", "v_cx", "v_cy", "omega_z", "theta", "theta_ddot"]
PATH_HEADER = ["t", "X", "Y", "X_dot", "Y_dot", "X_ddot", "Y_ddot"]
INVERSE_HEADER = ["t", "X", "Y", "psi", "omega_z", "theta", "theta_ddot", "consistency"]
SOLUTION_HEADER = ["t", "X", "Y", "X_desired", "Y_desired", "psi", "v_cx", "v_cy", "omega_z",
                   "theta", "theta_dot", "theta_ddot", "residual_26"]


def run_simulate(problem: Problem, out: Path, *, plots: bool = True) -> dict:
    """`fishocp simulate`: direct dynamics (13)-(16) for the problem's tail law."""
    law = problem.fixed_law()
    x0 = problem.x0()
    model = FishModel(problem.fish)
    t = output_grid(problem.horizon_s, problem.rate_hz)
    sim = simulate(model, law, x0, t)
    summary = problem.header()
    summary.update({
        "command": "simulate",
        "status": "done" if sim.success else "failed",
        "message": sim.message,
        "tail_law": law.describe(),
        "initial_state": x0.tolist(),
        "integrator": {"method": "CVODES BDF", "rtol": 1e-10, "atol": 1e-12, **sim.stats},
        "output_rate_hz": problem.rate_hz,
    })
    if sim.success:
        period = 1.0 / law.frequency if isinstance(law, Sinusoid) else None
        circle = steady_circle(t, sim.x, period_s=period)
        summary["steady_circle"] = circle if circle["settled"] else None
        if not circle["settled"]:
            summary["steady_circle_note"] = ("the motion did not settle into a circle over the "
                                             "horizon (radial residual or arc too small)")
        summary["max_abs_theta_deg"] = float(np.degrees(np.abs(sim.theta).max()))
    with _result_dir(out) as tmp:
        write_csv(tmp / "trajectory.csv", TRAJECTORY_HEADER,
                  [t, *sim.x.T, sim.theta, sim.theta_ddot])
        if sim.success:
            # the centre of mass path with exact derivatives (16), usable as a desired path
            pd = np.array(model.path_derivs.map(len(t))(sim.x.T, sim.theta, sim.theta_ddot))
            write_csv(tmp / "path.csv", PATH_HEADER, [t, sim.x[:, 0], sim.x[:, 1], *pd])
        write_json(tmp / "summary.json", summary)
        if plots and sim.success:
            from . import plots as pl

            title = f"{problem.name}: direct dynamics, {_law_text(law)}"
            fig = pl.path_figure(t, sim.x, sim.theta, title=title, params=problem.fish)
            c = summary.get("steady_circle")
            if c:
                a = np.linspace(0, 2 * math.pi, 200)
                fig.axes[0].plot(c["center_m"][0] + c["radius_m"] * np.cos(a),
                                 c["center_m"][1] + c["radius_m"] * np.sin(a), ":", color="C1",
                                 lw=1, label=f"fitted circle R = {c['radius_m']:.3f} m")
                fig.axes[0].legend(fontsize=8)
            pl.save(fig, tmp / "path.png")
            pl.save(pl.states_figure(t, sim.x, sim.theta, sim.theta_ddot, title=title,
                                     stall=(problem.tail.stall_min, problem.tail.stall_max)),
                    tmp / "states.png")
    return summary


def _law_text(law) -> str:
    d = law.describe()
    if d["type"] == "sinusoid":
        return (f"theta0 = {d['offset_deg']:.2f} deg, A = {d['amplitude_deg']:.2f} deg, "
                f"f = {d['frequency_hz']:.3g} Hz")
    return f"tail table ({d['knots']} knots)"


def initial_heading(problem: Problem, path) -> tuple[float, float]:
    """ψ(0) [rad] and ω_z(0) [rad/s] for the yaw ODE (27): from the initial state, or, when it is
    'free', the path's tangent direction and its rate of turn at t = 0."""
    if isinstance(problem.initial_state, str) and problem.initial_state == "free":
        p = path(np.array([0.0]))
        v2 = p.X_dot[0] ** 2 + p.Y_dot[0] ** 2
        if v2 == 0:
            return 0.0, 0.0
        psi0 = math.atan2(p.Y_dot[0], p.X_dot[0])
        return psi0, float((p.X_dot[0] * p.Y_ddot[0] - p.Y_dot[0] * p.X_ddot[0]) / v2)
    x0 = problem.x0()
    return float(x0[2]), float(x0[5])


def run_inverse(problem: Problem, out: Path, *, plots: bool = True) -> dict:
    """`fishocp inverse`: the closed-form method (23)-(29) on the problem's path, both sign
    rules computed, the one of ``method.sign`` reported as the result."""
    from .inverse import closed_form_inverse

    path = problem.require_path()
    model = FishModel(problem.fish)
    t = output_grid(problem.horizon_s, problem.rate_hz)
    psi0, w0 = initial_heading(problem, path)
    tail = problem.tail
    rules = ["state"] + (["frequency"] if tail.frequency else [])
    if problem.method["sign"] == "frequency" and not tail.frequency:
        from .errors import ProblemError

        raise ProblemError(problem.file, "method.sign", "'frequency' needs tail.frequency_hz "
                           "(or a sinusoid tail.law with a numeric frequency_hz)")
    runs = {r: closed_form_inverse(model, path, t, psi0, w0, sign=r, frequency=tail.frequency,
                                   phase=tail.phase, stall=(tail.stall_min, tail.stall_max),
                                   consistency_rel_tol=problem.method["consistency_rel_tol"])
            for r in rules}
    chosen = problem.method["sign"]
    inv = runs[chosen]
    summary = problem.header()
    summary.update({"command": "inverse", "path": path.describe(), "initial_psi_deg":
                    math.degrees(psi0), "initial_omega_z_rad_s": w0, "status": "done" if
                    inv.success else "failed", "message": inv.message, "sign_rule": chosen,
                    "tail_frequency_hz": tail.frequency, "output_rate_hz": problem.rate_hz,
                    "feasible_by_paper_method": inv.diagnostics.get("feasible_by_paper_method"),
                    "failed_conditions": inv.diagnostics.get("failed_conditions"),
                    "diagnostics": inv.diagnostics})
    if len(runs) == 2 and all(r.success for r in runs.values()):
        a, b = runs["state"], runs["frequency"]
        both = a.trusted & b.trusted
        summary["sign_rules_compared"] = {
            "max_abs_theta_difference_deg": float(np.degrees(np.max(np.abs(a.theta - b.theta)[both])))
            if both.any() else None,
            "max_abs_psi_difference_rad": float(np.max(np.abs(a.psi - b.psi))),
            "state_rule_feasible": a.diagnostics["feasible_by_paper_method"],
            "frequency_rule_feasible": b.diagnostics["feasible_by_paper_method"],
            "frequency_rule_samples_against_sgn_g2":
                b.diagnostics["branch"]["samples_where_rules_disagree"],
        }
    with _result_dir(out) as tmp:
        write_csv(tmp / "inverse.csv", INVERSE_HEADER,
                  [t, inv.X, inv.Y, inv.psi, inv.omega_z, inv.theta, inv.theta_ddot,
                   inv.consistency])
        write_json(tmp / "summary.json", summary)
        if plots and inv.success:
            from . import plots as pl

            pl.save(pl.inverse_figure(inv, stall=(tail.stall_min, tail.stall_max),
                                      title=f"{problem.name}: closed-form inverse, "
                                            f"sign rule '{chosen}'"), tmp / "inverse.png")
    return summary


def run_solve(problem: Problem, out: Path, *, plots: bool = True,
              verbose: bool = False) -> tuple[dict, dict | None]:
    """`fishocp solve`: the collocation NLP, its verdict, the files and, unless undecided, the
    servo export (``export:`` or CSV at 50 Hz), all moved into place together.  Returns the
    summary and the export summary (None when undecided)."""
    from .export import DEFAULT_EXPORT, write_export
    from .solve import NotSolved, solve_problem

    try:
        rep = solve_problem(problem, verbose=verbose)
    except NotSolved as exc:           # undecided without a solution: the summary says why
        with _result_dir(out) as tmp:
            write_json(tmp / "summary.json", exc.summary)
        return exc.summary, None
    s = rep.sample
    with _result_dir(out) as tmp:
        write_csv(tmp / "solution.csv", SOLUTION_HEADER,
                  [rep.t, s["x"][:, 0], s["x"][:, 1], rep.desired.X, rep.desired.Y,
                   *s["x"][:, 2:].T, s["theta"], s["theta_dot"], s["theta_ddot"],
                   s["residual_26"]])
        write_json(tmp / "summary.json", rep.summary)
        if plots and rep.nlp.success:
            from . import plots as pl

            pl.save_solution_figures(rep, problem, tmp)
        meta = None
        if rep.status != "undecided":
            e = problem.export or DEFAULT_EXPORT
            meta = write_export(tmp, tmp, record=True, rate_hz=e["rate_hz"], formats=e["format"],
                                calibration=e["calibration"], clip=e["clip"], strict=False,
                                certificate=rep.certificate)
    return rep.summary, meta
