"""Training windows: observation at t, chunk t..t+H-1, end-padded, never crossing episodes."""

from __future__ import annotations

import pytest
import torch
from conftest import make_spec, write_dataset

from mimicd.config import TrainConfig
from mimicd.data import WindowSampler, load, window_table
from mimicd.data.windows import start_weights


def test_window_table_pads_with_the_last_frame_of_the_episode():
    episode = torch.tensor([0, 0, 0, 1, 1, 2, 2, 2, 2])
    idx, pad = window_table(episode, horizon=4)
    assert idx[0].tolist() == [0, 1, 2, 2] and pad[0].tolist() == [False, False, False, True]
    assert idx[2].tolist() == [2, 2, 2, 2] and pad[2].tolist() == [False, True, True, True]
    assert idx[3].tolist() == [3, 4, 4, 4]
    assert idx[5].tolist() == [5, 6, 7, 8] and not pad[5].any()
    assert (episode[idx] == episode.unsqueeze(1)).all()  # never crosses an episode


def test_a_frame_stride_takes_the_command_that_ends_each_block_of_frames():
    episode = torch.tensor([0] * 12 + [1] * 4)
    idx, pad = window_table(episode, horizon=3, stride=5)
    assert idx[0].tolist() == [4, 9, 11] and pad[0].tolist() == [False, False, True]
    assert idx[2].tolist() == [6, 11, 11] and pad[2].tolist() == [False, False, True]
    assert idx[12].tolist() == [15, 15, 15] and pad[12].tolist() == [True, True, True]
    assert (episode[idx] == episode.unsqueeze(1)).all()  # never crosses an episode
    same, _ = window_table(episode, horizon=3, stride=1)
    assert torch.equal(same, window_table(episode, horizon=3)[0])
    assert same[0].tolist() == [0, 1, 2]


def test_windows_match_a_naive_reference(tmp_path):
    spec = make_spec(n_agents=3, env_state=True)
    write_dataset(tmp_path / "ds", spec, [5, 30, 2, 12])
    td = load(tmp_path / "ds")
    h = 7
    sampler = WindowSampler(
        td, horizon=h, batch_size=64, generator=torch.Generator().manual_seed(0)
    )
    starts = torch.arange(len(sampler))
    batch = sampler.sample(starts)
    assert batch["agents", "action"].shape == (len(starts), 3, h, 2)
    assert batch["agents", "action_is_pad"].shape == (len(starts), 3, h)
    ep = td["episode"]
    for t in starts.tolist():
        last = int(torch.nonzero(ep == ep[t]).max())
        for k in range(h):
            src = min(t + k, last)
            assert torch.equal(batch["agents", "action"][t, :, k], td["agents", "action"][src])
            assert bool(batch["agents", "action_is_pad"][t, 0, k]) == (t + k > last)
        assert torch.equal(
            batch["agents", "observation", "state"][t], td["agents", "observation", "state"][t]
        )
        assert torch.equal(
            batch["observation", "environment_state"][t], td["observation", "environment_state"][t]
        )
        first = int(torch.nonzero(ep == ep[t]).min())
        assert torch.equal(
            batch["observation", "environment_start"][t],
            td["observation", "environment_state"][first],
        )
    assert torch.equal(batch["episode"], td["episode"])


def test_heterogeneous_groups_and_reproducible_draws(tmp_path):
    write_dataset(tmp_path / "ds", make_spec(hetero=True), [6, 9])
    td = load(tmp_path / "ds")
    a = WindowSampler(
        td, horizon=5, batch_size=8, generator=torch.Generator().manual_seed(3)
    ).sample()
    b = WindowSampler(
        td, horizon=5, batch_size=8, generator=torch.Generator().manual_seed(3)
    ).sample()
    assert a["agent_1", "action"].shape == (8, 5, 3)
    assert a["agent_0", "action_is_pad"].shape == (8, 5)
    assert (a == b).all()


def test_start_weights_draw_the_first_frames_of_each_episode_that_much_more_often(tmp_path):
    write_dataset(tmp_path / "ds", make_spec(n_agents=2), [40, 60])
    td = load(tmp_path / "ds")
    weights = start_weights(td["episode"], first_frames=3, weight=20.0)
    early = (td["frame"] < 3).float()
    assert torch.equal(weights == 20.0, early.bool()) and int(early.sum()) == 6
    sampler = WindowSampler(td, 4, 20_000, torch.Generator().manual_seed(0), weights=weights)
    frames = sampler.sample()["frame"]
    # 6 windows of weight 20 against 94 of weight 1: 120 / 214 of the draws
    assert abs(float((frames < 3).float().mean()) - 120 / 214) < 0.01
    # each early window alike (20 / 214 per episode-first-frames position)
    counts = torch.bincount(sampler.sample()["index"], minlength=100)[early.bool()]
    assert counts.min() > 0.8 * 20_000 * 20 / 214
    # uniform weights keep the plain draw, bit for bit (runs resume on the same stream)
    plain = WindowSampler(td, 4, 64, torch.Generator().manual_seed(1)).sample()
    again = WindowSampler(td, 4, 64, torch.Generator().manual_seed(1), weights=None).sample()
    assert (plain == again).all()


def test_bad_start_weights_are_refused(tmp_path):
    write_dataset(tmp_path / "ds", make_spec(n_agents=2), [5, 5])
    td = load(tmp_path / "ds")
    with pytest.raises(ValueError, match="one per frame"):
        WindowSampler(td, 3, 4, weights=torch.ones(9))
    with pytest.raises(ValueError, match="not all zero"):
        WindowSampler(td, 3, 4, weights=torch.zeros(10))
    with pytest.raises(ValueError, match="weight must be > 0"):
        start_weights(td["episode"], 2, 0.0)
    with pytest.raises(ValueError, match="start_frames is 0"):
        TrainConfig(start_weight=5.0)
    with pytest.raises(ValueError, match="start_frames must be >= 0"):
        TrainConfig(start_frames=-1, start_weight=5.0)
