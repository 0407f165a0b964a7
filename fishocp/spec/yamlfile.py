"""Problem files as YAML documents: a safe loader of plain numbers that refuses a key given
twice, and the helpers that validate a section of a document key by key with one-line errors
naming the file and the key (:class:`ProblemError`)."""
from __future__ import annotations

import difflib
import math
import re
import reprlib
from pathlib import Path as FsPath

import yaml

from fishocp.errors import ProblemError
from fishocp.model.parts import (DEFAULT_CONSISTENCY_REL_TOL, DEFAULT_ENVELOPE_KNOT_S,  # noqa: F401
                   DEFAULT_STALL_DEG, FREE,
                   LIMIT_SLACK, MAX_BODY_SPEED_M_S, MAX_YAW_RATE_RAD_S, NOSE_AHEAD_M,
                   TANK_MIN_ROOM_M, TANK_POINTS, TIME_EPS_S, VARYING, LawSpec, TailSpec,
                   TankSpec)
from fishocp.spec.schema import Key, REQUIRED, SCHEMA


class _Loader(yaml.SafeLoader):
    """YAML's safe loader with plain numbers only, and no key twice in a mapping.

    * ``1e-6`` is a number (YAML 1.1 wants ``1.0e-6``; a user writing ``tol: 1e-6`` means it);
    * YAML 1.1's other number forms — sexagesimal ``1:30`` (= 90), ``0x10``, ``0o17``, ``1_0`` —
      are not numbers here but strings, which every numeric key then rejects by name;
    * booleans are ``true``/``false`` only (YAML 1.2): ``yes``, ``on`` are strings, refused;
    * a key that appears twice in one mapping is an error (YAML keeps the last one silently).
    """

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:           # an unhashable key: the base class reports it
                break
            if first is not None:
                raise DuplicateKey(key, first.line + 1, key_node.start_mark.line + 1)
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


class DuplicateKey(Exception):
    def __init__(self, key, first: int, again: int):
        self.key, self.first, self.again = key, first, again


_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float", "tag:yaml.org,2002:bool")
_Loader.yaml_implicit_resolvers = {
    c: [r for r in rs if r[0] not in _NUMBER_TAGS]
    for c, rs in yaml.SafeLoader.yaml_implicit_resolvers.items()}
# booleans are YAML 1.2's true/false only: YAML 1.1's yes/no/on/off are strings here, which
# a boolean key refuses by name like the other 1.1 forms
_Loader.add_implicit_resolver("tag:yaml.org,2002:bool",
                              re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                              list("tTfF"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^[-+]?(?:0|[1-9][0-9]*)$"),
                              list("-+0123456789"))
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?[0-9]+\.[0-9]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?[0-9]+[eE][-+]?[0-9]+
                    |[-+]?\.[0-9]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))
#: the largest magnitude a number in a problem file may have (beyond it float() overflows or
#: the value means nothing physical); integers of hundreds of digits are refused by name
MAX_MAGNITUDE = 1e15
#: the most rows an output table may have (output.rate_hz × horizon_s): 2e6 rows of
#: trajectory.csv are ~300 MB
MAX_OUTPUT_ROWS = 2_000_000
#: the most rows of a tracked path the GCV smoothing fit is run on (a 10-minute track at
#: 200 Hz is 120,000; 1e6 rows make scipy's fit ill-posed)
MAX_SMOOTH_ROWS = 200_000


