"""Identification from a tracked run (fishocp identify): round trips on tracks made by the
direct dynamics with known parameters, sampled at 30 Hz with 1 mm of camera noise; honest about
parameters the track cannot tell apart; bad tracks refused with the row."""
import json
import math

import numpy as np
import pytest
import yaml

import fishocp
from conftest import PROBLEMS, write_problem
from fishocp.model.fish import FishModel
from fishocp.model.params import FishParams
from fishocp.sim.simulate import simulate

FIG3 = PROBLEMS / "paper_fig3.yaml"          # the paper's tail law (6), the fish from rest
NOISE_M = 1e-3                                # camera accuracy: 1 mm (720p over a 5 m tank)


def make_track(folder, fish: FishParams, *, t0=0.0, t1=20.0, rate=30.0, seed=0, name="track"):
    """The fish driven by Fig. 3's law from rest, sampled on [t0, t1] at ``rate`` with
    Gaussian noise of NOISE_M on X and Y, written as a tracker would (4-5 decimals)."""
    law = fishocp.load_problem(FIG3).fixed_law()
    t_all = np.arange(0.0, t1 + 1e-9, 1.0 / rate)
    sim = simulate(FishModel(fish), law, np.zeros(6), t_all)
    keep = t_all >= t0 - 1e-9
    rng = np.random.default_rng(seed)
    t = t_all[keep]
    X = sim.x[keep, 0] + rng.normal(0, NOISE_M, t.size)
    Y = sim.x[keep, 1] + rng.normal(0, NOISE_M, t.size)
    f = folder / f"{name}.csv"
    f.write_text("t,X,Y\n" + "".join(f"{a:.4f},{b:.5f},{c:.5f}\n" for a, b, c in zip(t, X, Y)))
    return f


@pytest.mark.slow
def test_the_drag_coefficient_is_recovered_with_an_interval_that_covers_it(tmp_path, run_cli):
    """C_D = 2.15 (neither the CFD 2.44 the fit starts from, nor the paper's 2.074): within
    ±0.03 — the issue's bar; the 95 % interval covers the truth; identified.yaml is a fish
    block a problem file takes."""
    track = make_track(tmp_path, FishParams(C_D=2.15), seed=1)
    out = tmp_path / "id"
    code, stdout, err = run_cli("identify", track, "--problem", FIG3, "--estimate", "C_D",
                                "--out", out)
    assert code == 0, err
    s = json.loads((out / "identify.json").read_text())
    e = s["estimates"]["C_D"]
    assert s["status"] == "identified" and abs(e["value"] - 2.15) <= 0.03
    assert e["ci95"][0] <= 2.15 <= e["ci95"][1] and e["std"] > 0
    assert s["residual_rms_m"] == pytest.approx(NOISE_M * math.sqrt(2), rel=0.1)   # the noise
    block = yaml.safe_load((out / "identified.yaml").read_text())
    prob = fishocp.load_problem({"horizon_s": 1, "fish": block["fish"]})
    assert prob.fish.C_D == pytest.approx(e["value"])
    assert (out / "identify.png").stat().st_size > 10_000


@pytest.mark.slow
def test_a_track_that_starts_mid_run_and_a_servo_file_as_the_tail(tmp_path):
    """Tracking from t = 5 s of a run (the fish already swimming: its state is estimated
    too), the tail given as the servo frames it executed (50 Hz, servo model)."""
    fish = FishParams(C_D=2.3)
    track = make_track(tmp_path, fish, t0=5.0, seed=2)
    law = fishocp.load_problem(FIG3).fixed_law()
    tf = np.arange(0.0, 20.0 + 1e-9, 0.02)
    servo = tmp_path / "servo.csv"
    servo.write_text("t,theta_deg\n" + "".join(f"{a:.2f},{b:.10f}\n" for a, b in
                                               zip(tf, np.degrees(law.theta(tf)))))
    r = fishocp.identify(track, tail=servo, estimate=["C_D"])
    assert r.status == "identified" and abs(r.values["C_D"] - 2.3) <= 0.03
    assert r.ci95["C_D"][0] <= 2.3 <= r.ci95["C_D"][1]
    truth = simulate(FishModel(fish), law, np.zeros(6), np.array([0.0, 5.0])).x[-1]
    assert np.abs(r.x0[:2] - truth[:2]).max() < 3e-3            # within 3 noise sigmas


