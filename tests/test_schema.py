"""The schema is the parser's whole truth: for every key of ``fishocp keys`` (SCHEMA), the
values its entry allows are accepted and the values just beyond are refused, by name.

The probes are derived from each entry alone (its kind, range, words, choices), never from
the parser: a range that lived only in parser code, or a schema entry the parser reads
differently, fails here.  A probe "accepted" means no error names the key itself (another
key's check may still object, e.g. an offset of 90 deg that leaves the stall bounds); one
"refused" means the error names exactly that key.
"""
from __future__ import annotations

import copy
import math

import pytest
import yaml

from fishocp.errors import ProblemError
from fishocp.spec.problem import parse_problem
from fishocp.spec.schema import REQUIRED, SCHEMA, Key

CIRCLE = {"type": "circle", "radius": 0.3, "speed": 0.02}
SIN = {"type": "sinusoid", "amplitude_deg": 0, "frequency_hz": 1}
TANK = {"x": [-1, 1], "y": [-1, 1]}

#: key -> (the document it is probed in, the path of the key in it).  The context is the
#: smallest valid document in which the key is read: its section, with the keys its reader
#: needs beside it.
CONTEXTS = {
    "tail.law.knot_spacing_s": ({"tail": {"law": {**SIN, "offset_deg": "varying"}}}, None),
    "tail.law.knot_spacing_s (free)": ({"tail": {"law": {"type": "free"}}},
                                       "tail.law.knot_spacing_s"),
    "tank.obstacles[].center": ({"tank": {**TANK, "obstacles": [{"center": [0.5, 0.5],
                                                                  "radius": 0.05}]}},
                                "tank.obstacles[0].center"),
    "tank.obstacles[].radius": ({"tank": {**TANK, "obstacles": [{"center": [0.5, 0.5],
                                                                  "radius": 0.05}]}},
                                "tank.obstacles[0].radius"),
    "path.fit (csv)": ({"path": {"type": "csv", "file": "path.csv"}}, "path.fit"),
    "path.fit (csv, timing free)": ({"path": {"type": "csv", "file": "curve.csv",
                                              "timing": "free"}}, "path.fit"),
    "path.fit (waypoints)": ({"path": {"type": "waypoints", "points": [
        [0, 0, 0], [1, 0.02, 0], [2, 0.04, 0.01], [4, 0.08, 0.02]]}}, "path.fit"),
    "path.timing": ({"path": {"type": "circle", "radius": 0.05}}, None),
    "path.laps": ({"path": {"type": "circle", "radius": 0.05, "timing": "free"}}, None),
    "path.length_m": ({"path": {"type": "line", "timing": "free"}}, None),
    "path.speed_range": ({"path": {"type": "line", "timing": "free", "length_m": 0.01}}, None),
    "path.size": ({"path": {"type": "lemniscate", "period_s": 60}}, None),
    "path.period_s": ({"path": {"type": "lemniscate", "size": 0.3}}, None),
    "path.start": ({"path": {"type": "line", "speed": 0.02}}, None),
    "path.heading_deg": ({"path": {"type": "line", "speed": 0.02}}, None),
    "path.type": ({"path": {"radius": 0.3, "speed": 0.02}}, None),
}
#: the sections a key's dotted path runs through, and what each needs beside the key
SECTIONS = {"tail.law": {"tail": {"law": dict(SIN)}}, "tank": {"tank": dict(TANK)},
            "path": {"path": dict(CIRCLE)}, "export.calibration": {"export": {"calibration": {}}},
            # a tank with room for a 1 m margin, stall bounds wider than 2 x 45 deg, a rate
            # limit: the margin's own ranges are then the only ones its keys meet
            "control.margin": {"tank": {"x": [-5, 5], "y": [-5, 5]},
                               "tail": {"stall_deg": 80, "max_rate_deg_s": 200, "law": dict(SIN)}}}
#: text keys (structured: their parts are keys of their own) and file names
NOT_PROBED = {"initial_state", "tank.obstacles", "tank.keep_out", "tank.keep_out[].polygon",
              "path.points", "export.calibration",
              "path.file", "tail.law.file", "control.margin"}


def context(key: str):
    """The document to probe ``key`` in, and its path there."""
    if key in CONTEXTS:
        doc, path = CONTEXTS[key]
        return copy.deepcopy(doc), path or key
    for sec in sorted(SECTIONS, key=len, reverse=True):
        if key.startswith(sec + "."):
            return copy.deepcopy(SECTIONS[sec]), key
    return {}, key


def put(doc: dict, path: str, value) -> dict:
    parts = path.replace("[", ".[").split(".")
    node = doc
    for part, nxt in zip(parts[:-1], parts[1:]):
        if part.startswith("["):
            node = node[int(part[1:-1])]
            continue
        node = node.setdefault(part, [] if nxt.startswith("[") else {})
    node[parts[-1]] = value
    return doc


def nudge(b: float, direction: int) -> float:
    """A value just beyond ``b`` (direction -1: below, +1: above)."""
    return b + direction * max(1e-9, 1e-9 * abs(b))


