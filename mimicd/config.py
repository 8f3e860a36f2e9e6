"""Configuration dataclasses: one source of truth for policies, training and the train recipe.

Defaults are the paper's / the official implementation's values (DESIGN.md §1). Every config
validates itself in ``__post_init__`` with a message naming the field and the value. Recipes parse
these with draccus (``--policy.diffusion.horizon=16``, ``--config_path=preset.yaml``); the library
itself never imports the parser: :func:`to_dict` / :func:`from_dict` convert to and from the JSON
saved next to every checkpoint.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field

METHODS = ("diffusion", "centralized", "bc", "magail")
SAMPLERS = ("euler", "heun")
PLAN_FRAMES = ("absolute", "relative")
OBS_EMBEDDINGS = ("linear", "tokens")
CONDITION_DROPOUT_MODES = ("scalar", "token")


def _positive(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value < 1:
            raise ValueError(f"{type(obj).__name__}.{name} must be >= 1, got {value}")


def _choice(obj, name: str, choices) -> None:
    value = getattr(obj, name)
    if value not in choices:
        raise ValueError(f"{type(obj).__name__}.{name} must be one of {choices}, got {value!r}")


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


@dataclass
class DenoiserConfig:
    """Size of each agent's DiT denoiser (paper size by default, ~3.9 M parameters)."""

    width: int = 256  # model width
    depth: int = 3  # transformer blocks
    heads: int = 4  # attention heads
    mlp_ratio: float = 4.0  # MLP hidden width / width
    obs_token_width: int = 128  # width of the per-scalar observation tokens
    # How the observation becomes the conditioning vector. "linear" (the official design):
    # one linear map of the whole observation to one token per scalar, one attention layer,
    # the tokens flattened and projected. "tokens": each scalar's own affine token, a pre-LN
    # transformer layer, mean-pooled (the only one of checkpoints that predate this setting;
    # its plans run ahead of the demonstrations near their start: benchmarks/README.md,
    # "Observation embedding").
    obs_embedding: str = "linear"
    dropout: float = 0.1

    def __post_init__(self):
        _positive(self, "width", "depth", "heads", "obs_token_width")
        _choice(self, "obs_embedding", OBS_EMBEDDINGS)
        if self.width % self.heads:
            raise ValueError(
                f"DenoiserConfig.width ({self.width}) must be divisible by heads ({self.heads})"
            )
        if not 0 <= self.dropout < 1:
            raise ValueError(f"DenoiserConfig.dropout must be in [0, 1), got {self.dropout}")


