"""Executing and evaluating policies: rollouts, and the evaluate / reproduce / diagnose recipes."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from mimicd.config.checks import AMP_CHOICES, compile_setting
from mimicd.config.checks import choice as _choice
from mimicd.config.checks import positive as _positive
from mimicd.config.policy import LABELS, ExecutionConfig

ENVS = ("swap", "road")  # the planar scenes (stored trajectories, planar rollouts)
ROLLOUT_ENVS = (*ENVS, "lift")  # every scene a policy can be rolled out in


@dataclass
class EnvRolloutConfig:
    """How to execute a policy in an environment (which environment and seed are arguments)."""

    convention: str = "paper"  # start convention: "paper" (evaluation) or "data" (demos)
    n_episodes: int = 100  # E, run at once
    tracking: str = "perfect"  # "perfect" (the official evaluation: no simulator) or "env"
    # planning precision: "auto" (bf16 autocast where the hardware multiplies bf16 natively,
    # else fp32), "none" (fp32) or "bf16"
    amp: str = "auto"
    # plan through torch.compile-d denoisers (compiles once, seconds): "auto" (on CPUs), "true"
    # or "false"
    compile: str = "auto"
    progress: bool = True  # tqdm bar per rollout

    def __post_init__(self):
        _choice(self, "convention", ("paper", "data"))
        _choice(self, "tracking", ("perfect", "env"))
        _choice(self, "amp", AMP_CHOICES)
        self.compile = compile_setting(self.compile)
        _positive(self, "n_episodes")


@dataclass
class LiftEvalConfig:
    """The two-arm lift evaluation (``evaluate.py --env lift``): held-out pot placements × the
    ``--seeds`` of the arms' noise, episodes run in parallel processes."""

    placements: int = 20  # held-out pot placements
    # placement p is drawn by environment seed first_placement + p; every one of them must
    # differ from the seeds the training demos were collected with (checked when the
    # policy's dataset is at hand)
    first_placement: int = 1_000_000
    # instead, the placements of the first `placements` training demos, in collection order (the
    # paper's protocol: its test placements were demo seeds). A diagnostic of what a policy
    # memorised per placement (each episode records the demo's side), never a held-out score:
    # --card refuses it
    demo_placements: bool = False
    workers: int = 2  # parallel processes (each one torch thread and its own simulator)
    # length of an episode at 20 Hz; None: the training demos' (their card; 700 without them)
    control_steps: int | None = None
    videos: int = 2  # episodes filmed (the first placements, first seed); 0 = none
    camera: str = "frontview"  # the robosuite camera filmed (frontview, birdview, agentview, …)
    video_size: int = 256  # square frames (pixels)
    # film every k-th control step (20 Hz), rounded to whole policy steps (the lift presets'
    # are 5 control steps: every policy step is filmed); about 50 ms a frame with OSMesa
    video_every: int = 4

    def __post_init__(self):
        _positive(self, "placements", "workers", "video_size", "video_every")
        if self.control_steps is not None:
            _positive(self, "control_steps")
        if self.videos < 0 or self.first_placement < 0:
            raise ValueError("--lift.videos and --lift.first_placement must be >= 0")


def parse_seeds(seeds: str) -> list[int]:
    """``"0,10,20"`` -> ``[0, 10, 20]``, with an error naming a bad entry."""
    try:
        return [int(s) for s in seeds.split(",")]
    except ValueError:
        raise ValueError(f"seeds must be comma-separated integers, got {seeds!r}") from None


@dataclass
class ExecutionOverrides:
    """The diffusion execution settings (:class:`~mimicd.config.ExecutionConfig`) an
    evaluation replaces: each one given replaces the run's, each left out (None) stays as the
    run was trained. ``plan_bound -1`` turns off a plan bound the run was trained with."""

    n_action_steps: int | None = None  # h, plan steps executed before the agent replans
    num_inference_steps: int | None = None  # N, sampler steps
    sampler: str | None = None  # "euler" or "heun"
    guidance_scale: float | None = None  # classifier-free guidance w (needs condition dropout)
    plan_bound: float | None = None  # m >= 0: plans clamped to the demos' range ± m x its span

    def __post_init__(self):
        bound = self.plan_bound
        if bound is not None and bound != -1 and not bound >= 0:
            raise ValueError(f"--execution.plan_bound must be >= 0, or -1 (off), got {bound}")
        ExecutionConfig(**self.given())  # the same checks as a trained run's settings

    def given(self) -> dict:
        """The settings given, as ExecutionConfig values (``plan_bound -1``: None, off)."""
        out = {k: v for k, v in dataclasses.asdict(self).items() if v is not None}
        if out.get("plan_bound") == -1:
            out["plan_bound"] = None
        return out


