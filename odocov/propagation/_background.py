"""The blocks of a long dead reckoning worked on worker threads, their results taken in order.

The nine dead reckonings of the sigma points are the dearest part of a long replay,
and numpy releases the GIL inside its array loops, so their blocks can be worked on by
worker threads while the caller's thread goes on with the rest of the data path
(counts, the exact method's recursion, the plausibility checks). Each block's work
depends only on its own counts; :class:`InOrder` hands the results back to the caller
in the order the blocks came, and the caller sums them in that order, so the numbers
are those of the blocks worked one after another in its own thread. At most
:data:`DEPTH` blocks are in flight, so memory stays bounded.
"""

from __future__ import annotations

import contextvars
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from odocov._cpus import spare_cores
from odocov._heap import pad_heaps

if TYPE_CHECKING:
    from concurrent.futures import Future

__all__ = ["DEPTH", "MAX_THREADS", "THREAD_AFTER_STEPS", "InOrder", "second_core", "worker_threads"]

#: A reckoning goes to worker threads once it has been fed more steps than this (about
#: 25 ms of work on the sigma points): short runs, such as the many logs of a verify,
#: stay in the caller's thread and pay nothing for threads.
THREAD_AFTER_STEPS = 1 << 16
#: Worker threads of one reckoning, at most (:func:`worker_threads`).
MAX_THREADS = 2
#: Blocks handed to the workers and not yet taken back; the caller waits beyond that.
#: Enough for the caller to run ahead by more than one piece of a log read in blocks
#: (65 536 steps, ten blocks of the sigma points); about 7 MB of cumulative counts.
DEPTH = 64


def second_core() -> bool:
    """Whether this process has a processor to spare for threads
    (:func:`odocov._cpus.spare_cores`: not in a worker of a pool)."""
    return spare_cores() > 1


def worker_threads() -> int:
    """Worker threads for a long run's reckoning: one fewer than the processors this
    process may give threads (its own thread works meanwhile: reading the log, the
    first-order recursion, the checks), at least 1, at most :data:`MAX_THREADS`.

    On two processors one: a second worker thread only waited for the GIL there (the 10
    M-row CSV's replay 4.71 s against 5.04 s, medians of five alternating pairs, with
    0.73 s of system time against 1.10 s; the 1 M-message .mcap 0.671 s against 0.705 s,
    eight pairs).
    """
    return max(1, min(MAX_THREADS, spare_cores() - 1))


class InOrder:
    """Work on worker threads, each result handed to its ``done`` in the caller's thread,
    in the order the work was given.

    The caller's context (numpy's error state among it) goes with each piece of work.
    An exception raised by the work is raised where its result is taken (by
    :meth:`put` or :meth:`drain`).

    Args:
        threads: worker threads.
        name: their name's prefix.
    """

    def __init__(self, threads: int, name: str = "odocov") -> None:
        from concurrent.futures import ThreadPoolExecutor  # (only for a long run)

        pad_heaps()  # the threads' heaps would grow and shrink block after block
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix=name)
        self._waiting: deque[tuple[Future[Any], Callable[[Any], None]]] = deque()

    def put(
        self, work: Callable[..., Any], args: tuple[Any, ...], done: Callable[[Any], None]
    ) -> None:
        """Start ``work(*args)``; hand the oldest results on while DEPTH are in flight."""
        context = contextvars.copy_context()  # one each: a context runs in one thread at a time
        self._waiting.append((self._pool.submit(context.run, work, *args), done))
        while len(self._waiting) > DEPTH:
            self._take()

    def drain(self) -> None:
        """Wait for all the work, handing each result on, then stop the threads."""
        try:
            while self._waiting:
                self._take()
        finally:
            self.close()

    def close(self) -> None:
        """Stop the threads after the work in progress, dropping the results."""
        self._waiting.clear()
        self._pool.shutdown(cancel_futures=True)

    def _take(self) -> None:
        future, done = self._waiting.popleft()
        done(future.result())
