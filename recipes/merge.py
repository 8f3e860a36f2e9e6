"""Merge datasets of one task into one new dataset (e.g. teleoperated and scripted demos).

    uv run python recipes/merge.py --datasets outputs/teleop_swap,datasets/swap_expert \
        --out outputs/swap_mixed
    uv run python recipes/train.py --config_path recipes/configs/swap_mimicd.yaml \
        --dataset outputs/swap_mixed

Episodes keep their order (the first dataset's first), tasks and videos; LeRobot's
``aggregate_datasets`` merges the files, mimicd its agent layout (which must match), the
per-episode seeds log and the card (see :mod:`mimicd.data.merge`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class MergeConfig:
    datasets: str = ""  # two or more dataset folders, comma-separated, in order
    out: Path = Path("outputs/merged")  # the new dataset folder

    def __post_init__(self):
        if len(self.folders) < 2:
            raise ValueError(f"--datasets needs two or more folders (A,B), got {self.datasets!r}")

    @property
    def folders(self) -> list[str]:
        return [d.strip() for d in self.datasets.split(",") if d.strip()]


def main(cfg: MergeConfig):
    from mimicd.data.merge import merge_datasets  # torch and lerobot: not for --help
    from mimicd.data.reader import read_info

    root = merge_datasets(cfg.folders, cfg.out)
    info = read_info(root)
    print(f"{root}: {info.num_episodes} episodes, {sum(info.episode_lengths)} frames")
    for task in sorted(set(info.episode_tasks)):
        print(f"  {info.episode_tasks.count(task):5d}  {task}")
    return root


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, MergeConfig)
