"""Exceptions raised by the planner API; the CLI turns each into one line on stderr."""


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
