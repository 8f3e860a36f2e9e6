"""Configuration dataclasses: one source of truth for policies, training, rollouts and recipes.

Defaults are the paper's / the official implementation's values (DESIGN.md §1); where one is
not, its comment says so and why. Every config validates itself in ``__post_init__`` with a
message naming the field and the value. Recipes parse these with draccus
(``--policy.diffusion.network.width=128``, ``--config_path=preset.yaml``); the library never
imports the parser: :func:`to_dict` / :func:`from_dict` convert to and from the JSON saved next to
every checkpoint.

The diffusion settings are grouped by concern: ``network`` (the DiT), ``edm`` (noise levels and
preconditioning), ``loss`` (what training adds on top of the EDM loss) and ``execution`` (how a
trained policy plans: changing it never changes the weights).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

METHODS = ("diffusion", "centralized", "bc", "magail")
LABELS = ("mimicd", "vanilla", "bc", "magail", "centralized")  # names of methods in results
SAMPLERS = ("euler", "heun")
PLAN_FRAMES = ("absolute", "relative")
ENVS = ("swap", "road")


def _positive(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value < 1:
            raise ValueError(f"{type(obj).__name__}.{name} must be >= 1, got {value}")


def _choice(obj, name: str, choices) -> None:
    value = getattr(obj, name)
    if value not in choices:
        raise ValueError(f"{type(obj).__name__}.{name} must be one of {choices}, got {value!r}")


def _fraction(obj, name: str) -> None:
    value = getattr(obj, name)
    if not 0 <= value < 1:
        raise ValueError(f"{type(obj).__name__}.{name} must be in [0, 1), got {value}")


@dataclass
class ObservationConfig:
    """Which dataset features agent i observes: its observation function (o^i)."""

    own_state: bool = True  # agent i's own state
    other_states: bool = True  # the other agents' current states (MIMIC-D); False = Vanilla
    own_goal: bool = False  # agent i's goal (the paper's "extrainfo" variants)
    environment_state: bool = False  # the shared environment state, when the dataset has one

    def __post_init__(self):
        if not (self.own_state or self.other_states or self.own_goal or self.environment_state):
            raise ValueError("ObservationConfig selects no feature: enable at least one")


# --- diffusion: network, EDM, loss, execution ------------------------------------------------


@dataclass
class DiTConfig:
    """Each agent's DiT denoiser (paper size by default, ~3.9 M parameters for 2-D actions)."""

    width: int = 256  # model width
    depth: int = 3  # transformer blocks
    heads: int = 4  # attention heads
    mlp_ratio: float = 4.0  # MLP hidden width / width
    obs_token_width: int = 128  # width of the per-scalar observation tokens
    dropout: float = 0.1

    def __post_init__(self):
        _positive(self, "width", "depth", "heads", "obs_token_width")
        _fraction(self, "dropout")
        if self.width % self.heads:
            raise ValueError(
                f"DiTConfig.width ({self.width}) must be divisible by heads ({self.heads})"
            )


@dataclass
class EDMConfig:
    """EDM noise levels (Karras et al. 2022): training distribution and sampling schedule."""

    sigma_data: float | None = None  # σd; None = measured per agent on its normalised plans
    P_mean: float = -1.2  # training noise: ln σ ~ N(P_mean, P_std²)
    P_std: float = 1.2
    sigma_min: float = 0.001  # Karras schedule σ_max > … > σ_min, then 0
    sigma_max: float = 50.0
    rho: float = 7.0

    def __post_init__(self):
        if not 0 < self.sigma_min < self.sigma_max:
            raise ValueError(
                f"EDMConfig needs 0 < sigma_min < sigma_max, got {self.sigma_min}, {self.sigma_max}"
            )
        if self.sigma_data is not None and self.sigma_data <= 0:
            raise ValueError(f"EDMConfig.sigma_data must be > 0, got {self.sigma_data}")
        if self.P_std <= 0:
            raise ValueError(f"EDMConfig.P_std must be > 0, got {self.P_std}")


@dataclass
class DiffusionLossConfig:
    """What MIMIC-D's training adds to each agent's EDM loss."""

    endpoint_loss_weight: float = 2.0  # + w·MSE of the denoised first plan step (official: 2)
    # p of dropping each observation scalar in training: its own token is replaced by the
    # learned null token (the official masking; see mimicd.nn.dit.ObservationEmbedding)
    condition_dropout: float = 0.2
    # std of Gaussian noise added to every agent's observed state in training (state units),
    # the target plans kept clean: the policy learns to steer back onto the demonstrations.
    # 0 = off (official).
    state_noise: float = 0.0

    def __post_init__(self):
        _fraction(self, "condition_dropout")
        if self.state_noise < 0:
            raise ValueError(
                f"DiffusionLossConfig.state_noise must be >= 0, got {self.state_noise}"
            )
        if self.endpoint_loss_weight < 0:
            raise ValueError(
                "DiffusionLossConfig.endpoint_loss_weight must be >= 0, got "
                f"{self.endpoint_loss_weight}"
            )


