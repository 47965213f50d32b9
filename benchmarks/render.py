"""Render benchmarks/results/*.json as the Markdown tables docs/benchmarks.md shows.

    python benchmarks/render.py [--quick] > benchmarks/results/README.md
    python benchmarks/render.py --before-after     # docs/benchmarks.md's table of issue 12
    python benchmarks/render.py --peers            # docs/benchmarks.md's peer table
    python benchmarks/render.py --docs             # rewrite the docs' blocks

The docs quote no figure by hand: every measured figure in README.md and docs/*.md sits
between ``<!-- render.py NAME -->`` and ``<!-- /render.py -->``, a block of lines or a few
words inside a sentence, that :func:`docs_blocks` renders from these files or from the
comparison table `planner compare` writes (docs/compare.md); tests/test_docs.py checks that
the committed blocks are the rendering.
"""

import json
import re
import sys
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
ROOT = Path(__file__).resolve().parents[1]
#: Every file whose figures are rendered.
DOCS = [ROOT / "README.md", *sorted(set((ROOT / "docs").glob("*.md"))
                                     - {ROOT / "docs" / "compare.md"})]
#: The comparison table `planner compare --out docs` writes (the full run, not --quick).
COMPARISON = ROOT / "docs" / "compare.md"
#: A rendered block: its name, then the figures, on lines of their own or inline.
BLOCK = re.compile(r"(<!-- render\.py (\S+) -->\n?)(.*?)(\n?<!-- /render\.py -->)", re.S)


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


def _load(name: str) -> dict:
    return json.loads((RESULTS / f"{name}.json").read_text())


def _span(values, fmt: str = ".2g", unit: str = "") -> str:
    """'a to b' (or 'a' when they agree) of the smallest and largest value."""
    lo, hi = min(values), max(values)
    a, b = f"{lo:{fmt}}", f"{hi:{fmt}}"
    return f"{a}{unit}" if a == b else f"{a} to {b}{unit}"


