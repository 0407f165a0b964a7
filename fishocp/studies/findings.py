"""What a study found, in words: the counts, the boundary of the feasible region of a sweep,
the key that matters most, the worst case of a robustness study."""
from __future__ import annotations

import numpy as np


def _counts(rows) -> dict:
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    return {"counts": counts, "finished": len(rows)}


def _sweep_findings(keys, values, rows, tolerance) -> dict:
    """A sweep's: counts by verdict and the boundary."""
    return {**_counts(rows), "boundary": _boundary(keys, rows)}


def _robust_findings(keys, values, rows, tolerance) -> dict:
    """A robustness study's: the worst case, the fraction within tolerance, the parameter
    that matters most."""
    out = _counts(rows)
    ok = [r for r in rows if r["status"] == "done"]
    if ok:
        worst = max(ok, key=lambda r: r["max_deviation_m"])
        out["worst_case"] = {"values": worst["values"],
                             "max_deviation_m": worst["max_deviation_m"]}
        k = sum(bool(r["within_tolerance"]) for r in ok)
        out["fraction_within_tolerance"] = k / len(ok)
        out["fraction_within_tolerance_ci95"] = clopper_pearson(k, len(ok))
        out["matters_most"] = _matters_most(keys, ok)
    return out


def clopper_pearson(k: int, n: int, level: float = 0.95) -> list[float]:
    """The exact (Clopper-Pearson) ``level`` confidence interval of a fraction, ``k`` cases
    of ``n``: the cases are a sample of the fish (and cameras) the study draws from."""
    from scipy.stats import beta

    a = 1.0 - level
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return [lo, hi]


def _closed_loop_findings(keys, values, rows, tolerance) -> dict:
    """A closed-loop study's: the robustness study's, with the open loop beside it and the
    re-plans' deadline misses and times."""
    out = _robust_findings(keys, values, rows, tolerance)
    ok = [r for r in rows if r["status"] == "done"]
    if ok:
        out["open_loop_fraction_within_tolerance"] = sum(
            r["open_loop_within_tolerance"] for r in ok) / len(ok)
        out["open_loop_worst_max_deviation_m"] = max(r["open_loop_max_deviation_m"]
                                                     for r in ok)
        out["deadline_misses"] = int(sum(r["deadline_misses"] for r in ok))
        out["constraints_kept"] = int(sum(bool(r.get("constraints_kept", True)) for r in ok))
        out["tail_within_limits"] = int(sum(bool(r.get("tail_within_limits", True))
                                            for r in ok))
        # this machine's (run.json): a clone's resumed cases have none
        times = [r["replan_time_p95_s"] for r in ok if r.get("replan_time_p95_s") is not None]
        out["replan_time_p95_s"] = max(times) if times else None
    return out


def _boundary(keys, rows) -> list | dict | None:
    """Where the verdict changes.  One key: the pairs of neighbouring values between which it
    changes (feasible <-> infeasible).  Two keys: the feasible region's outline in both, a
    table for each key: at each value of the other key, this key's feasible runs (of grid
    values) and the neighbouring values between which the verdict changes."""
    decided = [r for r in rows if r["status"] in ("feasible", "infeasible")]
    if len(keys) == 1:
        return _changes(decided, keys[0])
    if len(keys) == 2:
        out = {"keys": list(keys)}
        for k, other in (keys, keys[::-1]):
            table = []
            for v in sorted({r["values"][other] for r in decided}, key=_order):
                line = [r for r in decided if r["values"][other] == v]
                table.append({other: v, "feasible": _runs(line, k),
                              "changes": _changes(line, k)})
            out[k] = table
        return out
    return None


def _order(v):
    return (0, v, "") if isinstance(v, (int, float)) else (1, 0, str(v))


def _line(rows, key) -> list:
    return sorted(((r["values"][key], r["status"] == "feasible") for r in rows),
                  key=lambda p: _order(p[0]))


def _changes(rows, key) -> list[dict]:
    """Neighbouring values of ``key`` (the others fixed) between which the verdict changes."""
    line = _line(rows, key)
    return [{"between": [a[0], b[0]], "feasible_at": a[0] if a[1] else b[0]}
            for a, b in zip(line, line[1:]) if a[1] != b[1]]


