"""Per-agent normalisation statistics: computed over frames, stored with the dataset, reloaded."""

from __future__ import annotations

import numpy as np
import torch
from conftest import make_spec, write_dataset

from mimicd.data import compute_stats, load, load_stats


def test_stats_per_agent_match_numpy_and_the_stored_file(tmp_path):
    spec = make_spec(n_agents=3, env_state=True)
    write_dataset(tmp_path / "ds", spec, [20, 35, 12])
    td = load(tmp_path / "ds")
    stats = compute_stats(td)
    x = td["agents", "action"].double().numpy()  # [F, N, D]
    np.testing.assert_allclose(stats["agents", "action", "mean"].numpy(), x.mean(0), rtol=1e-6)
    np.testing.assert_allclose(stats["agents", "action", "std"].numpy(), x.std(0), rtol=1e-6)
    assert torch.equal(stats["agents", "action", "min"], td["agents", "action"].amin(0))
    assert stats["agents", "observation", "state", "max"].shape == (3, 2)
    stored = load_stats(tmp_path / "ds")  # LeRobot's meta/stats.json, merged episode by episode
    for key in stats.keys(include_nested=True, leaves_only=True):
        np.testing.assert_allclose(stored[key].numpy(), stats[key].numpy(), rtol=1e-5, atol=1e-6)
    # per agent, not pooled: the agents' statistics differ
    assert not torch.allclose(
        stats["agents", "action", "mean"][0], stats["agents", "action", "mean"][1]
    )
