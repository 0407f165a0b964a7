"""Verdict lines that say why: each trap a new user met produces a line naming its cause and
its problem key (issue: what the user reads)."""
import pytest

from conftest import PROBLEMS, details, paper_circle, write_problem

FREE_SINUSOID = ("tail:\n  max_rate_deg_s: 200\n  law: {type: sinusoid, offset_deg: free, "
                 "amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}\n")


def check(run_cli, tmp_path, text):
    """`fishocp check`: (exit code, the verdict's whole line, stderr).  The line on stdout is
    the short one, at most 250 characters, the start of the details line (its status)."""
    code, out, err = run_cli("check", write_problem(tmp_path, text))
    out = out.strip()
    assert "\n" not in out and len(out) <= 250, out
    if code == 2 or not any(ln.startswith("fishocp: details: ") for ln in err.splitlines()):
        return code, out, err
    whole = details(err)
    assert whole.split(": ")[:2] == out.split(": ")[:2]      # the name and the verdict
    return code, whole, err


@pytest.mark.slow
def test_a_line_too_fast_says_the_speed_the_fish_can_reach(tmp_path, run_cli):
    """0.05 m/s: infeasible; the spans outside the tolerance, the stall bounds active, and
    what to change: the fastest speed certified (the fullest 1 Hz stroke, 30 s from rest,
    progresses at 0.040 m/s: the suggestion lands there).  With --no-suggest the line says
    the top speed instead."""
    code, out, err = check(run_cli, tmp_path, "horizon_s: 10\ninitial_state: free\npath: "
                           "{type: line, speed: 0.05}\n" + FREE_SINUSOID + "method: {starts: 1}\n")
    assert code == 1 and "\n" not in out
    assert "solution" not in out and "written" not in out     # check writes nothing
    assert "outside the tolerance during 0.00-" in out
    assert "active: tail.stall_deg (max), tail.stall_deg (min)" in out
    v = float(out.split("swimmable at path.speed ")[1].split(" m/s")[0])
    assert 0.036 <= v <= 0.045 and "; not at path.speed " in out
    top = [w for w in err.splitlines() if "top mean speed" in w]    # none that contradicts it
    assert all(float(w.split("top mean speed, ")[1].split(" m/s")[0]) >= v for w in top)
    code, out, err = run_cli("check", write_problem(tmp_path, "horizon_s: 10\ninitial_state: "
                             "free\npath: {type: line, speed: 0.05}\n" + FREE_SINUSOID +
                             "method: {starts: 1}\n"), "--no-suggest")
    assert code == 1 and "swimmable at" not in out
    assert "path.speed 0.05 m/s is above the fish's top mean speed, 0.040 m/s" in err


def test_a_fish_at_rest_far_from_the_path_start_is_named(tmp_path, run_cli):
    """The default initial_state (rest at the origin) and a circle starting 0.159 m away,
    with no run-up (runup_s: 0): the fish cannot be on the path at t = 0, and the line says
    why."""
    code, out, err = check(run_cli, tmp_path, "horizon_s: 6\nrunup_s: 0\npath: {type: circle, "
                           "radius: 0.3413, speed: 0.0206, center: [0, 0.5]}\n" + FREE_SINUSOID +
                           "method: {starts: 1}\n")
    assert code == 1
    assert ("the fish starts 0.159 m from the path's start (initial_state rest: at "
            "(0.000, 0.000) m; the path starts at (0.000, 0.159) m) with no run-up "
            "(runup_s: 0)") in err


def test_forward_only_is_named_when_it_shapes_the_answer(tmp_path, run_cli):
    """The fish's own path from rest (simulate's path.csv) has a brief backward twitch
    (v_cx down to -0.3 mm/s); under the default forward_only the answer says the limit is
    active."""
    sim = write_problem(tmp_path, "name: sim\nhorizon_s: 8\ntail: {law: {type: sinusoid, "
                        "offset_deg: -9.5, amplitude_deg: 15.5, frequency_hz: 1.0}}\n", "sim.yaml")
    code, _, _ = run_cli("simulate", sim, "--out", tmp_path / "sim", "--no-plots")
    assert code == 0
    code, out, err = check(run_cli, tmp_path, "horizon_s: 8\nrunup_s: 0\npath: {type: csv, "
                           "file: sim/path.csv}\n" + FREE_SINUSOID + "method: {starts: 1}\n")
    assert code in (0, 1) and "forward_only (v_cx >= 0)" in out.split("active: ")[1]


