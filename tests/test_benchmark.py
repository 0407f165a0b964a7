"""The benchmark runs (on a tiny problem; its timings are not tested: they belong to
results/benchmarks.md, as ratios measured side by side)."""
import pytest
import importlib.util

from conftest import ROOT


def _bench():
    spec = importlib.util.spec_from_file_location("bench", ROOT / "benchmarks" / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_benchmark_runs_and_both_formulations_solve_the_same_problem(tmp_path):
    bench = _bench()
    out = tmp_path / "bench.md"
    assert bench.main(["--horizons", "2", "4", "--sim-seconds", "2", "--no-cli",
                       "--out", str(out)]) == 0
    text = out.read_text()
    for what in ("| 2 | tool |", "| 2 | baseline |", "| 4 | tool |", "scipy solve_ivp DOP853",
                 "per doubling", "Machine:"):
        assert what in text, what
    _, ocp, grid = bench.circle_ocp(ROOT / "problems" / "circle.yaml", 2.0)
    tool, base = bench.tool_nlp(ocp, grid), bench.baseline_nlp(ocp, grid)
    assert tool["success"] and base["success"]
    assert tool["variables"] == base["variables"]          # the same grid and unknowns
    # the same NLP (model, grid, cost, limits), solved from different guesses: optimal
    # deviation costs within 2 % (measured 0.6 %; on a 2 s horizon the phase has nearby
    # local optima)
    assert abs(tool["cost"] - base["cost"]) <= 0.02 * base["cost"]
    sim = bench.simulation(2.0)
    assert sim["same_accuracy"] and sim["tool_error_m"] < 1e-8
