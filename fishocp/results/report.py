"""`fishocp report RESULT_DIR`: one self-contained Markdown page summarising a result folder
(verdict, limits, deviations, export) with its figures."""
from __future__ import annotations

import math
from pathlib import Path

from fishocp.errors import ProblemError
from fishocp.io.folders import MARKER, claim, read_summary, users_outputs
from fishocp.model.tail import law_text



def _model_range_rows(r: dict | None) -> list[str]:
    """The plan's stroke beside the one the model was validated at (summary's model_range)."""
    if not r:
        return []
    v = r["validated"]
    rows = []
    for name, what in (("path", "on the path"), ("runup", "in the run-up")):
        p = r.get(name)
        if p:
            rows.append(_row(f"stroke {what}: dominant frequency, amplitude, offset, largest "
                             "angle; energy above the band; progression speed",
                             f"{p['dominant_frequency_hz']:.3g} Hz, {p['amplitude_deg']:.3g}, "
                             f"{p['offset_deg']:.3g}, {p['peak_deg']:.3g} deg; "
                             f"{100 * p['energy_above_validated_band']:.2g} % above "
                             f"{v['band_hz']:g} Hz; {p['max_progression_speed_m_s']:.3g} m/s"))
    rows.append(_row("the validated stroke (Fig. 3)",
                     f"{v['frequency_hz']:g} Hz, {v['amplitude_deg']:g}, {v['offset_deg']:g}, "
                     f"{v['peak_deg']:g} deg; at most {100 * v['max_energy_above_band']:g} % "
                     f"above {v['band_hz']:g} Hz; {v['speed_m_s']:.3g} m/s"))
    rows.append(_row("inside the model's validated range",
                     "yes" if r["inside"] else "no: " + "; ".join(r["outside"])))
    return rows


def _row(name, value, unit=""):
    cell = f"{value}{(' ' + unit) if unit else ''}"
    return f"| {_cell(name)} | {_cell(cell)} |"


def _cell(text) -> str:
    """A Markdown table cell: its pipes escaped."""
    return str(text).replace("|", "\\|")


def _mm(v, digits: int) -> str:
    """A length in m as mm, or '-' where there is none (an undecided solve)."""
    return "-" if v is None or v != v else f"{v * 1000:.{digits}f}"


def write_report(result_dir: Path) -> Path:
    result_dir = Path(result_dir)
    s = read_summary(result_dir, need=("command", "status"))
    try:
        lines = _lines(result_dir, s)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ProblemError(result_dir / "summary.json", str(exc).strip("'"), "missing or "
                           "malformed: this summary.json was not written by fishocp (or was "
                           "edited)") from None
    out = result_dir / "report.md"
    if "report.md" in users_outputs(result_dir):
        raise ProblemError(out, "", f"fishocp did not write it (the marker {MARKER} does not "
                           "list it): it is never replaced; move it and run again")
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    claim(result_dir, "report.md")
    return out