def test_an_acceptable_level_stop_and_a_moving_fish_are_warned(tmp_path, run_cli):
    """solve warns of both; check, which writes no servo file, only of the first."""
    text = paper_circle(4, "method: {starts: 1}\nsolver: {tol: 1.0e-14, acceptable_tol: "
                        "1.0e-3, acceptable_iter: 2}")
    code, out, err = check(run_cli, tmp_path, text)
    assert code == 0 and "acceptable level" in err and "servo file" not in err
    code, out, err = run_cli("solve", write_problem(tmp_path, text), "--out", tmp_path / "r",
                             "--no-plots")
    out = out.strip().splitlines()[0]
    assert code == 0 and out.startswith("p: feasible") and len(out) <= 250
    assert details(err).startswith("p: feasible")
    assert "stopped at its acceptable level, not its tolerance (solver.acceptable_tol)" in err
    assert "the servo file assumes the fish already swimming at its first frame " \
           "(initial_state free" in err
    assert "Ipopt iterations in 1 solve" in details(err) and "s in all" in details(err)


def test_the_inverse_line_gives_the_fitted_stroke(tmp_path, run_cli):
    code, out, _ = run_cli("inverse", PROBLEMS / "paper_inverse.yaml", "--out",
                           tmp_path / "inv", "--no-plots")
    assert code == 0
    assert "theta fits (6) with theta0 = -9.50 deg, A = 15.50 deg, f = 1.000 Hz" in out


def test_progress_lines_while_ipopt_runs_and_none_with_quiet(tmp_path, run_cli, monkeypatch):
    """Not a terminal: a plain line every PROGRESS_EVERY_S (here every iteration) naming the
    grid, the objective and Ipopt's iteration; --quiet: the verdict and warnings only."""
    import fishocp.search.feasibility as feas

    monkeypatch.setattr(feas, "PROGRESS_EVERY_S", 0.0)
    f = write_problem(tmp_path, paper_circle(3, "method: {starts: 1}"))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "a", "--no-plots")
    assert code == 0
    lines = [ln for ln in err.splitlines() if "Ipopt iteration" in ln
             and not ln.startswith("fishocp: details: ")]
    assert len(lines) >= 5 and "intervals, mean-square: Ipopt iteration 1, " in lines[0]
    # an objective only once the iterate keeps the model's equations (PROGRESS_FEASIBLE)
    for ln in lines:
        if "not yet met" in ln:
            assert float(ln.split("(violation ")[1].split(")")[0]) > feas.PROGRESS_FEASIBLE
        else:
            assert ", objective " in ln, ln
    assert ", objective " in lines[-1]             # Ipopt ends on a feasible iterate
    code, out, err = run_cli("solve", f, "--out", tmp_path / "b", "--no-plots", "--quiet")
    assert code == 0
    assert all(ln.startswith("fishocp: warning:") for ln in err.strip().splitlines())
    # check too shows its progress on stderr (its verdict alone on stdout), none with --quiet
    code, out, err = run_cli("check", f, "--no-cache")       # its own search, not the kept one
    assert code == 0 and len(out.strip().splitlines()) == 1 and "Ipopt iteration" in err
    code, out, err = run_cli("check", f, "--quiet")
    assert code == 0 and all(ln.startswith("fishocp: warning:") for ln in err.strip().splitlines())


def test_casadi_nan_lines_are_counted_not_printed(capfd):
    """CasADi prints a line per NaN evaluation on fd 2; inside counted_eval_warnings they are
    counted, other lines pass, and Python's stderr still reaches the terminal."""
    import sys

    import casadi as ca

    from fishocp.transcribe.nlp import counted_eval_warnings

    x = ca.SX.sym("x")
    s = ca.nlpsol("s", "ipopt", {"x": x, "f": ca.sqrt(x) - x},
                  {"ipopt": {"print_level": 0, "sb": "yes"}, "print_time": False})
    counts = {"failed": 0}
    with counted_eval_warnings(counts):
        s(x0=-1.0)                                   # sqrt of a negative number: NaN
        print("progress line", file=sys.stderr)
    err = capfd.readouterr().err
    assert counts["failed"] >= 1 and "NaN detected" not in err and "progress line" in err


