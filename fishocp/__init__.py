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
from ._version import __version__ as __version__

#: the layers of the package, bottom up: (name, what it does, its modules)
ARCHITECTURE = (
    ("base", "errors, parameters, the problem's numerical parts, paths, tail laws, collocation "
     "bases, tables, folders", ("_version", "errors", "params", "spec", "paths", "tail",
                                "collocation", "interrupt", "budget", "forked", "cache",
                                "csvio", "formats", "folders")),
    ("model", "the symbolic model (1)-(16) in CasADi", ("model",)),
    ("numerics", "direct dynamics, steady-state analysis, the servo", ("simulate", "analysis",
                                                                       "servo")),
    ("methods", "the closed-form inverse (23)-(29), the certificate, the collocation NLP and "
     "its guesses, identification", ("constraints", "inverse", "certificate", "tailparam", "ocp", "guess",
                                         "identify")),
    ("study", "the feasibility search: grids, refinement, starts, verdict", ("feasibility",)),
    ("input", "problem files: YAML, validation", ("problem",)),
    ("output", "result objects, servo export, reports", ("results", "export", "report")),
    ("orchestration", "a problem's solve (the two stages of a start at rest, the search kept "
     "for the next command), simulation and inverse, their files and figures",
     ("runup", "suggestion", "solution", "runs", "plots")),
    ("api", "the public Python API", ("api",)),
    ("control", "the closed loop: a receding-horizon re-planner on the camera, its "
     "simulation, the live loop over UDP and a simulated tank", ("control", "live")),
    ("studies", "sweeps and robustness studies on a Dask cluster", ("studies",)),
    ("app", "the planner in a browser: a page and an HTTP API over the public API", ("app",)),
    ("cli", "the command line and its supervisor", ("cli", "supervise", "_entry", "__main__",
                                                     "__init__")),
)

#: the public names, and the module each comes from (imported on first use: ``import
#: fishocp`` imports neither CasADi nor matplotlib, and changes nothing in ``os.environ``)
_API = {n: "api" for n in ("InverseResult", "SimulationResult", "SolveResult", "ServoFrames",
                           "export_servo", "keys", "load_problem", "load_result", "plot",
                           "servo_frames", "solve", "write_report", "write_results",
                           "write_identification")}
_API.update({"ProblemError": "errors", "robust": "studies", "sweep": "studies",
             "Controller": "control", "closed_loop": "control"})
#: the methods whose module has their name: ``fishocp.simulate`` is the module
#: fishocp/simulate.py, callable as the API function (``fishocp.simulate(problem)``), so that
#: ``import fishocp.simulate`` and ``importlib.import_module("fishocp.simulate")`` give the
#: module and nothing in this namespace shadows it
_CALLABLE_MODULES = ("simulate", "inverse", "identify")

__all__ = sorted(set(_API) | set(_CALLABLE_MODULES) | {"__version__"})


def __getattr__(name):
    import importlib

    if name in _API:
        value = getattr(importlib.import_module(f".{_API[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in _CALLABLE_MODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'fishocp' has no attribute {name!r}")


def __dir__():
    return __all__


class CallableModule(__import__("types").ModuleType):
    """The class of the modules named like API functions (:data:`_CALLABLE_MODULES`):
    calling the module calls the API function of its name (:mod:`fishocp.api`)."""

    def __call__(self, *args, **kwargs):
        from . import api

        return getattr(api, self.__name__.rsplit(".", 1)[1])(*args, **kwargs)