@dataclass
class ExecutionConfig:
    """How a trained diffusion policy plans. None of it changes the weights, so an evaluation
    may change any of it (``evaluate.py --execution.<field>``)."""

    n_action_steps: int = 1  # h, plan steps executed before the agent replans
    num_inference_steps: int = 10  # N, sampler steps
    sampler: str = "euler"  # "euler" (official) or "heun" (EDM Algorithm 1)
    guidance_scale: float = 1.0  # classifier-free guidance w; 1 = conditional model only
    # None = off (official). m >= 0: every planned action is clamped, per dim, to the range of
    # that agent's demonstrated actions (the dataset stats' min and max) widened by m times its
    # span on each side, so a plan cannot run away once an agent leaves the demonstrations.
    plan_bound: float | None = None

    def __post_init__(self):
        _positive(self, "n_action_steps", "num_inference_steps")
        _choice(self, "sampler", SAMPLERS)
        if self.plan_bound is not None and not self.plan_bound >= 0:
            raise ValueError(
                f"ExecutionConfig.plan_bound must be None (off) or >= 0, got {self.plan_bound}"
            )


EXECUTION_SETTINGS = tuple(f.name for f in dataclasses.fields(ExecutionConfig))


@dataclass
class DiffusionConfig:
    """Per-agent EDM diffusion heads (MIMIC-D, Vanilla, and the centralized reference)."""

    horizon: int = 25  # H, steps in a plan
    # The plan starts at the agent's current state: plan = (s_t, a_t, …, a_{t+H−2}), its first
    # step forced to s_t while sampling (the official inpainting; needs state dims = action dims).
    inpaint_state: bool = True
    # "absolute" (official): plans are positions, normalised per dim. "relative": plans are
    # offsets from the current state, normalised per plan step and dim (the next waypoint is
    # then resolved at unit scale; needs state dims = action dims).
    plan_frame: str = "absolute"
    network: DiTConfig = field(default_factory=DiTConfig)
    edm: EDMConfig = field(default_factory=EDMConfig)
    loss: DiffusionLossConfig = field(default_factory=DiffusionLossConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def __post_init__(self):
        _positive(self, "horizon")
        _choice(self, "plan_frame", PLAN_FRAMES)
        if self.inpaint_state and self.horizon < 2:
            raise ValueError("DiffusionConfig.horizon must be >= 2 with inpaint_state")
        h = self.execution.n_action_steps
        if h > self.plan_actions:
            raise ValueError(
                f"execution.n_action_steps ({h}) exceeds the actions in a plan "
                f"({self.plan_actions} = horizon{' - 1' if self.inpaint_state else ''})"
            )
        if self.execution.guidance_scale != 1 and self.loss.condition_dropout == 0:
            raise ValueError(
                "execution.guidance_scale != 1 needs an unconditional model: train with "
                "loss.condition_dropout > 0"
            )

    @property
    def uses_state(self) -> bool:
        """Whether the plan is built from the agent's current state (inpainting or offsets)."""
        return self.inpaint_state or self.plan_frame == "relative"

    @property
    def plan_actions(self) -> int:
        """Actions in one plan (the first step of an inpainted plan is the current state)."""
        return self.horizon - 1 if self.inpaint_state else self.horizon

    @property
    def n_action_steps(self) -> int:
        return self.execution.n_action_steps


# --- baselines ---------------------------------------------------------------------------------


@dataclass
class BCConfig:
    """MLP behaviour cloning: one deterministic MLP per agent, trained jointly."""

    horizon: int = 1  # actions predicted per plan (1 = the next waypoint)
    n_action_steps: int = 1
    hidden: tuple[int, ...] = (512, 512, 512)
    dropout: float = 0.0

    def __post_init__(self):
        _positive(self, "horizon", "n_action_steps")
        _fraction(self, "dropout")
        if self.n_action_steps > self.horizon:
            raise ValueError(
                f"BCConfig.n_action_steps ({self.n_action_steps}) exceeds horizon ({self.horizon})"
            )
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"BCConfig.hidden must be positive widths, got {self.hidden}")


