"""fishocp: trajectory design and feasibility checks for a carangiform robotic fish.

Model and methods from M. Makrodimitris, K. Nanos, E. Papadopoulos, "A Novel Trajectory Planning
Method for a Robotic Fish".  Equation numbers in the docstrings refer to that paper.
"""
import os

# MUMPS (Ipopt's linear solver) and OpenBLAS spend more time in thread overhead than in work on
# these small banded KKT systems: one thread each, unless the user says otherwise.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
