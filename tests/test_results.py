"""The committed results agree with a fresh run (the fast Fig. 3 simulation)."""
import json

import numpy as np

from conftest import PROBLEMS, ROOT


def test_committed_fig3_results_match_a_fresh_run(tmp_path, run_cli):
    code, _, _ = run_cli("simulate", PROBLEMS / "paper_fig3.yaml", "--out", tmp_path / "f",
                         "--no-plots")
    assert code == 0
    old = np.loadtxt(ROOT / "results" / "paper_fig3" / "trajectory.csv", delimiter=",",
                     skiprows=1)
    new = np.loadtxt(tmp_path / "f" / "trajectory.csv", delimiter=",", skiprows=1)
    assert old.shape == new.shape
    # positions agree to the integration accuracy claimed in the README (1e-6 m)
    assert np.abs(old[:, 1:3] - new[:, 1:3]).max() < 1e-6
    a = json.loads((ROOT / "results" / "paper_fig3" / "summary.json").read_text())
    b = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert abs(a["steady_circle"]["radius_m"] - b["steady_circle"]["radius_m"]) < 1e-6


def test_two_runs_give_identical_csv(tmp_path, run_cli):
    for d in ("a", "b"):
        assert run_cli("simulate", PROBLEMS / "paper_fig3.yaml", "--out", tmp_path / d,
                       "--no-plots")[0] == 0
    assert (tmp_path / "a" / "trajectory.csv").read_bytes() == \
        (tmp_path / "b" / "trajectory.csv").read_bytes()
