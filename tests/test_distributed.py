"""Data-parallel training under torchrun: 2 gloo processes on this machine, against one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import torch
from conftest import REPO, make_spec, write_dataset

from mimicd import distributed
from mimicd.config import (
    BCConfig,
    CollectConfig,
    MultiAgentPolicyConfig,
    TrainConfig,
    TrainRunConfig,
)
from mimicd.runtime import Runtime

STEPS, BATCH = 5, 8
STEPS_KILLED = 150


def _config(ds, out, dropout: float = 0.0, **train) -> TrainRunConfig:
    fields = dict(
        steps=STEPS,
        batch_size=BATCH,
        batching="paired",
        log_every=1,
        checkpoint_every=STEPS,
        progress=False,
        amp="none",
        compile="false",
        threads=1,
    )
    return TrainRunConfig(
        dataset=str(ds),
        output_dir=str(out),
        policy=MultiAgentPolicyConfig(method="bc", bc=BCConfig(hidden=(32, 32), dropout=dropout)),
        train=TrainConfig(**(fields | train)),
    )


def _trainer(cfg: TrainRunConfig, world: distributed.World = distributed.SINGLE):
    """The run's trainer, built as ``recipes/train.py`` builds it (rank 0 prepares the folder;
    a new trainer seeds every rank afresh)."""
    from mimicd import run

    distributed.on_main_first(lambda: run.prepare_output(cfg), world)
    data = run.make_dataset(cfg)
    policy = run.make_policy(cfg.policy, data.spec, data.stats, data.frames, seed=0)
    runtime = Runtime.for_training(cfg.train)
    return run.make_trainer(cfg, policy, data, run.output_dir(cfg), runtime, echo=lambda _: None)


def _fixed_windows(seed: int = 3) -> torch.Tensor:
    """``[STEPS, BATCH]`` window starts, away from the episode ends (no padding)."""
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 12, (STEPS, BATCH), generator=g)  # episode 0: frames 0..19


TRAIN = textwrap.dedent("""
    import sys, torch
    sys.path.insert(0, {tests!r})
    from test_distributed import _config, _fixed_windows, _trainer
    from mimicd import distributed
    world = distributed.init("gloo")
    trainer = _trainer(_config({ds!r}, {out!r}), world)
    assert trainer.sampler.batch_size == {batch} // world.size
    starts = _fixed_windows()
    # this rank's half of the fixed windows of each step
    trainer.next_batch = lambda: trainer.sampler.sample(
        starts[trainer.step].chunk(world.size)[world.rank]
    )
    trainer.train()
""")


RESUME = textwrap.dedent("""
    import dataclasses, sys
    sys.path.insert(0, {tests!r})
    from test_distributed import _config, _trainer
    from mimicd import distributed
    world = distributed.init("gloo")
    _trainer(_config({ds!r}, {out!r} + "/whole", 0.5, steps=10, checkpoint_every=10), world).train()
    half = _config({ds!r}, {out!r} + "/halves", 0.5, steps=5, checkpoint_every=5)
    _trainer(half, world).train()
    rest = dataclasses.replace(half, resume=True, train=dataclasses.replace(half.train, steps=10))
    _trainer(rest, world).train()
