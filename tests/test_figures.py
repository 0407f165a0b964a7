"""Figures for a paper: --figures writes each format; --track overlays measured paths with
their RMS distance; bad values are refused before any work."""
import numpy as np
import pytest

from conftest import details, write_problem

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
    from fishocp.results.plots import SOLUTION_TITLES, solution_figures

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
        if r.status == "infeasible":           # the plan drawn is the evidence's own
            assert s["certificate"]["max_deviation_resimulated_m"] == pytest.approx(
                s["search"]["smallest_max_deviation_resimulated_m"], abs=1e-9)
            assert "the closest path in the mean" not in text
        want.append(s["tolerance_m"] * 1e3)
        assert np.allclose(got, want, atol=0.005), (name, got, want)   # printed to 0.01 mm
        plt.close("all")
    assert "closest" not in SOLUTION_TITLES["feasible"]


def test_a_small_largest_deviation_gets_an_inset_and_a_large_one_none():
    """Shipped circle (4.75 mm on a ~0.5 m plot: under 2 %): an inset centred on the largest
    deviation, magnified so that the deviation spans a readable part of it; tight_circle
    (39 mm on a ~0.2 m plot): none, the deviation is visible as it is."""
    import matplotlib.pyplot as plt

    from conftest import ROOT
    from fishocp.api import load_result
    from fishocp.results.plots import solution_figures
    from fishocp.results.plots import INSET_BELOW_FRACTION

    r = load_result(ROOT / "results" / "circle")
    fig = solution_figures(r)["path"]
    assert len(fig.axes) == 2
    main, inset = fig.axes
    (x0, x1), (y0, y1) = main.get_xlim(), main.get_ylim()
    dev = r.summary["max_deviation_m"]
    assert dev < INSET_BELOW_FRACTION * max(x1 - x0, y1 - y0)
    a0, a1 = inset.get_xlim()
    assert dev / (a1 - a0) > 0.2                   # the deviation spans a fifth of it or more
    # the inset is beside the axes and their legend, not on them
    fig.canvas.draw()
    ib = inset.get_window_extent()
    assert ib.x0 > main.get_window_extent().x1 and ib.x0 > main.get_legend().get_window_extent().x1
    plt.close("all")
    r = load_result(ROOT / "results" / "tight_circle")
    assert len(solution_figures(r)["path"].axes) == 1
    plt.close("all")


def test_robust_png_has_the_tolerance_band_and_a_label_on_every_case():
    import matplotlib.pyplot as plt
    from types import SimpleNamespace

    from fishocp.results.study_figures import robust_figure

    a = np.linspace(0, np.pi, 50)
    plan = SimpleNamespace(X_desired=np.cos(a), Y_desired=np.sin(a))
    rows = [{"status": "done", "max_deviation_m": 0.002 * (k + 1), "values": {"fish.C_D": c},
             "_path": (1.01 * np.cos(a), np.sin(a))} for k, c in enumerate((2.0, 2.2, 2.44))]
    fig = robust_figure(["fish.C_D"], rows, plan, tolerance=0.01)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[0] == "within the tolerance (10 mm)"
    for c, mm in ((2.0, 2), (2.2, 4), (2.44, 6)):
        assert any(f"fish.C_D = {c:g}: {mm:g} mm" in t for t in labels), labels
    # the band: a polygon whose points lie within the tolerance of the path, on both sides
    band = fig.axes[0].patches[0].get_path().vertices
    r = np.hypot(band[:, 0], band[:, 1])
    assert np.allclose(np.sort(np.abs(r - 1))[-5:], 0.01, rtol=0.05) and r.min() < 1 < r.max()
    plt.close("all")


def test_the_fish_outline_is_a_body_and_a_forked_fin_where_the_model_puts_them():
    from fishocp.results.plots import fish_outline
    from fishocp.model.parts import NOSE_AHEAD_M

    (bx, by), (tx, ty) = fish_outline(0.0, 0.0, 0.0, 0.0, l1=0.07, l2=0.05)
    assert np.isclose(bx.max(), NOSE_AHEAD_M) and np.isclose(bx.min(), -0.07)   # nose, joint
    assert np.allclose(by, -by[::-1])                               # symmetric about its axis
    assert (tx[0], ty[0]) == (-0.07, 0.0) and np.isclose(tx[1], -0.12)   # joint -> tip (11)
    assert tx[2] < tx[1] and ty[2] > 0 > ty[4]                       # the fork opens backwards
    (_, _), (tx2, ty2) = fish_outline(0.0, 0.0, np.pi / 2, 0.3, l1=0.07, l2=0.05)
    assert np.isclose(tx2[1], 0.05 * np.sin(0.3)) and np.isclose(ty2[1], -0.07 - 0.05 * np.cos(0.3))


