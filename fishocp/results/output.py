"""The checks of what the public API writes: a result held in memory only, the figure formats,
the tracks to draw and the kind of result a command takes."""
from __future__ import annotations

from pathlib import Path

from fishocp.errors import ProblemError
from fishocp.results.records import (InverseResult, Result, ServoFrames, SimulationResult,  # noqa: F401
                      SolveResult)


def _memory_only(result, what: str, out) -> bool:
    """Whether ``result`` is a solve result only in memory, to be written into ``out`` (False
    for a folder, or a result written or loaded).  ProblemError for what is neither a folder
    nor a solve result, and, naming ``out``, for a result only in memory without it: before
    any work."""
    if isinstance(result, (str, Path)):
        return False
    _check_result(result, what, SolveResult)
    if result.folder is not None:
        return False
    if out is None:
        raise ProblemError(result.problem.file, "out", f"{what} of a result only in memory "
                           "writes it into a folder: give out=FOLDER (or write_results(result, "
                           "FOLDER) first)")
    return True


def check_figures(figures) -> tuple:
    """The figure formats, validated (png, pdf, svg; a comma-separated string or a list)."""
    from fishocp.model.parts import FIGURE_FORMATS as FORMATS

    items = figures.split(",") if isinstance(figures, str) else list(figures)
    items = [str(f).strip().lower() for f in items if str(f).strip()]
    bad = [f for f in items if f not in FORMATS]
    if bad or not items:
        raise ProblemError(None, "--figures", f"must be one or more of {', '.join(FORMATS)} "
                           f"(comma-separated), got {repr(bad[0]) if bad else 'nothing'}")
    return tuple(dict.fromkeys(items))


def read_tracks(tracks) -> list:
    """Measured tracks (CSV paths ``t,X,Y`` or Track objects), each validated."""
    from fishocp.identification.track import Track

    return [t if isinstance(t, Track) else Track.read(t) for t in tracks or ()]


def _check_result(result, what: str, kind=None) -> None:
    """ProblemError unless ``result`` is a result object (of ``kind``)."""

    want = kind or Result
    if not isinstance(result, want):
        raise ProblemError(None, "result", f"{what} takes a {want.__name__} (from "
                           f"fishocp.solve, simulate, inverse or load_result), got "
                           f"{type(result).__name__}")
