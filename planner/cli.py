"""Command line: ``planner plan ...``.

Exit status: 0 when the plan converged, 1 when the solver ran but did not converge (the
JSON still says why), 2 for bad input (one line on stderr, nothing written).
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import signal
import sys
import threading
from functools import partial

import numpy as np

from . import __version__
from .api import plan
from .charts import auto_pole, make_chart
from .collocation import CollocationOptions
from .errors import (
    INTERRUPTED,
    PlannerError,
    raise_if_interrupted,
)
from .geodesic import GeodesicOptions
from .integrator import INTEGRATORS, IntegratorOptions
from .output import (
    FIGURE_FORMATS,
    check_folder,
    check_output,
    write_comparison,
    write_figure,
    write_text,
)
from .paper import PaperOptions
from .problem import Formulation, Problem
from .readers import FILLS, KNOT_SPACING, MOBILITY_HEIGHT, load_terrain
from .result import PlanResult, json_text
from .transcription import SCHEMES
from .verification import cross_check

#: Seconds a `planner plan` solve may take unless --time-limit says otherwise.
DEFAULT_TIME_LIMIT = 300.0

EXAMPLES = """examples:
  planner plan --terrain paraboloid --start 1,0 --goal 21.5,45 --json out.json
  planner plan --terrain jacksboro --start-xy 3000,3000 --goal-xy 26000,28000
  planner plan --terrain horseshoe --start 1,0 --goal 21.5,45 --method collocation
  planner sweep --terrain horseshoe --curve --start-ray 1:11:21,0 --goal 33,180 --json -