@dataclass
class DiffusionConfig:
    """Per-agent EDM diffusion heads (MIMIC-D, Vanilla, and the centralized reference)."""

    horizon: int = 25  # H, steps in a plan
    n_action_steps: int = 1  # h, plan steps executed before replanning
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    sigma_data: float | None = None  # σd; None = measured per agent on its normalised plans
    P_mean: float = -1.2  # training noise: ln σ ~ N(P_mean, P_std²)
    P_std: float = 1.2
    sigma_min: float = 0.001  # Karras schedule
    sigma_max: float = 50.0
    rho: float = 7.0
    num_inference_steps: int = 10  # N, sampler steps
    sampler: str = "euler"  # "euler" (official) or "heun" (EDM Algorithm 1)
    # The plan starts at the agent's current state: plan = (s_t, a_t, …, a_{t+H−2}), its first
    # step forced to s_t while sampling (the official inpainting; needs state dims = action dims).
    inpaint_state: bool = True
    # "absolute" (official): plans are positions, normalised per dim. "relative": plans are
    # offsets from the current state, normalised per plan step and dim (the next waypoint is
    # then resolved at unit scale; needs state dims = action dims).
    plan_frame: str = "absolute"
    endpoint_loss_weight: float = 2.0  # + w·MSE of the denoised first step (official: 2)
    condition_dropout: float = 0.2  # p of dropping each observation scalar in training
    # What a dropped scalar loses. "scalar": it reaches no part of the conditioning (its value
    # is zeroed before the embedding and its token replaced by the null token). "token" (the
    # official code): only its own token is replaced; with the linear embedding every other
    # token is a linear map of the whole observation, so the scalar still reaches the network.
    # Same for the unconditional pass of guidance (every token replaced either way).
    condition_dropout_mode: str = "scalar"
    # std of Gaussian noise added to every agent's observed state in training (state units),
    # the target plans kept clean: the policy learns to steer back onto the demonstrations.
    # 0 = off (official).
    state_noise: float = 0.0
    guidance_scale: float = 1.0  # classifier-free guidance w; 1 = conditional model only
    # Warm-started replanning (execution only). 0 = off (official): every plan starts from pure
    # noise. > 0: an agent's next plan starts from its own previous plan, shifted by the h
    # executed steps, noised to this σ (normalised plan units) and denoised over the schedule's
    # steps below it: consecutive plans stay in one mode, and fewer denoiser calls are made.
    warm_start_sigma: float = 0.0
    # Correlated sampler noise across replans (execution only), ρ in [0, 1]. 0 = off
    # (official): every plan draws fresh noise. ρ > 0: an agent's next plan starts from
    # z' = ρ·z + √(1 − ρ²)·ε, with z its previous plan's starting noise and ε a fresh draw, so
    # every plan is still a sample of the model (z' ~ N(0, I)) but consecutive plans stay in one
    # mode for about 1 / (1 − ρ) replans. 1 = one draw for the whole episode.
    noise_persistence: float = 0.0
    # Bounded plans (execution only). None = off (official). m >= 0: every planned action is
    # clamped, per dim, to the range of that agent's demonstrated actions (the dataset stats'
    # min and max) widened by m times its span on each side, so a plan cannot run away once
    # an agent is outside the demonstrations.
    plan_bound: float | None = None

    def __post_init__(self):
        _positive(self, "horizon", "n_action_steps", "num_inference_steps")
        _choice(self, "sampler", SAMPLERS)
        _choice(self, "plan_frame", PLAN_FRAMES)
        _choice(self, "condition_dropout_mode", CONDITION_DROPOUT_MODES)
        if self.inpaint_state and self.horizon < 2:
            raise ValueError("DiffusionConfig.horizon must be >= 2 with inpaint_state")
        if self.n_action_steps > self.plan_actions:
            raise ValueError(
                f"DiffusionConfig.n_action_steps ({self.n_action_steps}) exceeds the actions in a "
                f"plan ({self.plan_actions} = horizon{' - 1' if self.inpaint_state else ''})"
            )
        if not 0 < self.sigma_min < self.sigma_max:
            raise ValueError(
                f"DiffusionConfig needs 0 < sigma_min < sigma_max, got {self.sigma_min}, "
                f"{self.sigma_max}"
            )
        if self.sigma_data is not None and self.sigma_data <= 0:
            raise ValueError(f"DiffusionConfig.sigma_data must be > 0, got {self.sigma_data}")
        if self.state_noise < 0:
            raise ValueError(f"DiffusionConfig.state_noise must be >= 0, got {self.state_noise}")
        if not 0 <= self.warm_start_sigma < self.sigma_max:
            raise ValueError(
                f"DiffusionConfig.warm_start_sigma must be in [0, sigma_max={self.sigma_max}), "
                f"got {self.warm_start_sigma}"
            )
        if self.plan_bound is not None and not self.plan_bound >= 0:
            raise ValueError(
                f"DiffusionConfig.plan_bound must be None (off) or >= 0, got {self.plan_bound}"
            )
        if not 0 <= self.noise_persistence <= 1:
            raise ValueError(
                f"DiffusionConfig.noise_persistence must be in [0, 1], got {self.noise_persistence}"
            )
        if not 0 <= self.condition_dropout < 1:
            raise ValueError(
                f"DiffusionConfig.condition_dropout must be in [0, 1), got {self.condition_dropout}"
            )
        if self.guidance_scale != 1 and self.condition_dropout == 0:
            raise ValueError(
                "DiffusionConfig.guidance_scale != 1 needs an unconditional model: set "
                "condition_dropout > 0"
            )

    @property
    def uses_state(self) -> bool:
        """Whether the plan is built from the agent's current state (inpainting or offsets)."""
        return self.inpaint_state or self.plan_frame == "relative"

    @property
    def plan_actions(self) -> int:
        """Actions in one plan (the first step of an inpainted plan is the current state)."""
        return self.horizon - 1 if self.inpaint_state else self.horizon


@dataclass
class BCConfig:
    """MLP behaviour cloning: one deterministic MLP per agent, trained jointly."""

    horizon: int = 1  # actions predicted per plan (1 = the next waypoint)
    n_action_steps: int = 1
    hidden: tuple[int, ...] = (512, 512, 512)
    dropout: float = 0.0

    def __post_init__(self):
        _positive(self, "horizon", "n_action_steps")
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


@dataclass
class TrainConfig:
    """The joint training loop: one optimizer step over every agent's parameters."""

    steps: int = 50_000  # optimizer steps (official: 50 k swap, 250 k road)
    batch_size: int = 32  # windows per agent per step
    batching: str = "paired"  # "paired": time-aligned joint windows; "independent": own draws
    lr: float = 2e-4  # AdamW
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    grad_clip: float = 10.0  # max global grad norm (0 = off)
    ema_decay: float = 0.999  # EMA of the weights (0 = off)
    # decay min(ema_decay, (1 + n) / (10 + n)) at update n, so short runs are not dominated by
    # the initial weights (0.999 alone keeps 37 percent of them after 1,000 steps); False = official
    ema_warmup: bool = True
    lr_schedule: str = "constant"  # "constant" or "cosine" (after warm-up)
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
        if not 0 <= self.ema_decay < 1:
            raise ValueError(f"TrainConfig.ema_decay must be in [0, 1), got {self.ema_decay}")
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

    dataset: str = "datasets/swap_expert"  # a mimicd LeRobot-format dataset folder
    output_dir: str | None = None  # default: outputs/train/<dataset name>-<method>
    resume: bool = False  # continue from the latest good checkpoint in output_dir
    # Fine-tune: start from the weights (and EMA) of a trained run, a run folder or checkpoint
    # file with the same network and dataset layout; the optimizer, lr schedule and step count
    # start fresh. Ignored on --resume (the run's own checkpoint holds everything).
    init_from: str | None = None
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    wandb: WandbConfig = field(default_factory=WandbConfig)


def to_dict(cfg) -> dict:
    """A config as plain JSON-compatible data."""
    return dataclasses.asdict(cfg)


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
    return value
