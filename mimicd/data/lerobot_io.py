"""The LeRobot side of writing: the dataset class, one episode, the card, and recovery.

:class:`~mimicd.data.writer.MultiAgentDatasetWriter` validates everything before it reaches these
functions; :func:`recover` completes a writing session that was killed (the journal of
:mod:`mimicd.data.journal`), through the same episode writer.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mimicd import keys
from mimicd.data import integrity, journal
from mimicd.data.schema import DatasetError, DatasetSpec

log = logging.getLogger(__name__)
CARD_META_PATH = "meta/mimicd_card.json"
# one JSON line per episode (its seed, attempts, task, score), beside the data of a dataset
# mimicd collected or recorded (mimicd.collect, mimicd.teleop)
LOG_PATH = "meta/mimicd_collect.jsonl"


def lerobot_dataset():
    """LeRobot's ``LeRobotDataset`` class, offline and without progress bars."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local folders never need the Hub
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    datasets.disable_progress_bars()
    return LeRobotDataset


@contextlib.contextmanager
def no_image_embedding():
    """Skip LeRobot's per-row image embedding pass, the identity for image-free datasets.

    ``DatasetWriter._save_episode_data`` maps ``embed_table_storage`` over the episode row by row
    (most of ``save_episode``'s time); mimicd datasets hold only float features, for which that
    pass returns its input unchanged (timings in ``benchmarks/README.md``).
    """
    from lerobot.datasets import dataset_writer

    original = dataset_writer.embed_images
    dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = original


def write_episode(ds, arrays: Mapping[str, np.ndarray], task: str) -> None:
    """Hand one validated episode ``{feature: (T, D) float32}`` to an open LeRobotDataset."""
    n = len(next(iter(arrays.values())))
    for t in range(n):
        frame = {k: v[t] for k, v in arrays.items()}
        frame["task"] = task
        ds.add_frame(frame)
    with no_image_embedding():
        ds.save_episode()


def recover(root: str | Path, repo_id: str | None = None) -> int:
    """Complete an interrupted writing session at ``root``; return the episodes replayed.

    Does nothing (returns 0) when the dataset was closed cleanly.
    """
    root = Path(root)
    if not journal.is_interrupted(root):
        return 0
    pid = journal.writer_pid(root)
    if pid is not None:
        raise DatasetError(
            f"{root} is being written by process {pid}; open it once that writer has closed"
        )
    LeRobotDataset = lerobot_dataset()
    journal.restore_snapshot(root)
    episodes = journal.journaled(root)
    ds = LeRobotDataset.resume(repo_id or f"local/{root.name}", root=root)
    for index, arrays, task in episodes:
        if index != ds.meta.total_episodes:
            raise DatasetError(
                f"{journal.session_dir(root)}: journal holds episode {index} but the dataset has "
                f"{ds.meta.total_episodes} complete episodes; the journal is inconsistent"
            )
        write_episode(ds, arrays, task)
    ds.finalize()
    write_card(root)
    integrity.seal(root)
    journal.end(root)
    log.warning("recovered %s: replayed %d journaled episode(s)", root, len(episodes))
    return len(episodes)


def card_fields(root: Path) -> dict:
    """The keyword arguments of LeRobot's ``create_lerobot_dataset_card`` for the dataset at
    ``root`` (all but ``dataset_info`` and ``repo_id``): tags, license, paper and a description
    with its agents, tasks and provenance. The local card and a Hub push use the same ones."""
    card_meta = (
        json.loads((root / CARD_META_PATH).read_text()) if (root / CARD_META_PATH).exists() else {}
    )
    spec = DatasetSpec.read(root)
    lines = [card_meta.get("description", "A multi-agent dataset written by mimicd."), ""]
    lines.append("Agents (one frame = all agents at one time step):")
    for a in spec.agents:
        feats = ", ".join(
            f"`{keys.agent_feature(k, a.name)}` {list(v)}" for k, v in a.feature_names().items()
        )
        lines.append(f"- **{a.name}**: {feats}")
    if spec.environment_state_names:
        lines.append(
            f"- shared: `{keys.FEATURE_ENVIRONMENT_STATE}` {list(spec.environment_state_names)}"
        )
    provenance = card_meta.get("provenance")
    if provenance:
        lines += ["", "### Provenance", "", "```json", json.dumps(provenance, indent=2), "```"]
    return {
        "tags": ["mimicd", "multi-agent", *card_meta.get("tags", [])],
        "dataset_description": "\n".join(lines),
        "license": card_meta.get("license"),
        "paper": card_meta.get("paper"),
    }


def write_card(root: Path) -> None:
    """Write ``<root>/README.md``: LeRobot's card plus agents, tasks and provenance."""
    from lerobot.datasets.io_utils import load_info
    from lerobot.datasets.utils import create_lerobot_dataset_card

    card = create_lerobot_dataset_card(dataset_info=load_info(root), **card_fields(root))
    card.save(root / "README.md")


def read_log(root: Path, keep_below: int) -> list[str]:
    """The per-episode log lines of a dataset (:data:`LOG_PATH`), those of the episodes below
    ``keep_below`` (a line past the data is left by an interrupted write)."""
    path = Path(root) / LOG_PATH
    if not path.exists():
        return []
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    return [ln for ln in lines if json.loads(ln)["episode"] < keep_below]


def write_log(root: Path, lines: list[str]) -> None:
    """Replace the per-episode log with ``lines`` (atomically)."""
    tmp = Path(root) / (LOG_PATH + ".tmp")
    tmp.write_text("".join(ln + "\n" for ln in lines))
    tmp.replace(Path(root) / LOG_PATH)
