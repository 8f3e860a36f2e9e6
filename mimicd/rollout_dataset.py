"""An evaluation's rollouts written as a LeRobot dataset (``evaluate.py --save_rollouts DIR``).

The dataset has the spec of the data the policy trained on (its agents, features, frame rate
and scene), so it opens with the stock ``LeRobotDataset`` and goes wherever demonstrations go:
``inspect_dataset``, ``replay``, ``merge`` (beside the demos) and ``push``. One episode per
rollout, seed by seed: frame t holds every agent's position at t (``observation.state``), its
goal and the action it commanded at t (``action``; the episode's final position is its last
frame's action). Each seed is one task, ``"<label> rollout, seed <s>"``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mimicd.data import DatasetSpec, MultiAgentDatasetWriter


def save_navigation_rollouts(ev, spec: DatasetSpec, out: str | Path, source: str) -> Path:
    """Write the swap or road rollouts of evaluation ``ev`` into the new dataset ``out``."""
    ((label, runs),) = ev.runs.items()
    made = dict(ev.rollouts[label])
    tasks = [f"{label} rollout, seed {s}" for s, _ in runs]
    card = {
        "description": f"Rollouts of {source} ({label}) in the {ev.env}, evaluated by mimicd: "
        f"{sum(t.shape[0] for _, t in runs)} episodes over seeds {[s for s, _ in runs]}.",
        "provenance": {"evaluation": {"policy": source, "rollout": ev.info.get("rollout")}},
        "tags": ["mimicd", "rollouts", ev.env],
    }
    agents = spec.agent_names
    with MultiAgentDatasetWriter.create(out, spec, tasks=tasks, card=card) as writer:
        for (seed, trajs), task in zip(runs, tasks, strict=True):
            actions, goals = made[seed]["actions"], made[seed]["goals"]
            steps = actions.shape[2]
            for e in range(trajs.shape[0]):
                state = {a: trajs[e, i, :steps] for i, a in enumerate(agents)}
                action = {a: actions[e, i] for i, a in enumerate(agents)}
                goal = None
                if spec.has_goal:
                    goal = {a: np.repeat(goals[e, i][None], steps, 0) for i, a in enumerate(agents)}
                writer.add_episode(state, action, task=task, goal=goal)
    return Path(out)
