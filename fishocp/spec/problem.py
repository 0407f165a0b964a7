"""Problem files (YAML): loading and validation.

A problem file says *what to achieve* (fish, horizon, initial state, tail limits and law, desired
path, tolerance), *how to discretise* (``method:``) and *how to solve* (``solver:``), and what to
export (``export:``).  Angles are degrees with keys ending in ``_deg``; everything else is SI.
Unknown keys are errors (with a "did you mean" when a known key is close).  The reference of every
key is :data:`SCHEMA`, from which the README's table is generated (``fishocp keys``).
"""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np

from fishocp.errors import ProblemError
from fishocp.model import paths as P
from fishocp.model.params import FishParams
from fishocp.model.parts import (DEFAULT_CONSISTENCY_REL_TOL, DEFAULT_ENVELOPE_KNOT_S,  # noqa: F401
                   DEFAULT_STALL_DEG, FREE,
                   LIMIT_SLACK, MAX_BODY_SPEED_M_S, MAX_YAW_RATE_RAD_S, NOSE_AHEAD_M,
                   TANK_MIN_ROOM_M, TANK_POINTS, TIME_EPS_S, VARYING, LawSpec, TailSpec,
                   TankSpec, ControlMargin)
from fishocp.spec.schema import DEFAULT_SPEED_RANGE, MAX_NAME_BYTES, SCHEMA
from fishocp.spec.sections import _check_calibration_covers_stall, _check_law_can_stop, _control, _export, _fish, _initial_state, _method, _path, _runup, _solver, _tail, _tank
from fishocp.spec.yamlfile import MAX_OUTPUT_ROWS, _Section, _show, read_document


@dataclass
class Problem:
    file: FsPath
    name: str
    description: str
    fish: FishParams
    horizon_s: float
    initial_state: str | np.ndarray   # 'rest', 'free' or 6 numbers (SI, rad)
    tail: TailSpec
    rate_hz: float
    path: P.DesiredPath | None
    tolerance_m: float
    forward_only: bool
    method: dict
    solver: dict
    export: dict | None
    tank: TankSpec | None = None
    raw: dict = field(default_factory=dict, repr=False)
    runup: float | str = 0.0          # s, or "auto" (a start at rest)
    geometry: P.Geometry | None = None   # timing free: the curve
    speed_range: tuple = DEFAULT_SPEED_RANGE
    time_scale: float = 1.0
    end: str = "swim"                 # 'swim' or 'rest': the tail at rest at horizon_s
    max_speed: float | None = None    # m/s: limits.max_speed_m_s (None: no limit)
    margin: ControlMargin | None = None   # control.margin: what a plan reserves for feedback
    tightened: bool = False           # tail and tank already held inside by the margin
    tightened_plan: bool = True       # control.tightened_plan: a held-inside plan beside

    def planned(self) -> "Problem":
        """The problem the planner solves: this one, or with ``control.margin`` its tail
        limits and tank margin tightened (:meth:`ControlMargin.tightened`); the closed loop
        keeps this one's own."""
        if self.margin is None or self.tightened:
            return self
        tail, tank = self.margin.tightened(self.tail, self.tank)
        return dataclasses.replace(self, tail=tail, tank=tank, tightened=True)

    @property
    def starts_at_rest(self) -> bool:
        """The fish is put into the tank at rest (``initial_state`` rest or a pose)."""
        if isinstance(self.initial_state, str):
            return self.initial_state == "rest"
        return bool(np.all(np.asarray(self.initial_state)[3:] == 0.0))

    @property
    def free_timing(self) -> bool:
        return self.geometry is not None

    def x0(self) -> np.ndarray:
        if isinstance(self.initial_state, str):
            if self.initial_state == "rest":
                return np.zeros(6)
            raise ProblemError(self.file, "initial_state", "'free' is only allowed for "
                               "`fishocp solve`/`check`; give rest or a state for this command")
        return np.asarray(self.initial_state, float)

    def fixed_law(self):
        """The tail law as a :class:`~fishocp.model.tail.TailLaw` (simulate): no 'free' values."""
        from fishocp.model.tail import PiecewiseCubic, Sinusoid

        law = self.tail.law
        if law is None:
            raise ProblemError(self.file, "tail.law", "missing (required for this command)")
        if not law.is_fixed:
            raise ProblemError(self.file, "tail.law", "has 'free' or 'varying' entries, which only "
                               "`fishocp solve`/`check` can choose; give numbers to simulate")
        if law.type == "table":
            return PiecewiseCubic(law.table["t"], np.radians(law.table["theta_deg"]),
                                  source=str(law.file))
        return Sinusoid(law.offset, law.amplitude, law.frequency, law.phase)

    def require_path(self) -> P.DesiredPath:
        if self.path is None:
            if self.geometry is not None:
                raise ProblemError(self.file, "path.timing", "free: this command needs a "
                                   "time-stamped path (path.timing fixed); only "
                                   "`fishocp solve`/`check` choose the timing")
            raise ProblemError(self.file, "path", "missing (required for this command)")
        return self.path

    def referenced_files(self) -> dict:
        """The files this problem reads besides itself (``path.file``, ``tail.law.file``): key
        -> the SHA-256 of the file's bytes (None when it cannot be read), so that a study's
        fingerprint changes when one of them is edited."""
        import hashlib

        out = {}
        for key, where in (("path.file", ("path", "file")),
                           ("tail.law.file", ("tail", "law", "file"))):
            v = self.raw
            for k in where:
                v = v.get(k) if isinstance(v, dict) else None
            if isinstance(v, str):
                try:
                    out[key] = hashlib.sha256((self.file.parent / v).read_bytes()).hexdigest()
                except OSError:
                    out[key] = None
        return out

    def header(self) -> dict:
        """What was run: the problem, its fish parameters and the derived coefficients."""
        from fishocp._version import __version__

        return {"fishocp_version": __version__, "problem": self.name,
                "problem_file": self.file.name,
                # the document itself and where its relative file names point: what
                # fishocp.load_result rebuilds the problem from
                "problem_document": self.raw, "problem_dir": str(self.file.parent),
                "description": self.description,
                "horizon_s": self.horizon_s, "runup_s": self.runup if isinstance(self.runup, float)
                else None, "fish": self.fish.as_dict(),
                "coefficients": self.fish.coefficients.as_dict()}

    def results_dir(self, root: FsPath | None = None, suffix: str = "") -> FsPath:
        return (root or FsPath("results")) / (self.name + suffix)


