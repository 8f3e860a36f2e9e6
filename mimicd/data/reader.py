"""Read a multi-agent LeRobot dataset folder into one TensorDict (TorchRL multi-agent layout).

``load(root)`` reads the parquet files once with pyarrow (``LeRobotDataset.__getitem__`` serves
about 150 items/s; this reads 40,000 frames in well under a second) and returns a TensorDict with
batch ``[F]`` (all frames, in dataset order)::

    "episode", "frame", "index", "task", "timestamp"            [F]        root
    ("observation", "environment_state")                        [F, D]     root, optional
    ("agents", "observation", "state")                          [F, N, D]  homogeneous agents
    ("agents", "observation", "goal")                           [F, N, D]  optional
    ("agents", "action")                                        [F, N, D]
    (<agent>, "observation", "state"), (<agent>, "action"), ... [F, D]     heterogeneous agents

Agent order is ``meta/agents.json``'s. Nothing needs the network; corrupt or inconsistent files
raise :class:`DatasetError` naming the file, episode and feature. Reading never writes: a folder
left by an interrupted writer is refused with the command that recovers it
(:func:`mimicd.data.recover`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from tensordict import TensorDict

from mimicd import keys
from mimicd.data import journal
from mimicd.data.schema import DatasetError, DatasetSpec

_ROOT_COLUMNS = {
    "episode_index": keys.EPISODE,
    "frame_index": keys.FRAME,
    "index": keys.INDEX,
    "task_index": keys.TASK,
    "timestamp": keys.TIMESTAMP,
}


@dataclass(frozen=True)
class DatasetInfo:
    """What a dataset folder holds, read from its metadata (no frame data)."""

    root: Path
    spec: DatasetSpec
    tasks: tuple[str, ...]  # task text by task_index
    episode_lengths: tuple[int, ...]  # by episode index
    episode_tasks: tuple[str, ...]  # the (first) task of each episode

    @property
    def num_episodes(self) -> int:
        return len(self.episode_lengths)

    @property
    def num_frames(self) -> int:
        return sum(self.episode_lengths)


def _read_table(path: Path, what: str) -> pa.Table:
    if not path.exists():
        raise DatasetError(f"{path} is missing ({what})")
    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as e:
        raise DatasetError(
            f"{path} is corrupt ({what} cannot be read: {e}); if a writer was killed, "
            "MultiAgentDatasetWriter.resume() recovers its completed episodes"
        ) from e


def _check_complete(root: Path) -> None:
    """Refuse a folder that a writer is writing, or that an interrupted writer left: reading never
    modifies a dataset, so recovering one is an explicit step."""
    if not journal.is_interrupted(root):
        return
    pid = journal.writer_pid(root)
    if pid is not None:
        raise DatasetError(
            f"{root} is being written by process {pid}; open it once that writer has closed"
        )
    raise DatasetError(
        f"{root} was left by an interrupted writer; its completed episodes are journaled in "
        f"{journal.session_dir(root)}. Recover them (this rewrites the folder) with "
        f"mimicd.data.recover('{root}'), `uv run python recipes/inspect_dataset.py --dataset "
        f"{root} --recover true`, or MultiAgentDatasetWriter.resume(), then read it"
    )


def read_info(root: str | Path) -> DatasetInfo:
    """Read the agents, tasks and episode lengths of the dataset at ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root} is not a folder (expected a mimicd dataset folder)")
    _check_complete(root)
    spec = DatasetSpec.read(root)
    tasks_table = _read_table(root / "meta/tasks.parquet", "the task list")
    order = np.argsort(tasks_table["task_index"].to_numpy())
    tasks = tuple(tasks_table["task"].to_pylist()[i] for i in order)
    ep_files = sorted((root / "meta/episodes").glob("chunk-*/file-*.parquet"))
    if not ep_files:
        raise DatasetError(f"{root / 'meta/episodes'} holds no episode metadata files")
    episodes = pa.concat_tables(
        [
            _read_table(p, "episode metadata").select(["episode_index", "length", "tasks"])
            for p in ep_files
        ]
    ).sort_by("episode_index")
    index = episodes["episode_index"].to_numpy()
    if not np.array_equal(index, np.arange(len(index))):
        raise DatasetError(f"{root / 'meta/episodes'}: episode indices are not 0..{len(index) - 1}")
    info = json.loads((root / "meta/info.json").read_text())
    lengths = tuple(int(x) for x in episodes["length"].to_numpy())
    if info.get("total_episodes") != len(lengths) or info.get("total_frames") != sum(lengths):
        raise DatasetError(
            f"{root / 'meta/info.json'} counts {info.get('total_episodes')} episodes / "
            f"{info.get('total_frames')} frames, but meta/episodes holds {len(lengths)} / "
            f"{sum(lengths)}"
        )
    ep_tasks = tuple(t[0] for t in episodes["tasks"].to_pylist())
    return DatasetInfo(root, spec, tasks, lengths, ep_tasks)


