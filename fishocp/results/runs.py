"""The jobs behind the API and the CLI, in two halves: computing a result from a validated
:class:`~fishocp.spec.problem.Problem` (:func:`simulate_problem`, :func:`inverse_problem`; solving is
:func:`fishocp.api.solve`), and writing a result as one atomic result folder
(:func:`write_simulation`, :func:`write_inverse`, :func:`write_solution`, called by
:func:`fishocp.api.write_results`)."""
from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from fishocp.sim.analysis import steady_circle
from fishocp.io.csvio import write_csv
from fishocp.io.formats import SERVO_HEADER
from fishocp.model.fish import FishModel
from fishocp.spec.problem import Problem
from fishocp.results.records import TIGHTENED_DIR
from fishocp.io.folders import staged_dir, write_summary
from fishocp.io.jsonio import write_json
from fishocp.sim.simulate import DEFAULT_ATOL, DEFAULT_RTOL, output_grid, simulate
from fishocp.model.tail import Sinusoid


@contextmanager
def _result_dir(out: Path, command: str):
    """A staged result folder (moved into place only when complete) whose report.md, the
    one-page view of its summary.json, is written last."""
    from fishocp.results.report import write_report

    with staged_dir(out, command=command) as tmp:
        yield tmp
        write_report(tmp)

TRAJECTORY_HEADER = ["t", "X", "Y", "psi", "v_cx", "v_cy", "omega_z", "theta", "theta_ddot"]
PATH_HEADER = ["t", "X", "Y", "X_dot", "Y_dot", "X_ddot", "Y_ddot"]
INVERSE_HEADER = ["t", "X", "Y", "psi", "omega_z", "theta", "theta_ddot", "consistency"]
SOLUTION_HEADER = ["t", "X", "Y", "X_desired", "Y_desired", "psi", "v_cx", "v_cy", "omega_z",
                   "theta", "theta_dot", "theta_ddot", "residual_26"]
#: solution.csv's extra columns for a free timing: the progress along the curve and its speed
TIMING_COLUMNS = ["s_m", "speed_m_s"]
#: the unit of every column of the CSV files fishocp writes (the README's table of files is
#: generated from it: :func:`columns_markdown`)
COLUMN_UNITS = {"t": "s", "X": "m", "Y": "m", "X_desired": "m", "Y_desired": "m", "psi": "rad",
                "v_cx": "m/s", "v_cy": "m/s", "omega_z": "rad/s", "theta": "rad",
                "theta_dot": "rad/s", "theta_ddot": "rad/s^2", "residual_26": "rad/s^2",
                "X_dot": "m/s", "Y_dot": "m/s", "X_ddot": "m/s^2", "Y_ddot": "m/s^2",
                "consistency": "rad/s^2", "theta_deg": "deg", "pulse_us": "µs", "s_m": "m",
                "speed_m_s": "m/s"}
#: the CSV files and what they hold
CSV_FILES = {
    "trajectory.csv": (TRAJECTORY_HEADER, "`simulate`: the motion on the output grid"),
    "path.csv": (PATH_HEADER, "`simulate`: the centre of mass path with its exact derivatives "
                 "(16), usable as a desired path (`path.type: csv`)"),
    "inverse.csv": (INVERSE_HEADER, "`inverse`: (23), (24), (27) along the desired path; "
                    "consistency = d²θ/dt² − θ̈"),
    "solution.csv": (SOLUTION_HEADER + TIMING_COLUMNS, "`solve`: the plan on the output grid "
                     "from the first servo frame (t = 0: the fish at rest before a run-up; "
                     "X_desired, Y_desired empty where unscored); residual_26 of the "
                     "compatibility condition (26); s_m, speed_m_s (timing free only): the "
                     "progress along the curve and its speed"),
    "servo.csv": (SERVO_HEADER, "`solve`/`export`: the servo frames (pulse_us "
                  "with a calibration)"),
}