""")


def _torchrun(*args, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--standalone",
            "--nproc_per_node=2",
            *args,
        ],
        cwd=REPO,
        env={**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kw,
    )


def test_two_ranks_with_half_batches_match_one_process(tmp_path):
    """The same windows split over 2 gloo ranks (half the per-rank batch) give the parameters
    of one process on the whole batch after 5 steps (DDP averages the gradients of the summed
    loss; one AdamW step; the EMA follows)."""
    from mimicd import run

    ds = tmp_path / "ds"
    write_dataset(ds, make_spec(2), [20, 25])
    script = TRAIN.format(
        tests=str(REPO / "tests"), ds=str(ds), out=str(tmp_path / "ddp"), batch=BATCH
    )
    proc = _torchrun("--no-python", sys.executable, "-c", script)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out

    trainer = _trainer(_config(ds, tmp_path / "one"))
    starts = _fixed_windows()
    trainer.next_batch = lambda: trainer.sampler.sample(starts[trainer.step])
    trainer.train()

    for ema in (False, True):
        two, _ = run.load_policy(tmp_path / "ddp", ema=ema)
        one, _ = run.load_policy(tmp_path / "one", ema=ema)
        for (name, a), b in zip(two.state_dict().items(), one.state_dict().values(), strict=True):
            if a.is_floating_point():
                rel = (a - b).norm() / b.norm().clamp_min(1e-12)
                assert rel <= 1e-6, f"{name} (ema={ema}): relative difference {rel:.2e}"
    # rank 0 alone wrote the metrics: one record per step
    lines = (tmp_path / "ddp/metrics.jsonl").read_text().splitlines()
    assert len(lines) == STEPS


def test_a_resumed_two_rank_run_is_the_uninterrupted_one(tmp_path):
    """10 steps in one go, or 5, a restart and 5 more, on 2 ranks with dropout: the same
    parameters, bit for bit. Each rank's sampler, noise and global (dropout) RNG come back as
    its own, not rank 0's."""
    from mimicd import run

    ds = tmp_path / "ds"
    write_dataset(ds, make_spec(2), [20, 25])
    script = RESUME.format(tests=str(REPO / "tests"), ds=str(ds), out=str(tmp_path))
    proc = _torchrun("--no-python", sys.executable, "-c", script)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    for ema in (False, True):
        whole, _ = run.load_policy(tmp_path / "whole", ema=ema)
        halves, _ = run.load_policy(tmp_path / "halves", ema=ema)
        for name, a in whole.state_dict().items():
            torch.testing.assert_close(halves.state_dict()[name], a, rtol=0, atol=0, msg=name)


def test_a_killed_rank_resumes_from_the_last_good_checkpoint(tmp_path):
    """A 2-rank smoke training: SIGKILL one rank mid-run (torchrun ends the other), then
    ``--resume true`` continues from the last checkpoint to the end; every rank's generators
    come back (a checkpoint holds both)."""
    ds = tmp_path / "ds"
    write_dataset(ds, make_spec(2), [20, 25])
    out = tmp_path / "run"
    args = [
        "recipes/train.py",
        "--config_path",
        "recipes/configs/smoke.yaml",
        "--dataset",
        ds,
        "--output_dir",
        out,
        "--train.steps",
        STEPS_KILLED,
        "--train.checkpoint_every",
        25,
        "--train.log_every",
        25,
        "--train.progress",
        "false",
        "--train.compile",
        "false",
        "--train.threads",
        1,
    ]
    proc = _torchrun(*map(str, args))
    deadline = time.time() + 240
    ckpts = out / "checkpoints"
    while not (ckpts.exists() and len(list(ckpts.glob("checkpoint-*"))) >= 2):
        assert proc.poll() is None, proc.stdout.read()
        assert time.time() < deadline, "no checkpoint in time"
        time.sleep(0.2)
    ranks = subprocess.run(
        ["pgrep", "-f", "-P", str(proc.pid), "recipes/train.py"], capture_output=True, text=True
    ).stdout.split()
    assert len(ranks) == 2, ranks
    os.kill(int(ranks[-1]), signal.SIGKILL)
    proc.communicate(timeout=120)
    assert proc.returncode != 0
    saved = sorted(int(p.name.split("-")[1].split(".")[0]) for p in ckpts.glob("checkpoint-*"))
    assert saved[-1] < STEPS_KILLED

    proc = _torchrun(*map(str, args), "--resume", "true")
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, text
    assert f"(step {saved[-1]})" in text  # the newest good checkpoint
    lines = (out / "metrics.jsonl").read_text().splitlines()
    steps = [json.loads(line)["step"] for line in lines]
    assert steps == sorted(set(steps)) and steps[-1] == STEPS_KILLED  # no step twice


