"""What a mimicd-collected dataset records of how it was made: its collection's provenance (in
the dataset card), whether a teleop session or a scripted expert made it, and the environment
seeds it used (in ``meta/mimicd_collect.jsonl``).

Readers of a dataset need these without the collector: the lift scene takes its episode
length from them, the lift evaluation checks its placements against the demos' seeds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mimicd.data.lerobot_io import LOG_PATH


def episode_seed(seed: int, episode: int, attempt: int) -> int:
    """The seed of attempt ``attempt`` of episode ``episode`` in a run with base ``seed``."""
    return int(np.random.SeedSequence([seed, episode, attempt]).generate_state(1)[0])


def collect_provenance(root: str | Path) -> dict:
    """What the card of a collected dataset records of its collection (env, seed, the scene and
    expert config, ...); empty for a dataset mimicd did not collect."""
    card = Path(root) / "meta/mimicd_card.json"
    meta = json.loads(card.read_text()) if card.exists() else {}
    return meta.get("provenance", {}).get("collect", {})


def collected_seeds(root: str | Path) -> set[int]:
    """Every environment seed a collected dataset used: each episode's recorded seed and the
    seeds of its rejected attempts before it (from ``meta/mimicd_collect.jsonl`` and the base
    seed in the card). Empty for a dataset mimicd did not collect."""
    root = Path(root)
    path = root / LOG_PATH
    if not path.exists():
        return set()
    made_with = collect_provenance(root)
    base, group = made_with.get("seed"), made_with.get("start_group", 1)
    seeds = set()
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        rec = json.loads(line)
        seeds.add(int(rec["seed"]))
        if base is not None:
            start = rec["episode"] // group
            seeds.update(episode_seed(base, start, a) for a in range(rec["attempts"]))
    return seeds


TELEOP_GENERATOR = "teleop"  # a teleop session's generator: "teleop (<device>)"


def is_teleoperated(provenance: dict) -> bool:
    """Whether a collection's provenance (:func:`collect_provenance`) is a teleop session's
    (``recipes/teleop.py``) rather than a scripted expert's."""
    return str(provenance.get("generator", "")).startswith(TELEOP_GENERATOR)


def check_resumed_kind(out: Path, provenance: dict, teleoperated: bool) -> None:
    """Refuse to resume a collection of the other kind: teleoperated and scripted episodes
    stay in datasets of their own. A dataset mimicd did not collect (no provenance) passes."""
    if not provenance or is_teleoperated(provenance) == teleoperated:
        return
    held, adding = ("scripted", "teleoperated") if teleoperated else ("teleoperated", "scripted")
    raise ValueError(
        f"{out} holds {held} episodes ({provenance.get('generator')}); {adding} episodes go "
        "to a dataset of their own (recipes/merge.py combines the two)"
    )
