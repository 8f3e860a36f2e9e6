"""Episode-aware training windows: the observation at t and the action chunk t … t+H−1.

With a frame stride s > 1 (``MultiAgentPolicyConfig.frame_stride``) a policy step spans s frames:
the chunk holds the actions at frames t+s−1, t+2s−1, …, t+Hs−1, the command that ends each block of
s frames (the target a controller holding it for s steps must reach).

A window may start at every frame (with a stride too, not only at multiples of s). Chunks that
would run past the end of their episode are end-padded by repeating the episode's last frame
(as the official MIMIC-D code does), and ``action_is_pad`` marks the padded steps.
Windows never cross episodes.

By default every window is equally likely (the official sampling). ``start_weights`` gives the
windows that start in each episode's first frames a larger share: where the demos of one start
state part into different modes, those few ambiguous windows are what teaches the plan to hold
more than one mode (``TrainConfig.start_frames`` / ``start_weight``).

Sampling is plain index gathering over the in-memory TensorDict: a precomputed ``[F, H]`` table of
frame indices turns a batch of start frames into one ``index_select`` per feature. TorchRL's
``SliceSampler`` + ``ReplayBuffer`` is several times slower and cannot end-pad short tails
(``python -m benchmarks.window_sampling``).

A batch of ``B`` windows from a homogeneous dataset::

    ("agents", "observation", "state")    [B, N, D]      every agent's observation features at t
    ("agents", "observation", "goal")     [B, N, D]      (when the dataset has goals)
    ("agents", "action")                  [B, N, H, D]   the action chunk
    ("agents", "action_is_pad")           [B, N, H]
    ("observation", "environment_state")  [B, D]         (when present)
    ("observation", "environment_start")  [B, D]         its value at the episode's first frame
    "episode", "frame", "index", "task"   [B]            of the start frame t

Heterogeneous datasets give the same entries per agent group, without the ``N`` dim.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from mimicd import keys


def episode_bounds(episode: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The first frame ``[E]`` and the length ``[E]`` of every episode, from the ``[F]`` episode
    index of frames stored contiguously per episode."""
    n = episode.shape[0]
    change = torch.ones(n, dtype=torch.bool)
    change[1:] = episode[1:] != episode[:-1]
    starts = torch.nonzero(change).squeeze(1)
    return starts, torch.diff(starts, append=torch.tensor([n]))


def episode_firsts(episode: torch.Tensor) -> torch.Tensor:
    """``[F]``: the index of the first frame of each frame's episode."""
    starts, lengths = episode_bounds(episode)
    return torch.repeat_interleave(starts, lengths)


def window_table(
    episode: torch.Tensor, horizon: int, stride: int = 1
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frame indices ``[F, H]`` of the action chunk starting at each frame, and its padding mask.

    ``episode`` is the ``[F]`` episode index of frames stored contiguously per episode. Step k
    of the chunk at frame t is frame ``t + (k + 1)·stride − 1`` (``t + k`` without a stride).
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    n = episode.shape[0]
    starts, lengths = episode_bounds(episode)
    last = torch.repeat_interleave(starts + lengths - 1, lengths)  # [F] last frame of own episode
    idx = torch.arange(n).unsqueeze(1) + stride * torch.arange(1, horizon + 1) - 1  # [F, H]
    is_pad = idx > last.unsqueeze(1)
    return torch.minimum(idx, last.unsqueeze(1)), is_pad


def start_weights(episode: torch.Tensor, first_frames: int, weight: float) -> torch.Tensor:
    """``[F]`` draw weights: ``weight`` for the frames among the first ``first_frames`` of their
    episode, 1 for the rest."""
    if first_frames < 0:
        raise ValueError(f"first_frames must be >= 0, got {first_frames}")
    if weight <= 0:
        raise ValueError(f"weight must be > 0, got {weight}")
    offset = torch.arange(episode.shape[0]) - episode_firsts(episode)
    w = torch.ones(episode.shape[0], dtype=torch.float64)
    w[offset < first_frames] = weight
    return w


class WindowSampler:
    """Sample batches of training windows from a dataset TensorDict (see the module doc).

    Args:
        data: the TensorDict of :func:`mimicd.data.load`.
        horizon: H, the action-chunk length (the paper uses 25).
        batch_size: B, windows per batch.
        generator: torch.Generator for reproducible sampling.
        stride: frames per policy step (see the module doc).
        weights: optional ``[F]`` relative draw weight of the window starting at each frame
            (:func:`start_weights`); None draws every window equally often.
    """

    def __init__(
        self,
        data: TensorDict,
        horizon: int,
        batch_size: int,
        generator: torch.Generator | None = None,
        stride: int = 1,
        weights: torch.Tensor | None = None,
    ):
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        n = data[keys.EPISODE].shape[0]
        if weights is not None and (
            weights.shape != (n,) or not bool((weights >= 0).all()) or not weights.sum() > 0
        ):
            raise ValueError(
                f"weights must be [{n}] (one per frame), non-negative and not all zero; got "
                f"shape {tuple(weights.shape)}"
            )
        self.weights = weights
        self.data = data
        self.horizon = horizon
        self.batch_size = batch_size
        self.generator = generator
        self.stride = stride
        self.table, self.is_pad = window_table(data[keys.EPISODE], horizon, stride)  # [F, H]
        self.firsts = episode_firsts(data[keys.EPISODE])  # [F]
        self.groups = [
            k for k in data.keys() if isinstance(data.get(k), TensorDict) and k != keys.OBSERVATION
        ]

    def __len__(self) -> int:
        """Number of distinct windows (one per frame)."""
        return self.table.shape[0]

    def sample(self, starts: torch.Tensor | None = None) -> TensorDict:
        """One batch; ``starts`` ([B] frame indices) overrides the random draw."""
        if starts is None and self.weights is None:
            starts = torch.randint(len(self), (self.batch_size,), generator=self.generator)
        elif starts is None:
            starts = torch.multinomial(
                self.weights, self.batch_size, replacement=True, generator=self.generator
            )
        rows = self.table[starts]  # [B, H]
        pad = self.is_pad[starts]  # [B, H]
        b, h = rows.shape
        root = {k: self.data[k][starts] for k in (keys.EPISODE, keys.FRAME, keys.INDEX, keys.TASK)}
        out = TensorDict(root, batch_size=[b])
        env_key = keys.SHARED_FEATURES[keys.FEATURE_ENVIRONMENT_STATE]
        if env_key in self.data.keys(include_nested=True):
            out[env_key] = self.data[env_key][starts]
            start_key = keys.DERIVED_FEATURES[keys.FEATURE_ENVIRONMENT_START][0]
            out[start_key] = self.data[env_key][self.firsts[starts]]
        for group in self.groups:
            src = self.data[group]
            extra = src.batch_size[1:]  # (N,) for stacked agents, () per agent
            action = src[keys.ACTION][rows.reshape(-1)].reshape(b, h, *extra, -1)  # [B, H, *N, D]
            if extra:
                action = action.movedim(1, 2)  # [B, N, H, D]
            g = TensorDict(
                {
                    keys.OBSERVATION: src[keys.OBSERVATION][starts],
                    keys.ACTION: action,
                    keys.ACTION_IS_PAD: pad.view(b, *([1] * len(extra)), h).expand(b, *extra, h),
                },
                batch_size=[b, *extra],
            )
            out[group] = g
        return out

    def __iter__(self):
        while True:
            yield self.sample()