@dataclass
class GAILConfig:
    """MA-GAIL as the paper trains it: a conditional GAN on expert (observation, action) pairs,
    one generator per agent and one discriminator shared by all agents, one summed loss."""

    horizon: int = 1  # actions generated per plan
    n_action_steps: int = 1
    generator_hidden: tuple[int, ...] = (512, 512, 512)
    discriminator_hidden: tuple[int, ...] = (512, 512)
    noise_dim: int = 0  # latent z fed to the generators; 0 = deterministic (as the official)

    def __post_init__(self):
        _positive(self, "horizon", "n_action_steps")
        if self.n_action_steps > self.horizon:
            raise ValueError(
                f"GAILConfig.n_action_steps ({self.n_action_steps}) exceeds horizon "
                f"({self.horizon})"
            )
        if self.noise_dim < 0:
            raise ValueError(f"GAILConfig.noise_dim must be >= 0, got {self.noise_dim}")


@dataclass
class PolicyConfig:
    """Which method, what each agent observes, and each method's settings."""

    method: str = "diffusion"  # diffusion (MIMIC-D / Vanilla), centralized, bc, magail
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)  # diffusion, centralized
    bc: BCConfig = field(default_factory=BCConfig)
    magail: GAILConfig = field(default_factory=GAILConfig)

    def __post_init__(self):
        _choice(self, "method", METHODS)

    @property
    def settings_field(self) -> str:
        """Name of the field that holds the method's own settings (centralized: diffusion)."""
        return "diffusion" if self.method == "centralized" else self.method

    @property
    def horizon(self) -> int:
        """Length of the training action windows the method needs."""
        return getattr(self, self.settings_field).horizon

    @property
    def label(self) -> str:
        """The method's name in results: mimicd, vanilla, bc, magail or centralized. A diffusion
        policy is MIMIC-D when its agents observe the others, Vanilla when they do not."""
        if self.method == "diffusion":
            return "mimicd" if self.observation.other_states else "vanilla"
        return self.method


# --- training ----------------------------------------------------------------------------------


@dataclass
class TrainConfig:
    """The joint training loop: one optimizer step over every agent's parameters."""

    steps: int = 50_000  # optimizer steps (official: 50 k swap, 250 k road)
    batch_size: int = 32  # windows per agent per step
    # "independent": each agent draws its own windows (official); "paired": one draw of
    # time-aligned joint windows for all agents (what a centralized, joint plan needs)
    batching: str = "independent"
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
    amp: str = "none"  # "none" or "bf16" (autocast; CPU AMX / CUDA)
    compile: bool = False  # torch.compile each network (one-off compile time of ~1 min on CPU)
    seed: int = 0
    device: str = "auto"  # "auto" (CUDA when present), "cpu", "cuda", "cuda:1", …
    num_threads: int | None = None  # torch CPU threads (None: torch's default)
    log_every: int = 100  # steps between metric records
    checkpoint_every: int = 5_000  # steps between checkpoints (the last step always saves)
    keep_last: int = 3  # checkpoints kept
    progress: bool = True  # tqdm bar

    def __post_init__(self):
        _positive(self, "steps", "batch_size", "log_every", "checkpoint_every", "keep_last")
        _choice(self, "batching", ("paired", "independent"))
        _choice(self, "lr_schedule", ("constant", "cosine"))
        _choice(self, "amp", ("none", "bf16"))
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

    dataset: str = "datasets/swap_expert"  # a mimicd dataset folder, or official:<env>
    output_dir: str | None = None  # default: outputs/train/<dataset name>-<method>
    resume: bool = False  # continue from the latest good checkpoint in output_dir
    # Fine-tune: start from the weights (and EMA) of a trained run, a run folder or checkpoint
    # file with the same network and dataset layout; the optimizer, lr schedule and step count
    # start fresh. Ignored on --resume (the run's own checkpoint holds everything).
    init_from: str | None = None
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    wandb: WandbConfig = field(default_factory=WandbConfig)


# --- execution and evaluation ------------------------------------------------------------------


@dataclass
class RolloutConfig:
    """How to execute a policy in an environment (which environment and seed are arguments)."""

    convention: str = "paper"  # start convention: "paper" (evaluation) or "data" (demos)
    n_episodes: int = 100  # E, run at once
    tracking: str = "perfect"  # "perfect" (the official evaluation: no simulator) or "env"
    amp: str = "none"  # "none" or "bf16" (autocast while planning)
    compile: bool = False  # plan through torch.compile-d denoisers (compiles once, seconds)
    progress: bool = True  # tqdm bar per rollout

    def __post_init__(self):
        _choice(self, "convention", ("paper", "data"))
        _choice(self, "tracking", ("perfect", "env"))
        _choice(self, "amp", ("none", "bf16"))
        _positive(self, "n_episodes")