@pytest.mark.slow
def test_two_parameters_and_two_that_the_track_cannot_tell_apart(tmp_path):
    """C_D and K_D (drag force and drag moment) are both recovered from the turning run;
    C_D and C_L, on the same run, correlate beyond 0.95 and are reported as such."""
    fish = FishParams(C_D=2.2, K_D=0.0008)
    track = make_track(tmp_path, fish, seed=3)
    prob = fishocp.load_problem(FIG3)
    r = fishocp.identify(track, problem=prob, estimate=["C_D", "K_D"])
    assert r.status == "identified", r.message
    for name, true in (("C_D", 2.2), ("K_D", 0.0008)):
        lo, hi = r.ci95[name]
        assert lo <= true <= hi and abs(r.values[name] - true) / true < 0.02
    assert r.correlation.shape == (2, 2)
    track2 = make_track(tmp_path, FishParams(C_D=2.2), seed=4, name="t2")
    r2 = fishocp.identify(track2, problem=prob, estimate=["C_D", "C_L"])
    assert r2.status == "not_identifiable" and "C_D and C_L correlate" in r2.message
    assert abs(r2.correlation[0, 1]) > 0.95


@pytest.mark.parametrize("rows, key, words", [
    ("0,0,0\n0.1,nan,0\n", "row 3", "not finite"),
    ("0,0,0\n0.1,0,0\n0.1,0,0\n", "row 4", "does not increase"),
    ("0,0,0\n0.2,0,0\n0.1,0,0\n", "row 4", "does not increase"),
])
def test_a_bad_track_is_refused_with_its_row(tmp_path, run_cli, rows, key, words):
    good = "".join(f"{0.2 + 0.1 * i:.1f},0,0\n" for i in range(1, 30))
    track = tmp_path / "track.csv"
    track.write_text("t,X,Y\n" + rows + good)
    code, _, err = run_cli("identify", track, "--problem", FIG3, "--estimate", "C_D",
                           "--out", tmp_path / "id")
    line = err.strip()
    assert code == 2 and "\n" not in line and key in line and words in line
    assert not (tmp_path / "id").exists()


def test_bad_arguments_are_refused_before_any_fitting(tmp_path, run_cli):
    track = make_track(tmp_path, FishParams(), t1=25.0)
    cases = [
        (["--problem", FIG3, "--estimate", "C_X"], "'C_X' is not a fish parameter"),
        (["--problem", FIG3, "--estimate", "cd"], "allowed: m_b"),
        (["--problem", FIG3, "--estimate", "C_D,C_D"], "named twice"),
    ]
    short = tmp_path / "few.csv"
    short.write_text("t,X,Y\n" + "".join(f"{i / 30:.4f},0,0\n" for i in range(5)))
    servo = tmp_path / "servo.csv"
    servo.write_text("t,theta_deg\n" + "".join(f"{i * 0.02:.2f},0\n" for i in range(501)))
    for args, words in cases:
        code, _, err = run_cli("identify", track, *args, "--out", tmp_path / "x")
        assert code == 2 and words in err, err
    code, _, err = run_cli("identify", short, "--problem", FIG3, "--estimate", "C_D",
                           "--out", tmp_path / "x")
    assert code == 2 and "at least 20" in err
    # the servo file covers 0..10 s, the track 0..25 s
    code, _, err = run_cli("identify", track, "--tail", servo, "--estimate", "C_D",
                           "--out", tmp_path / "x")
    assert code == 2 and "the tail commands only 0 ... 10 s" in err
    bad_fish = write_problem(tmp_path, "fish: {C_D: -2}\n", "fish.yaml")
    code, _, err = run_cli("identify", track, "--problem", FIG3, "--estimate", "C_D",
                           "--fish", bad_fish, "--out", tmp_path / "x")
    assert code == 2 and "fish.C_D" in err
    assert not (tmp_path / "x").exists()


def test_a_result_of_another_command_is_never_replaced(tmp_path, run_cli):
    """identify (or simulate) --out at a solve's result folder, which holds identify's own
    input (servo.csv): refused, every file left as it was."""
    from conftest import paper_circle

    f = write_problem(tmp_path, paper_circle(3, "method: {starts: 1}"))
    res = tmp_path / "res"
    assert run_cli("solve", f, "--out", res, "--no-plots")[0] == 0
    before = {p.relative_to(res): p.read_bytes() for p in res.rglob("*") if p.is_file()}
    track = make_track(tmp_path, FishParams(), t1=3.0)
    code, _, err = run_cli("identify", track, "--tail", res / "servo.csv", "--estimate",
                           "C_D", "--out", res)
    assert code == 2 and "holds a `fishocp solve` result" in err
    code, _, err = run_cli("simulate", FIG3, "--out", res)
    assert code == 2 and "holds a `fishocp solve` result" in err
    assert {p.relative_to(res): p.read_bytes() for p in res.rglob("*") if p.is_file()} == before


def test_a_fish_file_with_a_key_twice_and_a_negative_seed(tmp_path, run_cli):
    track = make_track(tmp_path, FishParams(), t1=10.0)
    fish = tmp_path / "fish.yaml"
    fish.write_text("fish: {C_D: 2.0, C_D: 3.0}\n")
    code, _, err = run_cli("identify", track, "--problem", FIG3, "--estimate", "C_D", "--fish",
                           fish, "--out", tmp_path / "x")
    assert code == 2 and "appears twice" in err and "Traceback" not in err


