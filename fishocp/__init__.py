"""fishocp: trajectory design and feasibility checks for a carangiform robotic fish.

Model and methods from M. Makrodimitris, K. Nanos, E. Papadopoulos, "A Novel Trajectory Planning
Method for a Robotic Fish".  Equation numbers in the docstrings refer to that paper.

The public API (:mod:`fishocp.api`): :func:`load_problem`, :func:`solve`, :func:`simulate`,
:func:`inverse`, :func:`servo_frames`, :func:`write_results`, :func:`plot`,
:func:`export_servo`, :func:`write_report`, :func:`keys` (each command of the CLI), the results
:class:`SolveResult`, :class:`SimulationResult`, :class:`InverseResult`, and
:class:`ProblemError`.  ``import fishocp`` does not import matplotlib.

The architecture is :data:`ARCHITECTURE`: a package per layer, from the bottom up, a module
importing only from its own package or those below (a test checks every import, lazy ones
included, and that there is no import cycle).
"""
from fishocp._version import __version__ as __version__

#: the layers of the package, bottom up: (package, what it does); a module imports only from its
#: own package, from those below it, and from the top-level modules :mod:`fishocp.errors` and
#: :mod:`fishocp._version` (and :mod:`fishocp.api` from the layers above it)
ARCHITECTURE = (
    ("runtime", "what a run needs from the machine: interrupts, CPU budgets, forked workers, "
     "the kept searches"),
    ("io", "tables and folders: CSV files, servo file formats, atomic result folders"),
    ("model", "the fish: parameters, the symbolic model (1)-(16), desired paths, tail laws, "
     "the servo's spline"),
    ("spec", "the problem: its typed form, its YAML loader and schema, the tank's constraints"),
    ("sim", "direct dynamics (Fig. 3), steady-state analysis, the closed-form inverse (23)-(29)"),
    ("transcribe", "the collocation NLP: bases, the transcription, the tail parametrisations, "
     "the guesses"),
    ("search", "deciding a problem: the feasibility search, the certificate, the run-up, the "
     "suggestion, the pipeline of a solve"),
    ("identification", "the fish's parameters identified from a camera track"),
    ("results", "result objects, servo export, reports, figures and result folders"),
    ("api", "the public Python API (the module fishocp/api.py)"),
    ("control", "the closed loop: a receding-horizon re-planner on the camera, its simulation, "
     "the live loop over UDP and a simulated tank"),
    ("studies", "sweeps and robustness studies on a Dask cluster"),
    ("app", "the planner in a browser: a page and an HTTP API over the public API"),
    ("cli", "the command line and its supervisor"),
)
#: the public names, and the module each comes from (imported on first use: ``import
#: fishocp`` imports neither CasADi nor matplotlib, and changes nothing in ``os.environ``)
_API = {n: "api" for n in ("InverseResult", "SimulationResult", "SolveResult", "ServoFrames",
                           "export_servo", "identify", "inverse", "keys", "load_problem",
                           "load_result", "plot", "servo_frames", "simulate", "solve",
                           "write_report", "write_results", "write_identification")}
_API.update({"ProblemError": "errors", "robust": "studies.core", "sweep": "studies.core",
             "Controller": "control.controller", "closed_loop": "control.closed_loop",
             "closed_loop_verdict": "studies.verdict"})
__all__ = sorted(set(_API) | {"__version__"})


def __getattr__(name):
    import importlib

    if name in _API:
        value = getattr(importlib.import_module(f".{_API[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fishocp' has no attribute {name!r}")


def __dir__():
    return __all__
