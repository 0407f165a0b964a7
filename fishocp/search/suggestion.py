"""What to change when a time-stamped path is not swimmable: the fastest speed at which it is.

The value a user is told is a value certified, by the search a `check` of it would make
(``search``, :mod:`fishocp.search.runup`: the two stages of a fish put at rest).  Finding it costs
few such searches: slower versions of the path are first tried *as if the fish were already
swimming on them* (the first stage alone, :func:`fishocp.search.runup.swimming`: the path is what
is slowed, and what a run-up from rest can do is not in question), two at a time, until one is
certified, then bisected to :data:`SUGGEST_RESOLUTION`; only the fastest one certified so is
searched as asked, and, where the run-up from rest costs it its certificate, the next slower
one.  A path that is not swimmable even at :data:`SUGGEST_FRACTIONS`' slowest as if the fish
were already swimming on it is not a path that speed keeps from the fish: no speed is
offered.
"""
from __future__ import annotations

import copy
import math

from fishocp.runtime import budget as B
from fishocp.runtime.forked import ChildFailed, Forked
from fishocp.spec.problem import Problem, problem_from_document

#: slower speeds are tried at these fractions of the path's speed until one is certified,
#: then bisected until the fastest certified and the slowest not are within
#: SUGGEST_RESOLUTION of each other
SUGGEST_FRACTIONS = (0.8, 0.6, 0.4, 0.2)
SUGGEST_RESOLUTION = 0.05
#: the suggested values are rounded to this many significant digits (the value printed is the
#: value certified)
SUGGEST_DIGITS = 3
#: the bracket is narrowed where the deviation, interpolated in the speed, is this fraction of
#: the tolerance (a little inside it: the probes are as if already swimming, and the run-up
#: from rest costs a little)
SUGGEST_AIM = 0.95
#: the slower speeds searched as asked, at most, when the run-up costs the first its
#: certificate
SUGGEST_CONFIRMS = 2


def _round_sig(v: float, digits: int = SUGGEST_DIGITS, down: bool = True) -> float:
    """``v`` to ``digits`` significant digits, rounded down (or up)."""
    if v == 0:
        return 0.0
    f = 10.0 ** (math.floor(math.log10(abs(v))) - digits + 1)
    q = math.floor(v / f + 1e-9) if down else math.ceil(v / f - 1e-9)
    return round(q * f, 12)


def suggestion_key(problem: Problem) -> str:
    """The key a slower version of the path is asked with: ``path.speed`` where the path has
    one (circle, line, figure_eight), else ``path.time_scale``."""
    return "path.speed" if hasattr(problem.path, "speed") else "path.time_scale"


def slower_problem(problem: Problem, fraction: float) -> tuple[Problem, dict]:
    """The problem with its path swum at ``fraction`` of its speed (rounded as
    :data:`SUGGEST_DIGITS` says), and the keys that say so.  A path with time stamps
    (waypoints, csv) is slowed by ``path.time_scale`` and its horizon_s stretched with it, so
    that the whole path is swum."""
    doc = copy.deepcopy(problem.raw)
    path = doc.setdefault("path", {})
    keys = {}
    if suggestion_key(problem) == "path.speed":
        v = _round_sig(problem.path.speed * fraction)
        path["speed"] = v * problem.time_scale        # the document's speed, before its scale
        keys["path.speed"] = v
    else:
        k = _round_sig(problem.time_scale / fraction, down=False)
        path["time_scale"] = k
        keys["path.time_scale"] = k
        if path.get("type") in ("waypoints", "csv"):
            h = _round_sig(problem.horizon_s * k / problem.time_scale, down=True)
            doc["horizon_s"] = h
            keys["horizon_s"] = h
    return problem_from_document(doc, problem.file), keys


