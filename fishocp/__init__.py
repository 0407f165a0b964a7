"""fishocp: trajectory design and feasibility checks for a carangiform robotic fish.

Model and methods from M. Makrodimitris, K. Nanos, E. Papadopoulos, "A Novel Trajectory Planning
Method for a Robotic Fish".  Equation numbers in the docstrings refer to that paper.

The public API (:mod:`fishocp.api`): :func:`load_problem`, :func:`solve`, :func:`simulate`,
:func:`inverse`, :func:`servo_frames`, :func:`write_results`, :func:`plot`, the results
:class:`SolveResult`, :class:`SimulationResult`, :class:`InverseResult`, and
:class:`ProblemError`.  ``import fishocp`` does not import matplotlib.
"""
import os

# MUMPS (Ipopt's linear solver) and OpenBLAS spend more time in thread overhead than in work on
# these small banded KKT systems: one thread each, unless the user says otherwise.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"

# the submodules named like API functions are imported first, so that the names below are the
# functions (importing a submodule binds its name in the package)
from . import inverse as _inverse_module, simulate as _simulate_module  # noqa: E402,F401
from .api import (InverseResult, SimulationResult, SolveResult, ServoFrames,  # noqa: E402
                  load_problem, plot, servo_frames, solve, write_results)
from .api import inverse, simulate  # noqa: E402
from .errors import ProblemError  # noqa: E402

__all__ = ["load_problem", "solve", "simulate", "inverse", "servo_frames", "write_results",
           "plot", "SolveResult", "SimulationResult", "InverseResult", "ServoFrames",
           "ProblemError", "__version__"]
