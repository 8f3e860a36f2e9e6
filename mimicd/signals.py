"""The training loop's signals: a Ctrl-C or SIGTERM stops it after the step in progress (the
checkpoint then holds a whole step), and time the process spent stopped (SIGSTOP, Ctrl-Z) is
not counted as training time. Both only while active, and only in the main thread, where
handlers can be set.
"""

from __future__ import annotations

import signal
import statistics
import threading
import time
from collections import deque
from contextlib import contextmanager


class SignalHandlers:
    """A context manager that, while active, handles :attr:`SIGNALS` with :meth:`_handle` and
    then restores the handlers it replaced. Outside the main thread (where handlers cannot be
    set) it installs nothing."""

    SIGNALS: tuple[str, ...] = ()

    def _handle(self, signum, frame) -> None:
        raise NotImplementedError

    def __enter__(self):
        self._saved = {}
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                sig = getattr(signal, name)
                self._saved[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)
        self._saved = {}


class StopRequest(SignalHandlers):
    """While active, SIGINT (Ctrl-C) and SIGTERM (e.g. a scheduler's preemption) ask the loop to
    stop after the step in progress, so the checkpoint saved then is a whole step; a second
    signal stops at once, except inside :meth:`hold` (a checkpoint being written), which it
    stops as soon as that is done. Outside the main thread (where handlers cannot be set) it
    does nothing.

    A second signal often comes unasked: ``pkill -INT -f`` with a pattern that matches both
    ``uv run`` and its python child signals the child twice, since uv forwards what it gets."""

    SIGNALS = ("SIGINT", "SIGTERM")

    def __init__(self):
        self.signal: str | None = None
        self._holding = False
        self._deferred = False

    def _handle(self, signum, frame):
        if self.signal is None:
            self.signal = signal.Signals(signum).name
        elif self._holding:  # the second one, while a checkpoint is written: stop after it
            self._deferred = True
        else:  # the second one: stop now
            raise KeyboardInterrupt

    @contextmanager
    def hold(self, final: bool = False):
        """Within this block a second signal waits for the block to finish, then stops (raises
        ``KeyboardInterrupt``); after a ``final`` block, which the loop ends with anyway, it
        asks for nothing more."""
        self._holding = True
        try:
            yield
        finally:
            self._holding = False
        deferred, self._deferred = self._deferred, False
        if deferred and not final:
            raise KeyboardInterrupt


class Suspensions(SignalHandlers):
    """Time the process spent stopped (SIGSTOP, or Ctrl-Z's SIGTSTP) while active, so that it
    is not counted as training time (the ``steps_per_s`` that a pretrained folder's wall time
    is summed from). A stopped process runs nothing, but it gets SIGCONT when continued: the
    handler marks the loop iteration it lands in, and :meth:`lap` counts that iteration's
    time beyond the median of the recent unmarked ones as suspended. Outside the main thread
    (where handlers cannot be set) it counts nothing."""

    SIGNALS = ("SIGCONT",)

    def __init__(self, window: int = 64):
        self.continued = False
        self.recent: deque[float] = deque(maxlen=window)
        self.tick = time.perf_counter()  # the end of the last lap
        self.suspended = 0.0  # seconds suspended since the last :meth:`take`

    def _handle(self, signum, frame):
        self.continued = True

    def lap(self) -> float:
        """End a lap (a loop iteration, or its part up to a log record): its suspended part is
        added to :attr:`suspended`. Returns the time now."""
        now = time.perf_counter()
        seconds, self.tick = now - self.tick, now
        if not self.continued:
            self.recent.append(seconds)
        else:
            self.continued = False
            typical = statistics.median(self.recent) if self.recent else 0.0
            self.suspended += max(seconds - typical, 0.0)
        return now

    def take(self) -> float:
        """The seconds suspended since the last call."""
        out, self.suspended = self.suspended, 0.0
        return out