def columns_markdown() -> str:
    """The CSV files' columns with their units as a Markdown table (kept in README.md)."""
    rows = ["| file | columns [unit] | what |", "|---|---|---|"]
    for name, (header, what) in CSV_FILES.items():
        cols = ", ".join(f"{c} [{COLUMN_UNITS[c]}]" for c in header)
        rows.append(f"| `{name}` | {cols} | {what} |")
    return "\n".join(rows) + "\n"


def simulate_problem(problem: Problem):
    """The direct dynamics (13)-(16) for the problem's tail law, as a SimulationResult."""
    from fishocp.results.records import SimulationResult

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
        "integrator": {"method": "CVODES BDF", "rtol": DEFAULT_RTOL, "atol": DEFAULT_ATOL,
                       **sim.stats},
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
        if problem.tank is not None:
            from fishocp.spec.constraints import violations
            hits = violations(problem.tank, t, sim.x[:, 0], sim.x[:, 1])   # walls, obstacles
            summary["tank"] = {**problem.tank.summary(), "outside": hits}
            summary["warnings"] = [
                f"the fish's centre of mass comes closer to {h['wall']} than the margin "
                f"first at t = {h['first_s']:.2f} s (at most {h['by_m'] * 1e3:.3g} mm beyond "
                f"it, at t = {h['at_s']:.2f} s"
                f"{': through the wall itself' if h['by_m'] > problem.tank.inset else ''})"
                for h in hits]
    return SimulationResult(summary["status"], sim.message, problem, summary, t=t, x=sim.x,
                            theta=sim.theta, theta_ddot=sim.theta_ddot, tail=law)


def write_simulation(result, out: Path, *, plots: bool = True, figures=("png",),
                     tracks=()) -> None:
    """`fishocp simulate`'s folder: trajectory.csv, path.csv, summary.json, figures."""
    problem, summary, t = result.problem, result.summary, result.t
    ok = result.success
    with _result_dir(out, "simulate") as tmp:
        write_csv(tmp / "trajectory.csv", TRAJECTORY_HEADER,
                  [t, *result.x.T, result.theta, result.theta_ddot])
        if ok:
            # the centre of mass path with exact derivatives (16), usable as a desired path
            model = FishModel(problem.fish)
            pd = np.array(model.path_derivs.map(len(t))(result.x.T, result.theta,
                                                         result.theta_ddot))
            write_csv(tmp / "path.csv", PATH_HEADER, [t, result.x[:, 0], result.x[:, 1], *pd])
        write_summary(tmp, _with_tracks(summary, result, tracks if ok else ()))
        if plots and ok:
            from fishocp.results import plots as pl

            for name, fig in pl.figures(result, tracks).items():
                pl.save(fig, tmp / name, figures)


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


def inverse_problem(problem: Problem):
    """The closed-form method (23)-(29) on the problem's path, both sign rules computed, the
    one of ``method.sign`` reported as the result: an InverseResult."""
    from fishocp.results.records import InverseResult
    from fishocp.sim.inverse import closed_form_inverse

    path = problem.require_path()
    model = FishModel(problem.fish)
    t = output_grid(problem.horizon_s, problem.rate_hz)
    psi0, w0 = initial_heading(problem, path)
    tail = problem.tail
    rules = ["state"] + (["frequency"] if tail.frequency else [])
    if problem.method["sign"] == "frequency" and not tail.frequency:
        from fishocp.errors import ProblemError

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
    return InverseResult(summary["status"], inv.message, problem, summary, solution=inv)


def write_inverse(result, out: Path, *, plots: bool = True, figures=("png",),
                  tracks=()) -> None:
    """`fishocp inverse`'s folder: inverse.csv, summary.json, the figure."""
    inv, t = result.solution, result.solution.t
    with _result_dir(out, "inverse") as tmp:
        write_csv(tmp / "inverse.csv", INVERSE_HEADER,
                  [t, inv.X, inv.Y, inv.psi, inv.omega_z, inv.theta, inv.theta_ddot,
                   inv.consistency])
        write_summary(tmp, result.summary)
        if plots and inv.success:
            from fishocp.results import plots as pl

            for name, fig in pl.figures(result, tracks).items():
                pl.save(fig, tmp / name, figures)


