"""Work on the other cores (fishocp.runtime.forked): a function run in a forked child gives its value
and the CPU it spent; a failure is an exception of the parent's, never a hang; a child not
wanted is killed; and the search's starts run two at a time give the verdict and tail of the
starts run one after another."""
import os
import time

import numpy as np
import pytest

from fishocp.runtime.forked import ChildFailed, ForkExecutor, Forked, cores


def _spin(seconds):
    t0 = time.process_time()
    while time.process_time() - t0 < seconds:
        pass
    return os.getpid()


def test_a_forked_function_returns_its_value_and_its_cpu():
    f = Forked(_spin, 0.2)
    pid, cpu = f.result()
    assert pid == f.pid != os.getpid()
    assert 0.15 <= cpu <= 2.0             # the child's own CPU seconds (not the parent's)


def test_a_failure_in_the_child_is_raised_in_the_parent():
    f = Forked(lambda: 1 / 0)
    with pytest.raises(ChildFailed, match="ZeroDivisionError"):
        f.result()


def test_a_child_not_wanted_is_killed():
    f = Forked(_spin, 60.0)
    t0 = time.monotonic()
    f.cancel()
    assert time.monotonic() - t0 < 5.0
    with pytest.raises(ProcessLookupError):
        os.kill(f.pid, 0)                 # reaped: no such process
    with pytest.raises(ChildFailed):
        f.result()


def test_the_executor_has_the_cores_but_one():
    assert cores() >= 1 and ForkExecutor(3).workers == 3 and ForkExecutor(0).workers == 1


def test_the_starts_two_at_a_time_give_the_search_of_one_at_a_time(tmp_path):
    """A search of three starts (a tight circle: none is certified), one at a time and two at
    a time (the second of each pair in a forked child): the same starts, candidates,
    deviations and tail, to the last bit (the results are taken in the plan's order)."""
    import fishocp
    from conftest import write_problem

    f = write_problem(tmp_path, """
        horizon_s: 3
        initial_state: free
        path: {type: circle, radius: 0.01, speed: 0.03}
        tail: {max_rate_deg_s: 200, law: {type: sinusoid, offset_deg: free,
               amplitude_deg: free, frequency_hz: 1, phase_deg: free}}
        method: {starts: 3}
    """)
    one = fishocp.solve(f, crosscheck=False, suggest=False, closest=False, workers=1)
    two = fishocp.solve(f, crosscheck=False, suggest=False, closest=False, workers=2)
    a, b = one.summary["search"], two.summary["search"]
    assert one.status == two.status and a["starts"] == b["starts"] == 3
    assert [(r["start"], r["objective"], r["iterations"]) for r in a["candidates"]] == \
        [(r["start"], r["objective"], r["iterations"]) for r in b["candidates"]]
    assert one.max_deviation_m == two.max_deviation_m
    t = np.linspace(0, 3, 31)
    assert np.array_equal(one.tail.theta(t), two.tail.theta(t))
