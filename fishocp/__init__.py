"""fishocp: trajectory design and feasibility checks for a carangiform robotic fish.

Model and methods from M. Makrodimitris, K. Nanos, E. Papadopoulos, "A Novel Trajectory Planning
Method for a Robotic Fish".  Equation numbers in the docstrings refer to that paper.

The public API (:mod:`fishocp.api`): :func:`load_problem`, :func:`solve`, :func:`simulate`,
:func:`inverse`, :func:`servo_frames`, :func:`write_results`, :func:`plot`,
:func:`export_servo`, :func:`write_report`, :func:`keys` (each command of the CLI), the results
:class:`SolveResult`, :class:`SimulationResult`, :class:`InverseResult`, and
:class:`ProblemError`.  ``import fishocp`` does not import matplotlib.

The architecture is :data:`ARCHITECTURE`: layers from the bottom up, a module importing only
from its own layer or those below (a test checks every import, lazy ones included).
"""
import os

# MUMPS (Ipopt's linear solver) and OpenBLAS spend more time in thread overhead than in work on
# these small banded KKT systems: one thread each, unless the user says otherwise.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from ._version import __version__  # noqa: E402

#: the layers of the package, bottom up: (name, what it does, its modules)
ARCHITECTURE = (
    ("base", "errors, parameters, the problem's numerical parts, paths, tail laws, collocation "
     "bases, tables, folders", ("_version", "errors", "params", "spec", "paths", "tail",
                                "collocation", "interrupt", "csvio", "folders")),
    ("model", "the symbolic model (1)-(16) in CasADi", ("model",)),
    ("numerics", "direct dynamics, steady-state analysis, the servo", ("simulate", "analysis",
                                                                       "servo")),
    ("methods", "the closed-form inverse (23)-(29), the certificate, the collocation NLP and "
     "its guesses, identification", ("inverse", "certificate", "ocp", "guess", "identify")),
    ("study", "the feasibility search: grids, refinement, starts, verdict", ("feasibility",)),
    ("input", "problem files: YAML, validation", ("problem",)),
    ("output", "result objects, servo export, reports", ("results", "export", "report")),
    ("orchestration", "a problem's solve, simulation and inverse, their files and figures",
     ("solution", "runs", "plots")),
    ("api", "the public Python API", ("api",)),
    ("studies", "sweeps and robustness studies on a Dask cluster", ("studies",)),
    ("cli", "the command line and its supervisor", ("cli", "supervise", "__main__",
                                                     "__init__")),
)

# the submodules named like API functions are imported first, so that the names below are the
# functions (importing a submodule binds its name in the package)
from . import identify as _identify_module, inverse as _inverse_module  # noqa: E402,F401
from . import simulate as _simulate_module  # noqa: E402,F401
from .api import (InverseResult, SimulationResult, SolveResult, ServoFrames,  # noqa: E402
                  export_servo, keys, load_problem, plot, servo_frames, solve, write_report,
                  write_results)
from .api import identify, inverse, simulate, write_identification  # noqa: E402
from .errors import ProblemError  # noqa: E402
from .studies import robust, sweep  # noqa: E402

__all__ = ["load_problem", "solve", "simulate", "inverse", "servo_frames", "write_results",
           "plot", "export_servo", "write_report", "keys", "sweep", "robust", "identify",
           "write_identification", "SolveResult", "SimulationResult", "InverseResult", "ServoFrames",
           "ProblemError", "__version__"]
