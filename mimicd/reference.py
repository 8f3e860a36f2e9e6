"""Where the official MIMIC-D reference data lives (expert demos, stored rollouts).

One setting: the environment variable ``MIMICD_REFERENCE``. When unset, mimicd looks for
``../shared/reference/mimicd_official`` relative to the current directory, then relative to the
repository root of this checkout. The official release carries no license: mimicd never ships it.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "MIMICD_REFERENCE"
DEFAULT = Path("../shared/reference/mimicd_official")

# official file folder of each importer environment, inside the reference folder
ENV_FOLDERS = {
    "swap": "swap",
    "road": "road",
    "road100": "road",
    "lift": "lift",
    "lift_hardware": "lift_hardware",
}
ENVS = tuple(ENV_FOLDERS)  # the official importers' environments


def reference_dir() -> Path | None:
    """The reference folder, or ``None`` when it cannot be found."""
    if os.environ.get(ENV_VAR):
        path = Path(os.environ[ENV_VAR]).expanduser()
        return path if path.is_dir() else None
    for base in (Path.cwd(), Path(__file__).resolve().parents[1]):
        path = (base / DEFAULT).resolve()
        if path.is_dir():
            return path
    return None


def require_reference_dir() -> Path:
    path = reference_dir()
    if path is None:
        where = os.environ.get(ENV_VAR) or f"{DEFAULT} (relative to the current directory)"
        raise FileNotFoundError(
            f"the official MIMIC-D reference data was not found at {where}; "
            f"set {ENV_VAR} to the folder that holds swap/, road/, lift/, lift_hardware/"
        )
    return path
