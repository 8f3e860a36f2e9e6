"""Crash-safe file and folder writes: a reader sees the old content or the new, never a mix.

* :func:`write_bytes` / :func:`write_text`: one file, through a temporary sibling that is synced
  and then renamed over the target (``os.replace`` is atomic on POSIX).
* :func:`replace_folder`: a whole folder (a pretrained policy: weights, config, statistics and
  card), written complete into a hidden sibling, synced, then swapped in. On Linux the swap is
  one ``renameat2(RENAME_EXCHANGE)``, so the old folder stays whole until the instant the new
  one takes its place; elsewhere it is two renames, and a crash between them leaves the old
  folder whole beside the target (``.<name>.old-<pid>``).

Files are written with mode 0644 and folders 0755 (shared models must be readable by others).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

FILE_MODE, DIR_MODE = 0o644, 0o755
_RENAME_EXCHANGE = 2  # linux/fs.h
_AT_FDCWD = -100


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (synced, mode 0644)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    _sync_dir(path.parent)


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes(path, text.encode())


@contextlib.contextmanager
def replace_folder(target: str | Path) -> Iterator[Path]:
    """``with replace_folder(out) as staged:`` write the new folder's files into ``staged``;
    when the block ends without an error, ``staged`` is synced and takes ``out``'s place in one
    step (the old ``out``, if any, is then deleted). On an error ``out`` is untouched."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(target)
    staged = target.with_name(f".{target.name}.partial-{os.getpid()}")
    shutil.rmtree(staged, ignore_errors=True)
    staged.mkdir(mode=DIR_MODE)
    try:
        yield staged
        for p in staged.rglob("*"):
            os.chmod(p, DIR_MODE if p.is_dir() else FILE_MODE)
            if p.is_file():
                _sync_file(p)
        os.chmod(staged, DIR_MODE)
        _sync_dir(staged)
        _swap_in(staged, target)
    finally:
        shutil.rmtree(staged, ignore_errors=True)  # after the swap: the old folder


def _swap_in(staged: Path, target: Path) -> None:
    if not target.exists():
        os.rename(staged, target)
    elif not _exchange(staged, target):
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        os.rename(target, old)
        os.rename(staged, target)
        os.rename(old, staged)  # removed by the caller, as the exchanged folder would be
    _sync_dir(target.parent)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2``); False where the system has no such
    call."""
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return False
    libc = ctypes.CDLL(libc_name, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is None:
        return False
    args = (_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if renameat2(*args) == 0:
        return True
    errno = ctypes.get_errno()
    if errno in (38, 22, 95):  # ENOSYS, EINVAL, EOPNOTSUPP: no exchange on this file system
        return False
    raise OSError(errno, f"cannot swap {a} and {b}: {os.strerror(errno)}")


def _remove_stale(target: Path) -> None:
    """Delete what an earlier killed write left beside ``target``: of dead processes, or of
    this one (an earlier call that was interrupted)."""
    for p in target.parent.glob(f".{target.name}.*-*"):
        kind, _, pid = p.name.rpartition("-")
        if not kind.endswith((".partial", ".old")) or not pid.isdigit():
            continue
        if int(pid) != os.getpid() and process_alive(int(pid)):
            continue
        if p.name.endswith(f".old-{pid}") and not target.exists():
            os.rename(p, target)  # killed between the two renames: the old folder comes back
        else:
            shutil.rmtree(p, ignore_errors=True)


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _sync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
