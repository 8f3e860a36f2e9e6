"""Per-agent normalisation statistics (mean, std, min, max per dim) over all frames.

Because every agent has its own LeRobot features (``action.agent_0``, ...), LeRobot's own
``meta/stats.json`` already holds exactly the per-agent statistics, written with the dataset and
updated episode by episode (exact parallel mean/variance merge). :func:`load_stats` reads that file
into the TensorDict layout of :func:`mimicd.data.load`; :func:`compute_stats` computes the same
statistics from a loaded TensorDict (float64 accumulation). Policies keep their own copy.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from tensordict import TensorDict

from mimicd import keys
from mimicd.data.reader import read_info
from mimicd.data.schema import DatasetError

STATS = ("mean", "std", "min", "max")


def _leaf_stats(x: torch.Tensor) -> TensorDict:
    x64 = x.double()  # [F, *, D]
    return TensorDict(
        {
            "mean": x64.mean(0).float(),
            "std": x64.std(0, correction=0).float(),  # population std, as LeRobot
            "min": x.amin(0),
            "max": x.amax(0),
        },
        batch_size=[],
    )


def compute_stats(td: TensorDict) -> TensorDict:
    """Statistics of every float feature of a dataset TensorDict, over its frames (dim 0).

    Returns a TensorDict mirroring ``td``'s float entries, each replaced by a TensorDict with
    ``mean``, ``std``, ``min``, ``max``: e.g. ``stats["agents", "action", "mean"]`` is ``[N, D]``.
    """
    out = TensorDict({}, batch_size=[])
    for key, value in td.items(include_nested=True, leaves_only=True):
        if value.is_floating_point() and key != keys.TIMESTAMP:
            out[key] = _leaf_stats(value)
    return out


def load_stats(root: str | Path) -> TensorDict:
    """Read ``meta/stats.json`` of the dataset at ``root`` in :func:`compute_stats`' layout."""
    info = read_info(root)
    spec, path = info.spec, Path(root) / "meta/stats.json"
    if not path.exists():
        raise DatasetError(f"{path} is missing (the dataset's statistics)")
    try:
        raw = json.loads(path.read_bytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path} is corrupt (not valid JSON: {e})") from e

    def get(feature: str) -> dict[str, torch.Tensor]:
        if not isinstance(raw, dict) or feature not in raw:
            raise DatasetError(f"{path} has no statistics for '{feature}'")
        try:
            return {s: torch.tensor(raw[feature][s], dtype=torch.float32) for s in STATS}
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetError(f"{path}: the statistics of '{feature}' are malformed ({e})") from e

    out = TensorDict({}, batch_size=[])
    kinds = list(spec.agents[0].feature_names())
    for kind in kinds:
        per_agent = [get(keys.agent_feature(kind, a)) for a in spec.agent_names]
        if spec.homogeneous:
            out[(keys.AGENTS, *keys.AGENT_FEATURES[kind])] = TensorDict(
                {s: torch.stack([p[s] for p in per_agent]) for s in STATS}, batch_size=[]
            )
        else:
            for agent, p in zip(spec.agent_names, per_agent, strict=True):
                out[(agent, *keys.AGENT_FEATURES[kind])] = TensorDict(p, batch_size=[])
    if spec.environment_state_names is not None:
        feature = keys.FEATURE_ENVIRONMENT_STATE
        out[keys.SHARED_FEATURES[feature]] = TensorDict(get(feature), batch_size=[])
    return out
