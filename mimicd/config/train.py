"""The joint training loop, logging, and the whole train-recipe run."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from mimicd.config.checks import AMP_CHOICES, compile_setting
from mimicd.config.checks import choice as _choice
from mimicd.config.checks import fraction as _fraction
from mimicd.config.checks import positive as _positive
from mimicd.config.policy import MultiAgentPolicyConfig


@dataclass
class TrainConfig:
    """The joint training loop: one optimizer step over every agent's parameters."""

    steps: int = 50_000  # optimizer steps (official: 50 k swap, 250 k road)
    batch_size: int = 32  # windows per agent per step
    # "independent": each agent draws its own windows (official); "paired": one draw of
    # time-aligned joint windows for all agents (what a centralized, joint plan needs)
    batching: str = "independent"
    # windows that start in an episode's first start_frames frames are drawn start_weight
    # times as often as the others (0 / 1: every window equally often, the official sampling).
    # Where each start state is demonstrated in several modes, these are the windows whose
    # observation leaves the mode open (mimicd/data/windows.py)
    start_frames: int = 0
    start_weight: float = 1.0
    lr: float = 2e-4  # AdamW
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    grad_clip: float = 10.0  # max global grad norm (0 = off)
    ema_decay: float = 0.999  # EMA of the weights (0 = off)
    # decay min(ema_decay, (1 + n) / (10 + n)) at update n, so short runs are not dominated by
    # the initial weights (0.999 alone keeps 37 percent of them after 1,000 steps); beyond ~9,000
    # updates it is the plain 0.999. False = official.
    ema_warmup: bool = True
    lr_schedule: str = "constant"  # "constant" (official) or "cosine" (after warm-up)
    warmup_steps: int = 0
    # "auto": bf16 autocast where the hardware multiplies bf16 natively (CPU AMX or
    # AVX-512-BF16, CUDA with bf16), else fp32; "none" (fp32) and "bf16" force one
    amp: str = "auto"
    # torch.compile each network: "auto" (on a CPU with native bf16, for runs of at least 10,000
    # steps: it costs about a minute once), "true" or "false"; see mimicd/hardware.py
    compile: str = "auto"
    seed: int = 0
    device: str = "auto"  # "auto" (CUDA when present), "cpu", "cuda", "cuda:1", …
    threads: int | None = None  # torch CPU threads (None: the cores this process may use)
    # under torchrun: the process-group backend, "auto" (NCCL on CUDA, gloo on CPUs), "gloo"
    # or "nccl"; batch_size stays the global batch, split evenly over the processes
    dist_backend: str = "auto"
    log_every: int = 100  # steps between metric records
    checkpoint_every: int = 5_000  # steps between checkpoints (the last step always saves)
    keep_last: int = 3  # checkpoints kept
    progress: bool = True  # tqdm bar
    # stored runs may name a field as it was once called: old name -> field (from_dict reads it)
    RENAMED: ClassVar[dict[str, str]] = {"num_threads": "threads"}

    def __post_init__(self):
        _positive(self, "steps", "batch_size", "log_every", "checkpoint_every", "keep_last")
        _choice(self, "batching", ("paired", "independent"))
        _choice(self, "lr_schedule", ("constant", "cosine"))
        _choice(self, "amp", AMP_CHOICES)
        _choice(self, "dist_backend", ("auto", "gloo", "nccl"))
        self.compile = compile_setting(self.compile)
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"TrainConfig.threads must be >= 1, got {self.threads}")
        if self.start_frames < 0 or self.start_weight <= 0:
            raise ValueError(
                "TrainConfig.start_frames must be >= 0 and start_weight > 0, got "
                f"{self.start_frames} and {self.start_weight}"
            )
        if self.start_weight != 1 and self.start_frames == 0:
            raise ValueError(
                f"TrainConfig.start_weight is {self.start_weight} but start_frames is 0: say "
                "how many first frames of each episode it weights (--train.start_frames)"
            )
        if self.lr <= 0:
            raise ValueError(f"TrainConfig.lr must be > 0, got {self.lr}")
        _fraction(self, "ema_decay")
        if self.warmup_steps < 0 or self.grad_clip < 0 or self.weight_decay < 0:
            raise ValueError(
                "TrainConfig.warmup_steps, grad_clip and weight_decay must be >= 0, got "
                f"{self.warmup_steps}, {self.grad_clip}, {self.weight_decay}"
            )


