"""Figures for a paper: --figures writes each format; --track overlays measured paths with
their RMS distance; bad values are refused before any work."""
import numpy as np

from conftest import write_problem

SIM = ("name: sim\nhorizon_s: 6\ntail: {law: {type: sinusoid, offset_deg: -9.5, "
       "amplitude_deg: 15.5, frequency_hz: 1.0}}\n")


def test_figures_in_every_format_and_a_track_overlay(tmp_path, run_cli):
    f = write_problem(tmp_path, SIM)
    code, _, err = run_cli("simulate", f, "--out", tmp_path / "a", "--no-plots")
    assert code == 0, err
    d = np.loadtxt(tmp_path / "a" / "trajectory.csv", delimiter=",", skiprows=1, comments="#")
    track = tmp_path / "track.csv"
    rows = d[::10]                                           # 10 Hz of the fish itself
    track.write_text("t,X,Y\n" + "".join(f"{a},{b + 0.002},{c}\n" for a, b, c in rows[:, :3]))
    code, _, err = run_cli("simulate", f, "--out", tmp_path / "b", "--figures", "png,pdf,svg",
                           "--track", track)
    assert code == 0, err
    for name in ("path", "states"):
        for fmt in ("png", "pdf", "svg"):
            assert (tmp_path / "b" / f"{name}.{fmt}").stat().st_size > 5_000
    assert (tmp_path / "b" / "path.pdf").read_bytes()[:4] == b"%PDF"
    # the overlay's legend carries the RMS distance: a track shifted by 2 mm is 2.0 mm away
    assert b"RMS 2 mm" in (tmp_path / "b" / "path.svg").read_bytes()


def test_bad_figure_formats_and_tracks_are_refused_before_any_work(tmp_path, run_cli):
    f = write_problem(tmp_path, SIM)
    for args, words in ((["--figures", "png,jpg"], "--figures: must be one or more of png, "
                         "pdf, svg"),
                        (["--track", tmp_path / "none.csv"], "file not found")):
        code, _, err = run_cli("simulate", f, "--out", tmp_path / "x", *args)
        assert code == 2 and words in err, err
    assert not (tmp_path / "x").exists()


def test_a_track_s_distance_is_in_the_summary_too(tmp_path, run_cli):
    import json

    f = write_problem(tmp_path, SIM)
    code, _, _ = run_cli("simulate", f, "--out", tmp_path / "a", "--no-plots")
    d = np.loadtxt(tmp_path / "a" / "trajectory.csv", delimiter=",", skiprows=1, comments="#")
    track = tmp_path / "track.csv"
    track.write_text("t,X,Y\n" + "".join(f"{a},{b},{c + 0.003}\n" for a, b, c in d[::5, :3]))
    code, _, err = run_cli("simulate", f, "--out", tmp_path / "b", "--no-plots", "--track", track)
    assert code == 0 and "--track with --no-plots" in err
    (entry,) = json.loads((tmp_path / "b" / "summary.json").read_text())["tracks"]
    # a track 3 mm off the fish itself (12-digit CSV values): 3 mm everywhere
    assert abs(entry["rms_m"] - 0.003) < 1e-9 and abs(entry["max_m"] - 0.003) < 1e-9


def test_path_png_says_the_verdicts_numbers_and_its_title_follows_the_verdict():
    """On shipped results (feasible, infeasible with the evidence from another solve), the
    caption's deviations are summary.json's (which the verdict line and report.md print), each
    named, and the title says what the drawn plan is."""
    import re

    import matplotlib.pyplot as plt

    from conftest import ROOT
    from fishocp.api import load_result
    from fishocp.plots import SOLUTION_TITLES, solution_figures

    for name in ("circle", "tight_circle", "corner"):
        r = load_result(ROOT / "results" / name)
        fig = solution_figures(r)["path"]
        assert fig.axes[0].get_title() == SOLUTION_TITLES[r.status]
        text = " ".join(t.get_text() for t in fig.texts)
        s = r.summary
        got = [float(v) for v in re.findall(r"([0-9.]+) mm", text)]
        want = [s["max_deviation_m"] * 1e3]
        if s.get("certificate"):
            want.append(s["certificate"]["max_deviation_resimulated_m"] * 1e3)
        if r.status == "infeasible":
            want.append(s["search"]["best_max_deviation_m"] * 1e3)
            assert "the closest path in the mean" in text and "worst-case" in text
        want.append(s["tolerance_m"] * 1e3)
        assert np.allclose(got, want, atol=0.005), (name, got, want)   # printed to 0.01 mm
        plt.close("all")
    assert "closest" not in SOLUTION_TITLES["feasible"]
