"""`fishocp check --closed-loop`: the closed-loop verdict of a certified plan, from a study of
true fish and camera seeds.  Its counts are checked against the individual closed loops of the
same fish and cameras (fishocp.control.closed_loop, one at a time, outside the study), its
confidence interval against the exact binomial interval computed here, and its flags are
refused by name before any work."""

import pytest
from scipy.stats import binomtest

from conftest import write_problem
from fishocp.control.camera import Camera
from fishocp.control.closed_loop import closed_loop

#: a 6 s line swum already swimming, a sinusoid of free amplitude (certified open loop at
#: 4.8 mm, `fishocp check` of it)
LINE = """
horizon_s: 6
initial_state: free
{limits}
path: {{type: line, start: [0.5, 0.5], heading_deg: 0, speed: 0.02}}
tail:
  max_rate_deg_s: 200
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}}
"""


def lines(out):
    return [ln for ln in out.splitlines() if ln.strip()]


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    """LINE solved into a folder of its own (its search in a cache of its own)."""
    from fishocp.cli.main import main

    d = tmp_path_factory.mktemp("plan")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FISHOCP_CACHE", str(d / "cache"))
        f = write_problem(d, LINE.format(limits=""))
        assert main(["solve", str(f), "--out", str(d / "r"), "--no-plots",
                     "--no-suggest"]) == 0
    return d / "r"


@pytest.mark.parametrize("sample, status", [
    ((), "feasible"),                           # the default: C_D within ±20 % of 2.44
    (("fish.C_D=9:12",), "infeasible"),         # four to five times the drag: left behind
])
def test_the_verdict_counts_what_the_individual_closed_loops_give(plan, sample, status):
    """Three true fish of the hypercube of seed 5, cameras of seeds 5, 6, 7: each case is the
    closed loop of the same fish and camera run on its own, the verdict's "k of 3 within" is
    the count of those within the 10 mm tolerance, its status follows from it, its interval
    is the exact binomial one, its worst case theirs."""
    from fishocp.studies.cases import Sample, latin_hypercube
    from fishocp.studies.verdict import closed_loop_verdict

    v = closed_loop_verdict(plan, sample=sample, samples=3, seed=5, workers=1)
    fish = latin_hypercube([Sample.parse(sample[0] if sample else "fish.C_D=1.952:2.928")],
                           3, 5)
    devs = [closed_loop(plan, fish={k.split(".")[1]: x for k, x in case.items()},
                        camera=Camera(seed=5 + i)).max_deviation_m
            for i, case in enumerate(fish)]
    assert [r["max_deviation_m"] for r in v.study.rows] == pytest.approx(devs, abs=1e-12)
    within = sum(d <= 0.01 for d in devs)
    assert v.within == within and v.cases == 3 and v.status == status
    assert (within == 3) == (status == "feasible")
    ci = binomtest(within, 3).proportion_ci(0.95, method="exact")
    assert v.fraction_ci95 == pytest.approx([ci.low, ci.high], abs=1e-9)
    assert v.worst["max_deviation_m"] == pytest.approx(max(devs), abs=1e-12)
    assert f"{within} of 3 within the 10 mm tolerance" in v.message
    assert v.message.startswith(f"{status} closed loop for the camera (30 Hz, 0.1 s latency, "
                                "1 mm noise)")
    d = v.to_dict()
    assert d["cases"] == 3 and v.study.folder is None        # nothing kept
    if not sample:
        assert d["sample"]["fish.C_D"] == pytest.approx([2.44 * 0.8, 2.44 * 1.2])


def test_check_says_the_closed_loop_verdict_on_a_second_line(tmp_path, run_cli):
    """The check's own line, then the closed-loop verdict's, its exit code that verdict's;
    the plan's folder for the study is a temporary one, nothing is left behind."""
    f = write_problem(tmp_path, LINE.format(limits=""))
    code, out, err = run_cli("check", f, "--closed-loop", "--samples", "2", "--seed", "5",
                             "--workers", "1")
    assert "Traceback" not in err, err
    first, second = lines(out)
    assert first.startswith("p: feasible: ")
    assert second.startswith("p: feasible closed loop for the camera (30 Hz")
    assert "2 of 2 within the 10 mm tolerance" in second and "camera seeds 5 ... 6" in second
    assert code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.yaml"]


def test_a_plan_not_certified_gets_no_closed_loop_verdict(tmp_path, run_cli):
    """Infeasible open loop (a speed limit the line's length cannot keep): the check's own
    line and exit code only."""
    f = write_problem(tmp_path, LINE.format(limits="limits: {max_speed_m_s: 0.015}"))
    code, out, err = run_cli("check", f, "--closed-loop", "--samples", "2", "--workers", "1")
    assert code == 1 and "Traceback" not in err
    assert len(lines(out)) == 1 and "closed loop" not in out


@pytest.mark.parametrize("flags, key", [
    (["--sample", "fish.C_D=2:3"], "--sample"),                  # without --closed-loop
    (["--closed-loop", "--samples", "0"], "--samples"),
    (["--closed-loop", "--sample", "fish.nosuch=1:2"], "fish.nosuch"),
    (["--closed-loop", "--sample", "fish.C_D=3:2"], "--sample"),
    (["--closed-loop", "--sample", "fish.C_D=-1:2"], "C_D"),
    (["--closed-loop", "--camera-hz", "0"], "--camera-hz"),
    (["--closed-loop", "--replan-hz", "40"], "--replan-hz"),
    (["--closed-loop", "--seed", "-1"], "--seed"),
])
def test_bad_closed_loop_flags_are_refused_before_any_work(tmp_path, run_cli, flags, key):
    f = write_problem(tmp_path, LINE.format(limits=""))
    code, out, err = run_cli("check", f, *flags)
    assert code == 2 and out == "" and "Traceback" not in err
    assert err.count("\n") == 1 and key in err, err
