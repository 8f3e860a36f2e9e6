"""Several datasets of one task trained on as one (e.g. scripted plus teleoperated demos),
without writing a merged copy (for that, :func:`mimicd.data.merge.merge_datasets`).

The datasets must describe the same agents, frame rate, shared state, cameras and scene; the
first field that differs is named. Their frames are concatenated in the order given, each
dataset's episodes numbered after the previous ones' and its task indices mapped onto the union
of the task texts, so a window never crosses from one dataset into another.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from mimicd import keys
from mimicd.data.reader import MultiAgentDatasetInfo, load, read_info
from mimicd.data.schema import DatasetError, DatasetSpec

SPEC_FIELDS = ("agents", "fps", "environment_state_names", "cameras", "scene")


def same_spec(infos: list[MultiAgentDatasetInfo]) -> DatasetSpec:
    """The one spec of ``infos``; :class:`DatasetError` naming the first field that differs."""
    first = infos[0]
    for info in infos[1:]:
        for name in SPEC_FIELDS:
            mine, theirs = getattr(info.spec, name), getattr(first.spec, name)
            if mine != theirs:
                raise DatasetError(
                    f"{info.root}: its {name} differ from {first.root}'s ({mine} vs {theirs}); "
                    "only datasets of one task and layout go together"
                )
    return first.spec


def load_union(roots: list[str | Path]) -> tuple[MultiAgentDatasetInfo, TensorDict, list[dict]]:
    """The datasets at ``roots`` as one: the first one's info with the union's tasks and
    episode lengths, the frames (batch ``[F]``, episodes and tasks renumbered) and, per
    dataset, ``{"dataset", "episodes", "frames"}``."""
    infos = [read_info(r) for r in roots]
    spec = same_spec(infos)
    tasks: list[str] = []
    parts, sources, episodes, frames_before = [], [], 0, 0
    for root, info in zip(roots, infos, strict=True):
        frames = load(root)
        for task in info.tasks:
            if task not in tasks:
                tasks.append(task)
        remap = torch.tensor([tasks.index(t) for t in info.tasks], dtype=torch.int64)
        frames[keys.EPISODE] = frames[keys.EPISODE] + episodes
        frames[keys.INDEX] = frames[keys.INDEX] + frames_before
        frames[keys.TASK] = remap[frames[keys.TASK]]
        parts.append(frames)
        n = frames.batch_size[0]
        sources.append({"dataset": str(root), "episodes": info.num_episodes, "frames": n})
        episodes, frames_before = episodes + info.num_episodes, frames_before + n
    union = MultiAgentDatasetInfo(
        root=infos[0].root,
        spec=spec,
        tasks=tuple(tasks),
        episode_lengths=sum((i.episode_lengths for i in infos), ()),
        episode_tasks=sum((i.episode_tasks for i in infos), ()),
    )
    return union, torch.cat(parts, dim=0), sources


def dataset_weights(sources: list[dict], weights: list[float]) -> torch.Tensor:
    """``[F]`` draw weights of the union's frames that give dataset d the share
    ``weights[d] / sum(weights)`` of the training windows, uniform within it."""
    out = torch.empty(sum(s["frames"] for s in sources))
    start = 0
    for source, w in zip(sources, weights, strict=True):
        n = source["frames"]
        out[start : start + n] = w / n
        start += n
    return out
