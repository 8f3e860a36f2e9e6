"""The joint training loop: Σ_i L_i, one AdamW step over every agent's parameters per iteration.

Per step: draw windows (time-aligned joint windows, or each agent its own batch), compute
``policy(batch)["loss"]`` (the exact sum of the per-agent terms), clip the global gradient norm,
step AdamW and the learning-rate schedule, update the EMA of the weights. Library pieces used:
``torch.optim.AdamW``, ``torch.optim.lr_scheduler`` (``LinearLR`` warm-up, ``CosineAnnealingLR``),
``torch.optim.swa_utils.AveragedModel`` (the EMA: one averaged copy of the whole policy is
exactly one EMA per agent, since EMA is elementwise: its first update copies the weights, update
n >= 1 is e ← d·e + (1 − d)·w; :func:`ema_update` gives d, with the optional warm-up), and
``torchrl.checkpoint`` through :mod:`mimicd.checkpoint`.

Everything random flows from ``TrainConfig.seed``: the window sampler and the diffusion noise
have their own generators, dropout uses the global torch RNG; all of them, the optimizer, the
schedule and the EMA are checkpointed, so on CPU a resumed run reproduces the uninterrupted one
bit for bit.

Output folder::

    config.json            the resolved run config
    metrics.jsonl          one record per ``log_every`` steps (mean losses per agent, lr, grad
                           norm, steps per second; ``suspended_s`` where the process was stopped)
    checkpoints/checkpoint-<step>.torchrl   the newest ``keep_last``
"""

from __future__ import annotations

import json
import uuid
from contextlib import nullcontext
from pathlib import Path

import torch
from tensordict import TensorDict
from torch.optim.lr_scheduler import ConstantLR, CosineAnnealingLR, LinearLR, SequentialLR
from torch.optim.swa_utils import AveragedModel
from tqdm.auto import tqdm

from mimicd import distributed
from mimicd.checkpoint import Checkpointer, generators_state
from mimicd.config import TrainConfig, WandbConfig
from mimicd.data.windows import WindowSampler
from mimicd.distributed import World
from mimicd.hardware import autocast
from mimicd.nn import DiTDenoiser, MLPNet
from mimicd.policy import MultiAgentPolicy
from mimicd.pretrained import training_seconds
from mimicd.runtime import Runtime
from mimicd.signals import StopRequest, Suspensions
from mimicd.sources import load_weights, resolve_checkpoint


def make_scheduler(optimizer: torch.optim.Optimizer, cfg: TrainConfig):
    """Linear warm-up over ``warmup_steps``, then constant or cosine decay to 0."""
    rest = max(cfg.steps - cfg.warmup_steps, 1)
    if cfg.lr_schedule == "cosine":
        main = CosineAnnealingLR(optimizer, T_max=rest)
    else:
        main = ConstantLR(optimizer, factor=1.0, total_iters=0)
    if cfg.warmup_steps == 0:
        return main
    warmup = LinearLR(optimizer, start_factor=1 / cfg.warmup_steps, total_iters=cfg.warmup_steps)
    return SequentialLR(optimizer, [warmup, main], milestones=[cfg.warmup_steps])


def ema_update(decay: float, warmup: bool):
    """``multi_avg_fn`` of ``AveragedModel``: EMA with decay ``min(decay, (1 + n) / (10 + n))``
    at update n when ``warmup`` (torch's ``get_ema_multi_avg_fn`` has a fixed decay)."""

    @torch.no_grad()
    def update(ema: list[torch.Tensor], current: list[torch.Tensor], n_averaged) -> None:
        n = int(n_averaged)
        d = min(decay, (1 + n) / (10 + n)) if warmup else decay
        torch._foreach_lerp_(ema, current, 1 - d)

    return update


def compile_networks(policy: torch.nn.Module) -> None:
    """``torch.compile`` every DiT / MLP of ``policy`` in place (state-dict keys unchanged)."""
    for m in policy.modules():
        if isinstance(m, DiTDenoiser | MLPNet):
            m.compile()


class JointLoss(torch.nn.Module):
    """The policy's joint loss as a dict of tensors: what DistributedDataParallel wraps (it
    finds the graph's tensors in dicts, not in a TensorDict). All heads are in this one module,
    so one backward of the summed loss and one all-reduce cover every agent."""

    def __init__(self, policy: MultiAgentPolicy):
        super().__init__()
        self.policy = policy

    def forward(self, batch: TensorDict, generator: torch.Generator) -> dict[str, torch.Tensor]:
        return dict(self.policy(batch, generator=generator).items())