def shown_keys(keys: dict) -> str:
    """A suggestion's keys as its lines say them ("path.speed 0.0277 m/s")."""
    unit = {"path.speed": " m/s", "horizon_s": " s"}
    return ", ".join(f"{k} {v:g}{unit.get(k, '')}" for k, v in keys.items())


def suggest(problem: Problem, deadline: float, say, *, swim, search,
            swim_is_search: bool = False, own_dev: float | None = None,
            keep_plan: bool = False) -> dict:
    """The fastest slower version of the path that is certified (module docstring), within
    ``deadline`` (work clock): ``swim(variant)`` its first stage (a study), ``search(variant)``
    the whole search of a variant (a tuple, its study first; ``swim_is_search``: the first
    stage is that search already, a fish that is not put at rest); ``own_dev`` [m] the first
    stage's deviation at the path's own speed, where known.  Returns summary.json's
    ``suggestion``: the key and value, the certified deviation, the fastest value found not
    certified, every value tried and its message; and, with ``keep_plan`` (a solve, which
    writes it), under ``_plan`` the certified variant and what ``search`` returned for it
    (taken out before the summary is written)."""
    key = suggestion_key(problem)
    tried = []

    def probe(fraction):
        variant, keys = slower_problem(problem, fraction)
        study = swim(variant)
        return {"fraction": fraction, "keys": keys, "status": study.status,
                "dev": _executed(study), "stage": "on the path, as if already swimming"}

    def run(fractions):
        """Probes of ``fractions``: the first here, the others in forked children."""
        futures = [Forked(probe, f) for f in fractions[1:]]
        try:
            out = [probe(fractions[0])]
            for f, fut in zip(fractions[1:], futures):
                try:
                    got, cpu_s = fut.result()
                except ChildFailed as exc:
                    got, cpu_s = {"fraction": f, "keys": slower_problem(problem, f)[1],
                                  "status": "undecided", "dev": math.inf,
                                  "stage": f"failed ({exc})"}, 0.0
                B.charge(cpu_s)
                out.append(got)
        finally:
            for fut in futures:
                fut.cancel()
        for r in out:
            say(f"suggestion: {shown_keys(r['keys'])}, on the path as if already swimming: "
                + _said(r["status"], r["dev"]))
            tried.append(_public(r))
        return out

    good = None                              # the fastest certified, the slowest not
    bad = (None if own_dev is None or not math.isfinite(own_dev) else
           {"fraction": 1.0, "dev": own_dev, "keys": {}, "status": "infeasible"})
    hi = 1.0
    fractions = list(SUGGEST_FRACTIONS)
    while fractions and good is None and B.now() < deadline:
        got = run(fractions[:2])
        fractions = fractions[2:]
        for r in got:                        # in order of speed: the fastest first
            if r["status"] == "feasible":
                good = good or r
            elif good is None:
                bad, hi = r, r["fraction"]
    out = {"key": key, "searched": tried, "resolution": SUGGEST_RESOLUTION}
    if good is None:
        slowest = tried[-1] if tried else None
        out.update(value=None, message=(
            "no slower speed is swimmable" +
            (f" even as if the fish were already swimming, down to "
             f"{shown_keys(_keys(slowest))}" if slowest else "") + " (local search): the speed is "
            "not what keeps the fish from the path"))
        return out
    lo = good["fraction"]
    while hi / lo > 1 + SUGGEST_RESOLUTION and B.now() < deadline:
        # two probes at once: where the deviation, linear in the speed between the fastest
        # certified and the slowest not, meets the tolerance, and halfway from there to the
        # slowest not certified (a bisection of the bracket when it cannot be interpolated)
        est = _crossing(good, bad, problem.tolerance_m) if bad is not None else None
        mids = sorted({m for m in (est, math.sqrt(lo * hi) if est is None else
                                   0.5 * (est + hi)) if m is not None and lo < m < hi})
        mids = [m for m in mids if slower_problem(problem, m)[1] not in
                (good["keys"], bad and bad["keys"])]
        if not mids:
            break                            # the rounding leaves nothing in between
        for r in run(mids):
            if r["status"] == "feasible" and r["fraction"] > lo:
                good, lo = r, r["fraction"]
            elif r["status"] != "feasible" and r["fraction"] < hi:
                bad, hi = r, r["fraction"]
    # the fastest certified as if swimming, searched as asked (the run-up from rest too)
    confirmed = (good, None) if swim_is_search else None
    f = good["fraction"]
    for _ in range(0 if swim_is_search else SUGGEST_CONFIRMS):
        if B.now() >= deadline:
            break
        variant, keys = slower_problem(problem, f)
        found = search(variant)
        study = found[0]
        dev = _executed(study)
        r = {"fraction": f, "keys": keys, "status": study.status, "dev": dev,
             "stage": "as asked"}
        say(f"suggestion: {shown_keys(keys)}, as asked: {_said(study.status, dev)}")
        tried.append(_public(r))
        if study.status == "feasible":
            confirmed = (r, (variant, found))
            break
        bad = r
        f = f * (1 - SUGGEST_RESOLUTION)
    if confirmed is None:
        out.update(value=None, message=(
            f"swimmable as if the fish were already swimming at {shown_keys(good['keys'])}, but "
            "not certified from where it is put at that speed (local search)"))
        return out
    if confirmed[1] is None and keep_plan and B.now() < deadline:
        # the first stage was the search: its plan stayed where the probe ran (perhaps a
        # forked child); the same search again, here, keeps it
        variant, _ = slower_problem(problem, confirmed[0]["fraction"])
        found = search(variant)
        if found[0].status == "feasible":
            confirmed = (confirmed[0], (variant, found))
    r = confirmed[0]
    out.update(value=r["keys"][key], keys=r["keys"], certified_max_deviation_m=r["dev"],
               confirmed=True)
    if confirmed[1] is not None and keep_plan:
        # the certified plan itself (the variant problem and its search), for the result's
        # suggested/ folder; taken out of the summary by the pipeline
        out["_plan"] = confirmed[1]
    msg = f"swimmable at {shown_keys(r['keys'])} (certified {r['dev'] * 1e3:.3g} mm)"
    if bad is not None and bad["keys"]:
        b = {k: v for k, v in bad["keys"].items() if k != "horizon_s"}
        msg += "; not at " + shown_keys(b)
        out["not_certified_at"] = bad["keys"]
    else:
        original = problem.path.speed if key == "path.speed" else problem.time_scale
        msg += f"; not at {key} {original:g}"
    out["message"] = msg
    return out