def _lines(result_dir: Path, s: dict) -> list[str]:
    lines = [f"# fishocp result: {s.get('problem')}", "",
             f"Command: `fishocp {s.get('command')}` on `{s.get('problem_file')}`; fishocp "
             f"{s.get('fishocp_version')}.", ""]
    if s.get("command") == "solve" and "limits" not in s:       # refused or out of memory
        lines += ["## Verdict", "", f"**{s['status']}**: {s['message']} "
                  f"(solver: {s['solver']['status']})"]
    elif s.get("command") == "solve":
        lim = s["limits"]
        law = s["tail"]["law"]
        lines += ["## Verdict", "", f"**{s['status']}**: {s['message']}", "",
                  "| quantity | value |", "|---|---|",
                  _row("max deviation from the desired path", _mm(s["max_deviation_m"], 2), "mm"),
                  _row("RMS deviation", _mm(s["rms_deviation_m"], 2), "mm"),
                  _row("tolerance", f"{s['tolerance_m'] * 1000:.1f}", "mm"),
                  _row("re-simulation error (collocated vs integrated)",
                       _mm(s["resimulation_error_m"], 3), "mm"),
                  _row("servo frames re-simulated: max deviation from the desired path",
                       _mm((s.get("certificate") or {}).get("max_deviation_resimulated_m"), 2),
                       "mm"),
                  _row("certificate", (s.get("certificate") or {}).get("message", "-")),
                  _row("search", _search_text(s.get("search"))),
                  _row("Ipopt (the verdict's solve)", f"{s['solver']['status']}, "
                       f"{s['solver']['iterations']} iterations"),
                  _row("stall bounds", f"{lim['stall_deg'][0]:g} ... {lim['stall_deg'][1]:g}", "deg"),
                  _row("servo speed limit", _limit(lim["max_rate_deg_s"]),
                       "deg/s" if lim["max_rate_deg_s"] else ""),
                  _row("tail acceleration limit", _limit(lim.get("max_accel_deg_s2")),
                       "deg/s^2" if lim.get("max_accel_deg_s2") else ""),
                  _row("forward_only (v_cx >= 0)", "yes" if lim.get("forward_only") else "no"),
                  _row("tail range", f"{s['tail']['range_deg'][0]:.2f} ... {s['tail']['range_deg'][1]:.2f}", "deg"),
                  _row("largest tail rate", f"{s['tail']['max_rate_deg_s']:.1f}", "deg/s"),
                  _row("active limits", ", ".join(s["active_constraints"]) or "none"),
                  _row("active in the run-up only",
                       ", ".join(s.get("active_in_runup") or []) or "none")]
        lines.append(_row("tail law", law_text(law)))
        lines += _model_range_rows(s.get("model_range"))
        if s.get("export"):                  # in the table, each distance named
            e = s["export"]
            path_m = e.get("max_deviation_from_path_m")
            lines.append(_row("servo export", f"{e['frames']} frames at {e['rate_hz']:g} Hz; "
                              "re-simulated: " + (f"{path_m * 1000:.2f} mm from the desired "
                                                  "path, " if path_m is not None else "") +
                              f"{e['export_resimulation_error_m'] * 1000:.3f} mm from the plan"))
        spans = s.get("outside_tolerance") or []
        if spans:
            lines += ["", "### Outside the tolerance", "", "| from [s] | to [s] | largest "
                      "deviation [mm] |", "|---|---|---|"]
            lines += [f"| {a['t_start_s']:.2f} | {a['t_end_s']:.2f} | "
                      f"{a['max_deviation_m'] * 1000:.2f} |" for a in spans]
        if s.get("warnings"):
            lines += ["", "### Warnings", ""] + [f"* {w}" for w in s["warnings"]]
        cc = s.get("crosscheck", {}).get("desired_path")
        if cc:
            lines += ["", "## The paper's closed-form method on the same path", ""]
            if "feasible_by_paper_method" in cc:
                lines.append(f"feasible by the paper's method: {cc['feasible_by_paper_method']} "
                             f"({'; '.join(cc['failed_conditions']) or 'no condition failed'}).")
            else:     # the method itself failed (e.g. its integration at a path's corner)
                lines.append(f"the method failed: {cc.get('message', cc.get('status'))}.")
    elif s.get("command") == "simulate":
        lines += _simulate_lines(s)
    elif s.get("command") == "inverse":
        lines += _inverse_lines(s)
    if s.get("command") in ("simulate", "inverse", "solve") and s.get("fish"):
        lines += ["", "## Fish (Table I)", "", "| parameter | value |", "|---|---|"]
        lines += [_row(k, f"{v:g}") for k, v in s["fish"].items()]
    lines += ["", "## Figures", ""]
    for png in sorted(result_dir.glob("*.png")):
        lines.append(f"![{png.stem}]({png.name})")
    return lines


def _limit(v) -> str:
    return "none" if v is None else f"{v:g}"


