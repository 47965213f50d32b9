"""Exceptions raised by the planner API; the CLI turns each into one line on stderr. And
the interruption flag: set by the CLI's SIGINT handler, read where control comes back from
C (IPOPT's iteration callback, each integration), since an exception raised inside a
CasADi callback reaches the caller only as a RuntimeError that a solver would absorb."""

import threading

#: Set when the user asked the run to stop (Ctrl-C).
INTERRUPTED = threading.Event()


class PlannerError(Exception):
    """Base class of every error the planner raises on purpose."""


class TerrainError(PlannerError):
    """A terrain cannot be built: bad samples, bad file, bad function."""


class DomainError(PlannerError):
    """A point or a path lies outside the terrain's domain or the chart's valid region."""


class InfeasibleProblem(PlannerError):
    """The problem has no solution in the chosen chart (for example no r-monotone path)."""


class OptionError(PlannerError):
    """A solver option has a value outside its meaningful range."""


class SolverFailure(PlannerError):
    """A numerical solver failed in a way that leaves no result to report."""


class Interrupted(PlannerError):
    """The user interrupted the run (INTERRUPTED was set)."""


def raise_if_interrupted() -> None:
    """Raise Interrupted when INTERRUPTED is set."""
    if INTERRUPTED.is_set():
        raise Interrupted("interrupted")
