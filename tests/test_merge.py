"""Merging datasets: LeRobot's aggregation plus mimicd's layout, seeds log and card."""

from __future__ import annotations

import json

import pytest
import torch
from conftest import make_spec, run_recipe, write_dataset

from mimicd.data import DatasetError, load, read_info, verify
from mimicd.data.merge import merge_datasets


def test_merge_keeps_every_episode_in_order_with_its_task_and_log(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_dataset(a, make_spec(2), [5, 6], seed=1, tasks=("t0", "t1"))
    write_dataset(b, make_spec(2), [7, 4, 3], seed=2, tasks=("t2", "t0"))
    (b / "meta/mimicd_collect.jsonl").write_text(
        "".join(json.dumps({"episode": i, "seed": 10 + i, "task": "x"}) + "\n" for i in range(3))
    )
    out = tmp_path / "ab"
    proc = run_recipe("recipes/merge.py", "--datasets", f"{a},{b}", "--out", out)
    assert "5 episodes, 25 frames" in proc.stdout

    info = read_info(out)
    assert info.episode_lengths == (5, 6, 7, 4, 3)
    assert info.episode_tasks == ("t0", "t1", "t2", "t0", "t2")
    merged, first, second = load(out), load(a), load(b)
    both = torch.cat([first["agents", "action"], second["agents", "action"]])
    assert torch.equal(merged["agents", "action"], both)
    assert merged["episode"].unique().tolist() == [0, 1, 2, 3, 4]
    log = [json.loads(x) for x in (out / "meta/mimicd_collect.jsonl").read_text().splitlines()]
    assert [r["episode"] for r in log] == [2, 3, 4] and {r["source"] for r in log} == {str(b)}
    assert verify(out)  # sealed like any dataset mimicd writes

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/ab", root=out)
    assert (ds.num_episodes, ds.num_frames) == (5, 25)


def test_merge_refuses_mismatched_layouts_before_writing(tmp_path):
    a, c = tmp_path / "a", tmp_path / "c"
    write_dataset(a, make_spec(2), [5])
    write_dataset(c, make_spec(3), [5])
    with pytest.raises(DatasetError, match="agents differ"):
        merge_datasets([a, c], tmp_path / "ac")
    assert not (tmp_path / "ac").exists()
    with pytest.raises(DatasetError, match="already exists"):
        merge_datasets([a, a], c)
    with pytest.raises(DatasetError, match="two or more"):
        merge_datasets([a], tmp_path / "one")
