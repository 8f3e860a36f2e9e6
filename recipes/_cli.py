"""The recipes' command-line entry: parse the config, run, and turn a bad value into one line.

Every recipe ends with ``run(main, ConfigClass)``. A bad value on the command line (draccus
parse errors carry the config's own ``__post_init__`` message as their cause), a missing file, a
corrupt checkpoint or dataset becomes one ``error: ...`` line on stderr and exit status 2; a
Ctrl-C, ``interrupted`` and exit status 130.
``--debug`` (or ``MIMICD_DEBUG=1``) shows the traceback instead.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import draccus
import yaml
from draccus.utils import ParsingError

from mimicd.config import rename, renamed_fields
from mimicd.errors import CheckpointError, DatasetError, HubError, WorkerDied

USER_ERRORS = (
    ParsingError,
    DatasetError,
    CheckpointError,
    HubError,
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
    ValueError,
    WorkerDied,  # a worker process was killed: the message says what is kept
)


def reason(e: BaseException) -> str:
    """The message that says what is wrong: the innermost cause of a parse error."""
    while isinstance(e, ParsingError) and e.__cause__ is not None:
        e = e.__cause__
    return str(e)


def current_names(argv: list[str], config_class: type) -> list[str]:
    """``argv`` with a flag, or a key of its ``--config_path`` file (an older run's
    ``config.yaml``), that a setting was once called given the setting's name now
    (:func:`mimicd.config.renamed_fields`); stderr notes each one."""
    renamed = renamed_fields(config_class)
    out = []
    for a in argv:
        flag, eq, value = a.partition("=")
        if flag.startswith("--") and flag[2:] in renamed:
            print(f"note: {flag} is now --{renamed[flag[2:]]}", file=sys.stderr)
            a = f"--{renamed[flag[2:]]}{eq}{value}"
        out.append(a)
    at = [i for i, a in enumerate(out) if a == "--config_path" or a.startswith("--config_path=")]
    if not at:
        return out
    i = at[-1]
    path = out[i].split("=", 1)[1] if "=" in out[i] else (out[i + 1 : i + 2] or [""])[0]
    if not Path(path).is_file():
        return out  # draccus says what is wrong with it
    config = yaml.safe_load(Path(path).read_text()) or {}
    for old in (changed := rename(config, renamed)):
        print(f"note: {path}: {old} is now {renamed[old]}", file=sys.stderr)
    if changed:
        with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
            yaml.safe_dump(config, f)
        out[i : i + (1 if "=" in out[i] else 2)] = [f"--config_path={f.name}"]
    return out


def run(main: Callable, config_class: type, argv: list[str] | None = None, also: tuple = ()):
    """``main(draccus.parse(config_class))``; user errors (:data:`USER_ERRORS` and ``also``) as
    one line and exit status 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("MIMICD_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    try:
        prog = getattr(sys.modules.get("mimicd.cli"), "PROG", None)  # mimicd-train, ...
        args = current_names(argv, config_class)
        return main(draccus.parse(config_class, args=args, prog=prog))
    except KeyboardInterrupt:  # a Ctrl-C outside a training loop (which saves and exits itself)
        if debug:
            raise
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    except (*USER_ERRORS, *also) as e:
        if debug:
            raise
        print(f"error: {reason(e)}", file=sys.stderr)
        sys.exit(2)