# ---------------------------------------------------------------------------- validation helpers
class _Section:
    """Reads the keys of one mapping of the YAML document and rejects the ones not read."""

    def __init__(self, data, key: str, file):
        self.file, self.key = file, key
        if not isinstance(data, dict):
            raise ProblemError(file, key or "<document>",
                               f"must be a mapping of keys, got {_show(data)}")
        self.data, self.asked = data, set()

    def path(self, k: str) -> str:
        return f"{self.key}.{k}" if self.key else k

    def error(self, k: str, msg: str) -> ProblemError:
        return ProblemError(self.file, self.path(k), msg)

    def missing(self, k: str, what: str = "") -> ProblemError:
        """A required key is absent; a key of this mapping that no reader asks for and that is
        close to it is named ("sped" for "speed")."""
        unread = [str(u) for u in self.data if u not in self.asked and u != k]
        hint = _did_you_mean(k, unread).replace("did you mean", "found")
        if hint:
            hint = f"{hint[:-2]} — a misspelling of '{k}'?)"
        return self.error(k, f"missing (required){what}{hint}")

    def has(self, k):
        self.asked.add(k)
        return k in self.data

    def raw(self, k, default=None):
        self.asked.add(k)
        return self.data.get(k, default)

    def sub(self, k, required=False) -> "_Section | None":
        if not self.has(k):
            if required:
                raise self.missing(k)
            return None
        return _Section(self.raw(k), self.path(k), self.file)

    def number(self, k, default=None, *, required=False, lo=None, hi=None, lo_open=False,
               hi_open=False, allow_free=False, integer=False, pair=None, nonzero=False):
        """A number in [lo, hi]; ``allow_free`` = True (the word 'free') or a tuple of words
        accepted instead of a number; ``pair`` (plo, phi): a [min, max] with plo < min < max
        < phi accepted too (returned as a tuple); ``nonzero``: 0 refused."""
        if not self.has(k):
            if required:
                raise self.missing(k)
            return default
        v = self.raw(k)
        words = (FREE,) if allow_free is True else tuple(allow_free or ())
        if isinstance(v, str) and v in words:
            return v
        kind = "an integer" if integer else "a number"
        if pair is not None:
            if isinstance(v, (list, tuple)):
                if len(v) != 2 or not all(_is_finite_number(c) for c in v):
                    raise self.error(k, f"must be {kind}{_range(lo, hi, lo_open, hi_open)} or "
                                     f"[min, max], got {_show(v)}")
                if not pair[0] < v[0] < v[1] < pair[1]:
                    raise self.error(k, f"[min, max] must satisfy {pair[0]:g} < min < max < "
                                     f"{pair[1]:g}, got {_show(v)}")
                return (float(v[0]), float(v[1]))
            kind += " or [min, max]"
        if words:
            kind += "".join(f" or '{w}'" for w in words)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise self.error(k, f"must be {kind}, got {_show(v)}")
        if isinstance(v, int) and abs(v) > MAX_MAGNITUDE:
            raise self.error(k, f"must be {kind} of at most {MAX_MAGNITUDE:g} in size, got an "
                             f"integer of {len(str(abs(v)))} digits")
        v = int(v) if integer else float(v)
        if not math.isfinite(v):
            raise self.error(k, f"must be finite, got {v}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.error(k, f"must be {'>' if lo_open else '>='} {lo:g}{_range(lo, hi, lo_open, hi_open)}, got {v:g}")
        if hi is not None and (v > hi or (hi_open and v == hi)):
            raise self.error(k, f"must be {'<' if hi_open else '<='} {hi:g}{_range(lo, hi, lo_open, hi_open)}, got {v:g}")
        if nonzero and v == 0:
            raise self.error(k, "must be non-zero")
        return v

    def get(self, k, variant: str | None = None):
        """The key ``k`` of this mapping, read as :data:`SCHEMA` says (its kind, default and
        range): the value, or the default when ``k`` is absent.  ``variant`` picks the entry
        of a key whose range depends on its context (``path.fit (waypoints)``); an element of
        a list is looked up without its index (``tank.obstacles[].radius``)."""
        name = re.sub(r"\[\d+\]", "[]", self.path(k)) + (f" ({variant})" if variant else "")
        spec = SCHEMA[name]
        required = spec.default == REQUIRED
        default = None if required else spec.default
        if spec.kind in ("number", "integer"):
            return self.number(k, default, required=required, lo=spec.lo, hi=spec.hi,
                               lo_open=spec.lo_open, hi_open=spec.hi_open,
                               allow_free=spec.words, integer=spec.kind == "integer",
                               pair=spec.pair, nonzero=spec.nonzero)
        if spec.kind == "bool":
            return self.boolean(k, default)
        if spec.kind == "choice":
            return self.choice(k, spec.choices, default, required=required)
        if spec.kind == "choices":
            return self.choices(k, spec.choices, default)
        if spec.kind == "point":
            if required and not self.has(k):
                raise self.missing(k, ": [x, y] in m")
            return self.point(k, default)
        if spec.kind == "interval":
            return self.interval(k, spec, default, required=required)
        if spec.kind == "string":
            return self.string(k, default, required=required)
        raise KeyError(f"{name} has a reader of its own")

    def interval(self, k, spec: "Key", default=None, *, required=False):
        """[min, max] with min < max, both within ``spec``'s range."""
        if not self.has(k):
            if required:
                raise self.missing(k, ": [min, max]")
            return default
        v = self.raw(k)
        rng = spec.range_text()

        def inside(c):
            return ((spec.lo is None or c > spec.lo or (not spec.lo_open and c == spec.lo)) and
                    (spec.hi is None or c < spec.hi or (not spec.hi_open and c == spec.hi)))

        if (not isinstance(v, (list, tuple)) or len(v) != 2 or
                not all(_is_finite_number(c) for c in v) or not v[0] < v[1] or
                not all(inside(c) for c in v)):
            unit = re.search(r"\[([^\]]+)\]", spec.meaning)
            raise self.error(k, f"must be [min, max]{f' in {unit.group(1)}' if unit else ''} "
                             f"with min < max{f', both {rng}' if rng else ''}, got {_show(v)}")
        return (float(v[0]), float(v[1]))

    def choices(self, k, options, default):
        """One of ``options`` or a list of them (as a list, each once)."""
        if not self.has(k):
            return list(default)
        v = self.raw(k)
        for c in (v if isinstance(v, list) else [v]):
            if c not in options:
                raise self.error(k, f"must be {', '.join(options[:-1])} or {options[-1]} (or a "
                                 f"list of them), got {_show(c)}")
        return list(dict.fromkeys(v if isinstance(v, list) else [v]))

    def choice(self, k, options, default=None, *, required=False):
        if not self.has(k):
            if required:
                raise self.missing(k, f"; one of {', '.join(options)}")
            return default
        v = self.raw(k)
        if v not in options:
            hint = _did_you_mean(str(v), options)
            raise self.error(k, f"must be one of {', '.join(options)}, got {_show(v)}{hint}")
        return v

    def boolean(self, k, default):
        if not self.has(k):
            return default
        v = self.raw(k)
        if not isinstance(v, bool):
            raise self.error(k, f"must be true or false, got {_show(v)}")
        return v

    def string(self, k, default=None, *, required=False):
        if not self.has(k):
            if required:
                raise self.missing(k)
            return default
        v = self.raw(k)
        if not isinstance(v, str) or not v.strip():
            raise self.error(k, f"must be a non-empty string, got {_show(v)}")
        return v

    def point(self, k, default):
        if not self.has(k):
            return default
        v = self.raw(k)
        if (not isinstance(v, (list, tuple)) or len(v) != 2 or
                not all(_is_finite_number(c) for c in v)):
            raise self.error(k, f"must be a list of two finite numbers [x, y] in m, got {_show(v)}")
        return (float(v[0]), float(v[1]))

    def finish(self, allowed=()):
        for k in self.data:
            if k not in self.asked:
                known = sorted(self.asked | set(allowed))
                raise self.error(str(k), f"unknown key{_did_you_mean(str(k), known)}; allowed: "
                                 f"{', '.join(known) if known else '(none)'}")


def _is_finite_number(v) -> bool:
    """A bool-free int or float that is finite and at most :data:`MAX_MAGNITUDE` in size
    (an int of hundreds of digits is not: float() of it overflows)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    if isinstance(v, int):
        return abs(v) <= MAX_MAGNITUDE
    return math.isfinite(v) and abs(v) <= MAX_MAGNITUDE


def _range(lo, hi, lo_open, hi_open):
    if lo is None or hi is None:
        return ""
    return f" (allowed {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'})"


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother = 2, 4, 4, 40, 40
_REPR.maxlong = 20


def _show(v) -> str:
    """A short repr of a user's value: bounded work however large or nested it is (a YAML
    alias bomb is a few lines that expand to billions of elements)."""
    s = _REPR.repr(v)
    s = "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)
    return s if len(s) <= 60 else s[:57] + "..."


def _did_you_mean(word: str, options) -> str:
    close = difflib.get_close_matches(word, [str(o) for o in options], n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def read_document(text: str, file):
    """The YAML document ``text`` as this format reads it (:class:`_Loader`); a syntax
    error, a key twice, a pathological document: a ProblemError naming ``file``."""
    file = FsPath(file)
    try:
        doc = yaml.load(text, Loader=_Loader)
    except DuplicateKey as exc:
        raise ProblemError(file, _show(exc.key).strip("'"), f"appears twice in one mapping (lines "
                           f"{exc.first} and {exc.again}); give it once") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ProblemError(file, "", f"YAML syntax error at {where}{what}") from None
    except (ValueError, TypeError, RecursionError) as exc:  # pathological documents
        raise ProblemError(file, "", f"unreadable YAML: {exc}") from None
    return doc