def test_rank_seeds_and_batch_split():
    assert distributed.rank_seed(7, 0) == 7  # one rank reproduces the single-process draws
    assert len({distributed.rank_seed(7, r) for r in range(4)}) == 4
    world = distributed.World(rank=1, size=4)
    assert distributed.split_batch(32, world) == 8
    with pytest.raises(ValueError, match="does not split over 4 processes"):
        distributed.split_batch(30, world)
    with pytest.raises(ValueError, match="nccl needs CUDA"):
        distributed.resolve_backend("nccl", torch.device("cpu"))
    assert distributed.resolve_backend("auto", torch.device("cpu")) == "gloo"
    assert distributed.any_rank(True, distributed.SINGLE) is True


EXIT = textwrap.dedent("""
    import atexit, pathlib, sys, torch.distributed as dist
    from mimicd import distributed
    # registered before init, so it runs after everything init registers (atexit is LIFO):
    # what the group is as the interpreter goes down
    report = pathlib.Path({out!r}) / f"rank{{distributed.from_env().rank}}"
    atexit.register(lambda: report.write_text(str(dist.is_initialized())))
    world = distributed.init("gloo")
    assert dist.is_initialized()
    distributed.all_gather(world.rank, world)
""")


def test_every_rank_leaves_the_process_group_at_exit(tmp_path):
    """A rank that exits with its gloo group alive can be aborted as the interpreter is torn
    down (about one launch in three here), which fails the run after its work is done:
    :func:`distributed.init` has every process leave the group at exit."""
    script = tmp_path / "exit.py"
    script.write_text(EXIT.format(out=str(tmp_path)))
    proc = _torchrun(str(script))
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, text
    reports = sorted(tmp_path.glob("rank*"))
    assert len(reports) == 2, text
    assert [r.read_text() for r in reports] == ["False", "False"]


def test_two_rank_evaluation_equals_one_process(tmp_path, trained):
    """``torchrun recipes/evaluate.py`` shares the seeds out; rank 0 writes the same
    trajectories (bit for bit) and metrics as one process."""
    import draccus
    import numpy as np
    from conftest import recipe

    from mimicd.config import EvaluateConfig

    common = ["--checkpoint", trained.output_dir, "--env", "swap", "--seeds", "0,1"]
    common += ["--rollout.n_episodes", "4"]
    common += ["--rollout.amp", "none", "--rollout.compile", "false", "--threads", "1"]
    common += ["--rollout.progress", "false"]
    cfg = draccus.parse(EvaluateConfig, args=[*common, "--out", str(tmp_path / "one")])
    recipe("recipes/evaluate.py")["main"](cfg)
    proc = _torchrun("recipes/evaluate.py", *common, "--out", str(tmp_path / "two"))
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, text
    assert "(rank 1)" in text  # the second process rolled out a seed

    one, two = (np.load(tmp_path / d / "trajectories.npz") for d in ("one", "two"))
    assert sorted(one.files) == sorted(two.files) == ["mimicd_seed0", "mimicd_seed1"]
    for name in one.files:
        np.testing.assert_array_equal(one[name], two[name])
    metrics = [json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("one", "two")]
    assert metrics[0]["results"] == metrics[1]["results"]


def test_two_rank_collection_merges_to_the_one_process_dataset(tmp_path):
    """Each rank collects a block of the episodes into its shard, rank 0 merges them: the
    dataset one process collects with the same seeds, frame for frame."""
    from mimicd.collect import collect
    from mimicd.data import load, read_info
    from mimicd.data.provenance import collected_seeds

    one = tmp_path / "one"
    collect(CollectConfig("swap", 4, one, seed=5, progress=False))
    two = tmp_path / "two"
    args = ["--env", "swap", "--n_episodes", 4, "--seed", 5, "--out", two, "--progress", "false"]
    proc = _torchrun("recipes/collect.py", *map(str, args))
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, text
    assert not two.with_name("two.shards").exists()  # merged, then removed

    a, b = load(one), load(two)
    assert a.batch_size == b.batch_size
    for key in a.keys(include_nested=True, leaves_only=True):
        assert torch.equal(a[key], b[key]), key
    assert read_info(one).episode_tasks == read_info(two).episode_tasks
    assert collected_seeds(one) == collected_seeds(two)