#: what names a problem given as a dict (files it names are relative to the working folder)
DICT_SOURCE = FsPath("<dict>")


def load_problem(file) -> Problem:
    """Load and validate a problem: a YAML file's path, or a dict with the same keys (its
    ``name`` defaults to "problem"; relative file paths are taken from the working folder).
    Raises :class:`ProblemError` (a ValueError naming the key) on any bad input."""
    if isinstance(file, Mapping):
        doc = dict(file)
        doc.setdefault("name", "problem")
        return problem_from_document(doc, DICT_SOURCE)
    if not isinstance(file, (str, os.PathLike)):
        raise ProblemError(None, "", f"a problem is a YAML file's path or a dict, got "
                           f"{type(file).__name__}")
    file = FsPath(file)
    if not file.is_file():
        raise ProblemError(file, "", "file not found")
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(file, "", f"cannot read: {exc}") from None
    return parse_problem(text, file)


def parse_problem(text: str, file) -> Problem:
    """Validate the YAML document ``text`` (``file`` names it and anchors relative paths)."""
    return problem_from_document(read_document(text, file), file)


def problem_from_document(doc, file) -> Problem:
    """Validate a parsed problem document (``file`` names it and anchors relative paths)."""
    file = FsPath(file)
    top = _Section(doc, "", file)
    name = top.get("name") or file.stem
    if (any(c in name for c in "/\\") or name.startswith(".") or
            not all(c.isprintable() for c in name) or len(name.encode("utf-8")) > MAX_NAME_BYTES):
        raise top.error("name", f"must be a plain folder name: printable characters, no '/' or "
                        f"'\\', not starting with '.', at most {MAX_NAME_BYTES} bytes; got "
                        f"{_show(name)}")
    description = top.get("description")
    fish = _fish(top.sub("fish"), file)
    horizon = top.get("horizon_s")
    init = _initial_state(top, file)
    tail = _tail(top.sub("tail"), file, horizon)
    out = top.sub("output")
    rate = SCHEMA["output.rate_hz"].default
    if out is not None:
        rate = out.get("rate_hz")
        if rate * horizon > MAX_OUTPUT_ROWS:
            raise out.error("rate_hz", f"{rate:g} Hz over horizon_s = {horizon:g} s is "
                            f"{rate * horizon:.3g} output rows, more than {MAX_OUTPUT_ROWS:,}; "
                            "lower the rate")
        out.finish()
    runup = _runup(top, init)
    path_sec = top.sub("path")
    path, geometry, speed_range, time_scale = (_path(path_sec, file, horizon)
                                               if path_sec is not None else
                                               (None, None, DEFAULT_SPEED_RANGE, 1.0))
    tol = top.get("tolerance_m")
    end = top.get("end")
    if end == "rest":
        _check_law_can_stop(tail.law, file)
    forward = top.get("forward_only")
    method = _method(top.sub("method"))
    solver = _solver(top.sub("solver"))
    export = _export(top.sub("export"))
    tank_sec = top.sub("tank")
    tank = _tank(tank_sec, fish) if tank_sec is not None else None
    limits = top.sub("limits")
    max_speed = None
    if limits is not None:
        max_speed = limits.get("max_speed_m_s")
        limits.finish()
    margin, tightened_plan = _control(top.sub("control"), tail, tank)
    top.finish()
    if export is not None and export["calibration"] is not None:
        _check_calibration_covers_stall(export["calibration"], tail, file)
    return Problem(file, name, description, fish, horizon, init, tail, rate, path, tol, forward,
                   method, solver, export, tank=tank, raw=doc, runup=runup, geometry=geometry,
                   speed_range=speed_range, time_scale=time_scale, end=end,
                   max_speed=max_speed, margin=margin, tightened_plan=tightened_plan)
