"""`fishocp report RESULT_DIR`: one self-contained Markdown page summarising a result folder
(verdict, limits, deviations, export) with its figures."""
from __future__ import annotations

import json
from pathlib import Path

from .errors import ProblemError
from .folders import read_summary


def _row(name, value, unit=""):
    return f"| {name} | {value}{(' ' + unit) if unit else ''} |"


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
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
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
                  _row("Ipopt", f"{s['solver']['status']}, {s['solver']['iterations']} iterations, "
                       f"{s['solver']['time_s']:.2f} s"),
                  _row("stall bounds", f"{lim['stall_deg'][0]:g} ... {lim['stall_deg'][1]:g}", "deg"),
                  _row("servo speed limit", lim["max_rate_deg_s"], "deg/s" if lim["max_rate_deg_s"] else ""),
                  _row("tail range", f"{s['tail']['range_deg'][0]:.2f} ... {s['tail']['range_deg'][1]:.2f}", "deg"),
                  _row("largest tail rate", f"{s['tail']['max_rate_deg_s']:.1f}", "deg/s"),
                  _row("active limits", ", ".join(s["active_constraints"]) or "none")]
        lines.append(_row("tail law", law_text(law)))
        if s.get("export"):
            e = s["export"]
            lines.append(_row("servo export", f"{e['frames']} frames at {e['rate_hz']:g} Hz, "
                              f"re-simulated within {e['export_resimulation_error_m'] * 1000:.3f} mm"))
        cc = s.get("crosscheck", {}).get("desired_path")
        if cc:
            lines += ["", "## The paper's closed-form method on the same path", ""]
            if "feasible_by_paper_method" in cc:
                lines.append(f"feasible by the paper's method: {cc['feasible_by_paper_method']} "
                             f"({'; '.join(cc['failed_conditions']) or 'no condition failed'}).")
            else:     # the method itself failed (e.g. its integration at a path's corner)
                lines.append(f"the method failed: {cc.get('message', cc.get('status'))}.")
    else:
        lines += ["## Summary", "", "```json", json.dumps({k: v for k, v in s.items()
                                                          if k not in ("fish", "coefficients")},
                                                         indent=1)[:4000], "```"]
    lines += ["", "## Figures", ""]
    for png in sorted(result_dir.glob("*.png")):
        lines.append(f"![{png.stem}]({png.name})")
    return lines


def _search_text(search: dict | None) -> str:
    if not search:
        return "-"
    return (f"{search['starts']} start(s), {search['solves']} solve(s), "
            f"{search['ipopt_iterations']} Ipopt iterations, {search['ipopt_time_s']:.1f} s; "
            f"{search['elapsed_s']:.1f} s of the {search['time_budget_s']:g} s budget")


def law_text(law: dict) -> str:
    """One line for a tail-law summary (:func:`_law_summary`), in degrees and Hz."""
    if law["type"] != "sinusoid":
        return "free-form tail (C2 piecewise cubic)"
    parts = []
    for key, sym in (("offset", "theta0"), ("amplitude", "A")):
        if key in law.get("varying", ()):
            lo, hi = law[f"{key}_range_deg"]
            parts.append(f"{sym} {lo:.2f} ... {hi:.2f} deg (varying)")
        else:
            parts.append(f"{sym} = {law[key + '_deg']:.2f} deg")
    parts.append(f"f = {law['frequency_hz']:.3f} Hz")
    parts.append(f"phase = {law['phase_deg']:.1f} deg")
    return "sinusoid: " + ", ".join(parts)