def _simulate_lines(s: dict) -> list[str]:
    """`fishocp simulate`: the run, its tail law, the steady circle, the tank."""
    law, it = s["tail_law"], s.get("integrator", {})
    x0 = s.get("initial_state") or [0.0] * 6
    lines = ["## Direct dynamics (13)-(16)", "", f"**{s['status']}**: {s['message']}", "",
             "| quantity | value |", "|---|---|",
             _row("horizon", f"{s['horizon_s']:g}", "s"),
             _row("tail law", law_text(law) if law.get("type") == "sinusoid" else
                  ", ".join(f"{k} {v}" for k, v in law.items())),
             _row("initial state X, Y", f"{x0[0]:g}, {x0[1]:g}", "m"),
             _row("initial heading psi", f"{x0[2] * 57.29577951308232:g}", "deg"),
             _row("initial v_cx, v_cy", f"{x0[3]:g}, {x0[4]:g}", "m/s"),
             _row("initial omega_z", f"{x0[5]:g}", "rad/s"),
             _row("largest |theta|", f"{s.get('max_abs_theta_deg', float('nan')):.2f}", "deg"),
             _row("output rate", f"{s['output_rate_hz']:g}", "Hz"),
             _row("integrator", f"{it.get('method', '-')}, rtol {it.get('rtol', '-')}, atol "
                  f"{it.get('atol', '-')}, {it.get('nsteps', '-')} steps")]
    c = s.get("steady_circle")
    if c:
        lines += ["", "### Steady circle", "", "| quantity | value |", "|---|---|",
                  _row("radius", f"{c['radius_m']:.4f}", "m"),
                  _row("centre", f"{c['center_m'][0]:.4f}, {c['center_m'][1]:.4f}", "m"),
                  _row("progression speed along the circle",
                       f"{c['progression_speed_m_s']:.4f}", "m/s"),
                  _row("mean speed of the centre of mass", f"{c['mean_speed_m_s']:.4f}", "m/s"),
                  _row("mean yaw rate", f"{c['mean_yaw_rate_rad_s']:.4f}", "rad/s"),
                  _row("direction", c["direction"]),
                  _row("fitted over", f"{c['window_s'][0]:g} ... {c['window_s'][1]:g}", "s")]
    elif s.get("steady_circle_note"):
        lines += ["", f"Steady circle: {s['steady_circle_note']}."]
    if s.get("warnings"):
        lines += ["", "### Warnings", ""] + [f"* {w}" for w in s["warnings"]]
    return lines


def _inverse_lines(s: dict) -> list[str]:
    """`fishocp inverse`: the verdict of the paper's method and its diagnostics."""
    d = s.get("diagnostics") or {}
    verdict = ("feasible" if s.get("feasible_by_paper_method") else "not feasible") + \
        " by the paper's method"
    failed = "; ".join(s.get("failed_conditions") or []) or "none"
    lines = ["## The closed-form inverse (23)-(29)", "", f"**{verdict}** ({s['status']}: "
             f"{s['message']}); failed conditions: {failed}.", "",
             "| quantity | value |", "|---|---|",
             _row("sign rule for sgn(theta_ddot)", s.get("sign_rule", "-")),
             _row("tail frequency", _limit(s.get("tail_frequency_hz")), "Hz"),
             _row("initial psi", f"{s.get('initial_psi_deg', 0):g}", "deg"),
             _row("initial omega_z", f"{s.get('initial_omega_z_rad_s', 0):g}", "rad/s")]
    st, co, rv = d.get("stall"), d.get("consistency"), d.get("reversals")
    if st:
        lines += [_row("largest |theta|", f"{st['max_abs_theta_deg']:.2f}", "deg"),
                  _row("stall bounds", f"{st['bounds_deg'][0]:g} ... {st['bounds_deg'][1]:g}",
                       "deg"),
                  _row("time outside the stall bounds", f"{st['time_outside_s']:g}", "s")]
    if co:
        lines += [_row("consistency RMS (d2theta/dt2 - theta_ddot)",
                       f"{co['rms_rad_s2']:.3g}", "rad/s^2"),
                  _row("relative to RMS theta_ddot",
                       ("- (theta_ddot is zero throughout)" if co["relative_rms"] is None else
                        f"{co['relative_rms']:.3g}") +
                       f" (allowed {co['tolerance_relative_rms']:g})")]
    if rv:
        lines.append(_row("sign reversals of theta_ddot", rv["count"]))
    fit = d.get("theta_fit") or {}
    if fit.get("offset_deg") is not None and not fit.get("is_sinusoid", True):
        lines.append(_row("theta fitted by (6)", f"not a sinusoid: the best fit is off by "
                          f"{fit['rms_residual_deg']:.2g} deg RMS"))
    elif fit.get("offset_deg") is not None:
        lines.append(_row("theta fitted by (6)", f"theta0 = {fit['offset_deg']:.3f} deg, A = "
                          f"{fit['amplitude_deg']:.3f} deg, f = {fit['frequency_hz']:.4f} Hz, "
                          f"phase = {fit['phase_deg']:.2f} deg (RMS {fit['rms_residual_deg']:.2g}"
                          " deg)"))
    ps = d.get("psi_sensitivity")
    if ps and ps.get("e_folding_time_s"):
        lines.append(_row("heading error e-folding time (27)",
                          f"{ps['e_folding_time_s']:.3g}", "s"))
    return lines


