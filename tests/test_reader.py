"""Reader: TorchRL multi-agent layout, exact round trip, clear errors on bad folders."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from conftest import make_spec, unseal, write_dataset

from mimicd.data import DatasetError, load, read_info


def test_homogeneous_agents_are_stacked_and_exact(tmp_path):
    spec = make_spec(n_agents=3, env_state=True)
    eps = write_dataset(tmp_path / "ds", spec, [4, 6, 5])
    td = load(tmp_path / "ds")
    assert td.batch_size == torch.Size([15])
    assert td["agents"].batch_size == torch.Size([15, 3])
    assert td["agents", "observation", "state"].shape == (15, 3, 2)
    assert td["agents", "observation", "state"].dtype == torch.float32
    assert td["observation", "environment_state"].shape == (15, 3)
    assert td["episode"].tolist() == [0] * 4 + [1] * 6 + [2] * 5
    assert td["frame"].tolist() == [*range(4), *range(6), *range(5)]
    assert td["task"].tolist() == [0] * 4 + [1] * 6 + [0] * 5
    start = 0
    for ep in eps:  # bit-exact against what was written
        n = len(ep["state"]["agent_0"])
        for k, agent in enumerate(spec.agent_names):
            sl = slice(start, start + n)
            assert np.array_equal(
                td["agents", "observation", "state"][sl, k].numpy(), ep["state"][agent]
            )
            assert np.array_equal(td["agents", "action"][sl, k].numpy(), ep["action"][agent])
            assert np.array_equal(
                td["agents", "observation", "goal"][sl, k].numpy(), ep["goal"][agent]
            )
        assert np.array_equal(
            td["observation", "environment_state"][start : start + n].numpy(),
            ep["environment_state"],
        )
        start += n


def test_heterogeneous_agents_get_one_group_each(tmp_path):
    spec = make_spec(hetero=True)
    write_dataset(tmp_path / "ds", spec, [3, 4])
    td = load(tmp_path / "ds")
    assert "agents" not in td.keys()
    assert td["agent_0", "action"].shape == (7, 2)
    assert td["agent_1", "action"].shape == (7, 3)
    with pytest.raises(DatasetError, match="cannot be stacked"):
        load(tmp_path / "ds", group="stack")
    per_agent = load(tmp_path / "ds", group="per_agent")
    assert per_agent["agent_1", "observation", "state"].shape == (7, 2)


def test_stacked_and_per_agent_views_agree(tmp_path):
    write_dataset(tmp_path / "ds", make_spec(), [5])
    a, b = load(tmp_path / "ds"), load(tmp_path / "ds", group="per_agent")
    assert torch.equal(a["agents", "action"][:, 1], b["agent_1", "action"])


def test_missing_and_corrupt_files_are_named(tmp_path):
    root = tmp_path / "ds"
    write_dataset(root, make_spec(), [3, 3])
    data = next((root / "data").rglob("*.parquet"))
    original = data.read_bytes()
    data.write_bytes(original[: len(original) // 2])
    with pytest.raises(DatasetError, match=rf"{data} has changed since the dataset was written"):
        load(root)  # sealed: the checksum names it first
    unseal(root)
    with pytest.raises(DatasetError, match=rf"{data}.*corrupt"):
        load(root)
    data.unlink()
    with pytest.raises(DatasetError, match=rf"{data} is missing: meta/episodes places"):
        load(root)
    data.write_bytes(original)
    (root / "meta/agents.json").write_text("{not json")
    with pytest.raises(DatasetError, match=r"agents.json is corrupt"):
        load(root)
    (root / "meta/agents.json").unlink()
    with pytest.raises(DatasetError, match=r"agents.json is missing"):
        load(root)
    with pytest.raises(DatasetError, match="is not a folder"):
        load(tmp_path / "nowhere")


def test_nan_in_stored_frames_names_episode_and_feature(tmp_path):
    root = tmp_path / "ds"
    write_dataset(root, make_spec(), [3, 4])
    unseal(root)
    path = next((root / "data").rglob("*.parquet"))
    table = pq.read_table(path)
    col = table["action.agent_1"].combine_chunks()
    values = col.flatten().to_numpy().copy()
    values[2 * 5 + 1] = np.nan  # frame 5 = episode 1, frame 2
    fixed = pa.FixedSizeListArray.from_arrays(pa.array(values, pa.float32()), 2)
    table = table.set_column(table.column_names.index("action.agent_1"), "action.agent_1", fixed)
    pq.write_table(table, path)
    with pytest.raises(
        DatasetError, match=r"'action.agent_1' holds NaN or inf at episode 1, frame 2"
    ):
        load(root)


def test_metadata_that_disagrees_with_data_is_reported(tmp_path):
    root = tmp_path / "ds"
    write_dataset(root, make_spec(), [3, 4])
    unseal(root)
    info = json.loads((root / "meta/info.json").read_text())
    info["total_frames"] = 99
    (root / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match="counts 2 episodes / 99 frames"):
        read_info(root)
