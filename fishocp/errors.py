"""The package's exceptions.

Bad input raises :class:`ProblemError`, a ``ValueError``: it names the file, the key path
(e.g. ``tail.law.amplitude_deg``), the value and what is allowed.  The CLI prints it as one line
and exits with code 2.  Solver or integrator failures are *results* (status ``undecided``), never
exceptions.
"""
from __future__ import annotations


class ProblemError(ValueError):
    """Bad input: ``file: key: message``."""

    def __init__(self, file, key: str, message: str):
        self.file = str(file) if file is not None else "<input>"
        self.key = key
        self.message = message
        super().__init__(f"{self.file}: {key}: {message}" if key else f"{self.file}: {message}")
