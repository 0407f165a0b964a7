"""The jobs behind the CLI commands: each takes a validated :class:`~fishocp.problem.Problem`,
computes, and writes one result folder atomically.  They return the summary dictionary."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import __version__
from .analysis import steady_circle
from .csvio import write_csv
from .model import FishModel
from .problem import Problem
from .results import staged_dir, write_json
from .simulate import output_grid, simulate
from .tail import Sinusoid

TRAJECTORY_HEADER = ["t", "X", "Y", "psi", "v_cx", "v_cy", "omega_z", "theta", "theta_ddot"]


def problem_header(problem: Problem) -> dict:
    """What was run: the problem, its fish parameters and the derived coefficients."""
    return {
        "fishocp_version": __version__,
        "problem": problem.name,
        "problem_file": problem.file.name,
        "description": problem.description,
        "horizon_s": problem.horizon_s,
        "fish": problem.fish.as_dict(),
        "coefficients": problem.fish.coefficients.as_dict(),
    }


def run_simulate(problem: Problem, out: Path, *, plots: bool = True) -> dict:
    """`fishocp simulate`: direct dynamics (13)-(16) for the problem's tail law."""
    law = problem.fixed_law()
    x0 = problem.x0()
    model = FishModel(problem.fish)
    t = output_grid(problem.horizon_s, problem.rate_hz)
    sim = simulate(model, law, x0, t)
    summary = problem_header(problem)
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
    with staged_dir(out) as tmp:
        write_csv(tmp / "trajectory.csv", TRAJECTORY_HEADER,
                  [t, *sim.x.T, sim.theta, sim.theta_ddot])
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