def _crossing(good: dict, bad: dict, tol: float) -> float | None:
    """The fraction of the speed at which the deviation, linear in it between the probes
    ``good`` (certified) and ``bad`` (not), is :data:`SUGGEST_AIM` of the tolerance; None where
    their deviations do not bracket it."""
    (f0, d0), (f1, d1) = (good["fraction"], good["dev"]), (bad["fraction"], bad["dev"])
    aim = SUGGEST_AIM * tol
    if not (math.isfinite(d0) and math.isfinite(d1)) or not d0 < aim < d1:
        return None
    return f0 + (aim - d0) * (f1 - f0) / (d1 - d0)


def _keys(record: dict) -> dict:
    return {k: v for k, v in record.items()
            if k not in ("status", "max_deviation_resimulated_m", "stage")}


def _public(r: dict) -> dict:
    dev = r["dev"]
    return {**r["keys"], "status": r["status"], "stage": r["stage"],
            "max_deviation_resimulated_m": dev if math.isfinite(dev) else None}


def _executed(study) -> float:
    best = study.best_converged()
    return best.executed_deviation if best is not None else math.inf


def _said(status: str, dev: float) -> str:
    return (("certified" if status == "feasible" else status) +
            (f" ({dev * 1e3:.3g} mm)" if math.isfinite(dev) else ""))
