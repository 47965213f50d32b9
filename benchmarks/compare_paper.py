"""The paper's experiments side by side with its baselines and the exact mesh geodesic.

    python benchmarks/compare_paper.py [--quick] [--out results]

Writes results/compare.csv, results/compare.md and one figure per case (see
planner.compare); the same as ``planner compare``.
"""

import sys

from planner.cli import main

if __name__ == "__main__":
    sys.exit(main(["compare", *sys.argv[1:]]))
