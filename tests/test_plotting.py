"""Figures a researcher can put in a paper (issue 16): the terrain's features in the
window, an elevation colourbar, the path drawn above the 3D surface, PDF and SVG, both
methods overlaid with their costate difference, one style per planner, and sensitivity
plots labelled by chart."""

import math

import matplotlib
import numpy as np
import pytest

from planner.api import plan
from planner.charts import CartesianChart, PolarChart
from planner.cli import main
from planner.collocation import collocate
from planner.plotting import plot_result, plot_sensitivity
from planner.problem import Formulation, Problem
from planner.scenarios import horseshoe
from planner.sensitivity import sensitivity_curve
from planner.terrain import paraboloid

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def ring():
    terrain = horseshoe()
    problem = Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), (21.5, math.pi / 4))
    return terrain, plan(terrain, chart_start=problem.start, chart_goal=problem.goal), \
        collocate(problem)


def test_the_result_figure_shows_the_ring_a_colourbar_and_the_path_on_top(ring):
    terrain, result, direct = ring
    fig = plot_result(result, terrain)
    surface3d, contour = fig.axes[0], fig.axes[1]
    # The horseshoe's ring (radius 5.5 about the origin) and its opening are in the
    # window: the whole domain, which is not much larger than the path's box.
    x0, x1 = contour.get_xlim()
    y0, y1 = contour.get_ylim()
    assert x0 <= -5.5 and x1 >= 5.5 and y0 <= -5.5 and y1 >= 5.5
    assert any(a.get_label() == "<colorbar>" for a in fig.axes)
    assert not surface3d.computed_zorder
    line = surface3d.get_lines()[0]
    assert line.get_zorder() > max(c.get_zorder() for c in surface3d.collections)
    legend = contour.get_legend()
    assert legend.get_bbox_to_anchor().y0 < contour.get_window_extent().y0   # below it
    both = plot_result(result, terrain, other=direct)
    assert "costate" in both.axes[-2].get_title() or "costate" in both.axes[-1].get_title()


@pytest.mark.parametrize("suffix, magic", [(".pdf", b"%PDF"), (".svg", b"<?xml"),
                                           (".png", b"\x89PNG")])
def test_plan_and_sweep_write_pdf_svg_and_png(tmp_path, suffix, magic):
    figure = tmp_path / f"fig{suffix}"
    assert main(["plan", "--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45",
                 "--plot", str(figure), "-q"]) == 0
    assert figure.read_bytes()[:len(magic)] == magic
    curve = tmp_path / f"curve{suffix}"
    assert main(["sweep", "--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45",
                 "--lambda", "-0.9:0.9:9", "--plot", str(curve), "-q"]) == 0
    assert curve.read_bytes()[:len(magic)] == magic


def test_sensitivity_plots_are_labelled_by_chart():
    cartesian = Problem(Formulation(paraboloid(), CartesianChart()), (0.0, 0.0), (20.0, 20.0))
    polar = Problem(Formulation(paraboloid(), PolarChart()), (1.0, 0.0), (21.5, math.pi / 4))
    lambdas = np.linspace(-0.999, 0.999, 41)
    cart_fig = plot_sensitivity(sensitivity_curve(cartesian, lambdas))
    polar_fig = plot_sensitivity(sensitivity_curve(polar, lambdas))
    assert cart_fig.axes[0].get_ylabel() == "y(x_f) - y*"
    assert polar_fig.axes[0].get_ylabel() == "theta(r_f) - theta* (deg)"
    labels = [t.get_text() for t in polar_fig.axes[0].get_legend().get_texts()]
    assert "root" in labels
