"""Global search for the best certified extremal.

Local methods converge to the extremal nearest their initial guess: on symmetric obstacles
the straight line is a saddle, and between intractable regions there are many local
optima. ``plan_global`` starts from several globally informed guesses and certifies each
candidate by shooting (first order: terminal miss and dH/du; second order: no conjugate
point), returning the shortest and reporting every extremal found:

1. the default fast shooting: every winding, and the grid-graph shortest path
   (:mod:`planner.lattice`) mapped to the chart, through the Ritz and collocation warm
   starts from it, held against the straight chart line's basin (its own band scan when
   the shortest has a conjugate point);
2. Ritz solutions (:mod:`planner.ritz`) from the straight chart line bent sideways (a
   sine bump of several amplitudes, both ways), each followed by shooting from its
   costate: other homotopy classes. Each only has to find a basin: BASIN_ELEMENTS
   elements (the shooting then solves the extremal to full accuracy). (They had been
   collocations by IPOPT on 30 intervals: on the 13 cases the same extremals found, the
   search 1.2-1.6x faster.) A basin is shot from only when its Newton converged, its
   quadrature is sound (COARSE_QUADRATURE), the chart's restriction does not bind along
   it, and it is neither an extremal already certified (:func:`planner.certify.same_path`)
   nor the basin of one already shot from (the same discrete optimum within PATH_MATCH:
   on the horseshoe the 30 elements lie 3e-3 to 2e-2 rad off the extremal they lead to,
   and all four basins had been shot from, 29 and 60 integrations on figures 18 and 19).
   Newton stops near its optimum once its next iterate is one of those (``known`` of
   :func:`planner.ritz.solve`). Nor is a basin shot from whose own length exceeds the
   shortest extremal certified so far by more than BASIN_EXCESS: its extremal cannot be
   the shortest (it is reported as not solved, and why).

   Some guesses are reported and not solved. On a metric free of q
   (:meth:`Problem.metric_free_of_q`), where the geodesic of each turn is unique, none is
   solved once the default has certified winding 0's. Where the chart line through both
   ends is a mirror line of the metric (:meth:`Problem.mirror_symmetric`; Haro cases 1 and
   3), the guess bent by -a is the mirror image of the one bent by +a, and so would be its
   extremal, of the same length.

Only the winner gets the value-function check (about 10 integrations' worth).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from . import ritz
from .certify import LENGTH_TIE, PATH_MATCH, same_path, shortest
from .collocation import direct_starts
from .errors import deadline_of, seconds_left
from .integrator import IntegratorOptions
from .lattice import informed_start
from .problem import Problem
from .result import Extremal, PlanResult
from .shooting import FastOptions, shoot
from .transcription import COARSE_QUADRATURE
from .verification import with_value_gradient

#: A basin whose discrete optimum (BASIN_ELEMENTS elements) is longer than this share
#: above the shortest extremal certified so far is not shot from: the extremal it leads
#: to lies within the basin's discretization error of it (23 of the 26 basins the
#: regression set's global searches shot from were at most 0.33 % longer than the
#: shortest path certified, their quadrature checked to COARSE_QUADRATURE), so it cannot
#: be the shortest. The other three (27 % to 90 % longer: haro-2's, two horseshoe DEM
#: pairs') had each led to no certified extremal, at a shooting and a certification each
#: (a quarter of haro-2's search).
BASIN_EXCESS = 0.1
#: Why a mirrored bent guess is not solved.
MIRROR_REASON = ("the chart line through start and goal is a mirror line of the "
                 "terrain's metric, so its extremal is the mirror image of that one's, "
                 "of the same length")


def bent_guesses(problem: Problem,
                 amplitudes: tuple[float, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The straight chart line of winding 0 bent by each amplitude
    (:meth:`Problem.chart_line`)."""
    turn = problem.turns((0,))[0]
    return [problem.chart_line(turn, a) for a in amplitudes]


def basin_of(problem: Problem, guess: tuple[np.ndarray, np.ndarray], deadline: float,
             known: Callable[[np.ndarray, np.ndarray], bool] | None = None
             ) -> ritz.RitzSolution:
    """The Ritz solution from a bent guess: where it leads, for the shooting to solve;
    stopped near its optimum where that is a ``known`` path (:func:`planner.ritz.solve`)."""
    s, q = guess
    return ritz.solve(problem, problem.forward[0][1] + q[-1] - q[0], s, q,
                      elements=ritz.BASIN_ELEMENTS, deadline=deadline, known=known)