def headlines() -> str:
    """The figures docs/benchmarks.md quotes, one bullet per benchmark file, each naming
    its file and date."""
    out = []
    acc = {n: _load(f"accuracy_{n}") for n in ("paraboloid", "quarter-paraboloid",
                                                "gaussian-hill")}
    out.append(
        "- Surfaces of revolution against Clairaut (`accuracy_*`, "
        f"{acc['paraboloid']['date']}, {acc['paraboloid']['pairs']} seeded pairs each on "
        "the paraboloid, 0.25 r^2 and the Gaussian hill): largest relative length error of "
        "shooting " + ", ".join(f"{a['shooting_rel_length_error']['max']:.1e}"
                                for a in acc.values())
        + ", of collocation " + ", ".join(f"{a['collocation_rel_length_error']['max']:.1e}"
                                          for a in acc.values())
        + "; the geodesic within " + ", ".join(
            f"{max(abs(a['geodesic_rel_diff']['min']), abs(a['geodesic_rel_diff']['max'])):.1e}"
            for a in acc.values()) + ".")
    hill = _load("bspline_gaussian-hill")
    out.append(
        f"- B-spline fits of the Gaussian hill (`bspline_gaussian-hill`, {hill['date']}): "
        "for " + ", ".join(str(r["samples"]) for r in hill["rows"]) + " samples per axis "
        "the fit error is " + ", ".join(f"{r['max_fit_error']:.1e}" for r in hill["rows"])
        + " and the length error " + ", ".join(f"{r['rel_length_error']:.1e}"
                                               for r in hill["rows"]) + ".")
    spline = _load("speed_bspline")
    rows = spline["rows"]
    out.append(
        f"- The 161^2 horseshoe B-spline DEM against the analytic horseshoe, default plan "
        f"(1, 0) -> (21.5, 45 deg) (`speed_bspline`, {spline['date']}): "
        f"{spline['bspline_over_analytic_time']:.2f}x its time "
        f"({rows['horseshoe:bspline']['time_s']:.3f} s against "
        f"{rows['horseshoe']['time_s']:.3f} s), {rows['horseshoe:bspline']['integrations']} "
        f"integrations against {rows['horseshoe']['integrations']}.")
    shooting = _load("speed_shooting")
    r = shooting["rows"]
    returned = [x["integrations_returned_winding"] for x in r]
    out.append(
        f"- Fast shooting on the paraboloid's four figures (`speed_shooting`, "
        f"{shooting['date']}): {_span(returned, 'd')} "
        f"integration{'' if max(returned) == 1 else 's'} on the returned winding, "
        f"{_span([x['integrations'] for x in r], 'd')} "
        f"in all (every winding), the whole solve "
        f"{_span([x['time_over_one_integration'] for x in r], '.0f')} single-integration "
        f"times; paper mode {_span([x['paper_over_fast_time'] for x in r], '.2g')} times "
        f"fast mode's.")
    peers = _load("peers")
    faster = [x for x in peers["rows"] if (x.get("solve_bvp@1e-09") or {}).get("time_s")
              is not None and x["solve_bvp@1e-09"]["time_s"] < x["planner_s"]]
    out.append(
        f"- Against the peers at 1e-9 (`peers`, {peers['date']}): solve_bvp from the grid "
        f"path is faster than the default on {len(faster)} of {len(peers['rows'])} cases "
        "(table below).")
    for name in ("jacksboro", "coast_mountains"):
        d = _load(name)
        planners = {x["planner"]: x for x in d["planners"]}
        polar = [x for k, x in planners.items() if k.startswith("polar")]
        out.append(
            f"- `{name}` ({d['date']}), ({d['start'][0]:g}, {d['start'][1]:g}) -> "
            f"({d['goal'][0]:g}, {d['goal'][1]:g}): the geodesic "
            f"{planners['geodesic']['length_m']:.3f} m in {planners['geodesic']['time_s']:.2f} "
            "s; " + "; ".join(
                f"{x['planner']} {x['rel_diff_geodesic']:+.1e} relative in "
                f"{x['time_s']:.2f} s" for x in polar)
            + f"; the grid graph {planners['grid_graph']['rel_diff_geodesic']:+.1e}; the "
            "exact mesh geodesic at " + ", ".join(f"{m['spacing_m']:g}"
                                                  for m in d["mesh_geodesic"])
            + " m: " + ", ".join(f"{m['length_m']:.2f}" for m in d["mesh_geodesic"])
            + " m.")
    colloc = _load("speed_collocation")
    rows = colloc["rows"]
    out.append(
        f"- Collocation, `plan(method=\"collocation\")` (`speed_collocation`, "
        f"{colloc['date']}): the horseshoe (1, 0) -> (21.5, 45 deg) "
        f"{rows['horseshoe']['first_call_s']:.2f} s on its first call, "
        f"{rows['horseshoe']['warm_s']:.3f} s warm, {rows['horseshoe']['ipopt_iterations']} "
        f"IPOPT iterations in all; haro-1 {rows['haro-1']['first_call_s']:.2f} s on its first "
        f"call, {rows['haro-1']['warm_s']:.3f} s warm.")
    sweep = _load("speed_sweep")
    slowest = sweep["slowest"][0]
    verdict = "converged" if slowest["converged"] == "True" else \
        f"not converged: {slowest['message'].split(':')[0]}"
    out.append(
        f"- `planner sweep --pairs` on horseshoe:bspline (`speed_sweep`, {sweep['date']}): "
        f"{sweep['pairs']} seeded random world pairs with `--workers {sweep['workers']}` in "
        f"{sweep['wall_s']:.1f} s end to end; {sweep['converged']} converged, the median "
        f"pair {sweep['median_solve_s']:.2f} s, the slowest {slowest['solve_time_s']:.1f} s "
        f"({slowest['integrations']} integrations, {verdict}).")
    dems = _load("random_dems")
    reversals = [r["geodesic_r_reversal"] for r in dems["rows"]
                 if r["default_status"] == 2 and r["geodesic_r_reversal"] is not None]
    out.append(
        f"- Random DEMs nobody tuned for (`random_dems`, {dems['date']}; "
        "`planner.scenarios.random_dem`, two seeded Gaussian fields): on "
        f"{dems['pairs']} seeded pairs the default converges on {dems['default_converged']} "
        f"and reports the polar restriction binding on {dems['default_binding']}, the "
        f"geodesic formulation converges on {dems['geodesic_converged']}; where both "
        f"converge ({dems['both_converged']} pairs) they agree within "
        f"{dems['largest_rel_diff']:.1e}" + (
            "; where the default reports the binding the geodesic's path reverses r about "
            f"the default's pole by {_span(reversals, '.2g')}" if reversals else "") + ".")
    pair = _load("jacksboro_pairs")["pairs"][0]
    if "polar_warm_s" in pair:
        out.append(
            f"- Jacksboro ({pair['start'][0]:g}, {pair['start'][1]:g}) -> ({pair['goal'][0]:g}, "
            f"{pair['goal'][1]:g}) warm (`jacksboro_pairs`): the polar default "
            f"{pair['polar_warm_s']:.2f} s, the geodesic {pair['geodesic_warm_s']:.2f} s (best "
            f"of three), agreeing to {pair['rel_diff']:.0e} relative.")
    scaling = _load("scaling")
    b = scaling["bspline"]
    out.append(
        f"- Scaling (`scaling`, {scaling['date']}): a plan on B-spline fits of "
        f"{b[0]['samples']}^2 to {b[-1]['samples']}^2 samples takes {b[0]['time_s']:.2f} to "
        f"{b[-1]['time_s']:.2f} s (fit and build once: {b[0]['fit_and_build_s']:.2f} to "
        f"{b[-1]['fit_and_build_s']:.2f} s); collocation "
        f"{scaling['collocation'][0]['time_s']:.2f} s at "
        f"{scaling['collocation'][0]['intervals']} intervals to "
        f"{scaling['collocation'][-1]['time_s']:.2f} s at "
        f"{scaling['collocation'][-1]['intervals']}.")
    steps = _load("speed_steps")
    last = {x["samples"]: x for x in steps["rows"]}          # each size's last change
    out.append(
        f"- What each integrator change bought (`speed_steps`, {steps['date']}): from BDF "
        "with coupled tolerances to Adams, the second sensitivity pass and the compiled "
        "right-hand side, " + ", ".join(f"{x['over_bdf']:.0f}x at {n}^2 samples"
                                        for n, x in last.items()) + ".")
    jit = _load("speed_jit")
    out.append(
        f"- Compiled right-hand side (`speed_jit`, {jit['date']}): " + ", ".join(
            f"{x['speedup']:.2f}x on {x['terrain']}" for x in jit["rows"])
        + " per solve, for " + _span([x["first_solve_with_compile_s"] - x["first_solve_s"]
                                      for x in jit["rows"]], ".1f", " s")
        + " of compilation once.")
    return "\n".join(out)


