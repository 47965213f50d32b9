"""Render benchmarks/results/*.json as the Markdown tables docs/benchmarks.md shows.

    python benchmarks/render.py [--quick] > benchmarks/results/README.md
    python benchmarks/render.py --before-after     # docs/benchmarks.md's table of issue 12
    python benchmarks/render.py --peers            # docs/benchmarks.md's peer table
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
        if isinstance(rows, dict):                    # rows by name
            rows = [{"name": name, **row} for name, row in rows.items()]
        if rows:
            keys = list(dict.fromkeys(k for r in rows for k in r))   # every row's keys
            out.append("| " + " | ".join(keys) + " |")
            out.append("|" + "---|" * len(keys))
            for r in rows:
                out.append("| " + " | ".join(_fmt(r[k]) if k in r else "-" for k in keys)
                           + " |")
        else:
            for k, v in data.items():
                if k not in ("benchmark", "quick", "date", "machine"):
                    out.append(f"- {k}: {_fmt(v)}")
        out.append("")
    return "\n".join(out)


def before_after() -> str:
    """The 13 comparison cases before this round and now: length (and time) of the
    default, collocation and the global search, and which start won now."""
    data = json.loads((RESULTS / "default_is_best.json").read_text())

    def cell(run: dict | None, source: bool) -> str:
        if run is None:
            return "-"
        if not run["converged"]:
            what = "binding reported" if run.get("restriction_binding") else "fails"
            return f"{what} ({run['time_s']:.2f} s)"
        note = "" if run.get("minimum", "yes") == "yes" else ", conjugate point"
        won = f", {run['start_source']}" if source and run.get("start_source") else ""
        return f"{run['length']:.6f} ({run['time_s']:.2f} s{won}{note})"

    out = ["| case | before: default | before: collocation | before: global "
           "| now: default | now: collocation | now: global (x default) |",
           "|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        case = f"{r['scenario']} {r['figure']}"
        before = [cell(r["before"][m], False) for m in ("default", "collocation", "global")]
        now = [cell(r[m], True) for m in ("default", "collocation")]
        g = r["global"]
        now.append(f"{g['length']:.6f} ({r['global_over_default']:.1f}x)" if g["converged"]
                   else f"binding reported ({r['global_over_default']:.1f}x)"
                   if g["restriction_binding"] else f"fails ({r['global_over_default']:.1f}x)")
        out.append(f"| {case} | " + " | ".join(before + now) + " |")
    return "\n".join(out)


def peers() -> str:
    """The default against solve_bvp and Opti at 1e-9 (results/peers.json): seconds, and
    each peer's time over the default's."""
    data = json.loads((RESULTS / "peers.json").read_text())

    def cell(run: dict | None, ours: float) -> str:
        if run is None or run["time_s"] is None:
            return "-" if run is None else "not reached"
        return f"{run['time_s']:.3f} ({run['time_s'] / ours:.2f}x)"

    out = ["| case | default (s) | one winding (s) | solve_bvp | Opti Hermite-Simpson "
           "| Opti trapezoid |", "|---|---|---|---|---|---|"]
    for r in data["rows"]:
        ours = r["planner_s"]
        bare = "-" if r["planner_one_winding_s"] is None else \
            f"{r['planner_one_winding_s']:.3f}"
        out.append(f"| {r['scenario']} {r['figure']} | {ours:.3f} | {bare} | "
                   + " | ".join(cell(r.get(f"{peer}@1e-09"), ours) for peer in
                                ("solve_bvp", "opti_hermite-simpson", "opti_trapezoid"))
                   + " |")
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
    if "--before-after" in sys.argv:
        print(before_after())
    elif "--peers" in sys.argv:
        print(peers())
    else:
        print(main("--quick" in sys.argv))