class RankGenerators:
    """The generators of every rank, as one checkpoint entry (``rank_<r>`` -> their states):
    :meth:`gather` collects them before a save (every rank takes part), and on resume each
    rank takes its own.

    Each rank's process-global torch RNG (``GLOBAL``: dropout draws from it) is kept beside
    them. The checkpoint's own ``rng`` entry holds rank 0's only, so after the whole checkpoint
    is loaded :meth:`restore_global` gives every rank back its own."""

    GLOBAL, CUDA = "torch_global", "cuda_global"  # the CPU's, and the current GPU's

    def __init__(self, gens: dict[str, torch.Generator], world: World):
        self.gens, self.world = gens, world
        self.gathered: dict = {}
        self.loaded_global: dict[str, torch.Tensor] = {}

    def gather(self) -> None:
        local = {name: g.get_state() for name, g in self.gens.items()}
        local[self.GLOBAL] = torch.get_rng_state()
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            local[self.CUDA] = torch.cuda.get_rng_state()
        states = distributed.all_gather(local, self.world)
        self.gathered = {f"rank_{r}": s for r, s in enumerate(states)}

    def restore_global(self) -> None:
        """Set this rank's global torch RNG to the state its checkpoint holds for it (run after
        the checkpoint's ``rng`` entry, which holds rank 0's, was loaded)."""
        if self.GLOBAL in self.loaded_global:
            torch.set_rng_state(self.loaded_global[self.GLOBAL])
        if self.CUDA in self.loaded_global and torch.cuda.is_available():
            torch.cuda.set_rng_state(self.loaded_global[self.CUDA])

    def state_dict(self) -> dict:
        return self.gathered

    def load_state_dict(self, state: dict) -> None:
        if len(state) != self.world.size:
            raise ValueError(
                f"the checkpoint holds the generators of {len(state)} processes; resume it with "
                f"the same number (--nproc_per_node x --nnodes = {len(state)})"
            )
        mine = state[f"rank_{self.world.rank}"]
        for name, g in self.gens.items():
            g.set_state(mine[name].cpu())
        # absent from checkpoints written before they were kept: rank 0's global state then
        self.loaded_global = {k: mine[k].cpu() for k in (self.GLOBAL, self.CUDA) if k in mine}


