"""Per-file SHA-256 checksums of a dataset folder, so a damaged file is an error, never other data.

LeRobot's format stores no checksums, and parquet verifies little on its own: a flipped byte in a
frame's values, or in a file's metadata, can read back as different numbers without any error.
So every dataset mimicd writes is *sealed* when its writer closes (and when an interrupted
session is recovered): ``meta/mimicd_checksums.json`` lists the SHA-256 of every file under
``data/`` and ``meta/``, plus a SHA-256 of that list itself. :func:`verify`, which
:func:`mimicd.data.read_info` and :func:`mimicd.data.load` run first, refuses a folder in which a
listed file is missing or changed, a frame or episode file was added, or the list is damaged;
the error names the file.

A folder without the file (written by another tool, e.g. LeRobot's own dataset tools) is read with
the reader's structural checks only. After editing a sealed dataset on purpose, :func:`seal` it
again to accept the change.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from mimicd.data.schema import DatasetError

CHECKSUMS_PATH = "meta/mimicd_checksums.json"
_COVERED = ("data", "meta", "videos")  # every file below these is listed
_NO_EXTRAS = ("data/", "meta/episodes/")  # files the reader globs: none may appear unlisted


def _covered_files(root: Path) -> list[str]:
    out = []
    for top in _COVERED:
        for path in sorted((root / top).rglob("*")):
            rel = path.relative_to(root).as_posix()
            if path.is_file() and rel != CHECKSUMS_PATH and not rel.endswith(".tmp"):
                out.append(rel)
    return out


def _sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _listing_digest(files: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()


def seal(root: str | Path) -> Path:
    """Write ``meta/mimicd_checksums.json`` for the dataset folder ``root`` as it is now."""
    root = Path(root)
    files = {rel: _sha256(root / rel) for rel in _covered_files(root)}
    path = root / CHECKSUMS_PATH
    tmp = path.with_name(path.name + ".tmp")
    body = {"algorithm": "sha256", "files": files, "listing_sha256": _listing_digest(files)}
    tmp.write_text(json.dumps(body, indent=2) + "\n")
    tmp.replace(path)
    return path


def verify(root: str | Path) -> bool:
    """Check every file of ``root`` against its seal; False when the folder has none.

    Raises :class:`~mimicd.data.DatasetError` naming the first file that is missing, changed or
    unlisted, or the checksum file itself when it is damaged.
    """
    root = Path(root)
    path = root / CHECKSUMS_PATH
    if not path.exists():
        return False
    damaged = (
        f"{path} is corrupt ({{}}); it lists the SHA-256 of every file of the dataset. Restore "
        f"the folder from its source, or run mimicd.data.seal('{root}') to accept the files as "
        "they are now"
    )
    try:
        body = json.loads(path.read_bytes().decode())
        files = body["files"]
        ok = isinstance(files, dict) and body["listing_sha256"] == _listing_digest(files)
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise DatasetError(damaged.format(f"not a valid checksum list: {e}")) from e
    if not ok:
        raise DatasetError(damaged.format("its own checksum does not match its contents"))
    present = set(_covered_files(root))
    for rel, digest in files.items():
        if rel not in present:
            what = "is not a regular file" if (root / rel).exists() else "is missing"
            raise DatasetError(f"{root / rel} {what}; {path} lists it as part of the dataset")
        if _sha256(root / rel) != digest:
            raise DatasetError(
                f"{root / rel} has changed since the dataset was written (its SHA-256 differs "
                f"from the one in {path}): the file is corrupt or was edited. Restore it from the "
                f"dataset's source; if you edited it on purpose, run mimicd.data.seal('{root}') "
                "to accept the change"
            )
    for rel in sorted(present - set(files)):
        if rel.startswith(_NO_EXTRAS):
            raise DatasetError(
                f"{root / rel} is not part of the dataset as written ({path} does not list it); "
                f"remove it, or run mimicd.data.seal('{root}') if you added it on purpose"
            )
    return True