@dataclass
class EvaluateConfig:
    """``recipes/evaluate.py``: roll a trained run out, or score stored trajectories."""

    checkpoint: str | None = None  # a run folder or checkpoint file to roll out
    trajectories: str | None = None  # or a .npz of (episodes, agents, T, 2) arrays to score
    env: str | None = None  # swap | road | lift (default: the checkpoint's dataset scene)
    methods: str | None = None  # comma-separated method prefixes of --trajectories arrays
    seeds: str = "0"  # comma-separated seeds: of the rollouts, or of the arrays to keep
    ema: bool = True  # evaluate the EMA weights
    threads: int | None = None  # torch CPU threads (default: the cores this process may use)
    # where the swap and road policies plan: cpu, cuda, cuda:N, or auto (a GPU where there is
    # one); the lift's episodes always run on CPU worker processes
    device: str = "cpu"
    # expert set for EMD: auto (official when $MIMICD_REFERENCE is found, else the run's own
    # demos or the shipped datasets/<env>_expert, else none), official, a dataset folder, none
    reference: str = "auto"
    out: str | None = None  # output folder (default outputs/eval/<name>)
    # write the results, settings and the command into the model card of the pretrained-policy
    # folder --checkpoint names (its README.md and Hub model-index metadata)
    card: bool = False
    # also write the rollouts as a LeRobot dataset here (a new folder; swap and road), with the
    # spec of the policy's training data: inspect, replay, merge or push it like demos
    save_rollouts: str | None = None
    # also write a static page of the results (index.html: the tables and the trajectory plot)
    html: str | None = None
    rollout: EnvRolloutConfig = field(default_factory=EnvRolloutConfig)
    lift: LiftEvalConfig = field(default_factory=LiftEvalConfig)  # --env lift only
    # Diffusion execution settings. Each one given replaces the run's; the others stay as the
    # run was trained.
    execution: ExecutionOverrides = field(default_factory=ExecutionOverrides)

    def __post_init__(self):
        if (self.checkpoint is None) == (self.trajectories is None):
            raise ValueError("give exactly one of --checkpoint and --trajectories")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"--threads must be >= 1, got {self.threads}")
        if self.trajectories is not None and self.env not in ENVS:
            raise ValueError("--trajectories needs --env swap or --env road")
        if self.env is not None and self.env not in ROLLOUT_ENVS:
            raise ValueError(f"--env must be one of {ROLLOUT_ENVS}, got {self.env!r}")
        if self.card and self.checkpoint is None:
            raise ValueError(
                "--card true writes into a pretrained-policy folder: give --checkpoint"
            )
        if self.save_rollouts is not None and self.checkpoint is None:
            raise ValueError("--save_rollouts writes a policy's rollouts: give --checkpoint")
        parse_seeds(self.seeds)


@dataclass
class ReproduceConfig:
    """``recipes/reproduce.py``: train every method from one preset, evaluate, tabulate."""

    env: str = "swap"  # swap | road | lift
    datasets: str | None = None  # comma-separated; default the preset's (official:<env>; lift:
    # the shipped demos)
    methods: str = ",".join(LABELS)
    # the training run every method starts from: a preset name or file (default
    # <env>_mimicd_cpu: recipes/configs/<env>_mimicd_cpu.yaml, the CPU preset); each method then
    # sets its own lines (recipes/reproduce.py METHOD_FLAGS)
    preset: str | None = None
    # train-recipe flags on top, for every method, e.g. "--train.steps 20000
    # --policy.diffusion.network.width 256"; --train.amp and --train.compile also set how the
    # evaluation plans
    overrides: str = ""
    # evaluation seeds (default the cards': swap, road 0,10,…,90, the paper's stored seeds;
    # lift 0,1,2, the arms' noise over --lift.placements held-out placements)
    seeds: str | None = None
    n_episodes: int = 100  # swap, road: episodes per seed
    lift: LiftEvalConfig = field(default_factory=LiftEvalConfig)  # --env lift only
    out: Path = Path("outputs/reproduce")  # runs, rollouts and plots: out/<env>/<dataset>-<method>
    results: Path | None = None  # the results page (default: out/<env>/results.md)
    threads: int | None = None  # torch CPU threads (default: the cores this process may use)
    progress: bool = True  # progress bars while training and rolling out
    # expert set for EMD: auto (official when $MIMICD_REFERENCE is found, else the first
    # dataset), official, or a dataset folder
    reference: str = "auto"

    def __post_init__(self):
        _choice(self, "env", ROLLOUT_ENVS)
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"--threads must be >= 1, got {self.threads}")
        bad = set(self.methods.split(",")) - set(LABELS)
        if bad:
            raise ValueError(f"--methods: unknown {sorted(bad)}; choose from {LABELS}")
        if self.seeds is not None:
            parse_seeds(self.seeds)


DIAGNOSTICS = ("meetings", "closed_loop", "next_waypoint", "emd_by_mode")


@dataclass
class DiagnoseConfig:
    """``recipes/diagnose.py``: swap diagnostics beyond the paper's metrics."""

    # meetings: same-side approaches in stored rollouts and who gave way (--trajectories);
    # closed_loop: same-side demos restarted at --start_t and rolled out (--checkpoint);
    # next_waypoint: teacher-forced first-waypoint error (--checkpoint);
    # emd_by_mode: each agent's Fréchet-EMD split by swap mode (--trajectories)
    diagnostic: str = "meetings"
    trajectories: str | None = None  # a .npz of <method>_seed<s> arrays (episodes, 2, T, 2)
    methods: str | None = None  # comma-separated methods of --trajectories (default: all)
    seeds: str | None = None  # comma-separated seeds of --trajectories (default: all)
    checkpoint: str | None = None  # a run folder or checkpoint file
    dataset: str | None = None  # demonstrations to start from (default: the run's dataset)
    start_t: str = "30,38,42"  # closed_loop: comma-separated start times
    steps: int = 30  # closed_loop: steps rolled out from each start
    repeats: int = 4  # closed_loop: rollouts per start state
    samples: int = 20  # closed_loop: plans per start state, teacher-forced
    side_t: int = 35  # meetings: the time at which "same side" is read
    threshold: float = 2.7  # agent-agent collision distance
    n: int = 200  # next_waypoint: frames drawn
    phases: str = ""  # next_waypoint: time steps of the along-track bias (e.g. 0,10,40)
    seed: int = 0
    threads: int | None = None  # torch CPU threads (default: the cores this process may use)

    def __post_init__(self):
        _choice(self, "diagnostic", DIAGNOSTICS)
        needs = "trajectories" if self.diagnostic in ("meetings", "emd_by_mode") else "checkpoint"
        if getattr(self, needs) is None:
            raise ValueError(f"--diagnostic {self.diagnostic} needs --{needs}")
