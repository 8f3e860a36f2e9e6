"""Trainer and checkpoints: exact resume, corrupt files, atomic saves, loading policies."""

from __future__ import annotations

import dataclasses
import json
import logging
import re

import pytest
import torch
from conftest import make_spec, write_dataset

from mimicd.checkpoint import (
    CheckpointError,
    checkpoints,
    load_checkpoint,
    load_policy,
)
from mimicd.config import (
    DenoiserConfig,
    DiffusionConfig,
    PolicyConfig,
    TrainConfig,
    TrainRunConfig,
    WandbConfig,
    to_dict,
)
from mimicd.data import compute_stats, load
from mimicd.factory import make_policy
from mimicd.pipeline import check_init, check_output, train_run
from mimicd.trainer import Trainer

TINY = DenoiserConfig(width=32, depth=1, heads=2, obs_token_width=16)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("trainer") / "ds"
    spec = make_spec(2)
    write_dataset(root, spec, [30, 40, 20])
    data = load(root)
    return root, spec, data, compute_stats(data)


def run_cfg(dataset, method="diffusion", **train):
    train = {
        "steps": 12,
        "batch_size": 8,
        "checkpoint_every": 6,
        "log_every": 3,
        "progress": False,
        "lr_schedule": "cosine",
        "warmup_steps": 2,
        **train,
    }
    return TrainRunConfig(
        dataset=str(dataset[0]),
        policy=PolicyConfig(method=method, diffusion=DiffusionConfig(horizon=6, denoiser=TINY)),
        train=TrainConfig(**train),
    )


def make_trainer(dataset, out, cfg: TrainRunConfig, wandb=None) -> Trainer:
    _, spec, data, stats = dataset
    torch.manual_seed(cfg.train.seed)
    policy = make_policy(cfg.policy, spec, stats, data)
    return Trainer(
        policy, data, cfg.policy.horizon, cfg.train, out, to_dict(cfg), spec, stats, wandb
    )


