"""Trainer and checkpoints: exact resume, corrupt files, atomic saves, loading policies."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
import signal
import time

import pytest
import torch
from conftest import TINY, make_spec, write_dataset

from mimicd import run
from mimicd.checkpoint import (
    CheckpointError,
    checkpoints,
    load_checkpoint,
)
from mimicd.config import (
    DiffusionLossConfig,
    MultiAgentDiffusionConfig,
    MultiAgentPolicyConfig,
    TrainConfig,
    TrainRunConfig,
    WandbConfig,
)
from mimicd.data import compute_stats, load
from mimicd.policy import make_policy
from mimicd.run import init_stats, load_policy, prepare_output, resolved
from mimicd.runtime import Runtime
from mimicd.signals import StopRequest, Suspensions
from mimicd.trainer import Trainer, ema_update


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
        policy=MultiAgentPolicyConfig(
            method=method, diffusion=MultiAgentDiffusionConfig(horizon=6, network=TINY)
        ),
        train=TrainConfig(**train),
    )


def make_trainer(dataset, out, cfg: TrainRunConfig, wandb=None) -> Trainer:
    root, spec, data, stats = dataset
    cfg = dataclasses.replace(cfg, wandb=wandb or WandbConfig())
    policy = make_policy(cfg.policy, spec, stats, data, seed=cfg.train.seed)
    data = run.TrainingData(root, spec, data, stats, 3)
    return run.make_trainer(cfg, policy, data, out, Runtime.for_training(cfg.train), lambda _: None)


def train_run(cfg: TrainRunConfig, echo=print) -> None:
    """The train recipe's steps, in process."""
    run.train(cfg, echo=echo)


