"""The errors mimicd raises for what a user can mend: each message names the file, the setting
or the process involved, and what to do.

They live here, apart from the code that raises them, so that catching one (as the recipes'
command-line entry does) imports nothing heavy: no torch, no lerobot.
"""

from __future__ import annotations


class DatasetError(ValueError):
    """A dataset (or data handed to the writer) is not what mimicd expects.

    The message names the file, episode, frame and feature involved, and what to do.
    """


class CheckpointError(RuntimeError):
    """A checkpoint cannot be written or read; the message names the file and what to do."""


class HubError(RuntimeError):
    """A push or pull cannot go ahead; the message says why and that nothing was uploaded."""


class WorkerDied(RuntimeError):
    """A worker process ended without returning its job's result."""
