"""Shared fixtures and problem factories for the tests."""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from fishocp.cli import main

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"

FIG3_LAW = dict(offset=math.radians(-9.5), amplitude=math.radians(15.5), frequency=1.0)


def paper_circle(horizon_s: float, extra: str = "") -> str:
    """The circle the paper's fish swims (problems/circle.yaml) over ``horizon_s``, the fish
    already swimming, the 1 Hz sinusoid's offset, amplitude and phase free; ``extra`` YAML
    lines are appended."""
    return f"""
horizon_s: {horizon_s}
initial_state: free
path: {{type: circle, radius: 0.3413, speed: 0.0206}}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {{type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}}
{extra}
"""


def write_problem(folder: Path, text: str, name: str = "p.yaml") -> Path:
    f = folder / name
    f.write_text(textwrap.dedent(text), encoding="utf-8")
    return f


@pytest.fixture
def run_cli(capsys):
    """Run the CLI in-process: returns (exit code, stdout, stderr)."""

    def _run(*args):
        code = main([str(a) for a in args])
        cap = capsys.readouterr()
        return code, cap.out, cap.err

    return _run
