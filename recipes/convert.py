"""Convert demonstrations between the official MIMIC-D files, mimicd datasets and HDF5.

The direction follows from the arguments:

    # official .npy files -> dataset (src defaults to $MIMICD_REFERENCE/<env folder>)
    uv run python recipes/convert.py --env swap --dst outputs/official_swap
    uv run python recipes/convert.py --env road --src /path/to/road --dst outputs/official_road
    # dataset -> robomimic-layout HDF5, and back
    uv run python recipes/convert.py --src outputs/official_swap --dst outputs/swap.hdf5
    uv run python recipes/convert.py --src outputs/swap.hdf5 --dst outputs/swap_from_hdf5
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from mimicd.reference import ENV_FOLDERS, ENVS, require_reference_dir

HDF5_SUFFIXES = (".hdf5", ".h5")


@dataclass
class ConvertConfig:
    # Output: a new dataset folder, or a new .hdf5 file when exporting a dataset.
    dst: Path
    # Input: the official files' folder (with --env), a dataset folder, or a .hdf5 file.
    src: Path | None = None
    # Import official MIMIC-D files: swap | road (400 demos) | road100 | lift | lift_hardware.
    env: str | None = None

    def __post_init__(self):
        if self.env is not None and self.env not in ENVS:
            raise ValueError(f"--env must be one of {ENVS}, got {self.env!r}")
        if self.env is None and self.src is None:
            raise ValueError(
                "give --src (a dataset folder or .hdf5 file) or --env (official files)"
            )


def main(cfg: ConvertConfig) -> Path:
    from mimicd.data import from_hdf5, import_official, read_info, to_hdf5  # not for --help

    t0 = time.time()
    if cfg.env is not None:
        src = cfg.src or require_reference_dir() / ENV_FOLDERS[cfg.env]
        out = import_official(cfg.env, src, cfg.dst)
    elif cfg.src.suffix in HDF5_SUFFIXES:
        out = from_hdf5(cfg.src, cfg.dst)
    elif cfg.dst.suffix in HDF5_SUFFIXES:
        out = to_hdf5(cfg.src, cfg.dst)
    else:
        raise ValueError(
            f"cannot tell what to convert: --src {cfg.src} and --dst {cfg.dst}; one of them must "
            f"end in {' or '.join(HDF5_SUFFIXES)}, or give --env for the official files"
        )
    info = read_info(out if out.is_dir() else cfg.src)
    print(
        f"wrote {out}: {info.num_episodes} episodes, {info.num_frames} frames, "
        f"agents {info.spec.agent_names} in {time.time() - t0:.1f} s"
    )
    return out


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, ConvertConfig)