def test_report_md_is_tables_not_json_for_every_command(tmp_path, run_cli):
    """simulate, inverse and solve: report.md has tables and no JSON dump; a limit the
    problem does not set reads "none"."""
    sim = write_problem(tmp_path, "name: s\nhorizon_s: 3\ntail: {law: {type: sinusoid, "
                        "offset_deg: -9.5, amplitude_deg: 15.5, frequency_hz: 1.0}}\n", "s.yaml")
    sol = write_problem(tmp_path, paper_circle(3, "method: {starts: 1}").replace(
        "  max_rate_deg_s: 200\n", ""), "c.yaml")
    runs = [("simulate", sim, "Steady circle|Direct dynamics"),
            ("inverse", PROBLEMS / "paper_inverse.yaml", "closed-form inverse"),
            ("solve", sol, "servo speed limit | none")]
    for command, f, words in runs:
        out = tmp_path / command
        code, _, err = run_cli(command, f, "--out", out, "--no-plots")
        assert code == 0, err
        text = (out / "report.md").read_text()
        assert "```" not in text and "{" not in text and "| quantity | value |" in text
        assert any(w in text for w in words.split("|")) if command != "solve" else words in text


def test_active_lists_every_limit_the_frames_come_within_the_threshold_of(tmp_path, run_cli):
    """"active:" is decided against one threshold (solution.ACTIVE_FRACTION of the limit's
    scale, from the bound the NLP keeps): every tail limit whose certified frames come that
    close is listed, whatever the plan's nodes did; a lead-in is not a limit."""
    import json

    from fishocp.transcribe.ocpproblem import LIMIT_BACKOFF
    from fishocp.search.summary import ACTIVE_FRACTION

    # a faster circle than the paper's with a 25 deg stall: the stroke rides the lower bound
    f = write_problem(tmp_path, paper_circle(4.0, "name: act\nmethod: {starts: 1}").replace(
        "speed: 0.0206", "speed: 0.028").replace("stall_deg: 30", "stall_deg: 25"))
    code, out, err = run_cli("solve", f, "--out", tmp_path / "r", "--no-plots")
    assert code == 0, err
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    listed = s["active_constraints"]
    assert not any("lead-in" in a or "initial_state" in a for a in listed)
    assert isinstance(s["lead_in_at_envelope"], bool)
    scale = {"tail.stall_deg (max)": (25.0, LIMIT_BACKOFF["stall"] * 25.0),
             "tail.stall_deg (min)": (25.0, LIMIT_BACKOFF["stall"] * 25.0),
             "tail.max_rate_deg_s": (200.0, LIMIT_BACKOFF["rate"] * 200.0)}
    margins = s["certificate"]["limit_margins"]
    near = [k for k, m in margins.items() if m - scale[k][1] <= ACTIVE_FRACTION * scale[k][0]]
    assert near, margins                    # this stroke rides a limit: the check can fail
    for k in near:
        assert k in listed, (k, margins[k], listed)
    assert "tail.stall_deg (max)" not in listed and margins["tail.stall_deg (max)"] > 1.0
    assert "active: " + ", ".join(listed) in details(err)


def test_the_shipped_s_curves_timing_says_0_not_a_solvers_rounding():
    """results/s_curve's summary.json holds min_speed_m_s 4.1e-10 m/s (the fish at rest at
    the curve's start, to the solver's rounding): the verdict line says 0 ... and keeps three
    digits of the others (the mean and the largest as summary.json gives them)."""
    import json

    from conftest import ROOT
    from fishocp.results.report import verdict_line

    s = json.loads((ROOT / "results" / "s_curve" / "summary.json").read_text())
    # the run's timings live in the git-ignored run.json: any numbers do for this line
    s["search"].update(ipopt_time_s=1.0, elapsed_s=2.0)
    assert 0 < s["timing"]["min_speed_m_s"] < 1e-6
    line = verdict_line("s_curve", s)
    t = s["timing"]
    assert (f"at {t['mean_speed_m_s']:.3g} m/s mean (0 ... {t['max_speed_m_s']:.3g} m/s)"
            in line)
    assert "e-10" not in line