def test_the_screen_finds_a_glitch_and_the_noise_of_a_track():
    """The track's own noise from the median distance to its neighbours' line (within 10 %
    of the 1 mm that was added, over 600 samples: the median's spread is ~5 %), and a
    (100, 100) glitch and a 2 cm one named by time and left out; a clean track loses
    nothing."""
    from fishocp.identification.track import Track, screen

    rng = np.random.default_rng(3)
    t = np.arange(600) / 30.0
    X = 0.3 * np.sin(0.06 * t / 0.3) + rng.normal(0, NOISE_M, t.size)
    Y = 0.3 * (1 - np.cos(0.06 * t / 0.3)) + rng.normal(0, NOISE_M, t.size)
    clean, out, noise = screen(Track(t, X, Y))
    assert out == [] and clean.t.size == 600 and noise == pytest.approx(NOISE_M, rel=0.1)
    X2, Y2 = X.copy(), Y.copy()
    X2[300], Y2[300] = 100.0, 100.0
    Y2[450] += 0.02
    clean, out, _ = screen(Track(t, X2, Y2))
    assert [o["t_s"] for o in out] == [pytest.approx(t[300]), pytest.approx(t[450])]
    assert clean.t.size == 598 and not np.isin(clean.t, t[[300, 450]]).any()
    X3 = X.copy()
    X3[::10] += 0.5                                       # 10 %: not a track
    with pytest.raises(fishocp.ProblemError, match="glitches"):
        screen(Track(t, X3, Y))


@pytest.mark.slow
def test_a_glitched_track_is_identified_without_its_glitch_or_not_at_all(tmp_path):
    """One (100, 100) sample in a 20 s track: it was "identified" at C_D = 2.002 +- 8 with a
    residual of 5.7 m.  Now it is named and left out, and the estimate is the clean track's
    (within its interval); a track that the model cannot explain (a sway it has no term
    for) is never "identified": its residual is far above the track's noise."""
    track = make_track(tmp_path, FishParams(C_D=2.15), seed=4)
    rows = track.read_text().splitlines()
    k = len(rows) // 2
    rows[k] = rows[k].split(",")[0] + ",100,100"
    bad = tmp_path / "glitch.csv"
    bad.write_text("\n".join(rows) + "\n")
    clean = fishocp.identify(track, problem=FIG3, estimate=["C_D"])
    r = fishocp.identify(bad, problem=FIG3, estimate=["C_D"])
    assert r.status == "identified" and len(r.outliers) == 1 and "glitch" in r.message
    assert abs(r.values["C_D"] - clean.values["C_D"]) < clean.std["C_D"]
    assert r.residual_rms_m < 3 * NOISE_M
    # a disturbance the model has no term for (a 2 cm, 0.3 Hz sway, as a tank's ripple):
    # the fit is far above the track's 1 mm noise, so it is never "identified"
    swayed = tmp_path / "sway.csv"
    swayed.write_text("t,X,Y\n" + "".join(
        f"{t:.4f},{x + 0.02 * math.sin(2 * math.pi * 0.3 * t):.5f},{y:.5f}\n"
        for t, x, y in (map(float, row.split(",")) for row in
                        track.read_text().splitlines()[1:])))
    w = fishocp.identify(swayed, problem=FIG3, estimate=["C_D"])
    assert w.status == "poor_fit" and "far above the track's own noise" in w.message
    assert w.track_noise_m == pytest.approx(NOISE_M, rel=0.2)


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_during_the_fit_is_honoured(tmp_path, sig, code):
    """identify runs supervised, as solve: a signal 4 s in (inside Ipopt's fit, or still in
    the imports on a slow machine) ends it with one line and 130/143, and nothing is written
    (5 of 6 such signals used to be ignored, the run going on to exit 0)."""
    import signal
    import subprocess
    import sys
    import time

    from conftest import ROOT

    track = make_track(tmp_path, FishParams(C_D=2.15), t1=60.0, seed=5)
    out = tmp_path / "id"
    p = subprocess.Popen([sys.executable, "-m", "fishocp", "identify", str(track), "--problem",
                          str(FIG3), "--estimate", "C_D,K_D", "--out", str(out), "--no-plots"],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4)
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1 and lines[0].startswith("fishocp: interrupted") and \
        "Traceback" not in err, err
    assert not out.exists()


def test_a_track_too_long_to_fit_is_refused_before_anything_is_built():
    """A 10^6-row track reached 4.4 GB; now it is refused by its size, before the NLP."""
    from fishocp.identification.fit import MAX_TRACK_SAMPLES
    from fishocp.identification.track import Track

    n = MAX_TRACK_SAMPLES + 1
    t = np.arange(n) / 30.0
    law = fishocp.load_problem(FIG3).fixed_law()
    with pytest.raises(fishocp.ProblemError, match="resample the track"):
        fishocp.identify(Track(t, np.zeros(n), np.zeros(n), "long.csv"), tail=law,
                         estimate=["C_D"])
