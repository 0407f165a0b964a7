"""Reading input tables (tail tables, tracked paths) with validation, and writing result CSVs.

Inputs are checked before anything is solved: the file exists, is comma-separated, has the
required columns, at least ``min_rows`` rows, finite numbers only, and strictly increasing ``t``.
Every message names the file, the problem key that pointed to it and, where it applies, the row
(1-based, counting the header as row 1).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from fishocp.errors import ProblemError


def read_table(path: Path, *, key: str, problem_file, required: tuple, optional: tuple = (),
               min_rows: int = 2, nullable: tuple = ()) -> dict:
    """Read a CSV of numeric columns into ``{name: array}`` (optional columns only if present;
    an empty cell of a ``nullable`` column is NaN: nothing there, as fishocp writes it)."""
    where = f"{key} ({path})"
    if not path.is_file():
        raise ProblemError(problem_file, key, f"file not found: {path}")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(problem_file, key, f"cannot read {path}: {exc}") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ProblemError(problem_file, where, "the file is empty; expected a header line "
                           f"with columns {','.join(required)}")
    try:
        header = [h.strip() for h in next(csv.reader([lines[0]]))]
    except csv.Error as exc:
        raise ProblemError(problem_file, where, f"row 1 (header): {exc}") from None
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise ProblemError(problem_file, where, f"column(s) {','.join(dup)} appear more than "
                           "once in the header; give each column once")
    if len(header) == 1 and any(d in lines[0] for d in (";", "\t", " ")):
        raise ProblemError(problem_file, where, f"header {lines[0]!r} is not comma-separated; "
                           f"expected columns {','.join(required)}")
    missing = [c for c in required if c not in header]
    if missing:
        raise ProblemError(problem_file, where, f"missing column(s) {','.join(missing)}; "
                           f"the header has {','.join(header)}")
    unknown = [c for c in header if c not in required + optional]
    if unknown:
        raise ProblemError(problem_file, where, f"unknown column(s) {','.join(unknown)}; allowed: "
                           f"{','.join(required + optional)}")
    rows = []
    reader = enumerate(csv.reader(lines[1:]), start=2)
    while True:
        try:
            i, row = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:        # e.g. a field longer than the csv module's limit
            raise ProblemError(problem_file, where, f"row {len(rows) + 2}: {exc}") from None
        if len(row) != len(header):
            raise ProblemError(problem_file, where, f"row {i} has {len(row)} fields, "
                               f"the header has {len(header)}")
        vals = []
        for name, cell in zip(header, row):
            if name in nullable and not cell.strip():
                vals.append(math.nan)
                continue
            try:
                v = float(cell)
            except ValueError:
                raise ProblemError(problem_file, where,
                                   f"row {i}, column {name}: {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise ProblemError(problem_file, where,
                                   f"row {i}, column {name}: {cell.strip()} is not finite")
            vals.append(v)
        rows.append(vals)
    if len(rows) < min_rows:
        raise ProblemError(problem_file, where, f"{len(rows)} data row(s); at least {min_rows} "
                           "are needed")
    data = np.array(rows, dtype=float)
    cols = {name: data[:, j] for j, name in enumerate(header)}
    if "t" in cols:
        dt = np.diff(cols["t"])
        bad = np.nonzero(dt <= 0)[0]
        if bad.size:
            i = int(bad[0]) + 3  # row of the second sample of the pair
            raise ProblemError(problem_file, where, f"row {i}: t = {cols['t'][bad[0] + 1]:g} s does "
                               f"not increase (previous {cols['t'][bad[0]]:g} s); t must be "
                               "strictly increasing")
    return cols


def format_rows(columns: list[np.ndarray]) -> str:
    """Rows of ``%.12g`` numbers (deterministic, ~1e-12 relative); NaN (nothing there: the
    desired path during a run-up) is an empty cell."""
    data = np.column_stack(columns)
    return "\n".join(",".join("" if v != v else f"{v:.12g}" for v in row) for row in data) + "\n"


def write_csv(path: Path, header: list[str], columns: list[np.ndarray], comments=()) -> None:
    lines = "".join(f"# {c}\n" for c in comments)
    path.write_text(lines + ",".join(header) + "\n" + format_rows(columns), encoding="utf-8")
