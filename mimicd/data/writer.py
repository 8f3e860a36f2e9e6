"""Write multi-agent demonstrations as a LeRobot v3.0 dataset (DESIGN.md §3), crash-safely.

    spec = DatasetSpec(agents=(AgentSpec("agent_0", ("x", "y"), ("x", "y")), ...), fps=10)
    with MultiAgentDatasetWriter.create("datasets/my_swap", spec, tasks=["mode_1", ...]) as w:
        for t in range(T):
            w.add_frame(state={"agent_0": s0, ...}, action={"agent_0": a0, ...})
        w.save_episode(task="mode_1")

One frame holds every agent at one time step. Everything is validated before it reaches LeRobot
(float32 only, fixed dims, finite values, every agent present, episodes of at least 2 frames), so a
bad frame raises a :class:`DatasetError` naming the episode, frame and feature, and leaves the
episodes already written untouched. A writer killed at any point leaves every completed episode
recoverable (see :mod:`mimicd.data.journal`); :meth:`MultiAgentDatasetWriter.resume` and
:func:`mimicd.data.load` recover automatically and episode indices continue without gap.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from mimicd import keys
from mimicd.data import journal
from mimicd.data.schema import DatasetError, DatasetSpec
from mimicd.data.validate import check_array, check_per_agent, where

log = logging.getLogger(__name__)
CARD_META_PATH = "meta/mimicd_card.json"


def _lerobot():
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local folders never need the Hub
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    datasets.disable_progress_bars()
    return LeRobotDataset


@contextlib.contextmanager
def _no_image_embedding():
    """Skip LeRobot's per-row image embedding pass, the identity for image-free datasets.

    ``DatasetWriter._save_episode_data`` maps ``embed_table_storage`` over the episode row by row
    (2.5 ms a frame, 85 % of ``save_episode``); mimicd datasets hold only float features, for
    which that pass returns its input unchanged. Measured: 0.17 s -> 0.03 s per 100-frame episode.
    """
    from lerobot.datasets import dataset_writer

    original = dataset_writer.embed_images
    dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = original


def _write_episode(ds, arrays: Mapping[str, np.ndarray], task: str) -> None:
    """Hand one validated episode ``{feature: (T, D) float32}`` to an open LeRobotDataset."""
    n = len(next(iter(arrays.values())))
    for t in range(n):
        frame = {k: v[t] for k, v in arrays.items()}
        frame["task"] = task
        ds.add_frame(frame)
    with _no_image_embedding():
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
    LeRobotDataset = _lerobot()
    journal.restore_snapshot(root)
    episodes = journal.journaled(root)
    ds = LeRobotDataset.resume(repo_id or f"local/{root.name}", root=root)
    for index, arrays, task in episodes:
        if index != ds.meta.total_episodes:
            raise DatasetError(
                f"{journal.session_dir(root)}: journal holds episode {index} but the dataset has "
                f"{ds.meta.total_episodes} complete episodes; the journal is inconsistent"
            )
        _write_episode(ds, arrays, task)
    ds.finalize()
    _write_card(root)
    journal.end(root)
    log.warning("recovered %s: replayed %d journaled episode(s)", root, len(episodes))
    return len(episodes)


class MultiAgentDatasetWriter:
    """Append joint multi-agent episodes to a LeRobot dataset.

    Open one with :meth:`create` or :meth:`resume`; use it as a context manager or call
    :meth:`close`.
    """

    def __init__(self, root: Path, spec: DatasetSpec, lerobot_dataset):
        self.root = root
        self.spec = spec
        self._ds = lerobot_dataset
        self._dims = spec.feature_dims()
        self._frames: list[dict[str, np.ndarray]] = []
        self._closed = False

    # --- opening ------------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        root: str | Path,
        spec: DatasetSpec,
        *,
        tasks: Sequence[str] = (),
        card: Mapping | None = None,
        repo_id: str | None = None,
        robot_type: str | None = None,
    ) -> MultiAgentDatasetWriter:
        """Create a new dataset folder ``root`` (it must not exist).

        Args:
            tasks: task texts to register up front, so their ``task_index`` follows this order
                (e.g. coordination modes 1..6 -> indices 0..5). Others are added as they appear.
            card: dataset-card fields: ``description``, ``provenance`` (mapping), ``license``,
                ``tags``; the card is ``<root>/README.md``, rewritten on :meth:`close`.
        """
        root = Path(root)
        if root.exists():
            raise DatasetError(
                f"{root} already exists; pick a new folder, or use "
                "MultiAgentDatasetWriter.resume() to append to it"
            )
        if len(set(tasks)) != len(tasks):
            raise DatasetError(f"tasks must be unique, got {list(tasks)}")
        LeRobotDataset = _lerobot()
        ds = LeRobotDataset.create(
            repo_id or f"local/{root.name}",
            fps=spec.fps,
            features=spec.lerobot_features(),
            root=root,
            robot_type=robot_type,
            use_videos=False,
        )
        spec.write_meta(root)
        if tasks:
            from lerobot.datasets.io_utils import write_info

            ds.meta.save_episode_tasks(list(tasks))
            ds.meta.info.total_tasks = len(tasks)  # so a resumed session reloads this order
            write_info(ds.meta.info, root)
        (root / CARD_META_PATH).write_text(json.dumps(dict(card or {}), indent=2) + "\n")
        journal.begin(root)
        return cls(root, spec, ds)

    @classmethod
    def resume(cls, root: str | Path, *, repo_id: str | None = None) -> MultiAgentDatasetWriter:
        """Append to the dataset at ``root``, first recovering an interrupted session."""
        root = Path(root)
        if not (root / "meta/info.json").exists():
            raise DatasetError(f"{root} is not a dataset folder (no meta/info.json) to resume")
        recover(root, repo_id)
        spec = DatasetSpec.read(root)
        ds = _lerobot().resume(repo_id or f"local/{root.name}", root=root)
        journal.begin(root)
        return cls(root, spec, ds)

    @property
    def num_episodes(self) -> int:
        """Episodes saved so far (the index the next episode gets)."""
        return self._ds.meta.total_episodes

    # --- adding data --------------------------------------------------------------------------
    def add_frame(
        self,
        state: Mapping,
        action: Mapping,
        goal: Mapping | None = None,
        environment_state=None,
    ) -> None:
        """Add one time step of all agents to the current episode.

        Args:
            state, action, goal: mappings agent name -> float32 array ``(D,)``.
            environment_state: float32 array ``(D,)`` shared by all agents, if the spec has one.
        """
        at = where(self.num_episodes, len(self._frames), source=self.root)
        frame = self._check(state, action, goal, environment_state, at=at, frames=None)
        self._frames.append(frame)

    def add_episode(
        self,
        state: Mapping,
        action: Mapping,
        task: str,
        goal: Mapping | None = None,
        environment_state=None,
    ) -> int:
        """Add and save a whole episode of arrays ``(T, D)``; return its episode index."""
        if self._frames:
            raise DatasetError(
                f"{self.root}: episode {self.num_episodes} already has {len(self._frames)} frames "
                "from add_frame(); save or clear it before add_episode()"
            )
        try:  # T from the first agent's state; _check() reports any malformed input
            n = int(np.shape(state[self.spec.agent_names[0]])[0])
        except (KeyError, IndexError, TypeError):
            n = -1
        at = where(self.num_episodes, source=self.root)
        arrays = self._check(state, action, goal, environment_state, at=at, frames=n)
        return self._save(arrays, task)

    def save_episode(self, task: str) -> int:
        """Save the frames added since the last save as one episode; return its index."""
        if not self._frames:
            raise DatasetError(f"{self.root}: episode {self.num_episodes} has no frames to save")
        arrays = {k: np.stack([f[k] for f in self._frames]) for k in self._frames[0]}
        index = self._save(arrays, task)
        self._frames = []
        return index

    def clear_episode(self) -> None:
        """Discard the frames of the current, unsaved episode."""
        self._frames = []

    def _check(self, state, action, goal, environment_state, *, at: str, frames: int | None):
        spec, out = self.spec, {}
        per_agent = {
            keys.FEATURE_STATE: check_per_agent(
                state, kind="state", spec=spec, at=at, required=True
            ),
            keys.FEATURE_ACTION: check_per_agent(
                action, kind="action", spec=spec, at=at, required=True
            ),
        }
        if spec.has_goal:
            per_agent[keys.FEATURE_GOAL] = check_per_agent(
                goal, kind="goal", spec=spec, at=at, required=True
            )
        elif goal is not None:
            raise DatasetError(f"{at}: 'goal' given, but the dataset spec has no observation.goal")
        if frames is not None and frames < 0:
            raise DatasetError(f"{at}: add_episode() takes arrays of shape (T, D)")
        for kind, values in per_agent.items():
            for agent in spec.agent_names:
                name = keys.agent_feature(kind, agent)
                out[name] = check_array(
                    values[agent], feature=name, dim=self._dims[name], at=at, frames=frames
                )
        name = keys.FEATURE_ENVIRONMENT_STATE
        if spec.environment_state_names is not None:
            if environment_state is None:
                raise DatasetError(f"{at}: '{name}' is missing; the dataset spec declares it")
            out[name] = check_array(
                environment_state, feature=name, dim=self._dims[name], at=at, frames=frames
            )
        elif environment_state is not None:
            raise DatasetError(f"{at}: '{name}' given, but the dataset spec does not declare it")
        return out

    def _save(self, arrays: dict[str, np.ndarray], task: str) -> int:
        index = self.num_episodes
        at = where(index, source=self.root)
        if not isinstance(task, str) or not task:
            raise DatasetError(f"{at}: task must be a non-empty string, got {task!r}")
        n = len(next(iter(arrays.values())))
        if n < 2:
            # LeRobot's save_episode() can crash on a 1-frame episode: refuse it before writing.
            raise DatasetError(f"{at}: an episode needs at least 2 frames, got {n}")
        if self._closed:
            raise DatasetError(f"{self.root}: the writer is closed")
        _write_episode(self._ds, arrays, task)
        journal.record(self.root, index, arrays, task)
        return index

    # --- closing ------------------------------------------------------------------------------
    def update_card(self, **fields) -> None:
        """Merge ``fields`` into the dataset-card metadata (written to README.md on close)."""
        path = self.root / CARD_META_PATH
        meta = json.loads(path.read_text()) if path.exists() else {}
        meta.update(fields)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(meta, indent=2) + "\n")
        tmp.replace(path)

    def close(self) -> None:
        """Finalize LeRobot's files and the dataset card. Unsaved frames are discarded."""
        if self._closed:
            return
        if self._frames:
            log.warning("%s: discarding %d unsaved frame(s)", self.root, len(self._frames))
            self._frames = []
        self._ds.finalize()
        _write_card(self.root)
        journal.end(self.root)
        self._closed = True

    def __enter__(self) -> MultiAgentDatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _write_card(root: Path) -> None:
    """Write ``<root>/README.md``: LeRobot's card plus agents, tasks and provenance."""
    from lerobot.datasets.io_utils import load_info
    from lerobot.datasets.utils import create_lerobot_dataset_card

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
    card = create_lerobot_dataset_card(
        tags=["mimicd", "multi-agent", *card_meta.get("tags", [])],
        dataset_info=load_info(root),
        dataset_description="\n".join(lines),
        license=card_meta.get("license"),
        paper=card_meta.get("paper"),
    )
    card.save(root / "README.md")
