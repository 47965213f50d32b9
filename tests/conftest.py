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


@pytest.fixture(scope="session")
def discs_dem():
    """A random DEM (relief about +-11) with two intractable discs of mobility, 60 high
    with edges 0.8 wide (paper section 1): a terrain nobody tuned for."""
    import casadi as ca

    from planner.scenarios import random_dem
    from planner.terrain import with_mobility

    def mobility(x, y):
        d1 = ca.sqrt((x - 30) ** 2 + (y - 34) ** 2)
        d2 = ca.sqrt((x - 18) ** 2 + (y - 16) ** 2)
        return 1 / (1 + ca.exp((d1 - 7) / 0.8)) + 1 / (1 + ca.exp((d2 - 5) / 0.8))
    return with_mobility(random_dem(7, 3.0, 30.0), mobility, 60.0)


@pytest.fixture(scope="session")
def cliff():
    """A cliff 0.3 wide that winds across the square, z = 4 tanh((x - 10 + 1.5 sin(y/2)) /
    0.3), and a hill beyond it: the x-monotone restriction binds for many pairs across it,
    on meshes that do not resolve the cliff."""
    import casadi as ca

    from planner.terrain import from_function

    return from_function(lambda x, y: 4 * ca.tanh((x - 10 + 1.5 * ca.sin(y / 2)) / 0.3)
                         + 3 * ca.exp(-((x - 14) ** 2 + (y - 8) ** 2) / 4),
                         (0, 20, 0, 20), name="cliff")