def _search_text(search: dict | None) -> str:
    """The search in words: what it did and its budget, without its timings (they vary from
    run to run; run.json holds them), so that a re-run writes the same report.md."""
    if not search:
        return "-"
    exhausted = "; the budget ran out" if search.get("budget_exhausted") else ""
    return (f"{search['starts']} start(s), {search['solves']} solve(s), "
            f"{search['ipopt_iterations']} Ipopt iterations, within a budget of "
            f"{search['time_budget_s']:g} CPU s{exhausted} (timings: run.json)")


#: at most this many spans outside the tolerance are named in a verdict line
MAX_SPANS = 3


#: a progression speed below this [m/s] is shown as 0: the solver's rounding of a stop (a free
#: timing's fish at rest at the curve's start leaves 4e-10 m/s), a micrometre a second
SHOWN_SPEED_FLOOR_M_S = 1e-6


def _speed(v) -> str:
    """A speed [m/s] for a verdict line: three digits, 0 below :data:`SHOWN_SPEED_FLOOR_M_S`."""
    return "0" if v is None or abs(v) < SHOWN_SPEED_FLOOR_M_S else f"{v:.3g}"


#: the verdict line's longest [characters]: the verdict, the deviation and the one cause or
#: suggestion; the rest (the spans, the active limits, the run-up, the search) is the details
#: line (:func:`verdict_line`), in report.md and on stderr
VERDICT_LINE_MAX = 250


def _first_clause(message: str) -> str:
    return message.split("; ")[0].strip()


def _fit(line: str, limit: int = VERDICT_LINE_MAX) -> str:
    """``line`` cut to ``limit`` characters at a word, with an ellipsis, where it is longer."""
    if len(line) <= limit:
        return line
    cut = line[:limit - 1].rsplit(" ", 1)[0].rstrip(" ;,:(")
    return cut + "…"


def short_verdict(name: str, s: dict, where: str = "") -> str:
    """The verdict line of a solve's summary ``s``, at most :data:`VERDICT_LINE_MAX`
    characters: the verdict, the deviation the servo frames re-simulated give against the
    tolerance [mm], and the one cause or suggestion (a certified slower speed, a geometric
    fact, the reason it is undecided); a free timing's duration and mean speed; ``where``
    (" -> FOLDER") is kept whole."""
    status = s["status"]
    first = _first_clause(s.get("message", ""))
    tol = s.get("tolerance_m")
    if "resimulation_error_m" not in s or tol is None:      # refused, or not solved
        body = first
    elif status == "feasible":
        cert = s.get("certificate") or {}
        d = cert.get("max_deviation_resimulated_m", s.get("max_deviation_resimulated_m"))
        body = (f"certified {d * 1e3:.3g} mm from the path (tolerance {tol * 1e3:g} mm), the "
                "servo frames re-simulated")
        if s.get("control_margin"):
            body += ", held inside by the closed loop's margin (control.margin)"
        if s.get("tail_starts_at_rest"):
            body += f"; from rest, run-up {s['runup_s']:g} s"
        timing = s.get("timing")
        if timing:                                     # a free timing: the plan's choice
            body += (f"; the fish takes {timing['duration_s']:.1f} s at "
                     f"{_speed(timing['mean_speed_m_s'])} m/s mean")
    elif status == "infeasible":
        best = ((s.get("search") or {}).get("smallest_max_deviation_resimulated_m")
                or s.get("max_deviation_resimulated_m"))
        body = f"no tail within {tol * 1e3:g} mm"
        if best is not None and best == best:
            body += f"; the closest found is {best * 1e3:.3g} mm off"
        from fishocp.search.defaults import GEOMETRIC_FACT

        sug = s.get("suggestion") or {}
        if first.startswith(GEOMETRIC_FACT):            # a fact of the tank that says why
            body = f"{first}; {body}"
        elif sug.get("keys") and sug.get("certified_max_deviation_m") is not None:
            from fishocp.search.suggestion import shown_keys

            body += (f"; swimmable at {shown_keys(sug['keys'])} (certified "
                     f"{sug['certified_max_deviation_m'] * 1e3:.3g} mm)")
    else:
        body = first
    return _fit(f"{name}: {status}: {body}", VERDICT_LINE_MAX - len(where)) + where