def _compared(scenario: str, goal: str, method: str = "shooting-fast") -> float:
    """A method's length on one case of the comparison table (docs/compare.md)."""
    for line in COMPARISON.read_text().splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == scenario and cells[2].endswith(f"-> {goal}") and cells[3] == method:
            return float(cells[6])
    raise KeyError((scenario, goal, method))


def _scenario_row(case: str) -> dict:
    return next(r for r in _load("scenarios")["rows"] if r["case"] == case)


def _overruns() -> list[dict]:
    """Every run of the time-limit benchmark, with its case."""
    return [{"case": case, **run} for case, v in _load("time_limits").items()
            if isinstance(v, dict) for run in v["runs"]]


def _worst_overrun() -> str:
    """The largest overrun, rounded up to the hundredth of a second the docs quote."""
    import math
    return f"{math.ceil(max(r['overrun_s'] for r in _overruns()) * 100) / 100:.2f} s"


def _overrun_in_integrations() -> str:
    """The largest overrun on each terrain, in integrations on that terrain (the
    benchmark's unit: the larger of one across the terrain and one of the planned path)."""
    worst = {}
    for r in _overruns():
        terrain = r["case"].split(", ")[1].split()[0].replace("jacksboro", "Jacksboro")
        worst[terrain] = max(worst.get(terrain, 0.0), r["overrun_in_integrations"])
    quoted = [f"{v:.1f} of {k}" for k, v in sorted(worst.items(), key=lambda kv: -kv[1])]
    return quoted[0].replace(" of ", " integrations of ", 1) + "".join(
        f", {q}" for q in quoted[1:])


