"""Worker processes that fail fast: a worker that dies raises at once, naming its jobs.

``multiprocessing.Pool`` replaces a worker that dies (killed by the OOM killer, a segfault in a
native library, a stray signal) and silently loses the task it was running, so whoever waits
for that result waits forever. :func:`ordered_map` runs on
:class:`concurrent.futures.ProcessPoolExecutor` instead, which marks the whole pool broken
(``BrokenProcessPool``) as soon as one worker disappears: the caller gets a
:class:`WorkerDied` naming the jobs that were in flight, within a second or so.

Workers are started with ``spawn`` (never ``fork``: the parent holds torch threads and, in the
lift, a MuJoCo context), and only a bounded window of jobs is submitted ahead of the one the
caller waits for, so results (demos, episodes) never pile up in memory however many jobs there
are.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from mimicd.errors import WorkerDied


def ordered_map(
    fn: Callable,
    jobs: Iterable,
    workers: int,
    *,
    initializer: Callable | None = None,
    initargs: tuple = (),
    describe: Callable[[object], str] = repr,
    ahead: int | None = None,
) -> Iterator:
    """``fn(job)`` for every job, yielded in the jobs' order.

    Args:
        workers: 1 runs every job in this process (after ``initializer(*initargs)``); more
            spawn that many worker processes.
        describe: what a job is called in the error when a worker dies (e.g. ``"episode 7"``).
        ahead: how many jobs may be submitted but not yet yielded (default ``2 * workers``).

    Raises :class:`WorkerDied` when a worker process ends abruptly; an exception raised by
    ``fn`` in a worker is re-raised here as it is.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        if initializer is not None:
            initializer(*initargs)
        yield from map(fn, jobs)
        return
    ahead = ahead or 2 * workers
    todo = iter(jobs)
    pending: deque = deque()  # (job, future), oldest first
    context = mp.get_context("spawn")
    pool = ProcessPoolExecutor(workers, context, initializer=initializer, initargs=initargs)
    processes: dict = {}  # pid -> Process: the executor forgets them once it is broken
    try:
        while True:
            try:
                while len(pending) < ahead and (job := next(todo, _END)) is not _END:
                    pending.append((job, pool.submit(fn, job)))
                processes |= getattr(pool, "_processes", None) or {}
                if not pending:
                    return
                result = pending[0][1].result()
            except BrokenProcessPool as e:
                raise WorkerDied(_died(processes, [j for j, _ in pending], describe)) from e
            pending.popleft()
            yield result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


_END = object()


def _died(processes: dict, in_flight: list, describe) -> str:
    for p in processes.values():
        p.join(timeout=1)  # the dead one has its exit code once it is reaped
    codes = [p.exitcode for p in processes.values()]
    how = ", ".join(_exit(c) for c in codes if c not in (None, 0)) or "an unknown cause"
    names = ", ".join(describe(j) for j in in_flight[:4]) + (" ..." if len(in_flight) > 4 else "")
    return (
        f"a worker process died ({how}) while {names} were in flight; nothing of those was "
        "returned (a killed worker is often the kernel's out-of-memory killer: see dmesg)"
    )


def _exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"
