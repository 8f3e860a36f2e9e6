"""Coordination-mode labels of the two-agent swap (the rule of the official MIMIC-D analysis).

Applied in this order to agent 1's and agent 2's y coordinates over a whole trajectory:
6 if min y₂ < −5; 5 if max y₂ > 5; 4 if min y₁ < −5; 3 if max y₁ > 5; 2 if mean y₁ < mean y₂;
else 1. Modes 1–2: the agents pass the obstacle on opposite sides; 3–6: on the same side, one agent
yielding on the outside.
"""

from __future__ import annotations

import numpy as np

SWAP_MODES = {
    1: "opposite sides, agent_0 above",
    2: "opposite sides, agent_0 below",
    3: "same side, agent_0 yields outside above",
    4: "same side, agent_0 yields outside below",
    5: "same side, agent_1 yields outside above",
    6: "same side, agent_1 yields outside below",
}


def swap_mode_task(mode: int) -> str:
    """Dataset task text of a swap mode: ``"swap mode 2: opposite sides, agent_0 below"``."""
    return f"swap mode {mode}: {SWAP_MODES[mode]}"


def swap_modes(agent1: np.ndarray, agent2: np.ndarray) -> np.ndarray:
    """Mode (1..6) of each trajectory pair; inputs are ``(n, T, 2)`` or ``(T, 2)`` positions."""
    y1 = np.asarray(agent1)[..., 1]
    y2 = np.asarray(agent2)[..., 1]
    return np.select(
        [
            y2.min(-1) < -5,
            y2.max(-1) > 5,
            y1.min(-1) < -5,
            y1.max(-1) > 5,
            y1.mean(-1) < y2.mean(-1),
        ],
        [6, 5, 4, 3, 2],
        default=1,
    )