def params(module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


@pytest.mark.parametrize(
    ("method", "batching"),
    [("diffusion", "paired"), ("diffusion", "independent"), ("magail", "paired")],
)
def test_resume_reproduces_the_uninterrupted_run_exactly(dataset, tmp_path, method, batching):
    cfg = run_cfg(dataset, method, batching=batching)
    full = make_trainer(dataset, tmp_path / "full", cfg)
    full.train()
    part = make_trainer(dataset, tmp_path / "part", cfg)
    part.train(stop_after=6)  # "killed" after the checkpoint of step 6
    resumed = make_trainer(dataset, tmp_path / "part", cfg)
    assert resumed.resume().name == "checkpoint-000000000006.torchrl"
    resumed.train()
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
    t.train()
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
    make_trainer(dataset, tmp_path, cfg).train()
    ckpts = checkpoints(tmp_path / "checkpoints")
    assert len(ckpts) == 2
    newest = ckpts[-1]
    raw = bytearray(newest.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one flipped byte inside a tensor payload
    newest.write_bytes(bytes(raw))
    t = make_trainer(dataset, tmp_path, cfg)
    with pytest.raises(CheckpointError, match=f"checkpoint {newest} is truncated or corrupt"):
        load_checkpoint(t.checkpointer.checkpoint, newest)
    with caplog.at_level(logging.WARNING):
        assert t.resume() == ckpts[0]  # falls back to step 6
    assert t.step == 6 and "skipping checkpoint-000000000012.torchrl" in caplog.text
    newest.write_bytes(bytes(raw[: len(raw) // 3]))  # truncated
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(t.checkpointer.checkpoint, newest)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(t.checkpointer.checkpoint, tmp_path / "nope.torchrl")


def test_a_failed_save_never_replaces_the_last_good_checkpoint(dataset, tmp_path):
    cfg = run_cfg(dataset, steps=6)
    t = make_trainer(dataset, tmp_path, cfg)
    t.train()
    good = checkpoints(tmp_path / "checkpoints")
    before = {p.name: p.read_bytes() for p in good}

    class Exploding:
        def state_dict(self):
            raise OSError("disk full")

        def load_state_dict(self, state):
            pass

    t.checkpointer.checkpoint.register("zz_explodes", Exploding())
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
    t.train()
    policy, run = load_policy(tmp_path)  # the run folder: its newest checkpoint
    # the run config as given, with amp and compile as this machine resolved them
    expected = dataclasses.replace(resolved(cfg), output_dir=str(tmp_path))
    assert run == expected and not policy.training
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
    t.train()
    w, e = params(t.policy), params(t.ema.module)
    moved = [k for k in w if w[k].is_floating_point() and not torch.equal(w[k], e[k])]
    assert moved  # the EMA lags the weights ...
    assert all(torch.equal(w[k], e[k]) for k in w if "_norm." in k)  # ... normalisers stay


def test_wandb_offline_writes_a_local_run(dataset, tmp_path):
    t = make_trainer(dataset, tmp_path, run_cfg(dataset, steps=3), WandbConfig(mode="offline"))
    t.train()
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and any(runs[0].rglob("*.wandb"))


def test_init_from_starts_a_fresh_run_from_trained_weights_of_the_same_network(dataset, tmp_path):
    base = dataclasses.replace(run_cfg(dataset), output_dir=str(tmp_path / "base"))
    train_run(base, echo=lambda _: None)
    raw, _ = load_policy(tmp_path / "base", ema=False)
    ema, _ = load_policy(tmp_path / "base")
    # a fine-tune may change what shapes only the loss (and execution), nothing else
    loss = DiffusionLossConfig(condition_dropout=0.0, state_noise=0.01)
    diffusion = dataclasses.replace(base.policy.diffusion, loss=loss)
    cfg = dataclasses.replace(
        run_cfg(dataset, seed=1, steps=6),
        policy=dataclasses.replace(base.policy, diffusion=diffusion),
        init_from=str(tmp_path / "base"),
        output_dir=str(tmp_path / "tuned"),
    )
    path, stats = init_stats(cfg, dataset[1])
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
    with pytest.raises(ValueError, match=r"other settings \(policy\."):  # it keeps the policy
        prepare_output(dataclasses.replace(resumed, policy=base.policy))
    (tmp_path / "base").rename(tmp_path / "moved")  # a resumed fine-tune needs only its own run
    train_run(resumed, echo=lines.append)  # ... and it is not re-initialised
    assert any("resumed from" in line for line in lines)
    assert not any(line.startswith("initialised from") for line in lines)
    records = [json.loads(x) for x in (tmp_path / "tuned/metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [3, 6, 9]
    (tmp_path / "moved").rename(tmp_path / "base")

    wider = dataclasses.replace(diffusion, network=dataclasses.replace(TINY, width=48))
    for changed, name in [
        (wider, "policy.diffusion.network.width"),
        (dataclasses.replace(diffusion, plan_frame="relative"), "policy.diffusion.plan_frame"),
    ]:
        bad = dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy, diffusion=changed))
        with pytest.raises(ValueError, match=re.escape(f"differ in ['{name}']")):
            init_stats(bad, dataset[1])
    other_bc = dataclasses.replace(cfg.policy, bc=dataclasses.replace(cfg.policy.bc, hidden=(8,)))
    assert init_stats(dataclasses.replace(cfg, policy=other_bc), dataset[1])[0] == path  # unused
    with pytest.raises(ValueError, match="differ from this dataset"):
        init_stats(cfg, make_spec(3))
    with pytest.raises(CheckpointError, match="neither a checkpoint file nor a folder"):
        init_stats(dataclasses.replace(cfg, init_from=str(tmp_path / "nothing")), dataset[1])


def test_a_checkpoint_of_another_format_version_is_refused_by_name(dataset, tmp_path, monkeypatch):
    cfg = run_cfg(dataset, steps=3, checkpoint_every=3)
    make_trainer(dataset, tmp_path, cfg).train()
    monkeypatch.setattr("mimicd.checkpoint.FORMAT_VERSION", 99)
    with pytest.raises(CheckpointError, match="format version 2; this mimicd reads version 99"):
        load_policy(tmp_path)


@pytest.mark.parametrize("warmup", [False, True])
def test_ema_update_is_the_exact_formula(warmup):
    update = ema_update(0.999, warmup)
    ema, w = [torch.zeros(3)], [torch.ones(3)]
    expected = torch.zeros(3)
    for n in range(40):
        d = min(0.999, (1 + n) / (10 + n)) if warmup else 0.999
        expected = d * expected + (1 - d) * 1.0  # e <- d·e + (1 − d)·w
        update(ema, w, torch.tensor(n))
        torch.testing.assert_close(ema[0], expected, rtol=1e-6, atol=0)
    # with the warm-up the first update decays by 1/10 only; without it, by 0.999
    assert float(expected[0]) > 0.5 if warmup else float(expected[0]) < 0.05


@pytest.mark.parametrize("warmup", [False, True])
def test_the_trainers_ema_is_the_update_applied_to_every_step(dataset, tmp_path, warmup):
    cfg = run_cfg(dataset, steps=4, ema_warmup=warmup, ema_decay=0.9, lr_schedule="constant")
    t = make_trainer(dataset, tmp_path, cfg)
    expected = {}
    for n in range(4):  # update n: the first copies the weights (AveragedModel), then the EMA
        t.train_step()
        d = 0.0 if n == 0 else min(0.9, (1 + n) / (10 + n)) if warmup else 0.9
        for k, v in params(t.policy).items():
            if v.is_floating_point():
                expected[k] = d * expected.get(k, v) + (1 - d) * v
    for k, v in params(t.ema.module).items():
        torch.testing.assert_close(v, expected[k], rtol=1e-5, atol=1e-7)


def test_the_loops_signal_handlers_act_while_active_and_restore_what_they_replaced():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGCONT)}
    with StopRequest() as stop, Suspensions() as stopped:
        assert all(signal.getsignal(s) is not h for s, h in before.items())
        for _ in range(5):  # typical laps of about 10 ms
            time.sleep(0.01)
            stopped.lap()
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signal == "SIGTERM"
        time.sleep(0.2)  # a lap that took 0.2 s and in which the process was continued
        os.kill(os.getpid(), signal.SIGCONT)
        stopped.lap()
        assert 0.15 < stopped.take() < 0.2
        assert stopped.take() == 0.0  # taken once
        with pytest.raises(KeyboardInterrupt):  # a second stop signal stops at once
            os.kill(os.getpid(), signal.SIGINT)
        written = []
        with pytest.raises(KeyboardInterrupt):  # ...but a save in progress is finished first
            with stop.hold():
                os.kill(os.getpid(), signal.SIGINT)
                written.append("the rest of the save")
        assert written == ["the rest of the save"]
        with stop.hold(final=True):  # the last save: the loop ends after it anyway
            os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):  # the deferral ended with its block
            os.kill(os.getpid(), signal.SIGINT)
    assert {s: signal.getsignal(s) for s in before} == before


def test_a_second_signal_during_the_last_save_keeps_the_save_and_the_stop(dataset, tmp_path):
    """Ctrl-C asks for a stop; one more (``pkill -f`` matching ``uv run`` and its child sends
    two) arriving while that stop's checkpoint is written must not lose it."""
    t = make_trainer(dataset, tmp_path, run_cfg(dataset, steps=100, checkpoint_every=50))
    step, save = t.train_step, t.checkpointer.save

    def train_step():
        out = step()
        if t.step == 4:
            os.kill(os.getpid(), signal.SIGINT)
        return out

    def save_with_a_second_signal(n):
        os.kill(os.getpid(), signal.SIGINT)
        return save(n)

    t.train_step, t.checkpointer.save = train_step, save_with_a_second_signal
    t.train()
    assert t.stopped_by == "SIGINT" and t.step == 4
    names = [p.name for p in checkpoints(tmp_path / "checkpoints")]
    assert names == ["checkpoint-000000000004.torchrl"]
    assert make_trainer(dataset, tmp_path, run_cfg(dataset, steps=100)).resume().name == names[0]