def plan_global(problem: Problem, *, amplitudes: tuple[float, ...] = (-0.6, -0.3, 0.3, 0.6),
                integrator: IntegratorOptions | None = None,
                time_limit: float | None = None) -> PlanResult:
    """The shortest certified extremal over several globally informed starts.

    ``amplitudes`` are the sideways bends of the straight-line guesses, in units of the
    state (radians in polar). ``time_limit`` (seconds) bounds the whole search: each
    solver gets what is left of it, and no bent guess starts after it.
    """
    t0 = time.perf_counter()
    deadline = deadline_of(time_limit)
    informed = informed_start(problem)
    # The default's value-function check, which mostly integrates nothing (the
    # rootfinder's last iterate carries its derivatives); the bent guesses' shootings make
    # none, and a winner among them is checked at the end.
    first = shoot(problem, FastOptions(), integrator=integrator,
                  informed=informed, time_limit=seconds_left(deadline),
                  direct=direct_starts)
    found: list[tuple[str, PlanResult]] = [("shooting", first)]
    guesses = [(a, f"bent guess {a:+g}", g) for a, g in
               zip(amplitudes, bent_guesses(problem, amplitudes), strict=True)]
    iterations, integrations = first.iterations, first.integrations
    binding = [first.message] if first.info.get("restriction_binding") else []
    unique = _unique_geodesic_found(problem, first)
    mirrored = not unique and not binding and _mirror_line(problem)
    shot_from: list[ritz.RitzSolution] = []

    def known(s: np.ndarray, q: np.ndarray) -> bool:
        """Whether q(s) is a certified extremal's path or a basin already shot from."""
        return any(same_path(problem, s, q, r.path) for _, r in found if r.converged) \
            or any(_same_optimum(problem, s, q, other) for other in shot_from)

    for amplitude, label, guess in guesses if not binding else []:
        if unique or (mirrored and amplitude < 0 and -amplitude in amplitudes):
            why = unique or (f"the mirror image of bent guess {-amplitude:+g}: "
                             f"{MIRROR_REASON}")
            found.append((label, _not_solved(problem, why)))
            continue
        if time.perf_counter() > deadline:
            found.append((label, _not_solved(problem, "the time limit was reached",
                                             time_limit_reached=True)))
            continue
        basin = basin_of(problem, guess, deadline, known)
        iterations += basin.iterations
        if basin.abandoned:
            continue
        # Shot from only when Newton converged (from a stopped IPOPT iterate, horseshoe
        # (3, 0) -> (22.5, 315), the shooting had spent 38 integrations leaving the band),
        # its quadrature agrees with the finer rule's to COARSE_QUADRATURE (forbidden:
        # coarse paths tunnelling through the walls, 10-85 % off, each shot to the same
        # extremal) and its costates are off the band edge.
        if basin.unsound(COARSE_QUADRATURE):
            continue
        bound_by = basin.binding(problem)
        if bound_by:
            binding.append(f"{label} -> Ritz: {bound_by}")
            continue
        if known(basin.s, basin.q):
            continue
        shortest_found = min((r.length for _, r in found if r.converged), default=math.inf)
        if basin.length > shortest_found * (1 + BASIN_EXCESS):
            found.append((label, _not_solved(problem, (
                f"its Ritz basin is {basin.length:.9g} long, more than {BASIN_EXCESS:.0%} "
                f"above the certified {shortest_found:.9g}: its extremal cannot be the "
                f"shortest"))))
            continue
        shot_from.append(basin)
        turn = float(basin.q[-1] - basin.q[0])
        start = _shooting_start(problem, basin, turn, deadline)
        if start is not basin:
            iterations += start.iterations
        warm = shoot(problem, FastOptions(windings=(problem.winding_of(turn),),
                                          initial_costate=start.lambda0,
                                          initial_slope=start.end_slope,
                                          initial_source="bent", informed=False, scan=False,
                                          value_gradient=False, warm_start=False),
                     integrator=integrator, informed=informed,
                     time_limit=seconds_left(deadline))
        iterations += warm.iterations
        integrations += warm.integrations
        found.append((f"{label} -> Ritz -> shooting", warm))
    return _best(problem, found, informed.length, iterations, integrations,
                 time.perf_counter() - t0, binding, deadline)


