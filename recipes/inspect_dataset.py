"""Print what a mimicd dataset holds and optionally plot every demo.

    uv run python recipes/inspect_dataset.py --dataset outputs/official_swap --plot outputs/swap.png
    # a page to look at in a browser: tasks, episodes, every agent's paths, the camera videos
    uv run python recipes/inspect_dataset.py --dataset datasets/lift_expert --html outputs/lift_page

Prints agents and their feature dims, episodes, frames, tasks with episode counts and the
per-agent statistics (mean, std, min, max per dim) stored with the dataset.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from mimicd import keys


@dataclass
class InspectConfig:
    # The dataset folder to inspect.
    dataset: Path
    # Also draw every demo (one colour per agent, obstacles included) to this PNG.
    plot: Path | None = None
    # Plot at most this many episodes (all when unset).
    max_episodes: int | None = None
    # Also write a static page into this folder (index.html: tasks, episodes with their videos,
    # every agent's paths; the first --max_episodes episodes, default 20).
    html: Path | None = None
    # First complete a folder left by an interrupted writer (replays its journaled episodes;
    # this rewrites the folder). Reading alone never modifies a dataset.
    recover: bool = False


def main(cfg: InspectConfig) -> None:
    from mimicd.data import load_stats, read_info, recover  # torch and lerobot: not for --help
    from mimicd.data.plot import plot_demos

    if cfg.recover:
        print(f"recovered {recover(cfg.dataset)} journaled episode(s)")
    info = read_info(cfg.dataset)
    spec = info.spec
    lengths = info.episode_lengths
    print(f"dataset   {info.root}")
    print(
        f"episodes  {info.num_episodes}   frames {info.num_frames}   fps {spec.fps}   "
        f"episode length {min(lengths)}..{max(lengths)}"
    )
    print(
        f"agents    {len(spec.agents)} ({'homogeneous' if spec.homogeneous else 'heterogeneous'})"
    )
    for a in spec.agents:
        for kind, names in a.feature_names().items():
            print(f"  {keys.agent_feature(kind, a.name):34s} {len(names):3d}  {list(names)}")
    if spec.environment_state_names:
        print(f"  {keys.FEATURE_ENVIRONMENT_STATE:34s} {len(spec.environment_state_names):3d}")
    if spec.scene.obstacles:
        print(f"obstacles {[(o.cx, o.cy, o.r) for o in spec.scene.obstacles]}")
    counts = Counter(info.episode_tasks)
    print(f"tasks     {len(info.tasks)}")
    for i, task in enumerate(info.tasks):
        n = counts.get(task, 0)
        print(f"  [{i}] {n:5d} ({100 * n / info.num_episodes:5.1f} %)  {task}")
    stats = load_stats(cfg.dataset)
    print("statistics (per dim: mean ± std [min, max])")
    groups = [k[:-1] for k in stats.keys(include_nested=True, leaves_only=True) if k[-1] == "mean"]
    for key in groups:
        leaf = stats[key]
        mean, std, lo, hi = (
            leaf[s].reshape(-1, leaf[s].shape[-1]) for s in ("mean", "std", "min", "max")
        )
        rows = (
            spec.agent_names
            if mean.shape[0] == len(spec.agents) and key[0] == keys.AGENTS
            else [""]
        )
        for r, row in enumerate(rows):
            cells = "  ".join(
                f"{m:8.3f} ± {s:6.3f} [{a:8.3f}, {b:8.3f}]"
                for m, s, a, b in zip(mean[r], std[r], lo[r], hi[r], strict=True)
            )
            print(f"  {'/'.join(key):28s} {row:10s} {cells}")
    if cfg.plot is not None:
        print(f"plot      {plot_demos(cfg.dataset, cfg.plot, cfg.max_episodes)}")
    if cfg.html is not None:
        from mimicd.pages import dataset_page

        print(f"page      {dataset_page(cfg.dataset, cfg.html, cfg.max_episodes or 20)}")


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, InspectConfig)
