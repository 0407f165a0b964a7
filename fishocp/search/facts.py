"""What the tank and the limits make impossible before any solve: the geometric facts of a
problem (a desired path through an obstacle's or a wall's margin, a path that runs away from a
fish held to its speed limit), each named by its key with what would fix it."""
from __future__ import annotations

import numpy as np

from fishocp.search.defaults import GEOMETRIC_FACT
from fishocp.sim.simulate import output_grid
from fishocp.spec.constraints import violations as constraint_violations
from fishocp.spec.problem import Problem


def geometric_facts(problem: Problem) -> str:
    """What the tank makes impossible before any solve (empty: nothing): a desired path
    that passes more than the tolerance inside an obstacle's margin or beyond a wall's — the
    fish's centre of mass must keep out, so it leaves the path there by at least as much —
    named by its key, with what would fix it; and a path that runs away from a fish held to
    ``limits.max_speed_m_s`` (:func:`_speed_fact`).  A fact of geometry, not of a search."""
    speed = _speed_fact(problem)
    if problem.tank is None:
        return speed
    if problem.free_timing:
        s = np.linspace(0.0, problem.geometry.length, 2001)
        X, Y = problem.geometry.point(s)
        t = s
        where = "at s = {:.3f} m along it"
    else:
        t = output_grid(problem.horizon_s, 100.0)
        ps = problem.path(t)
        X, Y, where = ps.X, ps.Y, "at t = {:.2f} s of the path"
    facts = []
    for v in constraint_violations(problem.tank, t, X, Y):
        if v["by_m"] <= problem.tolerance_m:
            continue                         # the fish may keep out within the tolerance
        inside = "obstacles" in v["wall"] or "keep_out" in v["wall"]
        kind = "margin" if inside else "allowed region (the wall less the tank's margin)"
        what = "the obstacle" if "obstacles" in v["wall"] else "the keep-out zone"
        fix = (f"move the path, {what}, or shrink tank.margin_m" if inside else
               "move the path, or the tank's walls")
        facts.append(f"{GEOMETRIC_FACT}passes {v['by_m'] * 1e3:.3g} mm inside {v['wall']}'s "
                     f"{kind} ({where.format(v['at_s'])}), more than the tolerance "
                     f"{problem.tolerance_m * 1e3:g} mm: {fix}")
    return "; ".join(facts + ([speed] if speed else []))


#: the path's samples the speed fact compares, per second [Hz]
SPEED_FACT_RATE_HZ = 10.0


def _speed_fact(problem: Problem) -> str:
    """A fixed-timing path that no fish held to ``limits.max_speed_m_s`` can follow within
    the tolerance: two of its points, dt apart, farther apart than the fish can swim in dt
    plus twice the tolerance (the fish within the tolerance of both).  Empty: none found."""
    v = problem.max_speed
    if v is None or problem.free_timing or problem.path is None:
        return ""
    t = output_grid(problem.horizon_s, SPEED_FACT_RATE_HZ)
    ps = problem.path(t)
    X, Y = np.asarray(ps.X, float), np.asarray(ps.Y, float)
    worst, at = 0.0, None
    for k in range(1, len(t)):
        gap = np.hypot(X[k:] - X[:-k], Y[k:] - Y[:-k]) - v * (t[k:] - t[:-k]) \
            - 2 * problem.tolerance_m
        i = int(np.argmax(gap))
        if gap[i] > worst:
            worst, at = float(gap[i]), (i, i + k)
    if at is None:
        return ""
    i, j = at
    need = (np.hypot(X[j] - X[i], Y[j] - Y[i]) - 2 * problem.tolerance_m) / (t[j] - t[i])
    at = (float(t[i]), float(t[j]))
    return (f"{GEOMETRIC_FACT}runs from t = {at[0]:.1f} s to {at[1]:.1f} s farther than a fish "
            f"held to limits.max_speed_m_s ({v:g} m/s) can swim, by {worst * 1e3:.3g} mm more "
            f"than twice the tolerance: raise the limit to at least {need:.3g} m/s, or slow "
            "the path")