def verdict_line(name: str, s: dict) -> str:
    """The one-line verdict of a solve's summary ``s`` (of the problem ``name``), as `fishocp
    check` prints it and the app shows it: the verdict, the largest deviation and the spans
    outside tolerance, the active limits by their key, the run-up, the timing, a free tail's
    law, and the whole search's iterations and times (Ipopt's, and the wall clock's)."""
    if "resimulation_error_m" not in s:       # not solved at all
        why = s["solver"]["status"]
        return (f"{name}: {s['status']}: {s['message']}" +
                ("" if why == "Not_Run_Geometry" else f" (Ipopt {why})"))
    parts = [f"{name}: {s['status']}: {s['message']}"]
    spans = s.get("outside_tolerance") or []
    if spans and s["status"] != "feasible":
        shown = ", ".join(f"{a['t_start_s']:.2f}-{a['t_end_s']:.2f} s ("
                          f"{a['max_deviation_m'] * 1e3:.3g} mm)" for a in spans[:MAX_SPANS])
        more = f" and {len(spans) - MAX_SPANS} more" if len(spans) > MAX_SPANS else ""
        parts.append(f"outside the tolerance during {shown}{more}")
    if s.get("active_constraints"):
        parts.append("active: " + ", ".join(s["active_constraints"]))
    if s.get("active_in_runup"):
        parts.append("active in the run-up only: " + ", ".join(s["active_in_runup"]))
    if s.get("tail_starts_at_rest"):
        x0 = s["initial_state"]
        parts.append(f"from rest at ({x0[0]:.3f}, {x0[1]:.3f}) m, heading "
                     f"{math.degrees(x0[2]):.0f} deg: run-up {s['runup_s']:g} s")
    end = s.get("end") or {}
    if end.get("mode") == "rest":
        parts.append(f"the tail at rest at the end ({round(end['theta_deg'], 2) + 0.0:g} deg), "
                     f"the fish gliding at {end['speed_m_s']:.2g} m/s")
    timing = s.get("timing")
    if timing:
        parts.append(f"the fish takes {timing['duration_s']:.1f} s along the path at "
                     f"{_speed(timing['mean_speed_m_s'])} m/s mean "
                     f"({_speed(timing['min_speed_m_s'])} ... {_speed(timing['max_speed_m_s'])} "
                     "m/s)")
    law = s["tail"]["law"]
    if law["type"] == "sinusoid" and (law["free"] or law.get("varying")):
        parts.append(f"tail {law_text(law)}")
    search = s.get("search") or {}
    n = search.get("solves", 0)
    tried = (s.get("runup_search") or {}).get("tried") or []
    more = [r for r in (s.get("suggestion") or {}).get("searched", [])]
    before = ""
    if tried or more:
        it = sum(r.get("ipopt_iterations", 0) for r in tried)
        before = (f" (after {len(tried)} run-up{'s' * (len(tried) != 1)} tried on the path's "
                  f"start, {it} iterations)" if tried else "")
        if more:
            before += f" (and {len(more)} slower speed{'s' * (len(more) != 1)} tried)"
    parts.append(f"{search['ipopt_iterations']} Ipopt iterations in {n} solve{'s' * (n != 1)}"
                 f" ({search['ipopt_time_s']:.1f} s){before}; {search['elapsed_s']:.1f} s in "
                 "all, wall-clock" if search else
                 f"Ipopt {s['solver']['status']} ({s['solver']['iterations']} iterations)")
    return "; ".join(parts)
