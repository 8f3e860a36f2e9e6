"""Library noise kept out of the console; what a user must see kept in.

Installed when :mod:`mimicd` is imported (logging filters and a warning filter only; nothing is
imported for it):

* LeRobot logs torchcodec's whole loading traceback (about 40 lines) at every start on a machine
  without FFmpeg's libraries; it becomes one line that says what to install.
* robosuite logs INFO lines (controller files loaded, ...) to the console; its warnings and
  errors stay.
* POT's modules hold invalid escape sequences that Python reports as ``SyntaxWarning`` when
  they are compiled.
* DistributedDataParallel warns at every step without an unused parameter that
  ``find_unused_parameters=True`` costs a traversal; mimicd sets it on purpose (a head's null
  token gets no gradient in some steps).
"""

from __future__ import annotations

import logging
import warnings

FFMPEG = (
    "apt-get install libavutil57 libavcodec59 libavformat59 libavfilter8 libavdevice59 "
    "libswscale6 libswresample4"
)


class _TorchcodecLine(logging.Filter):
    """LeRobot's torchcodec fallback warning, as one line."""

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if "torchcodec" in text and "\n" in text:
            record.msg = (
                "torchcodec cannot load FFmpeg's libraries: LeRobot decodes videos through PyAV "
                f"(to use torchcodec: {FFMPEG})"
            )
            record.args = ()
        return True


def _not_info(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.WARNING


def install() -> None:
    """Install the filters (idempotent)."""
    lerobot = logging.getLogger("lerobot.utils.import_utils")
    if not any(isinstance(f, _TorchcodecLine) for f in lerobot.filters):
        lerobot.addFilter(_TorchcodecLine())
    robosuite = logging.getLogger("robosuite_logs")
    if _not_info not in robosuite.filters:
        robosuite.addFilter(_not_info)
    warnings.filterwarnings("ignore", category=SyntaxWarning, module=r".*[/\\]ot[/\\]")
    warnings.filterwarnings("ignore", message=r".*find_unused_parameters=True was specified")
