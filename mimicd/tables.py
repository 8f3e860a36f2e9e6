"""The paper's tables, in markdown, from per-seed scores
(:func:`mimicd.navigation_evaluation.score`).

``table(results, env)``: ``results[method]`` holds one score per seed; every cell is the mean ±
population std over the seeds. Tables: collisions (agent / obstacle / total on the swap),
agent-agent collisions per threshold, Fréchet-EMD per agent (and over the episodes that stayed in
the scene, where some did not), episodes that left the scene, and the swap mode histogram.
The lift's (:func:`mimicd.lift_evaluation.summarize` per seed): lifts, overall successes, the
sides the successes took (pooled over seeds), time to lift, drops, box knocked, box clearance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

Results = Mapping[str, Sequence[dict]]
# The paper's collision settings of each planar scene: the agent-agent threshold, the
# obstacles (x, y, radius) and the thresholds of the sweep table
PAPER = {
    "swap": {"threshold": 2.7, "obstacles": [(10.0, 0.0, 3.9)], "sweep": (2.7, 2.25, 0.75)},
    "road": {"threshold": 0.675, "obstacles": [], "sweep": (0.75, 0.74, 0.675, 0.5625, 0.5, 0.375)},
}


def _ms(values: Sequence[float], digits: int) -> str:
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def _per_agent(title: str, values: Mapping[str, Sequence[Sequence[float]]]) -> list[str]:
    """A markdown table of one value per agent: ``values[method]`` = one list per seed."""
    n = len(next(iter(values.values()))[0])
    lines = ["", title, "", "| method | " + " | ".join(f"agent_{k}" for k in range(n)) + " |"]
    lines.append("|---|" + "---|" * n)
    for m, vs in values.items():
        lines.append(f"| {m} | " + " | ".join(_ms([v[k] for v in vs], 4) for k in range(n)) + " |")
    return lines


def _collisions(results: Results, env: str) -> list[str]:
    p = PAPER[env]
    head = (
        "| method | seeds | agent | obstacle | total |"
        if env == "swap"
        else "| method | seeds | collisions |"
    )
    episodes = next(iter(results.values()))[0]["episodes"]
    caption = (
        f"Collisions (episodes of {episodes}; mean ± std over seeds), threshold {p['threshold']}"
    )
    if p["obstacles"]:
        caption += f", obstacle radius {p['obstacles'][0][2]}"
    # episodes whose positions became NaN or infinite: a failure of their own, shown where any
    broken = any(r["collisions"].get("non_finite", 0) for rs in results.values() for r in rs)
    if broken:
        head += " non-finite |"
        caption += "; non-finite: episodes whose states became NaN or infinite (failures)"
    lines = [caption, "", head, "|" + "---|" * (head.count("|") - 1)]
    for m, rs in results.items():
        c = [r["collisions"] for r in rs]
        cells = [_ms([x["agent"] for x in c], 1)]
        if env == "swap":
            cells += [_ms([x["obstacle"] for x in c], 1), _ms([x["total"] for x in c], 1)]
        if broken:
            cells.append(_ms([x.get("non_finite", 0) for x in c], 1))
        lines.append(f"| {m} | {len(rs)} | " + " | ".join(cells) + " |")
    return lines


def _sweep(results: Results) -> list[str]:
    sweep = list(next(iter(results.values()))[0]["sweep"])
    lines = ["", "Agent-agent collisions per threshold", ""]
    lines += ["| method | " + " | ".join(sweep) + " |", "|---|" + "---|" * len(sweep)]
    for m, rs in results.items():
        lines.append(
            f"| {m} | " + " | ".join(_ms([r["sweep"][t] for r in rs], 1) for t in sweep) + " |"
        )
    return lines


def _emd(results: Results) -> list[str]:
    if not all("emd" in r for rs in results.values() for r in rs):
        return []
    title = "Fréchet-EMD to the expert set, per agent (lower is better)"
    lines = _per_agent(title, {m: [r["emd"] for r in rs] for m, rs in results.items()})
    if any("emd_in_scene" in r for rs in results.values() for r in rs):
        title = "Fréchet-EMD over the episodes that stayed in the scene, per agent"
        stayed = {m: [r.get("emd_in_scene", r["emd"]) for r in rs] for m, rs in results.items()}
        lines += _per_agent(title, stayed)
    return lines


def _left_scene(results: Results) -> list[str]:
    if not all("left_scene" in r for rs in results.values() for r in rs):
        return []
    lines = [
        "",
        "Episodes in which an agent left the scene (its window widened by its size each side)",
    ]
    lines += ["", "| method | episodes |", "|---|---|"]
    for m, rs in results.items():
        lines.append(f"| {m} | {_ms([r['left_scene'] for r in rs], 1)} |")
    return lines


def _modes(results: Results) -> list[str]:
    lines = ["", "Swap coordination modes (% of episodes, mean over seeds)", ""]
    lines += ["| method | m1 | m2 | m3 | m4 | m5 | m6 | TV to expert |", "|---|" + "---|" * 7]
    for m, rs in results.items():
        h = np.mean([r["modes"] for r in rs], axis=0) * 100
        tv = _ms([r["mode_tv"] for r in rs], 3) if "mode_tv" in rs[0] else "—"
        lines.append(f"| {m} | " + " | ".join(f"{x:.1f}" for x in h) + f" | {tv} |")
    return lines


SIDES = ("agent_0", "agent_1")  # the lift's: the side of the box the pot passed


def _ms_some(values: Sequence[float | None], digits: int = 1) -> str:
    """:func:`_ms` of the values that are not None (— where none are)."""
    v = [x for x in values if x is not None]
    return _ms(v, digits) if v else "—"


def lift_table(results: Results) -> str:
    """The lift success table: one row per method, counts of its placements per seed."""
    lines = [
        "| method | seeds | placements | lifts | overall | side agent_0 / agent_1 "
        "(% of overall) | time to lift (s) | drops | box knocked | box clearance (m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m, rs in results.items():
        won = sum(sum(r["sides"].values()) for r in rs)
        sides = [sum(r["sides"][s] for r in rs) for s in SIDES]
        share = " / ".join(f"{100 * n / won:.0f}" for n in sides) if won else "—"
        lines.append(
            f"| {m} | {len(rs)} | {rs[0]['episodes']} | {_ms_some([r['lifts'] for r in rs])} | "
            f"{_ms_some([r['overall'] for r in rs])} | {share} | "
            f"{_ms_some([r['time_to_lift'] for r in rs])} | {sum(r['drops'] for r in rs)} | "
            f"{sum(r['box_knocked'] for r in rs)} | "
            f"{_ms_some([r['box_clearance'] for r in rs], 3)} |"
        )
    return "\n".join(lines) + "\n"


def table(results: Results, env: str) -> str:
    """The planar scenes' (swap, road) markdown tables in the paper's form: ``results[method]``
    = one score per seed (the lift's: :func:`lift_table`)."""
    lines = _collisions(results, env) + _sweep(results) + _emd(results) + _left_scene(results)
    if env == "swap":
        lines += _modes(results)
    return "\n".join(lines) + "\n"
