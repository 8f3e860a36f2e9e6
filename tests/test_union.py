"""Training on several datasets at once (``--dataset a,b``): their union, as if merged."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch
from conftest import TINY, make_spec, write_dataset

from mimicd.config import (
    MultiAgentDiffusionConfig,
    MultiAgentPolicyConfig,
    TrainConfig,
    TrainRunConfig,
)
from mimicd.data import DatasetError, compute_stats, load
from mimicd.data.merge import merge_datasets
from mimicd.data.union import dataset_weights, load_union


@pytest.fixture
def two(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_dataset(a, make_spec(2), [12, 15], seed=1, tasks=("t0", "t1"))
    write_dataset(b, make_spec(2), [14, 11, 13], seed=2, tasks=("t2", "t0"))
    return a, b


def _config(dataset: str, out, **kwargs) -> TrainRunConfig:
    policy = MultiAgentPolicyConfig(diffusion=MultiAgentDiffusionConfig(horizon=6, network=TINY))
    train = TrainConfig(steps=2, batch_size=4, progress=False, compile="false")
    return TrainRunConfig(
        dataset=dataset, output_dir=str(out), policy=policy, train=train, **kwargs
    )


def test_the_union_is_the_merged_dataset(two, tmp_path):
    a, b = two
    info, frames, sources = load_union([a, b])
    merged_root = merge_datasets([a, b], tmp_path / "ab")
    merged = load(merged_root)
    state = ("agents", "observation", "state")
    for key in ("episode", "index", "task", ("agents", "action"), state):
        assert torch.equal(frames[key], merged[key]), key
    assert info.tasks == ("t0", "t1", "t2") and info.episode_lengths == (12, 15, 14, 11, 13)
    got, want = compute_stats(frames), compute_stats(merged)  # statistics over the union
    assert all(torch.equal(got[k], want[k]) for k in want.keys(True, True))
    assert [(s["episodes"], s["frames"]) for s in sources] == [(2, 27), (3, 38)]


def test_a_run_on_two_datasets_records_each_one_and_its_share(two, tmp_path):
    from mimicd import run
    from mimicd.policy import load_policy

    a, b = two
    cfg = _config(f"{a},{b}", tmp_path / "run", dataset_weights="1,3")
    trainer = run.build_trainer(cfg, echo=lambda _: None)
    episodes = torch.cat([trainer.sampler.sample()["episode"] for _ in range(300)])
    share_b = (episodes >= 2).float().mean().item()  # episodes 2.. are b's
    assert 0.70 < share_b < 0.80  # 3 / 4 of the windows, not b's 38 / 65 frames
    trainer.train()
    policy, _ = load_policy(tmp_path / "run")
    sources = policy.origin.dataset["sources"]
    assert [(s["dataset"], s["weight"]) for s in sources] == [(str(a), 1.0), (str(b), 3.0)]
    card_dir = policy.save_pretrained(tmp_path / "folder")
    card = (card_dir / "README.md").read_text()
    assert f"`{a}`: 2 episodes, 27 frames, 25% of the training windows" in card
    assert json.loads((card_dir / "config.json").read_text())["sources"] == sources


def test_without_weights_every_window_of_the_union_is_as_likely(two):
    sources = [{"frames": 27}, {"frames": 38}]
    w = dataset_weights(sources, [1.0, 1.0])
    assert w.shape == (65,) and torch.isclose(w[:27].sum(), w[27:].sum())
    a, b = two
    cfg = _config(f"{a},{b}", "unused")
    from mimicd.run import make_dataset

    data = make_dataset(cfg)
    assert data.weights is None and [s["weight"] for s in data.sources] == [27, 38]


def test_datasets_of_another_layout_are_refused_naming_the_field(two, tmp_path):
    a, _ = two
    c = tmp_path / "c"
    write_dataset(c, replace(make_spec(2), fps=20), [10, 10])
    with pytest.raises(DatasetError, match=r"its fps differ from .*a's \(20 vs 10\)"):
        load_union([a, c])


@pytest.mark.parametrize(
    "dataset, weights, match",
    [
        ("a,a", None, "name each dataset once"),
        ("a,,b", None, "name each dataset once"),
        ("a,b", "1", "one positive weight per dataset"),
        ("a,b", "1,0", "one positive weight per dataset"),
        ("a,b", "1,x", "comma-separated numbers"),
    ],
)
def test_bad_dataset_lists_name_what_is_wrong(dataset, weights, match):
    with pytest.raises(ValueError, match=match):
        TrainRunConfig(dataset=dataset, dataset_weights=weights)