def _jacksboro_against_mesh() -> str:
    """The geodesic's relative difference from the mesh geodesics' Richardson limit."""
    from planner.baselines import richardson
    d = _load("jacksboro")
    limit = richardson([m["length_m"] for m in d["mesh_geodesic"]],
                       [m["spacing_m"] for m in d["mesh_geodesic"]])
    geodesic = next(x for x in d["planners"] if x["planner"] == "geodesic")["length_m"]
    return f"{abs(geodesic - limit) / limit:.0e}"


def _geodesic_against_polar() -> str:
    """The largest relative difference of the geodesic from polar shooting on the
    paraboloid's figures (r-monotone geodesics)."""
    rows = [r for r in _load("scenarios")["rows"] if r["case"].startswith("paraboloid")]
    return f"{max(abs(r['polar_minus_geodesic_rel']) for r in rows):.0e}"


def _memory(block: str, key: str, fmt: str = ".1f") -> str:
    return f"{_load('memory')[block][key]:{fmt}} MB"


def _coast_distortion() -> str:
    return re.search(r"scale distortion (\S+)\)", _load("coast_mountains")["crs"]).group(1)


def _forbidden_geodesic() -> str:
    row = _scenario_row("forbidden 21 (5, 45)->(31, 180)")
    return f"{row['geodesic']:.4f}; the mesh geodesics' limit {row['mesh_limit']:.4f}"


#: The figures the docs quote inside their sentences, by block name.
FIGURES = {
    "time-limit-overrun": _worst_overrun,
    "time-limit-integrations": _overrun_in_integrations,
    "memory-same-terrain": lambda: _memory("same_terrain", "growth_mb"),
    "memory-fresh-terrain": lambda: _memory("fresh_terrain_each_call", "growth_after_trim_mb"),
    "memory-fresh-terrain-untrimmed": lambda: _memory("fresh_terrain_each_call",
                                                      "growth_mb", ".0f"),
    "jacksboro-against-mesh": _jacksboro_against_mesh,
    "geodesic-against-polar": _geodesic_against_polar,
    "coast-distortion": _coast_distortion,
    "forbidden-geodesic": _forbidden_geodesic,
    "forbidden-variant": lambda: f"{_compared('forbidden', '(31, 100)'):.4f}",
    "haro-around": lambda: (f"{_compared('haro-1', '(45, 0)'):.3f} and "
                            f"{_compared('haro-3', '(45, 0)'):.3f}"),
}


def docs_blocks(text: str) -> str:
    """``text`` (one of :data:`DOCS`) with every generated block rendered afresh."""
    render = {"headlines": headlines, "before-after": before_after, "peers": peers, **FIGURES}
    return BLOCK.sub(lambda m: m.group(1) + render[m.group(2)]() + m.group(4), text)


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
    elif "--docs" in sys.argv:
        for doc in DOCS:
            doc.write_text(docs_blocks(doc.read_text()))
    else:
        print(main("--quick" in sys.argv))