def _column(table: pa.Table, name: str, dim: int, path: Path) -> np.ndarray:
    """Feature ``name`` of a frame table as ``[frames, dim]`` float32, refusing what the writer
    refuses: another dtype, or a frame that does not hold exactly ``dim`` values."""
    if name not in table.column_names:
        raise DatasetError(f"{path}: feature '{name}' is missing")
    col = table[name].combine_chunks()
    if pa.types.is_fixed_size_list(col.type):
        lengths = np.full(len(col), col.type.list_size)
        values = col.flatten().to_numpy(zero_copy_only=False)
    elif pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        lengths = col.value_lengths().to_numpy(zero_copy_only=False)
        values = col.flatten().to_numpy(zero_copy_only=False)
    else:
        lengths = np.ones(len(col), dtype=np.int64)
        values = col.to_numpy(zero_copy_only=False)
    wrong = lengths != dim
    if wrong.any():
        i = int(np.argmax(wrong))
        raise DatasetError(
            f"{path}: feature '{name}' holds {lengths[i]} values at episode "
            f"{_row(table, 'episode_index', i)}, frame {_row(table, 'frame_index', i)}; the "
            f"dataset declares {dim}"
        )
    if values.dtype != np.float32:
        what = "is float64" if values.dtype == np.float64 else f"has dtype {values.dtype}"
        raise DatasetError(
            f"{path}: feature '{name}' {what}, but mimicd datasets store float32; convert it "
            "explicitly (e.g. x.astype(np.float32)) so the rounding is your choice"
        )
    return values.reshape(len(table), dim)


def _row(table: pa.Table, column: str, i: int):
    return table[column][i].as_py() if column in table.column_names else "?"


def load(root: str | Path, group: str = "auto") -> TensorDict:
    """Load the dataset at ``root`` as a TensorDict with batch ``[frames]``.

    Args:
        group: ``"auto"`` (stack agents under ``"agents"`` when they are homogeneous, else one
            group per agent), ``"stack"`` (require homogeneous agents) or ``"per_agent"``.
    """
    if group not in ("auto", "stack", "per_agent"):
        raise ValueError(f"group must be 'auto', 'stack' or 'per_agent', got {group!r}")
    info = read_info(root)
    spec, root = info.spec, info.root
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise DatasetError(f"{root / 'data'} holds no parquet files")
    dims = spec.feature_dims()
    columns: dict[str, list[np.ndarray]] = {k: [] for k in [*dims, *_ROOT_COLUMNS]}
    for path in files:
        table = _read_table(path, "frame data")
        for name, dim in dims.items():
            columns[name].append(_column(table, name, dim, path))
        for name in _ROOT_COLUMNS:
            if name not in table.column_names:
                raise DatasetError(f"{path}: column '{name}' is missing")
            columns[name].append(table[name].to_numpy())
    data = {k: np.concatenate(v) for k, v in columns.items()}
    order = np.argsort(data["index"], kind="stable")
    data = {k: v[order] for k, v in data.items()}
    _check_frames(data, info, dims)

    n = len(data["index"])
    td = TensorDict({}, batch_size=[n])
    for name, key in _ROOT_COLUMNS.items():
        td[key] = torch.from_numpy(np.ascontiguousarray(data[name]))
    if spec.environment_state_names is not None:
        env = data[keys.FEATURE_ENVIRONMENT_STATE]
        td[keys.SHARED_FEATURES[keys.FEATURE_ENVIRONMENT_STATE]] = torch.from_numpy(env)
    stack = group == "stack" or (group == "auto" and spec.homogeneous)
    if stack and not spec.homogeneous:
        raise DatasetError(f"{root}: agents have different feature dims and cannot be stacked")
    kinds = list(spec.agents[0].feature_names())
    if stack:
        agents = TensorDict({}, batch_size=[n, len(spec.agents)])
        for kind in kinds:
            per_agent = [data[keys.agent_feature(kind, a)] for a in spec.agent_names]
            agents[keys.AGENT_FEATURES[kind]] = torch.from_numpy(np.stack(per_agent, axis=1))
        td[keys.AGENTS] = agents
    else:
        for agent in spec.agent_names:
            group_td = TensorDict({}, batch_size=[n])
            for kind in kinds:
                group_td[keys.AGENT_FEATURES[kind]] = torch.from_numpy(
                    data[keys.agent_feature(kind, agent)]
                )
            td[agent] = group_td
    return td


def _check_frames(data: dict[str, np.ndarray], info: DatasetInfo, dims: dict[str, int]) -> None:
    root = info.root
    n = len(data["index"])
    if n != info.num_frames or not np.array_equal(data["index"], np.arange(n)):
        raise DatasetError(
            f"{root / 'data'}: holds {n} frames with indices that are not 0..{info.num_frames - 1} "
            "as meta/episodes describes"
        )
    starts = np.cumsum((0, *info.episode_lengths))[:-1]
    expected_episode = np.repeat(np.arange(info.num_episodes), info.episode_lengths)
    if not np.array_equal(data["episode_index"], expected_episode):
        raise DatasetError(f"{root / 'data'}: episode_index does not match meta/episodes lengths")
    expected_frame = np.arange(n) - np.repeat(starts, info.episode_lengths)
    if not np.array_equal(data["frame_index"], expected_frame):
        raise DatasetError(f"{root / 'data'}: frame_index does not count 0..length-1 per episode")
    tasks = data["task_index"]
    if len(tasks) and (tasks.min() < 0 or tasks.max() >= len(info.tasks)):
        i = int(np.argmax((tasks < 0) | (tasks >= len(info.tasks))))
        raise DatasetError(
            f"{root / 'data'}: task_index {int(tasks[i])} at episode "
            f"{int(data['episode_index'][i])}, frame {int(data['frame_index'][i])} is not in "
            f"meta/tasks.parquet ({len(info.tasks)} tasks)"
        )
    for name in dims:
        bad = ~np.isfinite(data[name]).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise DatasetError(
                f"{root}: feature '{name}' holds NaN or inf at episode "
                f"{int(data['episode_index'][i])}, frame {int(data['frame_index'][i])}"
            )