def params(module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


@pytest.mark.parametrize(
    ("method", "batching"),
    [("diffusion", "paired"), ("diffusion", "independent"), ("magail", "paired")],
)
def test_resume_reproduces_the_uninterrupted_run_exactly(dataset, tmp_path, method, batching):
    cfg = run_cfg(dataset, method, batching=batching)
    full = make_trainer(dataset, tmp_path / "full", cfg)
    full.fit()
    part = make_trainer(dataset, tmp_path / "part", cfg)
    part.fit(stop_after=6)  # "killed" after the checkpoint of step 6
    resumed = make_trainer(dataset, tmp_path / "part", cfg)
    assert resumed.resume().name == "checkpoint-000000000006.torchrl"
    resumed.fit()
    a, b = params(full.policy), params(resumed.policy)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    if full.ema is not None:
        ea, eb = params(full.ema), params(resumed.ema)
        assert all(torch.equal(ea[k], eb[k]) for k in ea)
    oa, ob = full.optimizer.state_dict(), resumed.optimizer.state_dict()
    assert all(
        torch.equal(oa["state"][k]["exp_avg"], ob["state"][k]["exp_avg"]) for k in oa["state"]
    )
    records = [json.loads(x) for x in (tmp_path / "part/metrics.jsonl").read_text().splitlines()]
    full_records = [
        json.loads(x) for x in (tmp_path / "full/metrics.jsonl").read_text().splitlines()
    ]
    assert [r["step"] for r in records] == [3, 6, 9, 12]
    assert [r["loss"] for r in records] == [r["loss"] for r in full_records]


def test_the_loss_goes_down_and_checkpoints_rotate(dataset, tmp_path):
    cfg = run_cfg(dataset, steps=60, checkpoint_every=10, keep_last=2, log_every=20, lr=2e-3)
    t = make_trainer(dataset, tmp_path, cfg)
    t.fit()
    names = [p.name for p in checkpoints(tmp_path / "checkpoints")]
    assert names == ["checkpoint-000000000050.torchrl", "checkpoint-000000000060.torchrl"]
    records = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert records[-1]["loss"] < records[0]["loss"]
    assert {"loss_agent_0", "loss_agent_1", "grad_norm", "lr", "steps_per_s"} <= set(records[0])
    assert json.loads((tmp_path / "config.json").read_text())["train"]["steps"] == 60


def test_corrupt_checkpoints_give_a_clear_error_and_resume_uses_the_last_good_one(
    dataset, tmp_path, caplog
):
    cfg = run_cfg(dataset)
    make_trainer(dataset, tmp_path, cfg).fit()
    ckpts = checkpoints(tmp_path / "checkpoints")
    assert len(ckpts) == 2
    newest = ckpts[-1]
    raw = bytearray(newest.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one flipped byte inside a tensor payload
    newest.write_bytes(bytes(raw))
    t = make_trainer(dataset, tmp_path, cfg)
    with pytest.raises(CheckpointError, match=f"checkpoint {newest} is truncated or corrupt"):
        load_checkpoint(t.checkpoint, newest)
    with caplog.at_level(logging.WARNING):
        assert t.resume() == ckpts[0]  # falls back to step 6
    assert t.step == 6 and "skipping checkpoint-000000000012.torchrl" in caplog.text
    newest.write_bytes(bytes(raw[: len(raw) // 3]))  # truncated
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(t.checkpoint, newest)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(t.checkpoint, tmp_path / "nope.torchrl")


def test_a_failed_save_never_replaces_the_last_good_checkpoint(dataset, tmp_path):
    cfg = run_cfg(dataset, steps=6)
    t = make_trainer(dataset, tmp_path, cfg)
    t.fit()
    good = checkpoints(tmp_path / "checkpoints")
    before = {p.name: p.read_bytes() for p in good}

    class Exploding:
        def state_dict(self):
            raise OSError("disk full")

        def load_state_dict(self, state):
            pass

    t.checkpoint.register("zz_explodes", Exploding())
    t.step = 12
    with pytest.raises(CheckpointError, match="could not write the checkpoint of step 12"):
        t.save()
    after = {p.name: p.read_bytes() for p in checkpoints(tmp_path / "checkpoints")}
    assert after == before
    leftovers = [p.name for p in (tmp_path / "checkpoints").iterdir()]
    assert leftovers == list(before)  # no half-written staging folder either


def test_load_policy_rebuilds_the_trained_policy_without_code(dataset, tmp_path):
    cfg = run_cfg(dataset)
    t = make_trainer(dataset, tmp_path, cfg)
    t.fit()
    policy, run = load_policy(tmp_path)  # the run folder: its newest checkpoint
    assert run == cfg and not policy.training
    ema = params(t.ema.module)
    assert all(torch.equal(v, ema[k]) for k, v in params(policy).items())
    raw, _ = load_policy(tmp_path, ema=False)
    assert all(torch.equal(v, params(t.policy)[k]) for k, v in params(raw).items())
    obs = dataset[2][:4]
    policy.reset(seed=0)
    assert policy.predict_action_chunk(obs)["agents", "action"].shape == (4, 2, 5, 2)
    with pytest.raises(CheckpointError, match="neither a checkpoint file nor a folder"):
        load_policy(tmp_path / "empty")


def test_ema_follows_the_weights(dataset, tmp_path):
    t = make_trainer(dataset, tmp_path, run_cfg(dataset, steps=3, ema_decay=0.5))
    t.fit()
    w, e = params(t.policy), params(t.ema.module)
    moved = [k for k in w if w[k].is_floating_point() and not torch.equal(w[k], e[k])]
    assert moved  # the EMA lags the weights ...
    assert all(torch.equal(w[k], e[k]) for k in w if "_norm." in k)  # ... normalisers stay


def test_wandb_offline_writes_a_local_run(dataset, tmp_path):
    t = make_trainer(dataset, tmp_path, run_cfg(dataset, steps=3), WandbConfig(mode="offline"))
    t.fit()
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and any(runs[0].rglob("*.wandb"))


def test_init_from_starts_a_fresh_run_from_trained_weights_of_the_same_network(dataset, tmp_path):
    base = dataclasses.replace(run_cfg(dataset), output_dir=str(tmp_path / "base"))
    train_run(base, echo=lambda _: None)
    raw, _ = load_policy(tmp_path / "base", ema=False)
    ema, _ = load_policy(tmp_path / "base")
    # a fine-tune may change what shapes only the loss (and execution), nothing else
    diffusion = dataclasses.replace(base.policy.diffusion, condition_dropout=0.0, state_noise=0.01)
    cfg = dataclasses.replace(
        run_cfg(dataset, seed=1, steps=6),
        policy=dataclasses.replace(base.policy, diffusion=diffusion),
        init_from=str(tmp_path / "base"),
        output_dir=str(tmp_path / "tuned"),
    )
    path, stats = check_init(cfg, dataset[1])
    t = make_trainer(dataset, tmp_path / "tuned", cfg)
    assert t.init_weights(path) == path
    assert all(torch.equal(v, params(raw)[k]) for k, v in params(t.policy).items())
    assert all(torch.equal(v, params(ema)[k]) for k, v in params(t.ema.module).items())
    assert t.step == 0 and not t.optimizer.state  # optimizer and schedule start fresh
    assert all(torch.equal(v, dataset[3][k]) for k, v in stats.items(True, True))
    lines: list[str] = []
    train_run(cfg, echo=lines.append)
    assert any(line.startswith("initialised from") for line in lines)
    records = [json.loads(x) for x in (tmp_path / "tuned/metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [3, 6]
    resumed = dataclasses.replace(cfg, resume=True, train=dataclasses.replace(cfg.train, steps=9))
    lines.clear()
    with pytest.raises(ValueError, match="settings differ"):  # a resume keeps the policy settings
        check_output(tmp_path / "tuned", dataclasses.replace(resumed, policy=base.policy))
    (tmp_path / "base").rename(tmp_path / "moved")  # a resumed fine-tune needs only its own run
    train_run(resumed, echo=lines.append)  # ... and it is not re-initialised
    assert any("resumed from" in line for line in lines)
    assert not any(line.startswith("initialised from") for line in lines)
    records = [json.loads(x) for x in (tmp_path / "tuned/metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [3, 6, 9]
    (tmp_path / "moved").rename(tmp_path / "base")

    wider = dataclasses.replace(diffusion, denoiser=dataclasses.replace(TINY, width=48))
    for changed, name in [
        (wider, "policy.diffusion.denoiser.width"),
        (dataclasses.replace(diffusion, plan_frame="relative"), "policy.diffusion.plan_frame"),
    ]:
        bad = dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy, diffusion=changed))
        with pytest.raises(ValueError, match=re.escape(f"differ in ['{name}']")):
            check_init(bad, dataset[1])
    other_bc = dataclasses.replace(cfg.policy, bc=dataclasses.replace(cfg.policy.bc, hidden=(8,)))
    assert check_init(dataclasses.replace(cfg, policy=other_bc), dataset[1])[0] == path  # unused
    with pytest.raises(ValueError, match="differ from this dataset"):
        check_init(cfg, make_spec(3))
    with pytest.raises(CheckpointError, match="neither a checkpoint file nor a folder"):
        check_init(dataclasses.replace(cfg, init_from=str(tmp_path / "nothing")), dataset[1])


def test_checkpoints_from_before_a_setting_existed_load_with_the_value_they_were_trained_with(
    dataset, tmp_path
):
    # a run of the per-scalar token embedding, saved with a config that predates the setting
    _, spec, data, stats = dataset
    tokens = dataclasses.replace(TINY, obs_embedding="tokens")
    cfg = run_cfg(dataset, steps=6, checkpoint_every=6)
    cfg = dataclasses.replace(
        cfg, policy=dataclasses.replace(cfg.policy, diffusion=DiffusionConfig(6, denoiser=tokens))
    )
    legacy = to_dict(cfg)
    del legacy["policy"]["diffusion"]["denoiser"]["obs_embedding"]
    for later in ("noise_persistence", "plan_bound", "condition_dropout_mode"):  # newer, default
        del legacy["policy"]["diffusion"][later]
    legacy = json.loads(json.dumps(legacy | {"dataset": str(cfg.dataset)}))
    torch.manual_seed(0)
    policy = make_policy(cfg.policy, spec, stats, data)
    t = Trainer(policy, data, 6, cfg.train, tmp_path / "old", legacy, spec, stats)
    t.fit()

    loaded, run = load_policy(tmp_path / "old")
    assert run.policy.diffusion.denoiser.obs_embedding == "tokens"
    assert all(torch.equal(v, params(t.ema.module)[k]) for k, v in params(loaded).items())
    assert type(loaded.heads[0].net.obs_embed).__name__ == "ObservationEmbedding"
    old = str(tmp_path / "old")
    tuned = dataclasses.replace(cfg, init_from=old, output_dir=str(tmp_path / "t"))
    assert check_init(tuned, spec)[0].parent.parent == tmp_path / "old"
    default = dataclasses.replace(tuned, policy=run_cfg(dataset).policy)  # the "linear" default
    with pytest.raises(ValueError, match=re.escape("['policy.diffusion.denoiser.obs_embedding']")):
        check_init(default, spec)
    # --resume of such a run compares its config.json the same way
    again = dataclasses.replace(cfg, resume=True, output_dir=str(tmp_path / "old"))
    (tmp_path / "old/config.json").write_text(
        json.dumps(legacy | {"output_dir": str(tmp_path / "old")})
    )
    check_output(tmp_path / "old", again)
    with pytest.raises(ValueError, match="settings differ"):
        check_output(tmp_path / "old", dataclasses.replace(again, policy=default.policy))