def probes(spec: Key) -> tuple[list, list]:
    """(values the entry allows, values just beyond it), from the entry alone."""
    good, bad = [], ["zz-not-allowed"]
    if spec.kind in ("number", "integer"):
        step = 1 if spec.kind == "integer" else None
        for b, side, is_open in ((spec.lo, -1, spec.lo_open), (spec.hi, 1, spec.hi_open)):
            if b is None:
                continue
            if step:
                good.append(int(b))
                bad.append(int(b) + side)
            else:
                good.append(nudge(b, -side) if is_open else b)
                bad.append(b if is_open else nudge(b, side))
        if spec.kind == "integer":
            bad.append(1.5)
        if spec.lo is None and spec.hi is None and not spec.nonzero:
            good.append(0.5)
        if spec.nonzero:
            good.append(0.5)
            bad.append(0)
        good += list(spec.words)
        if spec.pair is not None:
            lo, hi = spec.pair
            good.append([lo / 2, hi / 2])
            bad += [[lo, hi / 2], [hi / 2, lo / 2], [lo / 2]]
    elif spec.kind == "bool":
        good += [True, False]
        bad += ["yes", 1]
    elif spec.kind == "choice":
        good += list(spec.choices)
    elif spec.kind == "choices":
        good += list(spec.choices) + [list(spec.choices)]
        bad.append([spec.choices[0], "zz"])
    elif spec.kind == "point":
        good.append([0.5, 0.5])
        bad += [[0.5], [0.5, "a"]]
    elif spec.kind == "interval":
        lo = spec.lo if spec.lo is not None else -1.0
        hi = spec.hi if spec.hi is not None else 1.0
        good.append([lo, hi])
        bad += [[hi, lo], [lo, lo], [lo]]
        if spec.lo is not None:
            bad.append([nudge(spec.lo, -1), hi])
        if spec.hi is not None:
            bad.append([lo, nudge(spec.hi, 1)])
    elif spec.kind == "string":
        good.append("a-name")
        bad = [["a"], 3]
    return good, bad


def outcome(tmp_path, doc: dict):
    """The ProblemError's key, or None when the document loads."""
    base = {"horizon_s": 4}
    base.update(doc)
    (tmp_path / "path.csv").write_text("t,X,Y\n" + "".join(
        f"{i},{0.01 * i},0\n" for i in range(8)))
    (tmp_path / "curve.csv").write_text("X,Y\n" + "".join(f"{0.01 * i},{0.001 * (i % 2)}\n" for i in range(6)))
    try:
        parse_problem(yaml.safe_dump(base), tmp_path / "p.yaml")
    except ProblemError as exc:
        return exc.key, exc.message
    return None, None


PROBED = sorted(k for k, v in SCHEMA.items() if k not in NOT_PROBED and v.kind != "text")


def test_every_key_but_the_structured_ones_is_typed():
    """Only keys made of other keys (or a file's name) have no typed entry of their own."""
    untyped = {k for k, v in SCHEMA.items() if v.kind == "text"}
    assert untyped <= NOT_PROBED, untyped - NOT_PROBED
    assert len(PROBED) >= 80


@pytest.mark.parametrize("key", PROBED)
def test_the_parser_allows_what_the_schema_allows_and_refuses_what_it_does_not(tmp_path, key):
    spec = SCHEMA[key]
    good, bad = probes(spec)
    for value in good:
        doc, path = context(key)
        got, msg = outcome(tmp_path, put(doc, path, value))
        assert got != path, f"{key} = {value!r}: the schema allows it, the parser says {msg}"
    for value in bad:
        doc, path = context(key)
        got, msg = outcome(tmp_path, put(doc, path, value))
        assert got == path, f"{key} = {value!r}: the schema refuses it, the parser: {got}: {msg}"


@pytest.mark.parametrize("key", sorted(k for k, v in SCHEMA.items() if v.default == REQUIRED
                                       and k not in NOT_PROBED and k != "horizon_s"))
def test_a_required_key_missing_is_named(tmp_path, key):
    doc, path = context(key)
    parts = path.replace("[", ".[").split(".")
    node = doc
    for part in parts[:-1]:
        node = node[int(part[1:-1])] if part.startswith("[") else node.setdefault(part, {})
    node.pop(parts[-1], None)
    got, msg = outcome(tmp_path, doc)
    assert got == path and "missing" in msg, (got, msg)


def test_the_defaults_the_schema_states_are_the_loaders():
    """A document that gives no optional key loads to the schema's defaults."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = parse_problem(yaml.safe_dump({"horizon_s": 4, "path": CIRCLE, "tail": {"law": SIN},
                                          "export": {}}), Path(d) / "p.yaml")
    assert p.tolerance_m == SCHEMA["tolerance_m"].default
    assert p.forward_only is SCHEMA["forward_only"].default
    assert p.rate_hz == SCHEMA["output.rate_hz"].default
    assert math.degrees(p.tail.stall_max) == pytest.approx(SCHEMA["tail.stall_deg"].default)
    for k, v in p.method.items():
        assert v == SCHEMA[f"method.{k}"].default, k
    assert p.export["rate_hz"] == SCHEMA["export.rate_hz"].default
    assert p.export["format"] == list(SCHEMA["export.format"].default)
    for f in ("C_D", "m_b", "K_D"):
        assert getattr(p.fish, f) == SCHEMA[f"fish.{f}"].default