def _shooting_start(problem: Problem, basin: ritz.RitzSolution, turn: float,
                    deadline: float) -> ritz.RitzSolution:
    """The Ritz solution a basin's shooting starts from: the basin's solved again on the
    default's RITZ_ELEMENTS uniform elements, from its own nodes, whose costate and slope
    start Newton closer (haro-2's second extremal, 53.05 long: its 30-element costate
    missed the goal by 3e-4 rad and took 4 integrations of that long path, this one 6e-7
    and 2; horseshoe 19's 5 and 4). Not refined at the band edge as the default's is: on
    horseshoe 19 that solve cost more than the integration it saved. The basin's own
    where it does not converge."""
    finer = ritz.solve(problem, problem.forward[0][1] + turn, basin.s, basin.q,
                       deadline=deadline)
    return finer if finer.converged else basin


def _not_solved(problem: Problem, why: str, **info) -> PlanResult:
    """A bent guess reported and not solved, and ``why``."""
    return PlanResult("collocation", problem.chart.name, "global", False,
                      f"not solved: {why}", info=info)


def _mirror_line(problem: Problem) -> bool:
    """Whether the chart line through both ends is a mirror line of the metric over every
    q the bent guesses can reach: the whole turn about the pole (polar), or as far to each
    side as the ends are apart (cartesian)."""
    (s0, _), (s1, _) = problem.forward
    period = problem.chart.period
    return problem.mirror_symmetric(period / 2 if period else abs(s1 - s0))


def _same_optimum(problem: Problem, s: np.ndarray, q: np.ndarray,
                  other: ritz.RitzSolution) -> bool:
    """True when q at the nodes s, of a bent guess's Ritz solution, is within PATH_MATCH
    everywhere of ``other`` on the same nodes: one discrete optimum, which the shooting
    would solve alike."""
    return s.shape == other.s.shape and bool(np.all(s == other.s)) and \
        bool(np.max(np.abs(q - other.q)) < PATH_MATCH * problem.q_unit)


def _unique_geodesic_found(problem: Problem, first: PlanResult) -> str:
    """Why the bent guesses (all of winding 0) can find nothing new, or '': on a metric
    free of q the r-monotone geodesic of a turn is unique, and the default certified
    winding 0's (on the paraboloid the bent guesses' collocations had been two thirds
    of the search, only to find it again)."""
    base = problem.turns((0,))[0]
    if not problem.metric_free_of_q() or not any(
            e.converged and abs(e.turn - base) <= 1e-12 * max(1.0, abs(base))
            for e in first.extremals):
        return ""
    return ("the metric is free of the angle (a surface of revolution about the pole), "
            "where the r-monotone geodesic of each turn is unique, and the default "
            "certified that of winding 0")


def _best(problem: Problem, found, grid_length: float | None, iterations: int,
          integrations: int, elapsed: float, binding: list[str],
          deadline: float) -> PlanResult:
    """The shortest converged result of the searches, with every distinct converged
    extremal; its value-function check (its own shooting's, else one made here when it
    ends before ``deadline``)."""
    out_of_time = time.perf_counter() > deadline
    limit = {"time_limit_reached": True} if out_of_time else {}
    extremals: list[Extremal] = []
    candidates = []
    for label, result in found:
        for e in result.extremals:
            if e.converged and all(abs(e.length - k.length) > LENGTH_TIE * e.length
                                   for k in extremals if k.converged):
                extremals.append(Extremal(e.turn, e.length, e.lambda0, True,
                                          f"{label}: {e.message}", e.integrations,
                                          e.conjugate_point, e.start_source))
        if result.converged:
            candidates.append(result)
    if not candidates:
        reasons = "; ".join(f"{label}: {r.message}" for label, r in found)
        message = f"no certified extremal: {reasons}"
        if binding:
            message = f"no interior extremal: {binding[0]}"
        elif out_of_time:
            message = f"time limit reached: {message}"
        out = PlanResult("shooting", problem.chart.name, "global", False, message,
                         iterations=iterations, integrations=integrations,
                         solve_time_s=elapsed, extremals=extremals, info=dict(limit))
        out.info["grid_length"] = grid_length
        out.info["restriction_binding"] = bool(binding)
        return out
    best = shortest(candidates, lambda r: r.length, lambda r: r.info["turn"])
    if not out_of_time and best.info.get("value_gradient_check") is None:
        best = with_value_gradient(problem, best, deadline)
    best.info.update(limit)
    best.mode = "global"
    best.extremals = sorted(extremals, key=lambda e: e.length)
    best.iterations, best.integrations, best.solve_time_s = iterations, integrations, elapsed
    best.info["grid_length"] = grid_length
    best.info["candidates"] = len(found)
    return best