def test_limits_that_bind_only_in_the_run_up_are_said_apart(tmp_path, run_cli):
    """The paper's circle from rest 0.1 m behind its start (problems/circle.yaml, 8 s): the
    run-up from rest drives the tail to its limits, the path itself does not (about ±15°,
    100 °/s).  The verdict's "active" list is the path's; the run-up's are said apart.
    Checked on the servo file itself (scipy's not-a-knot spline through its frames, on a
    1 ms grid): every limit named active on the path comes within 0.1 % of its scale (the
    ACTIVE_FRACTION, plus the NLP's back-off of the stall, 2e-5 of its half range, and of
    the rate, 0.1 %) after the run-up, and none named for the run-up only does."""
    import json

    import numpy as np
    from scipy.interpolate import CubicSpline

    from conftest import read_servo

    text = (PROBLEMS / "circle.yaml").read_text().replace("horizon_s: 20", "horizon_s: 8")
    out = tmp_path / "r"
    code, stdout, err = run_cli("solve", write_problem(tmp_path, text), "--out", out,
                                "--no-plots")
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "feasible" and s["runup_s"] > 0
    assert s["active_in_runup"], s["active_in_runup"]
    assert "active in the run-up only: " + ", ".join(s["active_in_runup"]) in details(err)
    t, th = read_servo(out)
    sp = CubicSpline(t, np.radians(th), bc_type="not-a-knot")
    tt = np.arange(s["runup_s"], t[-1], 1e-3)
    theta, rate = np.degrees(sp(tt)), np.degrees(np.abs(sp(tt, 1)))
    near = {"tail.stall_deg (max)": 30 - theta.max() <= 1.2e-3 * 30,
            "tail.stall_deg (min)": theta.min() + 30 <= 1.2e-3 * 30,
            "tail.max_rate_deg_s": 200 - rate.max() <= 2.1e-3 * 200}
    for name, close in near.items():
        if name in s["active_constraints"]:
            assert close, (name, theta.min(), theta.max(), rate.max())
        if name in s["active_in_runup"]:
            assert not close, (name, theta.min(), theta.max(), rate.max())


def test_every_shipped_verdict_line_is_short_and_says_the_certified_deviation():
    """Each shipped solve's verdict line is at most 250 characters, names the problem and the
    verdict, and gives the re-simulated servo frames' deviation in mm (summary.json's
    certificate, to its three digits) against the tolerance; an infeasible one its certified
    slower speed where it has one.  A name of 200 characters is cut, not the folder."""
    import json
    import re

    from fishocp.results.report import VERDICT_LINE_MAX, short_verdict

    seen = 0
    for f in sorted((PROBLEMS.parent / "results").glob("*/summary.json")):
        s = json.loads(f.read_text())
        if s.get("command") != "solve":
            continue
        seen += 1
        name = f.parent.name
        line = short_verdict(name, s, f" -> results/{name}")
        assert len(line) <= VERDICT_LINE_MAX, line
        assert line.startswith(f"{name}: {s['status']}: ") and line.endswith(f" -> results/{name}")
        cert = s["certificate"]["max_deviation_resimulated_m"] * 1e3
        if s["status"] == "feasible":
            got = float(re.search(r"certified ([0-9.]+) mm from the path", line).group(1))
            assert got == pytest.approx(cert, rel=5e-3)
            assert f"(tolerance {s['tolerance_m'] * 1e3:g} mm)" in line
        elif (s.get("suggestion") or {}).get("keys"):
            assert "swimmable at " in line
        long = short_verdict("x" * 200, s, f" -> results/{name}")
        assert len(long) <= VERDICT_LINE_MAX and long.endswith(f"… -> results/{name}")
    assert seen >= 8
