"""Shared fixtures and problem factories for the tests."""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from fishocp.cli.main import main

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


@pytest.fixture(autouse=True)
def _own_cache(tmp_path_factory, monkeypatch):
    """Every test keeps its searches (fishocp.runtime.cache) in a folder of its own, never the
    user's: a search kept by one test is never another's."""
    monkeypatch.setenv("FISHOCP_CACHE", str(tmp_path_factory.mktemp("cache")))


@pytest.fixture
def run_cli(capsys):
    """Run the CLI in-process: returns (exit code, stdout, stderr)."""

    def _run(*args):
        code = main([str(a) for a in args])
        cap = capsys.readouterr()
        return code, cap.out, cap.err

    return _run


def details(err: str) -> str:
    """The verdict's details line a `check` or `solve` prints on stderr (fishocp: details:)."""
    lines = [ln for ln in err.splitlines() if ln.startswith("fishocp: details: ")]
    assert len(lines) == 1, err
    return lines[0][len("fishocp: details: "):]


def read_servo(folder: Path):
    """servo.csv's frames: t [s], theta [deg]."""
    import numpy as np
    data = np.loadtxt(folder / "servo.csv", delimiter=",", skiprows=1, comments="#")
    return data[:, 0], data[:, 1]


def independent_run(folder: Path, x0, t, fish=None):
    """The fish driven by a result folder's servo.csv, re-simulated by an integrator that is
    not the tool's: a not-a-knot cubic spline through the frames (the documented servo model),
    the model's right-hand side (13)-(16) integrated by scipy's DOP853 from the state ``x0``
    at the first frame, sampled at ``t`` [s]; ``fish`` overrides summary.json's fish.  Returns
    the states (6, len(t))."""
    import json

    import numpy as np
    from scipy.integrate import solve_ivp
    from scipy.interpolate import CubicSpline

    from fishocp.model.fish import FishModel
    from fishocp.model.params import FishParams

    s = json.loads((folder / "summary.json").read_text())
    t_f, th = read_servo(folder)
    sp = CubicSpline(t_f, np.radians(th), bc_type="not-a-knot")
    f = FishModel(FishParams(**{**s["fish"], **(fish or {})})).f

    def rhs(tt, x):
        return np.array(f(x, sp(tt), sp(tt, 2))).ravel()

    sol = solve_ivp(rhs, (float(t[0]), float(t[-1])), np.asarray(x0, float), method="DOP853",
                    t_eval=t, rtol=1e-10, atol=1e-12, max_step=t_f[1] - t_f[0])
    assert sol.success, sol.message
    return sol.y
