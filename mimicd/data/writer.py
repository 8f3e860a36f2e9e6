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
recoverable (see :mod:`mimicd.data.journal`): :meth:`MultiAgentDatasetWriter.resume` and
:func:`mimicd.data.recover` complete it (``load()`` refuses such a folder and says so), and
episode indices continue without gap.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from mimicd import keys
from mimicd.data import integrity, journal
from mimicd.data.lerobot_io import (
    CARD_META_PATH,
    lerobot_dataset,
    recover,
    write_card,
    write_episode,
)
from mimicd.data.schema import DatasetError, DatasetSpec
from mimicd.data.validate import check_array, check_images, check_per_agent, where

__all__ = ["CARD_META_PATH", "MultiAgentDatasetWriter", "recover"]
log = logging.getLogger(__name__)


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
        LeRobotDataset = lerobot_dataset()
        ds = LeRobotDataset.create(
            repo_id or f"local/{root.name}",
            fps=spec.fps,
            features=spec.lerobot_features(),
            root=root,
            robot_type=robot_type,
            use_videos=bool(spec.cameras),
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
        ds = lerobot_dataset().resume(repo_id or f"local/{root.name}", root=root)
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
        images: Mapping | None = None,
    ) -> None:
        """Add one time step of all agents to the current episode.

        Args:
            state, action, goal: mappings agent name -> float32 array ``(D,)``.
            environment_state: float32 array ``(D,)`` shared by all agents, if the spec has one.
            images: camera name -> uint8 RGB frame ``(H, W, 3)``, for the spec's cameras.
        """
        at = where(self.num_episodes, len(self._frames), source=self.root)
        frame = self._check(state, action, goal, environment_state, images, at=at, frames=None)
        self._frames.append(frame)

    def add_episode(
        self,
        state: Mapping,
        action: Mapping,
        task: str,
        goal: Mapping | None = None,
        environment_state=None,
        images: Mapping | None = None,
    ) -> int:
        """Add and save a whole episode of arrays ``(T, D)`` (camera frames ``(T, H, W, 3)``);
        return its episode index."""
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
        arrays = self._check(state, action, goal, environment_state, images, at=at, frames=n)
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

    def _check(self, state, action, goal, environment_state, images, *, at, frames):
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
        if spec.cameras or images:
            out.update(check_images(images, cameras=spec.cameras, at=at, frames=frames))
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
        write_episode(self._ds, arrays, task)
        journal.record(self.root, index, arrays, task)
        return index

    def flush(self) -> None:
        """Make every episode saved so far readable now, by any LeRobot reader: finalize
        LeRobot's files, the card and the seal as :meth:`close` does, then go on appending
        (later episodes go to new data files). Between episodes only. A recorder that a person
        may kill at any moment calls it after each save (``recipes/teleop.py``)."""
        if self._frames:
            raise DatasetError(
                f"{self.root}: flush() goes between episodes; episode {self.num_episodes} has "
                f"{len(self._frames)} unsaved frames"
            )
        repo_id = self._ds.repo_id
        self.close()
        self._ds = lerobot_dataset().resume(repo_id, root=self.root)
        journal.begin(self.root)
        self._closed = False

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
        """Finalize LeRobot's files and the dataset card, and seal the folder with its checksums
        (:mod:`mimicd.data.integrity`). Unsaved frames are discarded."""
        if self._closed:
            return
        if self._frames:
            log.warning("%s: discarding %d unsaved frame(s)", self.root, len(self._frames))
            self._frames = []
        self._ds.finalize()
        write_card(self.root)
        integrity.seal(self.root)
        journal.end(self.root)
        self._closed = True

    def __enter__(self) -> MultiAgentDatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
