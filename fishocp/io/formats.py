"""The servo file formats: the registry of what ``export.format`` / ``--format`` may name.

A format is a :class:`ServoFormat`: its name (the word in a problem file and on the command
line), the file it writes into a result folder, and ``write(path, t, theta, pulses, meta)``
with the frame times t [s], the angles θ [deg], the calibrated pulses [µs] (or None) and the
export's metadata (servo_meta.json's: rate, frames, sign convention, servo model, problem).
:func:`register` adds one; the schema's choices (``export.format``), the command line's
``--format``, the result folders' list of output files and the export read this registry, so
a new format is this module's entry and nothing else.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from fishocp.io.csvio import write_csv
from fishocp.io.jsonio import write_json

#: servo.csv's columns (pulse_us only with a calibration)
SERVO_HEADER = ["t", "theta_deg", "pulse_us"]


@dataclass(frozen=True)
class ServoFormat:
    """One servo file format (module docstring)."""

    name: str
    filename: str
    write: Callable[[Path, np.ndarray, np.ndarray, "np.ndarray | None", dict], None]
    description: str = ""


#: the formats by name, in the order they are listed
SERVO_FORMATS: dict[str, ServoFormat] = {}


def register(fmt: ServoFormat) -> ServoFormat:
    """Add ``fmt`` to :data:`SERVO_FORMATS` (a name or a file name used twice is refused)."""
    if fmt.name in SERVO_FORMATS or fmt.filename in {f.filename for f in SERVO_FORMATS.values()}:
        raise ValueError(f"servo format {fmt.name!r} ({fmt.filename}) is registered already")
    SERVO_FORMATS[fmt.name] = fmt
    return fmt


def _csv(path, t, theta, pulses, meta):
    header = SERVO_HEADER if pulses is not None else SERVO_HEADER[:2]
    write_csv(path, header, [t, theta] + ([pulses] if pulses is not None else []))


def _json(path, t, theta, pulses, meta):
    d = dict(meta)
    d["t"] = [float(v) for v in t]
    d["theta_deg"] = [float(f"{v:.12g}") for v in theta]
    if pulses is not None:
        d["pulse_us"] = [int(v) for v in pulses]
    write_json(path, d)


def c_header(theta, pulses, meta) -> str:
    """A C header with the frames as a const array: integer pulse widths [µs] when calibrated,
    centi-degrees otherwise."""
    if pulses is not None:
        name, ctype, vals, unit = "FISH_SERVO_PULSE_US", "uint16_t", [int(v) for v in pulses], "us"
    else:
        name, ctype, unit = "FISH_SERVO_CENTIDEG", "int16_t", "centi-degrees"
        vals = [int(v) for v in np.rint(np.asarray(theta) * 100)]
    body = ",\n".join("  " + ", ".join(str(v) for v in vals[i:i + 12])
                      for i in range(0, len(vals), 12))
    return (f"/* Tail servo frames from fishocp, problem {meta['source_problem']!s}.\n"
            f" * {meta['frames']} frames at {meta['rate_hz']:g} Hz, values in {unit}.\n"
            f" * Sign: {meta['sign_convention']}.\n"
            f" * Servo model used to verify: {meta['servo_model']}.\n */\n"
            "#ifndef FISH_SERVO_H\n#define FISH_SERVO_H\n#include <stdint.h>\n"
            f"#define FISH_SERVO_RATE_HZ {meta['rate_hz']:g}\n"
            f"#define FISH_SERVO_FRAMES {meta['frames']}\n"
            f"static const {ctype} {name}[FISH_SERVO_FRAMES] = {{\n{body}\n}};\n"
            "#endif\n")


def _c(path, t, theta, pulses, meta):
    Path(path).write_text(c_header(theta, pulses, meta), encoding="utf-8")


register(ServoFormat("csv", "servo.csv", _csv, "t, theta_deg[, pulse_us] per frame"))
register(ServoFormat("json", "servo.json", _json, "the frames with servo_meta.json's fields"))
register(ServoFormat("c", "servo.h", _c, "a C header: a const array of the frames"))
#: the export's own metadata file, beside the formats' files
META_FILE = "servo_meta.json"


def export_files() -> set[str]:
    """Every file an export may write: each format's and the metadata."""
    return {f.filename for f in SERVO_FORMATS.values()} | {META_FILE}
