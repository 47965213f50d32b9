"""Render benchmarks/results/*.json as the Markdown tables the README shows.

    python benchmarks/render.py [--quick] > benchmarks/results/README.md
"""

import json
import sys
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def main(quick: bool) -> str:
    files = sorted(RESULTS.glob("*.quick.json" if quick else "*[!k].json"))
    out = []
    for f in files:
        data = json.loads(f.read_text())
        out.append(f"### {data['benchmark']} ({data['machine']}, {data['date']}"
                   f"{', quick' if data['quick'] else ''})\n")
        rows = data.get("rows")
        if rows:
            keys = list(rows[0])
            out.append("| " + " | ".join(keys) + " |")
            out.append("|" + "---|" * len(keys))
            for r in rows:
                out.append("| " + " | ".join(_fmt(r[k]) for k in keys) + " |")
        else:
            for k, v in data.items():
                if k not in ("benchmark", "quick", "date", "machine"):
                    out.append(f"- {k}: {_fmt(v)}")
        out.append("")
    return "\n".join(out)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items()) + "}"
    return str(v)


if __name__ == "__main__":
    print(main("--quick" in sys.argv))
