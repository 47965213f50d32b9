"""planner: shortest paths over known terrain by optimal control (Krishnan et al. 2017).

Every module is reachable as an attribute (``planner.geodesic``, ``planner.sweeps``, ...),
imported on first use.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version

from .api import plan
from .charts import CartesianChart, PolarChart
from .collocation import CollocationOptions, collocate
from .errors import DomainError, InfeasibleProblem, OptionError, PlannerError, TerrainError
from .integrator import IntegratorOptions
from .paper import PaperOptions
from .problem import Formulation, Problem
from .result import Extremal, PlanPath, PlanResult
from .shooting import FastOptions, shoot
from .terrain import Terrain, from_function, paraboloid, sampled_terrain, with_mobility
from .verification import cross_check

try:
    __version__ = version("planner")
except PackageNotFoundError:          # run from a source tree that was never installed
    __version__ = "0+unknown"

#: The package's modules, by layer (see the README): each an attribute of ``planner``.
SUBMODULES = ("terrain", "charts", "problem", "errors", "result", "compiled", "clairaut",
              "integrator", "lattice", "shooting", "paper", "transcription", "ritz",
              "collocation", "geodesic",
              "certify", "search", "verification", "api",
              "scenarios", "baselines", "sensitivity", "sweeps", "compare",
              "readers", "plotting", "output", "cli")


def __getattr__(name: str):
    if name in SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'planner' has no attribute {name!r}")


__all__ = [
    "CollocationOptions", "collocate", "cross_check",
    "CartesianChart", "DomainError", "Extremal", "FastOptions", "Formulation",
    "InfeasibleProblem", "IntegratorOptions", "OptionError", "PaperOptions", "PlanPath",
    "PlanResult", "PlannerError", "PolarChart", "Problem", "Terrain", "TerrainError",
    "from_function", "paraboloid", "plan", "sampled_terrain", "shoot", "with_mobility",
    *SUBMODULES,
]
