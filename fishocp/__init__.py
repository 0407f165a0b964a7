"""fishocp: trajectory design and feasibility checks for a carangiform robotic fish.

Model and methods from M. Makrodimitris, K. Nanos, E. Papadopoulos, "A Novel Trajectory Planning
Method for a Robotic Fish".  Equation numbers in the docstrings refer to that paper.
"""
__version__ = "0.1.0"