@dataclass
class WandbConfig:
    """Weights & Biases logging; never needs the network unless mode is "online"."""

    mode: str = "disabled"  # "online", "offline" or "disabled"
    project: str = "mimicd"
    entity: str | None = None
    name: str | None = None  # run name (default: the output folder's name)

    def __post_init__(self):
        _choice(self, "mode", ("online", "offline", "disabled"))


@dataclass
class TrainRunConfig:
    """Everything ``recipes/train.py`` needs: data, method, loop, logging, where to write."""

    # a dataset folder, hf:USER/NAME or official:<env>; several, comma-separated (e.g. scripted
    # and teleoperated demos of one task): trained on their union, statistics over the union
    dataset: str = "datasets/swap_expert"
    # with several datasets, each one's relative share of the training windows (e.g. "1,3");
    # default: every window of the union equally likely (each dataset in proportion to its size)
    dataset_weights: str | None = None
    output_dir: str | None = None  # default: outputs/train/<dataset name>-<method>
    resume: bool = False  # continue from the latest good checkpoint in output_dir
    # Fine-tune: start from the weights (and EMA) of a trained run, a run folder or checkpoint
    # file with the same network and dataset layout; the optimizer, lr schedule and step count
    # start fresh. Ignored on --resume (the run's own checkpoint holds everything).
    init_from: str | None = None
    policy: MultiAgentPolicyConfig = field(default_factory=MultiAgentPolicyConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    wandb: WandbConfig = field(default_factory=WandbConfig)

    def __post_init__(self):
        names = self.datasets
        if not all(names) or len(set(names)) != len(names):
            raise ValueError(f"--dataset {self.dataset!r}: name each dataset once, comma-separated")
        if self.dataset_weights is not None:
            weights = self.weights
            if len(weights) != len(names) or not all(w > 0 for w in weights):
                raise ValueError(
                    f"--dataset_weights {self.dataset_weights!r}: one positive weight per "
                    f"dataset ({len(names)}: {', '.join(names)})"
                )

    @property
    def datasets(self) -> list[str]:
        """The datasets named by ``dataset``, in order."""
        return dataset_names(self.dataset)

    @property
    def weights(self) -> list[float] | None:
        """``dataset_weights`` as numbers, or None."""
        if self.dataset_weights is None:
            return None
        try:
            return [float(w) for w in self.dataset_weights.split(",")]
        except ValueError:
            raise ValueError(
                f"--dataset_weights must be comma-separated numbers, got {self.dataset_weights!r}"
            ) from None


def dataset_names(dataset: str) -> list[str]:
    """The datasets of a run's ``dataset`` setting: ``"a,b"`` -> ``["a", "b"]``."""
    return [d.strip() for d in str(dataset).split(",")]


@dataclass
class ExportConfig:
    """``recipes/export.py``: a training run -> a pretrained-policy folder (mimicd.pretrained)."""

    run: str = ""  # a run folder (its newest checkpoint) or a checkpoint file
    out: str = ""  # the folder to write, e.g. models/swap_mimicd
    ema: bool = True  # export the EMA weights (what the paper evaluates), where the run kept one
    overwrite: bool = False  # replace the pretrained policy already in --out
    # where the run's training data are now, if the folder was copied or moved since (e.g. from
    # outputs/ into datasets/ to ship it); checked to hold the same spec and statistics
    dataset: str | None = None
    # one agent as a LeRobot policy instead: --agent agent_0 --lerobot OUT writes LeRobot's
    # pretrained_model folder of that agent (lerobot_policy_mimicd; --run may then also be a
    # pretrained folder or hf: id)
    agent: str | None = None
    lerobot: str | None = None

    def __post_init__(self):
        if (self.agent is None) != (self.lerobot is None):
            raise ValueError("--agent and --lerobot go together: the agent and its LeRobot folder")
        if self.lerobot is not None:
            if not self.run or self.out or self.dataset:
                raise ValueError(
                    "--lerobot writes one agent of --run: give --run, without --out or --dataset"
                )
            return
        if not self.run or not self.out:
            raise ValueError("give --run (a training run) and --out (the folder to write)")