def parse_seeds(seeds: str) -> list[int]:
    """``"0,10,20"`` -> ``[0, 10, 20]``, with an error naming a bad entry."""
    try:
        return [int(s) for s in seeds.split(",")]
    except ValueError:
        raise ValueError(f"seeds must be comma-separated integers, got {seeds!r}") from None


@dataclass
class EvaluateConfig:
    """``recipes/evaluate.py``: roll a trained run out, or score stored trajectories."""

    checkpoint: str | None = None  # a run folder or checkpoint file to roll out
    trajectories: str | None = None  # or a .npz of (episodes, agents, T, 2) arrays to score
    env: str | None = None  # swap | road (default: the checkpoint's dataset scene)
    methods: str | None = None  # comma-separated method prefixes of --trajectories arrays
    seeds: str = "0"  # comma-separated seeds: of the rollouts, or of the arrays to keep
    ema: bool = True  # evaluate the EMA weights
    threads: int | None = None  # torch CPU threads (default: torch's, one per core)
    reference: str = "official"  # expert set for EMD: official | a dataset folder | none
    out: str | None = None  # output folder (default outputs/eval/<name>)
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    # Diffusion execution settings. Each one given on the command line replaces the run's;
    # the others stay as the run was trained.
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def __post_init__(self):
        if (self.checkpoint is None) == (self.trajectories is None):
            raise ValueError("give exactly one of --checkpoint and --trajectories")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"--threads must be >= 1, got {self.threads}")
        if self.trajectories is not None and self.env not in ENVS:
            raise ValueError("--trajectories needs --env swap or --env road")
        parse_seeds(self.seeds)


@dataclass
class ReproduceConfig:
    """``recipes/reproduce.py``: train every method on the CPU preset, evaluate, tabulate."""

    env: str = "swap"  # swap | road
    datasets: str | None = None  # comma-separated; default official:<env>
    methods: str = ",".join(LABELS)
    steps: int = 8000  # training steps per method
    width: int = 128  # DiT width of the diffusion methods (paper: 256)
    batch_size: int = 32
    amp: str = "bf16"  # training and planning precision: bf16 | none
    # diffusion plans: offsets from the current state, normalised per step (official: absolute)
    plan_frame: str = "relative"
    # training noise on the observed states, in state units (official: 0); default about a
    # fifth of the scene's mean demonstrated step: swap 0.05 (step 0.23), road 0.007 (0.034)
    state_noise: float | None = None
    condition_dropout: float = 0.0  # (official: 0.2, although it samples without guidance)
    seeds: str = "0,10,20,30,40,50,60,70,80,90"  # evaluation seeds (the paper's stored seeds)
    n_episodes: int = 100
    out: Path = Path("outputs/reproduce")  # runs, rollouts and plots: out/<env>/<dataset>-<method>
    results: Path | None = None  # the results page (default: out/<env>/results.md)
    threads: int = 2
    progress: bool = True  # progress bars while training and rolling out
    # expert set for EMD: auto (official when $MIMICD_REFERENCE is found, else the first
    # dataset), official, or a dataset folder
    reference: str = "auto"

    def __post_init__(self):
        _choice(self, "env", ENVS)
        if self.state_noise is None:
            self.state_noise = {"swap": 0.05, "road": 0.007}[self.env]
        if self.state_noise < 0:
            raise ValueError(f"--state_noise must be >= 0, got {self.state_noise}")
        bad = set(self.methods.split(",")) - set(LABELS)
        if bad:
            raise ValueError(f"--methods: unknown {sorted(bad)}; choose from {LABELS}")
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
    threads: int = 2

    def __post_init__(self):
        _choice(self, "diagnostic", DIAGNOSTICS)
        needs = "trajectories" if self.diagnostic in ("meetings", "emd_by_mode") else "checkpoint"
        if getattr(self, needs) is None:
            raise ValueError(f"--diagnostic {self.diagnostic} needs --{needs}")


# --- JSON round trip ---------------------------------------------------------------------------


def to_dict(cfg) -> dict:
    """A config as plain JSON-compatible data."""
    return json_ready(dataclasses.asdict(cfg))


def json_ready(value):
    """Tuples as lists and paths as strings, as JSON stores them."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def from_dict(cls, data: dict):
    """Rebuild config dataclass ``cls`` from :func:`to_dict`'s output (validation included)."""
    if not isinstance(data, dict):
        raise ValueError(f"{cls.__name__}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown fields {sorted(unknown)}")
    kwargs = {name: _decode(hints[name], value) for name, value in data.items()}
    return cls(**kwargs)


def _decode(tp, value):
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return _decode(inner[0], value)
    if origin is tuple:
        return tuple(value)
    if tp is Path:
        return Path(value)
    return value
