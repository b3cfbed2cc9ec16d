"""1D infiltration of rain into a soil column: eq. (1) (fractional) and eq. (2) (fractal)."""

from .problems import FractalProblem, FractionalProblem, Noise, PowerLaw
from .result import Solution
from .solve import METHODS, methods, solve

__all__ = ["FractalProblem", "FractionalProblem", "Noise", "PowerLaw", "Solution", "METHODS",
           "methods", "solve"]
