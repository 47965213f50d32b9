"""Exceptions raised by the planner API; the CLI turns each into one line on stderr. And
run control: deadlines from time limits, and the interruption flag, set by the CLI's
SIGINT handler and read where control comes back from C (IPOPT's iteration callback, each
integration), since an exception raised inside a CasADi callback reaches the caller only
as a RuntimeError that a solver would absorb."""

import math
import threading
import time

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


class OutputError(PlannerError):
    """An output path that cannot be written (a directory, an unwritable folder, a full
    disk)."""


class Interrupted(PlannerError):
    """The user interrupted the run (INTERRUPTED was set)."""


def raise_if_interrupted() -> None:
    """Raise Interrupted when INTERRUPTED is set."""
    if INTERRUPTED.is_set():
        raise Interrupted("interrupted")


def deadline_of(time_limit: float | None) -> float:
    """The ``time.perf_counter()`` at which a run of ``time_limit`` seconds from now ends
    (inf without a limit); OptionError unless the limit is positive."""
    if time_limit is None:
        return math.inf
    if not time_limit > 0:
        raise OptionError(f"time_limit must be positive, got {time_limit}")
    return time.perf_counter() + time_limit


def fits(deadline: float, seconds: float) -> bool:
    """True when a step of about ``seconds`` (its last duration), started now, ends before
    ``deadline``: a step that cannot be stopped once started (an IPOPT solve's start-up, the
    value-function check) starts only then."""
    return time.perf_counter() + seconds <= deadline


def seconds_left(deadline: float) -> float | None:
    """What is left of ``deadline`` as the time limit of a solver started now: None without
    a deadline, and at least 1e-9 (the solver then stops at once) once it has passed."""
    return None if math.isinf(deadline) else max(deadline - time.perf_counter(), 1e-9)