def test_overlaid_tracks_sit_beside_the_data_and_are_told_apart(tmp_path, run_cli):
    """Two tracks of one path (a camera's samples and a simulation's output): different
    styles, drawn beneath the plan, the legend outside the axes."""
    import matplotlib.pyplot as plt

    import fishocp
    from fishocp.identification.track import Track
    from fishocp.results.plots import figures

    f = write_problem(tmp_path, SIM)
    r = fishocp.simulate(f)
    t = np.arange(0, 6, 1 / 30)
    cam = Track(t, np.interp(t, r.t, r.x[:, 0]) + 0.001, np.interp(t, r.t, r.x[:, 1]),
                source=str(tmp_path / "camera.csv"))
    t2 = np.arange(0, 6, 0.01)
    sim = Track(t2, np.interp(t2, r.t, r.x[:, 0]), np.interp(t2, r.t, r.x[:, 1]) - 0.001,
                source=str(tmp_path / "other" / "path.csv"))
    fig = figures(r, [cam, sim])["path"]
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    a = next(v for k, v in lines.items() if k.startswith("camera"))
    b = next(v for k, v in lines.items() if k.startswith("other/path"))
    assert (a.get_linestyle(), a.get_marker()) != (b.get_linestyle(), b.get_marker())
    assert a.get_zorder() < lines["centre of mass"].get_zorder()
    fig.canvas.draw()
    assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1
    plt.close("all")


def test_a_tracked_fish_has_one_deviation_in_caption_report_summary_and_verdict(tmp_path,
                                                                                run_cli):
    """The tracked fish (problems/tracked.yaml): the deviation the verdict line prints, the
    caption's, report.md's and summary.json's are one number for each quantity (the plan's,
    the servo frames' re-simulated), each named where it is another one."""
    import json
    import re

    import matplotlib.pyplot as plt

    from conftest import PROBLEMS
    from fishocp.api import load_result
    from fishocp.results.plots import solution_figures

    out = tmp_path / "tracked"
    code, stdout, err = run_cli("solve", PROBLEMS / "tracked.yaml", "--out", out)
    assert code == 0, err
    s = json.loads((out / "summary.json").read_text())
    plan_mm = s["max_deviation_m"] * 1e3
    frames_mm = s["certificate"]["max_deviation_resimulated_m"] * 1e3
    # the verdict line: the re-simulated frames' in mm; its details: the plan's in m too
    line = stdout.splitlines()[0]
    assert float(re.search(r"certified ([0-9.]+) mm from the path", line).group(1)) == \
        pytest.approx(frames_mm, rel=5e-3)
    whole = details(err)
    assert float(re.search(r"max deviation ([0-9.]+) m", whole).group(1)) * 1e3 == \
        pytest.approx(plan_mm, abs=0.005)
    assert float(re.search(r"stay within ([0-9.]+) mm", whole).group(1)) == \
        pytest.approx(frames_mm, rel=5e-3)
    # the caption: both, named
    fig = solution_figures(load_result(out))["path"]
    text = " ".join(t.get_text() for t in fig.texts)
    got = {m.group(1): float(m.group(2)) for m in re.finditer(
        r"(the plan's largest deviation|the servo frames' re-simulated) ([0-9.]+) mm", text)}
    assert got == pytest.approx({"the plan's largest deviation": plan_mm,
                                 "the servo frames' re-simulated": frames_mm}, abs=0.005)
    plt.close("all")
    # report.md: the same two, each in its named row
    report = (out / "report.md").read_text()
    rows = dict(re.findall(r"^\| ([^|]+) \| ([^|]+) \|$", report, re.M))
    nums = [float(v) for k, v in rows.items() if "deviation" in k
            for v in re.findall(r"([0-9.]+) mm", v)]
    assert any(abs(n - plan_mm) < 0.005 for n in nums), rows
    assert any(abs(n - frames_mm) < 0.005 for n in nums), rows


def test_in_a_tank_the_fish_outlines_are_to_scale():
    """A short path in a tank (the outlines would be shrunk to fit a small path): drawn at
    full size, so that the clearance to the walls is the figure's; the outline's nose lies
    NOSE_AHEAD_M ahead of the centre of mass in the figure's own metres.  Without a tank the
    same path's outlines are shrunk and the caption says by how much."""
    from matplotlib.patches import Polygon as Patch

    from fishocp.model.params import FishParams
    from fishocp.model.parts import NOSE_AHEAD_M, TankSpec
    from fishocp.results.plots import path_figure

    t = np.linspace(0.0, 4.0, 401)
    x = np.zeros((t.size, 6))
    x[:, 0] = 0.5 + 0.02 * t
    x[:, 1] = 0.5
    tank = TankSpec((0.0, 2.0), (0.0, 1.0), 0.12)
    for with_tank in (True, False):
        fig = path_figure(t, x, np.zeros_like(t), params=FishParams(), title="a line",
                          tank=tank if with_tank else None)
        caption = " ".join(txt.get_text() for txt in fig.texts)
        noses = [p.get_xy()[:, 0].max() - xc for p in fig.axes[0].patches
                 if isinstance(p, Patch) for xc in [x[0, 0]] if abs(p.get_xy()[:, 1].mean() - 0.5) < 0.05]
        if with_tank:
            assert "drawn at" not in caption
            assert noses and np.isclose(noses[0], NOSE_AHEAD_M, atol=1e-9)
        else:
            assert "drawn at 0.08 x their size" in caption
        import matplotlib.pyplot as plt
        plt.close(fig)
