import math

import pytest

from planner.charts import PolarChart
from planner.problem import Formulation
from planner.terrain import paraboloid, sample, sampled_terrain

#: The paper's paraboloid cases (polar, degrees): figures 12, 13, 14 and 16.
PAPER_CASES = [((1, 0), (21.5, 45)), ((1, 0), (21.5, 90)), ((1, 180), (21, 180)),
               ((5, 45), (25, 270))]


def polar_point(r_deg):
    r, deg = r_deg
    return (float(r), math.radians(deg))


def recorded_passes(integ) -> list[bool]:
    """The integration passes ``integ`` (an ExtremalIntegrator) makes from now on, each
    True when it carries the sensitivity: its ``function`` wrapped."""
    passes: list[bool] = []
    function = integ.function

    def recording(sensitivity, *args, **kwargs):
        passes.append(sensitivity)
        return function(sensitivity, *args, **kwargs)

    integ.function = recording
    return passes


@pytest.fixture(scope="session")
def paraboloid_polar():
    return Formulation(paraboloid(), PolarChart())


@pytest.fixture(scope="session")
def paraboloid_bspline_polar():
    import numpy as np
    axis = np.linspace(-30, 30, 61)
    exact = paraboloid()
    return Formulation(sampled_terrain(axis, axis, sample(exact, axis, axis),
                                       name="paraboloid_bspline"), PolarChart())
