"""Crash safety for dataset writing: a snapshot of the last complete state plus an episode journal.

LeRobot writes an episode into a parquet file that stays open (its footer is written only by
``finalize()``) and updates ``meta/info.json`` before the episode metadata is flushed. A process
killed mid-collection therefore leaves files LeRobot cannot open. Re-opening LeRobot after every
episode would fix that but costs O(episodes) per episode (0.7 s at 50 episodes, 1.2 s at 100).

So a writing session keeps, in ``<root>/.mimicd_session/``:

* ``snapshot/``: copies of ``meta/info.json``, ``meta/stats.json``, ``meta/tasks.parquet``, the
  checksums of :mod:`mimicd.data.integrity`, and the list of data / episode-metadata files as
  they were when the session started (a valid dataset);
* ``journal/episode_<i>.npz``: every episode completed in this session, written atomically
  (temporary file + ``os.replace``) right after it is handed to LeRobot (camera frames
  included, compressed; LeRobot starts a new video file in every session, so the videos
  written before it are never changed);
* ``session.json``: present while a session is open.

Recovery (:func:`recover`) restores the snapshot, deletes the files the session created, and
replays the journal through a new LeRobot session. It is idempotent: a recovery that is itself
killed is simply run again. A clean ``close()`` finalizes LeRobot and removes the folder.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import numpy as np

from mimicd import files

log = logging.getLogger(__name__)

SESSION_DIR = ".mimicd_session"
_SNAPSHOT_FILES = (
    "meta/info.json",
    "meta/stats.json",
    "meta/tasks.parquet",
    "meta/mimicd_checksums.json",
)
_TRACKED_DIRS = ("data", "meta/episodes", "videos")


def session_dir(root: Path) -> Path:
    return Path(root) / SESSION_DIR


def is_interrupted(root: Path) -> bool:
    """True when a writing session at ``root`` was not closed (its process died or is writing)."""
    return (session_dir(root) / "session.json").exists()


def writer_pid(root: Path) -> int | None:
    """The pid of another live process that holds the open session at ``root``, if any."""
    try:
        pid = json.loads((session_dir(root) / "session.json").read_text())["pid"]
    except (OSError, ValueError, KeyError):
        return None
    if pid == os.getpid() or not files.process_alive(pid):
        return None
    return pid


def _tracked_files(root: Path) -> list[str]:
    out = []
    for d in _TRACKED_DIRS:
        base = root / d
        if base.exists():
            out += [str(p.relative_to(root)) for p in sorted(base.rglob("*")) if p.is_file()]
    return out


def begin(root: Path) -> None:
    """Snapshot the (complete) dataset at ``root`` and open a session journal."""
    root = Path(root)
    sess = session_dir(root)
    if sess.exists():
        shutil.rmtree(sess)  # leftovers of a cleanly closed session whose removal was cut short
    snap = sess / "snapshot"
    (sess / "journal").mkdir(parents=True)
    snap.mkdir()
    for rel in _SNAPSHOT_FILES:
        if (root / rel).exists():
            (snap / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / rel, snap / rel)
    (snap / "files.json").write_text(json.dumps(_tracked_files(root)))
    files.write_bytes(sess / "session.json", json.dumps({"pid": os.getpid()}).encode())


def record(root: Path, episode_index: int, arrays: dict[str, np.ndarray], task: str) -> None:
    """Journal one completed episode (atomic)."""
    path = session_dir(root) / "journal" / f"episode_{episode_index:06d}.npz"
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        save = (
            np.savez_compressed if any(a.dtype == np.uint8 for a in arrays.values()) else np.savez
        )
        save(f, __task__=np.array(task), **arrays)  # camera frames: compressed
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def journaled(root: Path) -> list[tuple[int, dict[str, np.ndarray], str]]:
    """The journaled episodes of an open or interrupted session, in episode order."""
    out = []
    for path in sorted((session_dir(root) / "journal").glob("episode_*.npz")):
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != "__task__"}
            out.append((int(path.stem.split("_")[1]), arrays, str(z["__task__"])))
    return out


def restore_snapshot(root: Path) -> None:
    """Put ``root`` back into the state it had when the session began."""
    root = Path(root)
    snap = session_dir(root) / "snapshot"
    keep = set(json.loads((snap / "files.json").read_text()))
    for rel in _tracked_files(root):
        if rel not in keep:
            (root / rel).unlink()
    for rel in _SNAPSHOT_FILES:
        if (snap / rel).exists():
            shutil.copy2(snap / rel, root / rel)
        elif (root / rel).exists():
            (root / rel).unlink()


def end(root: Path) -> None:
    """Close the session after LeRobot was finalized: the dataset on disk is complete."""
    sess = session_dir(root)
    (sess / "session.json").unlink()  # from here on the dataset counts as complete
    shutil.rmtree(sess)
