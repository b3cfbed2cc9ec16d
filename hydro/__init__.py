"""1D infiltration of rain into a soil column: eq. (1) (fractional) and eq. (2) (fractal)."""

from .errors import StepFailed
from .problems import FractalProblem, FractionalProblem, Noise, PowerLaw, Soil
from .rain import Rainfall, read_rainfall_csv
from .registry import METHODS
from .result import Solution
from .richards_problem import Gardner, RichardsProblem, VanGenuchten
from .slope_problem import SlopeProblem
from .solve import methods, solve
from .stepper import Stepper

__all__ = ["FractalProblem", "FractionalProblem", "Noise", "PowerLaw", "Solution", "METHODS",
           "methods", "solve", "Stepper", "ColumnBatch", "RichardsProblem", "VanGenuchten",
           "Gardner", "Soil", "Rainfall", "read_rainfall_csv", "SlopeProblem", "StepFailed"]


def __getattr__(name: str):
    # The batched stepper pulls in the ABM core; import it only when a caller asks for it.
    if name == "ColumnBatch":
        from .columns import ColumnBatch

        return ColumnBatch
    raise AttributeError(f"module 'hydro' has no attribute {name!r}")
