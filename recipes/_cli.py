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
from collections.abc import Callable

import draccus
from draccus.utils import ParsingError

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


def run(main: Callable, config_class: type, argv: list[str] | None = None, also: tuple = ()):
    """``main(draccus.parse(config_class))``; user errors (:data:`USER_ERRORS` and ``also``) as
    one line and exit status 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("MIMICD_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    try:
        return main(draccus.parse(config_class, args=argv))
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