class Trainer:
    """Train ``policy`` on windows drawn by ``sampler``, saving through ``checkpointer``.

    The run folder is the checkpointer's (``config.json``, ``metrics.jsonl`` and
    ``checkpoints/`` inside it). ``wandb_cfg``: optional Weights & Biases logging.

    ``runtime`` (:class:`~mimicd.runtime.Runtime`) is where and how it runs, resolved once by
    the builder (the trainer applies it: threads, device, compilation). Under ``torchrun`` (its
    ``world``, :mod:`mimicd.distributed`) each rank trains on its own ``sampler`` (its share
    of the global batch, its own generator) through one DistributedDataParallel module over
    all heads; rank 0 alone writes the folder, and a checkpoint holds every rank's generators.
    """

    def __init__(
        self,
        policy: MultiAgentPolicy,
        sampler: WindowSampler,
        cfg: TrainConfig,
        checkpointer: Checkpointer,
        runtime: Runtime,
        wandb_cfg: WandbConfig | None = None,
    ):
        self.cfg, self.checkpointer, self.world = cfg, checkpointer, runtime.world
        self.out = checkpointer.run_dir
        self.stopped_by: str | None = None  # the signal that ended the last train(), if any
        self.wandb_cfg = wandb_cfg or WandbConfig()
        self.device, self.amp, self.compiled = runtime.device, runtime.amp, runtime.compiled
        if self.world.distributed and self.device.type == "cuda":
            torch.cuda.set_device(self.device)
        torch.set_num_threads(runtime.threads)  # processes on one machine share its cores
        world = self.world
        # dropout and anything else on the global RNG (each rank its own stream)
        torch.manual_seed(distributed.rank_seed(cfg.seed, world.rank))
        self.policy = policy.to(self.device).train()
        if self.compiled:
            compile_networks(policy)
        self.n_agents = len(policy.agents)
        self.sampler = sampler
        noise_seed = distributed.rank_seed(cfg.seed + 1, world.rank)
        self.noise_gen = torch.Generator(self.device).manual_seed(noise_seed)
        self.params = [p for p in policy.parameters() if p.requires_grad]
        self.ddp = self._ddp() if world.distributed else None  # after compiling: it wraps them
        self.optimizer = torch.optim.AdamW(
            self.params, lr=cfg.lr, weight_decay=cfg.weight_decay, betas=cfg.betas, fused=True
        )
        self.scheduler = make_scheduler(self.optimizer, cfg)
        self.ema = None
        if cfg.ema_decay > 0:
            self.ema = AveragedModel(
                policy, multi_avg_fn=ema_update(cfg.ema_decay, cfg.ema_warmup), use_buffers=True
            )
        self.step = 0
        self.state = {"step": 0, "run_id": uuid.uuid4().hex[:8]}
        self._attach(checkpointer)

    def _ddp(self):
        """One DistributedDataParallel module over every head's joint loss."""
        from torch.nn.parallel import DistributedDataParallel

        ids = [self.device.index] if self.device.type == "cuda" else None
        # find_unused_parameters: a head's null token, say, gets no gradient in a step
        # without condition dropout
        return DistributedDataParallel(
            JointLoss(self.policy), device_ids=ids, find_unused_parameters=True
        )

    def _attach(self, checkpointer: Checkpointer) -> None:
        """Give the checkpointer everything a checkpoint holds: weights, optimizer, schedule,
        generators (each rank's, under torchrun), the step, and the EMA where there is one."""
        gens = {"sampler": self.sampler.generator, "noise": self.noise_gen}
        if self.world.distributed:
            self.generators = RankGenerators(gens, self.world)
        else:
            self.generators = generators_state(gens)
        checkpointer.attach(
            policy=self.policy,
            optimizer=self.optimizer,
            scheduler=self.scheduler,
            generators=self.generators,
            trainer=self.state,
            **({"ema": self.ema} if self.ema is not None else {}),
        )

    @property
    def checkpoint_dir(self) -> Path:
        return self.checkpointer.directory

    def next_batch(self) -> TensorDict:
        if self.cfg.batching == "independent":  # each agent its own draw: batch [N, B]
            batch = torch.stack([self.sampler.sample() for _ in range(self.n_agents)])
        else:
            batch = self.sampler.sample()
        return batch.to(self.device)

    def train_step(self) -> tuple[TensorDict, torch.Tensor]:
        """One joint optimizer step; returns the loss terms (detached) and the grad norm."""
        batch = self.next_batch()
        with autocast(self.amp, self.device):
            if self.ddp is not None:  # the gradients are averaged over the ranks in backward
                out = TensorDict(self.ddp(batch, self.noise_gen), batch_size=[])
            else:
                out = self.policy(batch, generator=self.noise_gen)
        self.optimizer.zero_grad(set_to_none=True)
        out["loss"].backward()
        clip = self.cfg.grad_clip if self.cfg.grad_clip > 0 else float("inf")
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, clip)
        self.optimizer.step()
        self.scheduler.step()
        if self.ema is not None:
            self.ema.update_parameters(self.policy)
        self.step += 1
        return out.detach(), grad_norm.detach()

    def resume(self) -> Path:
        """Restore the newest good checkpoint of the output folder; returns its path."""
        path = self.checkpointer.load_latest()
        if self.world.distributed:
            self.generators.restore_global()
        self.step = int(self.state["step"])
        if self.world.main:
            self._truncate_metrics()
        distributed.barrier(self.world)
        return path

    def init_weights(self, path: str | Path) -> Path:
        """Start from the trained weights (and EMA) at ``path``, a checkpoint file or run folder;
        the optimizer, schedule and step stay fresh. Returns the checkpoint used."""
        path = resolve_checkpoint(path)
        load_weights(path, self.policy, self.ema)
        return path

    def save(self) -> Path | None:
        """Checkpoint the step reached (every rank takes part; rank 0 writes): its path, on
        rank 0."""
        self.state["step"] = self.step
        if self.world.distributed:
            self.generators.gather()
        path = None
        if self.world.main:
            seconds = training_seconds(self.out, self.step)
            for module in (self.policy, self.ema.module if self.ema is not None else None):
                if getattr(module, "origin", None) is not None:  # what save_pretrained records
                    module.origin.at_step(self.step, seconds)
            path = self.checkpointer.save(self.step)
        distributed.barrier(self.world)  # no rank runs ahead of a checkpoint being written
        return path

    def train(self, stop_after: int | None = None) -> dict:
        """Train to ``cfg.steps`` (or stop after ``stop_after`` steps, for tests of resume).

        Returns the last logged record (the losses averaged over the ranks).
        """
        cfg, main = self.cfg, self.world.main
        self.out.mkdir(parents=True, exist_ok=True)
        if main:
            (self.out / "config.json").write_text(
                json.dumps(self.checkpointer.run_config, indent=2) + "\n"
            )
        end = cfg.steps if stop_after is None else min(cfg.steps, stop_after)
        run = self._wandb() if main else None
        show = cfg.progress and main
        bar = tqdm(total=cfg.steps, initial=self.step, disable=not show, desc="train")
        sums: dict[str, float] = {}
        stop, stopped = StopRequest(), Suspensions()
        count, t0, record = 0, stopped.tick, {}
        with stop, stopped, open(self.out / "metrics.jsonl", "a") if main else nullcontext() as log:
            signal_now = None
            while self.step < end and not signal_now:
                stopped.lap()
                out, grad_norm = self.train_step()
                for k, v in out.items():
                    sums[k] = sums.get(k, 0.0) + float(v)
                sums["grad_norm"] = sums.get("grad_norm", 0.0) + float(grad_norm)
                count += 1
                bar.update(1)
                # every rank stops at the same step, whichever got the signal
                if distributed.any_rank(stop.signal is not None, self.world):
                    signal_now = stop.signal or "SIGTERM"
                last = self.step == end or signal_now is not None
                if self.step % cfg.log_every == 0 or last:
                    now, suspended = stopped.lap(), stopped.take()
                    record = self._record(sums, count, now - t0 - suspended, suspended)
                    if main:
                        log.write(json.dumps(record) + "\n")
                        log.flush()
                    if run is not None:
                        run.log(record, step=self.step)
                    bar.set_postfix({k: f"{v:.4g}" for k, v in record.items() if "loss" in k})
                    sums, count, t0 = {}, 0, now  # the windows tile the run
                if self.step % cfg.checkpoint_every == 0 or last:
                    with stop.hold(final=last):  # a second Ctrl-C would lose this save
                        self.save()
        bar.close()
        if run is not None:
            run.finish()
        self.stopped_by = signal_now
        if main:
            self._report(record, signal_now)
        return record

    def _record(self, sums: dict, count: int, seconds: float, suspended: float) -> dict:
        """One metrics record: the step, the losses and grad norm averaged over the ``count``
        steps since the last record (and over the ranks), the lr, the steps per second of the
        ``seconds`` spent training, and the time suspended where there was any."""
        mean = distributed.mean_over_ranks({k: v / count for k, v in sums.items()}, self.world)
        record = {"step": self.step, **mean}
        record["lr"] = self.optimizer.param_groups[0]["lr"]
        record["steps_per_s"] = count / max(seconds, 1e-9)
        if suspended:
            record["suspended_s"] = suspended
        return record

    def _report(self, record: dict, signal_now: str | None) -> None:
        """The lines a finished (or stopped) train() prints: the last losses, and how to go on."""
        losses = ", ".join(f"{k} {v:.4f}" for k, v in record.items() if k.startswith("loss"))
        print(f"step {self.step}: {losses}; checkpoints in {self.checkpoint_dir}")
        if signal_now:
            print(
                f"stopped by {signal_now} at step {self.step} of {self.cfg.steps}, saved; "
                "continue with: uv run python recipes/train.py --resume true --output_dir "
                f"{self.out}"
            )

    def _truncate_metrics(self) -> None:
        """Drop metric records past the restored step (written after the checkpoint)."""
        path = self.out / "metrics.jsonl"
        if path.exists():
            lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
            kept = [ln for ln in lines if json.loads(ln)["step"] <= self.step]
            path.write_text("".join(ln + "\n" for ln in kept))

    def _wandb(self):
        w = self.wandb_cfg
        if w.mode == "disabled":
            return None
        import wandb  # imported only when used: it is slow to import

        return wandb.init(
            project=w.project,
            entity=w.entity,
            name=w.name or self.out.name,
            mode=w.mode,
            dir=str(self.out),
            config=self.checkpointer.run_config,
            id=self.state["run_id"],
            resume="allow",
        )