def write_solution(result, out: Path, *, plots: bool = True, figures=("png",),
                   tracks=()) -> dict | None:
    """`fishocp solve`'s folder: solution.csv, summary.json, figures and, unless undecided, the
    servo export (``export:`` or CSV at 50 Hz) of the certified frames, all moved into place
    together.  Returns the export summary (None when nothing was exported)."""
    with _result_dir(out, "solve") as tmp:
        meta = _solution_files(result, tmp, plots, figures, tracks)
        # the certified plan at the suggested speed, and the plan held inside for the closed
        # loop: each a result folder of its own, inside
        for name, sub_result in ((SUGGESTED_DIR, result.suggested),
                                 (TIGHTENED_DIR, result.tightened)):
            if sub_result is not None:
                _sub_folder(tmp / name, sub_result, plots, figures)
    return meta


def _sub_folder(sub: Path, result, plots: bool, figures) -> None:
    """A result folder of its own inside a result folder being written (suggested/,
    tightened/): its files, its report, its marker."""
    from fishocp.io.folders import mark_folder
    from fishocp.results.report import write_report

    sub.mkdir()
    _solution_files(result, sub, plots, figures, ())
    write_report(sub)
    mark_folder(sub)


#: the sub-folder of an infeasible path's result folder that holds the certified plan at the
#: suggested speed (its own solution.csv, summary.json, servo file and figures)
SUGGESTED_DIR = "suggested"


def _solution_files(result, tmp: Path, plots: bool, figures, tracks) -> dict | None:
    """A solve's files written into the folder ``tmp``; the export summary (None: none)."""
    from fishocp.model.servo import DEFAULT_EXPORT
    from fishocp.results.export import write_export

    problem = result.problem
    meta = None
    if result.states is not None:
        s = result.sample()                     # on the plan's output grid, result.t
        header = SOLUTION_HEADER + (TIMING_COLUMNS if result.progress is not None else [])
        write_csv(tmp / "solution.csv", header, [s[k] for k in header])
    write_summary(tmp, _with_tracks(
        result.summary, result, tracks if result.states is not None else ()))
    if result.states is not None:
        if plots and result.status != "undecided":
            from fishocp.results import plots as pl

            for name, fig in pl.figures(result, tracks).items():
                pl.save(fig, tmp / name, figures)
        if result.status != "undecided":
            e = problem.export or DEFAULT_EXPORT
            meta = write_export(tmp, tmp, record=True, rate_hz=e["rate_hz"],
                                formats=e["format"], calibration=e["calibration"],
                                clip=e["clip"], strict=False, certificate=result.certificate)
    return meta


def _with_tracks(summary: dict, result, tracks) -> dict:
    """summary.json with the measured tracks' distances from the result (``tracks``: the
    `--track` files), under ``tracks``."""
    if not tracks:
        return summary
    return {**summary, "tracks": [result.distance_to(tr) for tr in tracks]}


def write_identification(ident, out: Path, *, track=None, plots: bool = True,
                         figures=("png",)) -> None:
    """`fishocp identify`'s folder: identify.json, identified.yaml, identify.png."""
    import yaml

    from fishocp._version import __version__

    summary = {"fishocp_version": __version__, "command": "identify",
               "track": None if track is None else track.source, **ident.to_summary()}
    if ident.fish is not None:
        summary["fish"] = ident.fish.as_dict()
    with staged_dir(out, command="identify") as tmp:
        write_json(tmp / "identify.json", summary)
        if ident.fish is not None and ident.success:
            head = "".join(f"# {n} = {ident.values[n]:.6g} (95 %: {a:.6g} ... {b:.6g})\n"
                           for n, (a, b) in ident.ci95.items())
            (tmp / "identified.yaml").write_text(
                f"# identified by fishocp identify from {summary['track']} ({ident.status})\n"
                + head + yaml.safe_dump({"fish": ident.fish.as_dict()}, sort_keys=False),
                encoding="utf-8")
        if plots and ident.fitted is not None and track is not None:
            from fishocp.results import plots as pl
            from fishocp.results.study_figures import identify_figure

            pl.save(identify_figure(ident, track), tmp / "identify", figures)
