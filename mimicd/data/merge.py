"""Merge multi-agent datasets of one task into one (e.g. teleoperated + scripted demos).

The LeRobot files (frames, episodes, tasks, videos, statistics) are merged by LeRobot's own
``aggregate_datasets``, which copies them without re-encoding any video and renumbers the
episodes and tasks. mimicd adds what it keeps beside them: the agent and scene description
(which must be the same in every source), the per-episode log (``meta/mimicd_collect.jsonl``,
renumbered, each line naming its source), and a card whose provenance lists every source's.
The result is sealed like any dataset mimicd writes.

    from mimicd.data.merge import merge_datasets
    merge_datasets(["outputs/teleop_swap", "datasets/swap_expert"], "outputs/swap_mixed")
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path

from mimicd.data import integrity
from mimicd.data.lerobot_io import CARD_META_PATH, read_log, write_card, write_log
from mimicd.data.reader import read_info
from mimicd.data.schema import DatasetError
from mimicd.data.union import same_spec


def merge_datasets(
    sources: Sequence[str | Path], out: str | Path, card: dict | None = None
) -> Path:
    """Write the episodes of ``sources`` (in that order) as one new dataset ``out``.

    ``card``: the card metadata of the result (description, provenance, license, tags);
    default, one that names the sources and carries each one's provenance.

    Raises :class:`DatasetError` before writing anything when ``out`` exists, a source is not
    a complete mimicd dataset (an interrupted one: recover it first), a source is named twice
    (the same folder, however written), or the sources' agents, frame rate, shared state,
    cameras or scene (``meta/scene.json``: environment, obstacles, bounds) differ.
    """
    from lerobot.datasets.aggregate import aggregate_datasets

    roots, out = [Path(s) for s in sources], Path(out)
    _check_sources(roots, out)
    infos = [read_info(r) for r in roots]  # a clear error for anything that does not load
    spec = same_spec(infos)
    aggregate_datasets(
        repo_ids=[f"local/{r.name}" for r in roots],
        aggr_repo_id=f"local/{out.name}",
        roots=roots,
        aggr_root=out,
    )
    spec.write_meta(out)
    provenance, offset = _merge_logs(roots, infos, out)
    tags = sorted({t for p in provenance for t in p.get("tags", [])})
    card = card or {
        "description": "Multi-agent demonstrations merged by mimicd from "
        + ", ".join(f"{p['source']} ({p['episodes']} episodes)" for p in provenance)
        + ".",
        "provenance": {"merge": [{k: v for k, v in p.items() if k != "tags"} for p in provenance]},
        "license": provenance[0].get("license"),
        "tags": [*tags, "merged"],
    }
    (out / CARD_META_PATH).write_text(json.dumps(card, indent=2) + "\n")
    write_card(out)
    integrity.seal(out)
    got = read_info(out)
    if got.num_episodes != offset:  # LeRobot's aggregation must not lose an episode
        shutil.rmtree(out)
        raise DatasetError(f"merging wrote {got.num_episodes} episodes, expected {offset}")
    return out


def _check_sources(roots: list[Path], out: Path) -> None:
    """Two or more sources, each named once, and a new folder to merge them into."""
    if len(roots) < 2:
        raise DatasetError(f"merging needs two or more datasets, got {len(roots)}")
    if out.exists():
        raise DatasetError(f"{out} already exists; merge into a new folder")
    seen: dict[Path, Path] = {}
    for r in roots:
        if (same := seen.setdefault(r.resolve(), r)) is not r:
            raise DatasetError(
                f"{r} is named twice among the sources ({same} is the same folder); each "
                "episode would be merged twice"
            )


def _merge_logs(roots: list[Path], infos, out: Path) -> tuple[list[dict], int]:
    """Write the sources' collection logs as one (episode numbers offset, each line naming its
    source); returns each source's provenance (its path, episodes and card metadata) and the
    episodes of all."""
    lines, offset, provenance = [], 0, []
    for root, info in zip(roots, infos, strict=True):
        for line in read_log(root, keep_below=info.num_episodes):
            rec = json.loads(line)
            lines.append(
                json.dumps(rec | {"episode": rec["episode"] + offset, "source": str(root)})
            )
        source_card = root / CARD_META_PATH
        meta = json.loads(source_card.read_text()) if source_card.exists() else {}
        provenance.append({"source": str(root), "episodes": info.num_episodes, **meta})
        offset += info.num_episodes
    if lines:
        write_log(out, lines)
    return provenance, offset