def _runs(rows, key) -> list[list]:
    """The runs of neighbouring feasible values of ``key``: [[first, last], ...]."""
    out = []
    prev = False
    for v, ok in _line(rows, key):
        if ok and prev:
            out[-1][1] = v
        elif ok:
            out.append([v, v])
        prev = ok
    return out


#: a sampled parameter's values are grouped in this many quantile bins for its main effect
EFFECT_BINS = 4


def _matters_most(keys, rows) -> dict | None:
    """The varied parameter that moves the largest deviation most: its *main effect*, the
    spread (max - min) of the mean largest deviation over its values — each grid value, or
    :data:`EFFECT_BINS` quantile bins of a sampled one — the other parameters averaged over."""
    dev = np.array([r["max_deviation_m"] for r in rows], float)
    effects = {}
    for k in keys:
        x = np.array([r["values"][k] for r in rows], float)
        uniq = np.unique(x)
        if len(uniq) < 2:
            continue
        if len(uniq) <= 2 * EFFECT_BINS:
            groups = [dev[x == u] for u in uniq]
        else:
            edges = np.quantile(x, np.linspace(0, 1, EFFECT_BINS + 1))
            idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, EFFECT_BINS - 1)
            groups = [dev[idx == b] for b in range(EFFECT_BINS)]
        means = [g.mean() for g in groups if len(g)]
        effects[k] = float(max(means) - min(means))
    if not effects:
        return None
    key = max(effects, key=effects.get)
    return {"key": key, "main_effect_m": effects[key], "main_effects_m": effects}


def _head(kind: str, s: dict) -> str:
    counts = ", ".join(f"{n} {k}" for k, n in sorted(s["counts"].items()))
    return f"{kind} {s['status']}: {s['finished']}/{s['cases']} cases ({counts or 'none'})"


def _sweep_message(s: dict) -> str:
    head = _head("sweep", s)
    b = s.get("boundary")
    if isinstance(b, list) and b and "between" in b[0]:
        head += "; the verdict changes between " + ", ".join(
            f"{x['between'][0]:g} and {x['between'][1]:g}" for x in b)
    elif isinstance(b, dict):                     # two keys: the outline in both
        head += "; the feasible region's outline (sweep.json: boundary): " + "; ".join(
            f"{sum(len(e['changes']) for e in b[k])} changes of verdict along {k}"
            for k in b["keys"])
    return head


def _worst_text(s: dict) -> str:
    w = s["worst_case"]
    shown = ", ".join(f"{k}={v:g}" for k, v in w["values"].items())
    ci = s.get("fraction_within_tolerance_ci95")
    return (f"; worst max deviation {w['max_deviation_m'] * 1e3:.3g} mm at {shown}; "
            f"{s['fraction_within_tolerance']:.0%} within tolerance "
            f"{s['tolerance_m'] * 1e3:.3g} mm" +
            (f" (95 % confidence {ci[0]:.0%} ... {ci[1]:.0%} of such cases)" if ci else ""))


def _matters_text(s: dict) -> str:
    m = s.get("matters_most")
    return (f"; {m['key']} matters most (moves it by {m['main_effect_m'] * 1e3:.3g} mm)"
            if m else "")


def _robust_message(s: dict) -> str:
    head = _head("robust", s)
    if "worst_case" in s:
        head += _worst_text(s) + _matters_text(s)
    return head


def _closed_loop_message(s: dict) -> str:
    head = _head("closed_loop_study", s)
    if "worst_case" in s:
        head += (_worst_text(s) + f" closed loop; open loop "
                 f"{s['open_loop_fraction_within_tolerance']:.0%} (worst "
                 f"{s['open_loop_worst_max_deviation_m'] * 1e3:.3g} mm); "
                 f"{s['deadline_misses']} deadline misses" +
                 (f"; every constraint kept in {s['constraints_kept']} of the "
                  f"{s['counts'].get('done', 0)} cases, the executed tail within its limits in "
                  f"{s['tail_within_limits']}" if "constraints_kept" in s else "") +
                 _matters_text(s))
    return head
