"""The search's budget, counted in work: CPU seconds, not wall-clock seconds.

A budget in wall-clock seconds makes the verdict depend on the machine's load: on a busy
machine the same search runs out of time after fewer starts (corner.yaml made 7 of its 8
starts beside two other processes, all 8 on a quiet machine).  The clock here is the CPU time
this process has spent (all its threads: Ipopt, MUMPS, CVODES), plus the CPU time the study's
workers report for the starts they ran (:func:`charge`): the same work costs the same budget
whether the machine is quiet or busy, so the same problem makes the same search.

A wall-clock cap stays available (``method.wall_budget_s``, :func:`set_wall_cap`): once it has
passed, :func:`now` is infinite, so every deadline on this clock has passed too.

Deadlines are plain numbers on this clock: ``budget.now() + seconds``; ``now() >= deadline``
says it has passed, ``deadline - now()`` is what is left.
"""
from __future__ import annotations

import math
import os
import time

_state = {"charged": 0.0, "wall_cap": math.inf}


def now() -> float:
    """The work clock [CPU s]: this process's CPU time plus what :func:`charge` added; infinite
    once the wall-clock cap has passed."""
    if time.monotonic() >= _state["wall_cap"]:
        return math.inf
    return time.process_time() + _state["charged"]


def charge(cpu_s: float) -> None:
    """Count ``cpu_s`` CPU seconds spent elsewhere for this process (a worker's start)."""
    if cpu_s > 0 and math.isfinite(cpu_s):
        _state["charged"] += float(cpu_s)


def set_wall_cap(seconds: float | None) -> None:
    """A wall-clock cap ``seconds`` from now (None: none) on every deadline of this clock."""
    _state["wall_cap"] = math.inf if seconds is None else time.monotonic() + float(seconds)


def cpu_of(pid: int) -> float | None:
    """The CPU seconds (user + system) process ``pid`` has spent, from /proc (None where that
    cannot be read)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            fields = fh.read().rsplit(b")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None
