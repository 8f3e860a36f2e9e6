"""Evaluation metrics on trajectories ``(episodes, agents, T, 2)``.

Collision conventions follow the paper's charts (reference README §6): every step counts,
including t = 0, and comparisons are strict (``<``). An episode collides between agents when any
pair is closer than ``threshold`` at any step, and with an obstacle ``(cx, cy, r)`` when any agent
is closer than ``r`` to its centre at any step; ``total`` counts episodes with either.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _pair_min(trajs: np.ndarray) -> np.ndarray:
    """Smallest distance between any two agents over time, per episode: ``[E]``."""
    n = trajs.shape[1]
    out = np.full(trajs.shape[0], np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(trajs[:, i] - trajs[:, j], axis=-1)  # [E, T]
            out = np.minimum(out, d.min(-1))
    return out


def count_collisions(
    trajs: np.ndarray,
    threshold: float,
    obstacles: Sequence[tuple[float, float, float]] | None = None,
) -> dict[str, int]:
    """Episodes with an agent-agent, an agent-obstacle, and any collision.

    Args:
        trajs: ``(E, N, T, 2)`` positions.
        threshold: agent pairs closer than this collide.
        obstacles: discs ``(cx, cy, r)``; an agent closer than ``r`` to a centre collides.

    Returns ``{"agent": int, "obstacle": int, "total": int}`` (episode counts).
    """
    trajs = np.asarray(trajs, dtype=np.float64)
    if trajs.ndim != 4 or trajs.shape[-1] != 2:
        raise ValueError(f"trajs must be (episodes, agents, T, 2), got {trajs.shape}")
    agent = _pair_min(trajs) < threshold  # [E]
    obstacle = np.zeros(trajs.shape[0], dtype=bool)
    for cx, cy, r in obstacles or ():
        d = np.linalg.norm(trajs - np.array([cx, cy]), axis=-1)  # [E, N, T]
        obstacle |= (d < r).any(axis=(1, 2))
    return {
        "agent": int(agent.sum()),
        "obstacle": int(obstacle.sum()),
        "total": int((agent | obstacle).sum()),
    }


def collision_sweep(
    trajs: np.ndarray,
    thresholds: Sequence[float],
    obstacles: Sequence[tuple[float, float, float]] | None = None,
) -> dict[float, dict[str, int]]:
    """:func:`count_collisions` at every threshold."""
    return {float(t): count_collisions(trajs, t, obstacles) for t in thresholds}
