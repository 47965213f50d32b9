"""planner: shortest paths over known terrain by optimal control (Krishnan et al. 2017)."""

from .api import plan
from .charts import CartesianChart, PolarChart
from .collocation import CollocationOptions, collocate
from .errors import DomainError, InfeasibleProblem, OptionError, PlannerError, TerrainError
from .problem import Formulation, Problem
from .result import Extremal, Path, PlanResult
from .shooting import FastOptions, IntegratorOptions, PaperOptions, shoot
from .terrain import Terrain, from_function, paraboloid, sampled_terrain, with_mobility
from .verification import compare, cross_check

__all__ = [
    "CollocationOptions", "collocate", "compare", "cross_check",
    "CartesianChart", "DomainError", "Extremal", "FastOptions", "Formulation",
    "InfeasibleProblem", "IntegratorOptions", "OptionError", "PaperOptions", "Path",
    "PlanResult", "PlannerError", "PolarChart", "Problem", "Terrain", "TerrainError",
    "from_function", "paraboloid", "plan", "sampled_terrain", "shoot", "with_mobility",
]
