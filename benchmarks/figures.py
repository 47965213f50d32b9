"""Write every figure docs/ shows, each by the command a user would run.

    python benchmarks/figures.py            # the plan and sensitivity figures (seconds)
    python benchmarks/figures.py --compare  # also the comparison's figures (minutes)

The comparison's figures come from the full ``planner compare`` run that also writes
docs/compare.md (``planner compare --out docs`` would write one figure per case; the docs
keep two).
"""

import shutil
import sys
import tempfile
from pathlib import Path

from planner.cli import main
from planner.compare import case_figure_name
from planner.scenarios import SCENARIOS

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: Each figure in docs/ and the planner command that draws it (its --plot added).
COMMANDS = {
    "plan_horseshoe_both.png": ["plan", "--terrain", "horseshoe", "--start", "1,0", "--goal",
                                "21.5,45", "--method", "both"],
    "sweep_horseshoe.png": ["sweep", "--terrain", "horseshoe", "--start", "1,0", "--goal",
                            "33,180", "--lambda", "-1:1:200"],
}
#: The figures of the full comparison the docs keep: scenario and case of each.
COMPARISON = {"compare_haro-1.png": ("haro-1", 0), "compare_forbidden.png": ("forbidden", 0)}


def write(names: list[str] | None = None, folder: Path = DOCS) -> list[Path]:
    """Run the commands of ``names`` (every one by default), writing into ``folder``."""
    written = []
    for name in names or list(COMMANDS):
        path = folder / name
        if main([*COMMANDS[name], "-q", "--plot", str(path)]) not in (0, 1):
            raise SystemExit(f"figures: {name} failed")
        written.append(path)
    return written


def write_comparison(folder: Path = DOCS) -> None:
    with tempfile.TemporaryDirectory() as out:
        if main(["compare", "-q", "--out", out]) != 0:
            raise SystemExit("figures: planner compare failed")
        for name, (scenario, case) in COMPARISON.items():
            source = case_figure_name(scenario, SCENARIOS[scenario].cases[case])
            shutil.copy(Path(out) / source, folder / name)
        shutil.copy(Path(out) / "compare.md", folder / "compare.md")


if __name__ == "__main__":
    write()
    if "--compare" in sys.argv:
        write_comparison()
