"""Draw every demonstration of a dataset: one colour per agent, obstacles included."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mimicd import keys
from mimicd.data.reader import MultiAgentDatasetInfo, load, read_info


def plot_demos(dataset: str | Path, out: str | Path, max_episodes: int | None = None) -> Path:
    """Plot the (x, y) path (the first two state dims) of every agent in every episode to PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    info: MultiAgentDatasetInfo = read_info(dataset)
    td = load(dataset, group="per_agent")
    spec = info.spec
    n_ep = info.num_episodes if max_episodes is None else min(max_episodes, info.num_episodes)
    bounds = np.cumsum((0, *info.episode_lengths))
    colours = plt.get_cmap("tab10").colors
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for k, agent in enumerate(spec.agent_names):
        xy = td[(agent, *keys.AGENT_FEATURES[keys.FEATURE_STATE])][:, :2].numpy()
        c = colours[k % len(colours)]
        for e in range(n_ep):
            p = xy[bounds[e] : bounds[e + 1]]
            ax.plot(p[:, 0], p[:, 1], color=c, alpha=0.35, lw=0.8, label=agent if e == 0 else None)
            ax.plot(p[0, 0], p[0, 1], "o", color=c, ms=2.5, alpha=0.6)
    for o in spec.scene.obstacles:
        ax.add_patch(plt.Circle((o.cx, o.cy), o.r, color="0.35", alpha=0.6, zorder=3))
    if spec.scene.xlim:
        ax.set_xlim(*spec.scene.xlim)
    if spec.scene.ylim:
        ax.set_ylim(*spec.scene.ylim)
    names = spec.agents[0].state_names
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1] if len(names) > 1 else "")
    ax.set_aspect("equal", adjustable="box")
    title = spec.scene.env or Path(dataset).name
    ax.set_title(f"{title}: {n_ep} of {info.num_episodes} demos")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out