angles on the command line are in degrees; the JSON and the Python API use radians."""


class UsageError(PlannerError):
    """Bad command-line arguments."""


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # Let values such as "-10,12" (a point) follow an option without "=".
        self._negative_number_matcher = re.compile(r"^-[\d.][\d.,:eE+-]*$")

    def error(self, message: str) -> None:  # one line, no usage dump
        raise UsageError(message)


def _pair(text: str, what: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{what} must be two numbers separated by a comma, got {text!r}") \
            from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise UsageError(f"{what} must be finite, got {text!r}")
    return a, b


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="planner", description=__doc__.splitlines()[0],
                     epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"planner {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    quiet = _Parser(add_help=False)
    quiet.add_argument("-q", "--quiet", action="store_true",
                       help="no summary line (the 'planner' logger at WARNING, not INFO)")
    p = sub.add_parser("plan", help="plan one path", parents=[quiet])
    p.add_argument("--terrain", required=True,
                   help="scenario name (paraboloid, horseshoe, forbidden, haro-1..3; "
                        "NAME:bspline; the real DEMs jacksboro, coast-mountains), FILE.npz, "
                        "FILE.asc, FILE.tif or FILE.py:FUNC")
    p.add_argument("--start", help="R,THETA_DEG (polar)")
    p.add_argument("--goal", help="R,THETA_DEG (polar)")
    p.add_argument("--start-xy", help="X,Y world point")
    p.add_argument("--goal-xy", help="X,Y world point")
    p.add_argument("--pole", help="X,Y of the polar chart's pole [0,0 for --start/--goal; "
                                  "placed automatically for --start-xy/--goal-xy]")
    p.add_argument("--formulation", choices=("polar", "cartesian", "geodesic"), default="polar",
                   help="polar (paper section 4), cartesian (section 3), or geodesic: the "
                        "unconstrained shortest path, with --start-xy/--goal-xy")
    p.add_argument("--method", choices=("shooting", "collocation", "both"), default="shooting",
                   help="indirect shooting, direct collocation (IPOPT), or both compared")
    p.add_argument("--mode", choices=("fast", "paper"), default="fast")
    p.add_argument("--search", choices=("local", "global"), default="local",
                   help="shooting: local (windings from the straight line) or global "
                        "(grid-graph and multi-start collocations certified by shooting)")
    p.add_argument("--root", choices=("table", "upper", "lower", "both"), default="table",
                   help="paper mode: root of the quadratic (table 5 by default)")
    p.add_argument("--seed", type=int, default=0, help="paper mode: seed of the restarts")
    p.add_argument("--integrator", choices=INTEGRATORS, default="cvodes")
    p.add_argument("--step", type=float, help="fixed step in s for rk/euler")
    p.add_argument("--jit", action="store_true",
                   help="compile the extremal ODE with the C compiler (falls back without)")
    p.add_argument("--intervals", type=int, default=100, help="collocation intervals N [100]")
    p.add_argument("--degree", type=int, default=3, help="collocation degree d [3]")
    p.add_argument("--scheme", choices=SCHEMES, default="legendre")
    p.add_argument("--mesh", choices=("uniform", "steep"), default="uniform")
    p.add_argument("--verbose", action="store_true", help="show IPOPT's output")
    p.add_argument("--knot-spacing", type=int,
                   help=f"grid files: one interior B-spline knot every N samples "
                        f"[{KNOT_SPACING}]")
    p.add_argument("--mobility-height", type=float,
                   help=f"grid files: elevation added where mobility = 1 [{MOBILITY_HEIGHT:g}]")
    p.add_argument("--fill", choices=FILLS,
                   help="grid files: fill NODATA cells by scipy's nearest or linear "
                        "interpolation of the valid ones [refuse them]")
    p.add_argument("--crop", action="store_true",
                   help="grid files: cut the grid to the largest rectangle free of NODATA "
                        "around the start and the goal")
    p.add_argument("--time-limit", type=float, default=DEFAULT_TIME_LIMIT,
                   help="bound the solve (shooting, collocation, both, global) to about "
                        f"SECONDS; the result says when it was reached [{DEFAULT_TIME_LIMIT:g}]")
    p.add_argument("--json", help="write the result as JSON to PATH, or - for stdout")
    p.add_argument("--plot", help="write the paper-style figure to PATH (.png, .pdf or "
                                  ".svg); with --method both, the two paths overlaid")
    w = sub.add_parser("sweep", help="a lambda(r_s) sensitivity curve, or many problems",
                       parents=[quiet])
    w.add_argument("--terrain", required=True)
    w.add_argument("--start", help="R,THETA_DEG")
    w.add_argument("--goal", help="R,THETA_DEG")
    w.add_argument("--lambda", dest="lambdas", help="LO:HI:N initial costates")
    w.add_argument("--curve", action="store_true",
                   help="lambda*(r_s) by continuation along --start-ray to --goal")
    w.add_argument("--start-ray", help="R0:R1:N,THETA_DEG: N starts from r = R0 to R1 at "
                                       "one angle (degrees), for --curve")
    w.add_argument("--pairs", help="CSV of problems: columns start_x,start_y,goal_x,goal_y "
                                   "(world points) or start_r,start_theta_deg,goal_r,"
                                   "goal_theta_deg (polar points about --pole, degrees)")
    w.add_argument("--csv", help="output CSV for --pairs")
    w.add_argument("--formulation", choices=("polar", "cartesian", "geodesic"),
                   default="polar", help="--pairs: as for plan [polar]")
    w.add_argument("--pole", help="--pairs: X,Y of the polar chart's pole [placed "
                                  "automatically for world points; 0,0 for polar ones]")
    w.add_argument("--knot-spacing", type=int,
                   help=f"--pairs on grid files: one interior B-spline knot every N "
                        f"samples [{KNOT_SPACING}]")
    w.add_argument("--method", choices=("shooting", "collocation"), default="shooting")
    w.add_argument("--workers", type=int, default=1, help="local processes [1]")
    w.add_argument("--time-limit", type=float, default=DEFAULT_TIME_LIMIT,
                   help=f"--pairs: bound each problem's solve to about SECONDS "
                        f"[{DEFAULT_TIME_LIMIT:g}]")
    w.add_argument("--scheduler", help="address of a Dask distributed scheduler")
    w.add_argument("--json", help="sensitivity curve JSON to PATH or -")
    w.add_argument("--plot", help="sensitivity curve figure PATH (.png, .pdf or .svg)")
    c = sub.add_parser("compare", help="every scenario with every planner against the "
                                       "exact mesh geodesic", parents=[quiet])
    c.add_argument("--out", default="results", help="output folder [results]")
    c.add_argument("--quick", action="store_true", help="three cases, coarser references")
    c.add_argument("--no-figures", action="store_true")
    return parser


def _points(args, chart) -> tuple[tuple[float, float], tuple[float, float]]:
    out = []
    for polar, world, what in ((args.start, args.start_xy, "start"),
                               (args.goal, args.goal_xy, "goal")):
        if (polar is None) == (world is None):
            raise UsageError(f"give exactly one of --{what} R,THETA_DEG and --{what}-xy X,Y")
        if polar is not None:
            if chart.name != "polar":
                raise UsageError(f"--{what} is polar; the cartesian formulation takes "
                                 f"--{what}-xy X,Y")
            r, th = _pair(polar, f"--{what}")
            out.append((r, math.radians(th)))
        else:
            s, q = chart.to_chart(*_pair(world, f"--{what}-xy"))
            out.append((float(s), float(q)))
    return out[0], out[1]


def _world_points(args) -> tuple[tuple[float, float], tuple[float, float]]:
    """The start and the goal as world points (x, y), however they were given."""
    chart = make_chart("polar", _pair(args.pole, "--pole") if args.pole is not None
                       else (0.0, 0.0))
    out = []
    for polar, world, what in ((args.start, args.start_xy, "start"),
                               (args.goal, args.goal_xy, "goal")):
        if world is not None:
            out.append(_pair(world, f"--{what}-xy"))
        elif polar is not None:
            r, th = _pair(polar, f"--{what}")
            out.append(tuple(float(v) for v in chart.to_world(r, math.radians(th))))
        else:
            raise UsageError(f"give exactly one of --{what} R,THETA_DEG and --{what}-xy X,Y")
    return out[0], out[1]


def run_plan(args) -> PlanResult:
    """The plan command: everything but ``--method both`` through :func:`planner.plan`."""
    if args.mobility_height is not None and not args.mobility_height >= 0:
        raise UsageError(f"--mobility-height must be >= 0, got {args.mobility_height:g}")
    if not 0 < args.time_limit < float("inf"):
        raise UsageError(f"--time-limit must be a positive number of seconds, got "
                         f"{args.time_limit:g}")
    terrain = load_terrain(args.terrain, knot_spacing=args.knot_spacing,
                           mobility_height=args.mobility_height, fill=args.fill,
                           crop=_world_points(args) if args.crop else None)
    limit = args.time_limit
    if args.formulation == "geodesic":
        if not (args.start_xy and args.goal_xy) or args.start or args.goal:
            raise UsageError("the geodesic formulation takes --start-xy X,Y and --goal-xy X,Y")
        result = plan(terrain, _pair(args.start_xy, "--start-xy"),
                      _pair(args.goal_xy, "--goal-xy"), formulation="geodesic",
                      geodesic=GeodesicOptions(intervals=args.intervals, degree=args.degree,
                                               scheme=args.scheme, verbose=args.verbose),
                      time_limit=limit)
        _emit(args, result, result.to_json(), terrain)
        return result
    if args.pole is not None:
        pole = _pair(args.pole, "--pole")
    elif args.formulation == "polar" and args.start_xy and args.goal_xy:
        pole = auto_pole(_pair(args.start_xy, "--start-xy"), _pair(args.goal_xy, "--goal-xy"))
    else:
        pole = (0.0, 0.0)
    chart = make_chart(args.formulation, pole)
    start, goal = _points(args, chart)
    integrator = IntegratorOptions(method=args.integrator, step=args.step, jit=args.jit)
    colloc = CollocationOptions(intervals=args.intervals, degree=args.degree,
                                scheme=args.scheme, mesh=args.mesh, verbose=args.verbose)
    if args.method == "both":
        problem = Problem(Formulation(terrain, chart), start, goal)
        result, direct, comparison = cross_check(problem, collocation=colloc,
                                                 integrator=integrator, time_limit=limit)
        result.info["time_limit_s"] = direct.info["time_limit_s"] = limit
        result.info["terrain"] = direct.info["terrain"] = terrain.frame()
        text = json_text({"shooting": result.to_dict(), "collocation": direct.to_dict(),
                          "comparison": comparison})
        result.converged = result.converged and direct.converged
        other = direct
    else:
        other = None
        result = plan(terrain, chart_start=start, chart_goal=goal,
                      formulation=args.formulation, pole=pole, method=args.method,
                      search=args.search, integrator=integrator,
                      shooting=PaperOptions(seed=args.seed, root=args.root)
                      if args.mode == "paper" else None,
                      collocation=colloc if args.method == "collocation" else None,
                      time_limit=limit)
        text = result.to_json()
    _emit(args, result, text, terrain, other)
    return result


def _emit(args, result: PlanResult, text: str, terrain,
          other: PlanResult | None = None) -> None:
    raise_if_interrupted()               # nothing is written after Ctrl-C
    if args.json:
        write_text(args.json, text + "\n")
    if args.plot:
        if result.path is None:
            print(f"planner: no path to plot ({result.message})", file=sys.stderr)
        else:
            from .plotting import plot_result
            write_figure(plot_result(result, terrain, other=other), args.plot)
    if args.json != "-":
        state = "converged" if result.converged else "NOT converged"
        lam = f", lambda0 {result.lambda0:.12g}" if math.isfinite(result.lambda0) else ""
        LOG.info(f"{state}: length {result.length:.12g}{lam}, "
              f"max |dH/du| {result.max_abs_dH_du:.2e}, {result.iterations} iterations, "
              f"{result.integrations} integrations, {result.solve_time_s:.3f} s; "
              f"{result.message}")


def run_sweep(args) -> int:
    from . import sensitivity, sweeps
    if args.pairs:
        if not args.csv:
            raise UsageError("--pairs needs --csv OUT.csv")
        if not 0 < args.time_limit < float("inf"):
            raise UsageError(f"--time-limit must be a positive number of seconds, got "
                             f"{args.time_limit:g}")
        pole = None if args.pole is None else _pair(args.pole, "--pole")
        tasks = sweeps.read_pairs(args.pairs, args.terrain, formulation=args.formulation,
                                  method=args.method, pole=pole, time_limit=args.time_limit)
        load = partial(load_terrain, knot_spacing=args.knot_spacing)
        load(args.terrain)                               # bad terrain: one error, now
        rows = sweeps.run_tasks(tasks, workers=args.workers, scheduler=args.scheduler,
                                load=load)
        raise_if_interrupted()
        write_text(args.csv, sweeps.rows_csv(rows))
        converged = sum(r["converged"] for r in rows)
        LOG.info(f"{converged} of {len(rows)} converged; wrote {args.csv}")
        return 0 if converged == len(rows) else 1
    ignored = [o for o, v in (("--formulation", args.formulation != "polar"),
                              ("--pole", args.pole), ("--knot-spacing", args.knot_spacing))
               if v]
    if ignored:
        raise UsageError(f"{', '.join(ignored)} appl{'ies' if len(ignored) == 1 else 'y'} "
                         f"to --pairs only")
    if args.curve:
        return _run_curve(args, sensitivity)
    if not (args.start and args.goal and args.lambdas):
        raise UsageError("a sensitivity curve needs --start, --goal and --lambda LO:HI:N "
                         "(or give --pairs FILE.csv --csv OUT.csv)")
    try:
        lo, hi, n = args.lambdas.split(":")
        lambdas = np.linspace(float(lo), float(hi), int(n))
    except ValueError:
        raise UsageError(f"--lambda must be LO:HI:N, got {args.lambdas!r}") from None
    terrain = load_terrain(args.terrain)
    (r0, t0), (r1, t1) = _pair(args.start, "--start"), _pair(args.goal, "--goal")
    problem = Problem(Formulation(terrain, make_chart("polar")), (r0, math.radians(t0)),
                      (r1, math.radians(t1)))
    curve = sensitivity.sensitivity_curve(problem, lambdas)
    raise_if_interrupted()
    if args.json:
        write_text(args.json, json_text(curve.to_dict()) + "\n")
    if args.plot:
        from .plotting import plot_sensitivity
        write_figure(plot_sensitivity(curve), args.plot)
    if args.json != "-":
        LOG.info(f"{int(curve.feasible.sum())} of {lambdas.size} costates feasible; "
              f"{len(curve.roots)} roots")
    return 0


def _run_curve(args, sensitivity) -> int:
    """``sweep --curve``: the costate curve lambda*(r_s) as JSON."""
    if not (args.start_ray and args.goal):
        raise UsageError("--curve needs --start-ray R0:R1:N,THETA_DEG and --goal R,THETA_DEG")
    try:
        span, theta = args.start_ray.split(",")
        r0, r1, n = span.split(":")
        starts = [(float(r), math.radians(float(theta)))
                  for r in np.linspace(float(r0), float(r1), int(n))]
    except ValueError:
        raise UsageError(f"--start-ray must be R0:R1:N,THETA_DEG, got {args.start_ray!r}") \
            from None
    terrain = load_terrain(args.terrain)
    r_f, t_f = _pair(args.goal, "--goal")
    curve = sensitivity.costate_curve(terrain, starts, (r_f, math.radians(t_f)))
    raise_if_interrupted()
    if args.json:
        write_text(args.json, json_text(curve.to_dict()) + "\n")
    if args.json != "-":
        solved = curve.status.count("solved")
        LOG.info(f"{solved} of {len(starts)} starts on the curve"
              + (f"; {curve.end}" if curve.end else ""))
    return 0


def run_compare(args) -> int:
    """The compare command: the output folder checked first, then every case run and
    written."""
    from .compare import run_comparison
    check_folder(args.out)
    reports = run_comparison(quick=args.quick)
    raise_if_interrupted()
    write_comparison(reports, args.out, figures=not args.no_figures)
    figures = 0 if args.no_figures else len(reports)
    LOG.info(f"wrote {args.out}/compare.csv, compare.md and {figures} figures")
    return 0


def _interrupt(signum, frame) -> None:
    """SIGINT: flag the run for the solvers (IPOPT and the integrations poll it) and raise
    KeyboardInterrupt where Python code is running."""
    INTERRUPTED.set()
    raise KeyboardInterrupt


#: The CLI's summary lines: INFO to standard output, silenced by -q (WARNING).
LOG = logging.getLogger("planner")


def _log_to_stdout(quiet: bool) -> None:
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("%(message)s"))
    LOG.handlers[:] = [handler]
    LOG.setLevel(logging.WARNING if quiet else logging.INFO)
    LOG.propagate = False


def _interrupted() -> int:
    print("planner: interrupted", file=sys.stderr)
    return 130


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _interrupt)
    if not argv:
        sys.stderr.write(build_parser().format_usage() + "run 'planner -h' for the "
                         "commands and examples\n")
        return 2
    try:
        args = build_parser().parse_args(argv)
        _log_to_stdout(getattr(args, "quiet", False))
        if args.command == "compare":
            return run_compare(args)
        if args.plot and not args.plot.lower().endswith(FIGURE_FORMATS):
            raise UsageError(f"--plot must name a {', '.join(FIGURE_FORMATS)} file")
        # Every output path is checked before any solving: nothing is left half-done.
        for output in (args.json, args.plot, getattr(args, "csv", None)):
            if output and output != "-":
                check_output(output)
        if args.command == "sweep":
            return run_sweep(args)
        result = run_plan(args)
    except KeyboardInterrupt:
        return _interrupted()
    except Exception as exc:
        # Interrupted, or what a KeyboardInterrupt raised inside a CasADi call came back as.
        if INTERRUPTED.is_set():
            return _interrupted()
        if isinstance(exc, PlannerError):
            print(f"planner: error: {exc}", file=sys.stderr)
            return 2
        raise
    if INTERRUPTED.is_set():
        return _interrupted()
    return 0 if result.converged else 1


if __name__ == "__main__":
    sys.exit(main())
