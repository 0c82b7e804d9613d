"""Work on many logs in parallel processes, and verify a set of logs on disk.

:func:`run_in_processes` is the process pool (any picklable work, results in input
order, progress reported). :func:`verify_paths` is the one way odocov verifies a
set: it expands the paths into logs (:func:`odocov.io.find_logs`), reads and checks
every log (:func:`odocov.io.read_log`, :func:`odocov.verify.check_run`; a batch of
short logs is propagated in stacks, :func:`odocov.verify.propagate_checks`) in worker
processes, and gathers the runs with their set statistics
(:func:`odocov.verify.summarize`). A log that cannot be read or checked costs only
itself -- whatever went wrong: the reader, numbers that are not finite, an
unexpected error, even a worker process that dies -- it becomes a
:class:`~odocov.verify.LogFailure` in the result, in its input place.

The pool hands the items to its workers in batches, so that a worker costs one
process start (a fork: the imports and the items are inherited) and one message each
way per batch rather than per item; when a worker dies on a batch, its items are done
again one at a time, so that the one it died on is known. Its workers die with it:
when the parent is stopped (SIGTERM, SIGINT, or any exception) it terminates them
before it goes, and a worker whose parent vanishes is killed by the kernel (Linux
``PR_SET_PDEATHSIG``). Workers never hold the terminal: their standard streams point
to ``/dev/null``, so a pipeline such as ``odocov verify ... | tee`` ends when odocov
does.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import signal
import sys
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np

from odocov._cpus import one_core_each, usable_cpus
from odocov.errors import OdocovError
from odocov.guard import check_log_values, check_run_finite, collected_warnings
from odocov.io import MissingLog, ReadOptions, find_logs, import_reader, log_kind, read_log
from odocov.montecarlo.endpoint import Sampling
from odocov.params import DEFAULT_EFFECTS, EffectName, RobotParams
from odocov.propagation import DEFAULT_METHOD, Integration
from odocov.replay import StartSpec
from odocov.verify import (
    CheckMethod,
    LogFailure,
    PendingCheck,
    RunCheck,
    VerifyResult,
    begin_check,
    check_probability,
    propagate_checks,
    summarize,
)

if TYPE_CHECKING:  # the pool's modules are imported when it starts (not for one process)
    from multiprocessing.connection import Connection
    from multiprocessing.process import BaseProcess

__all__ = [
    "MAX_BATCH",
    "Progress",
    "WorkerDied",
    "default_jobs",
    "jobs_for",
    "parallel_jobs",
    "run_in_processes",
    "verify_paths",
]

T = TypeVar("T")
R = TypeVar("R")

#: ``work_batch(items, done)``: the results of the items, calling ``done(j)`` as each is
#: finished (:func:`run_in_processes`).
BatchWork = Callable[[list[T], Callable[[int], None]], list[R]]


def _ignore(_: int) -> None:
    """A worker's ``done``: its batch's results go to the parent in one message."""


#: Called as ``on_progress(done, total)`` after every item (verify_paths also calls it
#: once with done = 0 when the logs are known).
Progress = Callable[[int, int], None]

#: Items handed to a worker at a time, at most. A batch is a quarter of a worker's
#: share of the items not yet handed out (so that the batches shrink towards the end,
#: and workers that are slowed down, e.g. by other load on the machine, hand their work
#: over) and at most this many items: 1000 short CSV logs on 2 workers go in batches
#: of 32 down to 1, one message each way per batch instead of per log.
MAX_BATCH = 32

#: Batches a worker holds at a time: the next one waits in its pipe while it works on
#: one, so that it does not wait for the parent between batches (a batch of 32 short
#: logs' results took 3-5 ms to go to the parent and the next batch to come back).
AHEAD = 2

#: Items worked at a time in this process when the work has a batch form (one process):
#: verify's short logs are propagated in stacks of this many at most.
SERIAL_BATCH = 256

#: Seconds a worker gets to exit after it was told to stop, before it is killed.
_STOP_TIMEOUT_S = 5.0

#: Without ``jobs``, a set of logs is verified in worker processes (one per core) once it
#: has this many logs or this many bytes of log files; a smaller set is verified in this
#: process. Starting the workers costs about 50 ms (benchmarks/bench_verify.py), more
#: than two workers save on a few short logs (a short CSV log takes about 6 ms).
PARALLEL_FROM_LOGS = 32
PARALLEL_FROM_BYTES = 32 << 20


def default_jobs() -> int:
    """The number of CPU cores this process may use."""
    return usable_cpus()


def _log_bytes(path: Path) -> int:
    """The size of a log: its file, or the files directly in its directory."""
    with contextlib.suppress(OSError):
        if path.is_dir():
            return sum(p.stat().st_size for p in path.iterdir() if p.is_file())
        return path.stat().st_size
    return 0


def parallel_jobs() -> int:
    """Every core (:func:`default_jobs`), unless other work already takes them all.

    When the 1-minute load average is at least the number of cores, one process: on 2
    cores with two busy processes beside it, verify of 1000 short logs took 1.17x as
    long with two workers as with one, for 21 % more CPU, while on an idle machine two
    took 0.60x (benchmarks/bench_verify.py, README "Performance").
    """
    cores = default_jobs()
    try:
        load = os.getloadavg()[0]
    except OSError:  # no load average: assume the cores are free
        return cores
    return 1 if load >= cores else cores


def jobs_for(logs: Sequence[Path]) -> int:
    """The processes to verify these logs in, when the caller does not say.

    :func:`parallel_jobs` for a set of at least :data:`PARALLEL_FROM_LOGS` logs or
    :data:`PARALLEL_FROM_BYTES` bytes, else this process alone.
    """
    if len(logs) >= PARALLEL_FROM_LOGS:
        return parallel_jobs()
    total = 0
    for path in logs:
        total += _log_bytes(path)
        if total >= PARALLEL_FROM_BYTES:
            return parallel_jobs()
    return 1


class WorkerDied(OdocovError):
    """A worker process died (a signal, e.g. the out-of-memory killer) while on an item."""


class _RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker, as text (shown by ``--debug``)."""

    def __str__(self) -> str:
        return str(self.args[0])


def _batches(count: int, workers: int) -> list[range]:
    """Consecutive index ranges covering range(count), each a quarter of a worker's share
    of the items after it began (at least 1, at most MAX_BATCH)."""
    batches = []
    start = 0
    while start < count:
        size = max(1, min(MAX_BATCH, -(-(count - start) // (4 * workers))))
        batches.append(range(start, start + size))
        start += size
    return batches


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel to kill this process when its parent goes (Linux), and check it is there."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent_pid:  # the parent went before the request was made
        os._exit(1)


def _worker_main(
    conn: Connection,
    work: Callable[[Any], Any],
    work_batch: BatchWork[Any, Any] | None,
    items: Sequence[Any],
    parent_pid: int,
) -> None:
    """A worker: receive batches (ranges of item indices), send back one message a batch.

    The message is ``(start, outcomes)`` with one outcome per item from ``start`` on:
    ``("ok", result)``, or ``("error", exception, traceback_text)`` for the last one when
    ``work`` raised (``work_batch``, when given, works the whole batch in one call; when
    it raises, the batch's first item gets the error). ``None`` (or a closed connection)
    ends the worker.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler came with fork
    _die_with_parent(parent_pid)
    one_core_each()  # its siblings have the other cores: no threads of its own
    devnull = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):  # never hold the terminal or a pipe the user waits on
        os.dup2(devnull, fd)
    while True:
        try:
            batch = conn.recv()
        except (EOFError, OSError):
            return
        if batch is None:
            return
        outcomes: list[tuple[Any, ...]] = []
        if work_batch is not None:
            try:
                outcomes = [("ok", r) for r in work_batch([items[i] for i in batch], _ignore)]
            except Exception as err:
                outcomes = [("error", err, traceback.format_exc())]
        else:
            for i in batch:
                try:
                    outcomes.append(("ok", work(items[i])))
                except Exception as err:
                    outcomes.append(("error", err, traceback.format_exc()))
                    break
        try:
            conn.send((batch.start, outcomes))
        except Exception:  # a result or an exception that cannot be pickled
            conn.send((batch.start, _picklable(outcomes)))


def _picklable(outcomes: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
    """The outcomes up to the first that cannot be pickled, which becomes an error."""
    import pickle

    kept: list[tuple[Any, ...]] = []
    for outcome in outcomes:
        try:
            pickle.dumps(outcome)
        except Exception as err:
            kept.append(("error", RuntimeError(f"{type(err).__name__}: {err}"), ""))
            break
        kept.append(outcome)
    return kept


class _Worker(Generic[T]):
    """One worker process, its end of the pipe, and the indices it has not answered yet."""

    def __init__(
        self,
        context: Any,
        work: Callable[[T], Any],
        work_batch: BatchWork[T, Any] | None,
        items: Sequence[T],
    ) -> None:
        here, there = context.Pipe()
        self.process: BaseProcess = context.Process(
            target=_worker_main, args=(there, work, work_batch, items, os.getpid()), daemon=True
        )
        self.process.start()
        there.close()
        self.conn: Connection = here
        self.owed: deque[int] = deque()
        self.batches = 0  # batches given and not answered

    def give(self, indices: range) -> None:
        self.owed.extend(indices)
        self.batches += 1
        with contextlib.suppress(OSError):  # it died: its sentinel says so, its items go back
            self.conn.send(indices)

    def top_up(self, pending: deque[range], alone: set[int]) -> None:
        """Give batches from ``pending`` until the worker holds AHEAD of them; an item of
        ``alone`` (put back after a worker died) is held by a worker with nothing else,
        so that a death there names it."""
        while self.batches < AHEAD and pending:
            suspect = pending[0].start in alone or not alone.isdisjoint(self.owed)
            if self.batches and suspect:
                return
            self.give(pending.popleft())

    def stop(self) -> None:
        """End the process: ask, then terminate, then kill; always reaped."""
        if self.process.is_alive() and not self.owed:
            with contextlib.suppress(OSError):
                self.conn.send(None)
            self.process.join(0.5)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(_STOP_TIMEOUT_S)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def _death(process: BaseProcess) -> str:
    """How a worker died, for a message."""
    code = process.exitcode
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (the out-of-memory killer?)" if -code == signal.SIGKILL else ""
        return f"the worker process was killed by {name}{hint}"
    return f"the worker process exited with code {code}"


def _context() -> Any:
    """Fork where it is safe and cheap (Linux): workers start in milliseconds, imports done."""
    method = "fork" if sys.platform.startswith("linux") else "spawn"
    import multiprocessing

    return multiprocessing.get_context(method)


def run_in_processes(
    work: Callable[[T], R],
    items: Sequence[T],
    jobs: int,
    on_progress: Progress | None = None,
    on_crash: Callable[[T, str], R] | None = None,
    work_batch: BatchWork[T, R] | None = None,
) -> list[R]:
    """``work`` applied to every item, in ``jobs`` processes, the results in item order.

    One job (or one item) works in this process. ``work`` must be a module-level
    function and the items and results picklable: the results cross back from the
    worker processes, a batch at a time (see :data:`MAX_BATCH`); the items are
    inherited (a fork) or pickled once per worker (a spawn). An exception in ``work``
    is raised here, with the worker's traceback as its cause (catch inside ``work``
    what must not stop the others). Whatever ends this call -- a result, an exception,
    SIGINT or SIGTERM turned into an exception by the caller -- no worker process
    outlives it.

    Args:
        work: the function.
        items: its arguments.
        jobs: processes.
        on_progress: called as ``on_progress(done, total)`` after every item.
        on_crash: the result for an item whose worker process died on it, from the item
            and a sentence saying how the worker died; the other items go on in a new
            worker. None raises :class:`WorkerDied` instead.
        work_batch: ``[work(item) for item in batch]`` in one call, where that costs
            less (verify propagates short logs in stacks), calling ``done(j)`` as each
            item j of the batch is finished (for the progress in this process); each
            batch of a worker, and the items in batches of :data:`SERIAL_BATCH` in this
            process, go through it.

    Raises:
        WorkerDied: a worker died on an item and ``on_crash`` is None.
    """
    results: dict[int, R] = {}

    def finished(i: int, outcome: R) -> None:
        results[i] = outcome
        if on_progress is not None:
            on_progress(len(results), len(items))

    if jobs <= 1 or len(items) <= 1:
        if work_batch is None:
            for i, item in enumerate(items):
                finished(i, work(item))
        else:
            done = 0

            def one_done(_: int) -> None:
                nonlocal done
                done += 1
                if on_progress is not None:
                    on_progress(done, len(items))

            for first in range(0, len(items), SERIAL_BATCH):
                batch = range(first, min(first + SERIAL_BATCH, len(items)))
                outcomes = work_batch([items[i] for i in batch], one_done)
                results.update(zip(batch, outcomes, strict=True))
        return [results[i] for i in range(len(items))]

    from multiprocessing.connection import wait  # the pool's (one process needs none)

    context = _context()
    count = min(jobs, len(items))
    pending = deque(_batches(len(items), count))
    alone: set[int] = set()  # items put back one by one after a worker died
    workers: list[_Worker[T]] = []

    def start_worker() -> None:
        workers.append(_Worker(context, work, work_batch, items))
        workers[-1].give(pending.popleft())

    try:
        while len(workers) < count and pending:
            start_worker()
        for worker in workers:  # each has one batch; now the next
            worker.top_up(pending, alone)
        while len(results) < len(items):
            busy = [w for w in workers if w.owed]
            if not busy:  # cannot happen: a free worker takes the next batch at once
                raise RuntimeError("process pool: items left but no worker at work")
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
            for worker in busy:
                if worker.conn not in ready and worker.process.sentinel not in ready:
                    continue
                open_ = _drain(worker, finished)
                if open_ and worker.process.sentinel not in ready:
                    worker.top_up(pending, alone)
                    continue
                # The worker is gone; what it sent before is read. The item it died on
                # fails; of several items (a batch, or the batches it held), which one
                # that was is not known, so they go back to the queue one by one, and a
                # new worker takes over.
                worker.process.join()
                workers.remove(worker)
                if len(worker.owed) == 1:
                    why = _death(worker.process)
                    i = worker.owed.popleft()
                    if on_crash is None:
                        raise WorkerDied(f"{why} while working on item {i}")
                    finished(i, on_crash(items[i], why))
                elif worker.owed:
                    pending.extendleft(range(i, i + 1) for i in reversed(worker.owed))
                    alone.update(worker.owed)
                    worker.owed.clear()
                worker.stop()
                if pending:
                    start_worker()
                    workers[-1].top_up(pending, alone)
    finally:
        for worker in workers:
            worker.stop()
    return [results[i] for i in range(len(items))]


def _drain(worker: _Worker[Any], finished: Callable[[int, Any], None]) -> bool:
    """Act on every message a worker has sent; False when its end of the pipe is closed.

    Raises:
        Exception: the exception ``work`` raised in the worker, its traceback as the cause.
    """
    while True:
        try:
            if not worker.conn.poll():
                return True
            start, outcomes = worker.conn.recv()
        except (EOFError, OSError):
            return False
        worker.batches -= 1  # a message answers a batch (or ends in its error)
        for i, outcome in enumerate(outcomes, start):
            if outcome[0] == "error":
                _, err, text = outcome
                if text:
                    raise err from _RemoteTraceback(text)
                raise err
            worker.owed.remove(i)
            finished(i, outcome[1])


@dataclass(frozen=True)
class _Task:
    """One log to verify (picklable: it crosses into a worker process)."""

    path: Path
    index: int
    params: RobotParams
    method: CheckMethod
    integration: Integration | None
    confidence: float
    options: ReadOptions
    track_points: int | None
    debug: bool
    effects: tuple[EffectName, ...] = DEFAULT_EFFECTS
    sampling: Sampling | None = None
    start: StartSpec | None = None


def _verify_one(task: _Task) -> RunCheck | LogFailure:
    """Read and check one log; any error becomes a LogFailure (unless debugging)."""
    return _verify_batch([task], _ignore)[0]


def _verify_batch(tasks: list[_Task], done: Callable[[int], None]) -> list[RunCheck | LogFailure]:
    """Read and check logs, the short ones' propagations in stacks
    (:func:`odocov.verify.propagate_checks`); each log's errors are its own.

    Numbers that are not finite -- in the log or in the results -- are errors of this
    log (:mod:`odocov.guard`); numpy's floating-point warnings are silenced (the
    results are checked instead) and other warnings become notes of the run. A log that
    waits for a stack is all that is held: a log that is not stacked is checked at once
    (and ``done`` is told so at once, for the progress).
    """
    out: list[RunCheck | LogFailure | None] = [None] * len(tasks)
    waiting: list[tuple[int, PendingCheck, list[str]]] = []
    for i, task in enumerate(tasks):
        begun, notes = _attempt(task, functools.partial(_begin, task))
        if isinstance(begun, LogFailure):
            out[i] = begun
        elif begun.run is None:
            out[i] = _finish(task, begun, notes)
        else:
            waiting.append((i, begun, notes))
            continue
        done(i)
    try:
        with np.errstate(all="ignore"):
            propagate_checks([pending for _, pending, _ in waiting])
    except Exception:  # unexpected: each log alone, so that only the one at fault fails
        for i, pending, _ in waiting:
            alone, _ = _attempt(tasks[i], functools.partial(propagate_checks, [pending]))
            if isinstance(alone, LogFailure):
                out[i] = alone
    for i, pending, notes in waiting:
        if out[i] is None:
            out[i] = _finish(tasks[i], pending, notes)
        done(i)
    return [o for o in out if o is not None]


def _begin(task: _Task) -> PendingCheck:
    log = read_log(task.path, task.options)
    check_log_values(log)
    return begin_check(
        log,
        task.params,
        task.method,
        integration=task.integration,
        confidence=task.confidence,
        track_points=task.track_points,
        index=task.index,
        effects=task.effects,
        sampling=task.sampling,
        start=task.start,
    )


def _finish(task: _Task, pending: PendingCheck, notes: list[str]) -> RunCheck | LogFailure:
    """The check of a propagated run, with the notes of its reading."""

    def finish() -> RunCheck:
        run = pending.finish()
        check_run_finite(run, pending.log, task.params)
        return run

    run, more = _attempt(task, finish)
    if isinstance(run, LogFailure):
        return run
    notes = notes + [n for n in more if n not in notes]
    return dataclasses.replace(run, notes=(*run.notes, *notes)) if notes else run


def _attempt(task: _Task, step: Callable[[], T]) -> tuple[T | LogFailure, list[str]]:
    """``step()`` and the warnings it raised as notes, or the log's failure (unless debugging)."""
    try:
        with collected_warnings() as notes, np.errstate(all="ignore"):
            value = step()
    except (OdocovError, OSError) as err:
        if task.debug:
            raise
        message = str(err) if isinstance(err, OdocovError) else f"{err.strerror or err}"
        return _failure(task, message), []
    except Exception as err:  # one broken log must not cost the others their results
        if task.debug:
            raise
        return _failure(
            task,
            f"unexpected error ({type(err).__name__}: {err}); rerun with --debug for the"
            " traceback and please report it",
        ), []
    return value, notes


def _failure(task: _Task, message: str) -> LogFailure:
    """The LogFailure of a task, its message on one line and naming the log."""
    message = " ".join(message.split())
    if str(task.path) not in message:
        message = f"{task.path}: {message}"
    return LogFailure(str(task.path), message, task.index)


def _crashed(task: _Task, why: str) -> LogFailure:
    return _failure(task, f"{why} while reading or checking this log")


def verify_paths(
    paths: Sequence[Path | MissingLog],
    params: RobotParams,
    *,
    searched: bool = False,
    method: CheckMethod = DEFAULT_METHOD,
    integration: Integration | None = None,
    confidence: float = 0.95,
    alpha: float = 0.05,
    strict: bool = False,
    options: ReadOptions | None = None,
    track_points: int | None = None,
    jobs: int | None = None,
    on_progress: Progress | None = None,
    debug: bool = False,
    effects: tuple[EffectName, ...] = DEFAULT_EFFECTS,
    sampling: Sampling | None = None,
    start: StartSpec | None = None,
) -> VerifyResult:
    """Verify the logs that ``paths`` name, each against its reference fixes.

    Logs that repeat the counts and fixes of an earlier one are reported as copies and
    counted once (:func:`odocov.verify.summarize`).

    Args:
        paths: logs, or directories searched for logs (see :func:`odocov.io.find_logs`);
            a log named twice is verified once.
        params: declared parameters and uncertainty.
        searched: ``paths`` is what :func:`odocov.io.find_logs` gave (logs, and a
            :class:`~odocov.io.MissingLog` in the place of a path that is none): taken
            as it is, not searched again (the command has searched them to check its
            outputs; the second search of 1000 logs took 23 ms).
        method: EXACT, PAPER, SIGMA or MONTECARLO.
        integration: the scheme of each step; default: the method's.
        confidence: p of the ellipses, in (0, 1).
        alpha: significance of the set's binomial test and ANEES bounds.
        strict: fail the set when any endpoint is outside.
        options: reader settings (topics, counters, time source).
        track_points: keep an odometric track of about this many poses per run (for
            the path figure); None keeps none.
        jobs: worker processes, 1 works in this process; None: every core for a large
            set, this process for a small one (:func:`jobs_for`).
        on_progress: called as ``on_progress(done, total)`` once the logs are found
            (done = 0) and after each log.
        debug: let the first error inside a log through instead of recording it.
        effects: what the parameters' uncertainty is made of (``--effects``).
        sampling: the runs of MONTECARLO; in worker processes each log's runs use one
            thread (the processes use the cores).
        start: how each run starts (e.g. the heading of a first fix without one).

    Returns:
        The runs and the failures (missing paths, directories without logs, logs
        that cannot be read or checked), both in input order, with the statistics.

    Raises:
        ValueError: confidence or alpha outside (0, 1), track_points below 1.
    """
    check_probability("confidence", confidence)
    check_probability("alpha", alpha)
    if track_points is not None and track_points < 1:
        raise ValueError("track_points must be at least 1")
    if searched:
        found = list(paths)
    else:
        found = find_logs([p.path if isinstance(p, MissingLog) else p for p in paths])
    workers = (
        jobs_for([f for f in found if not isinstance(f, MissingLog)]) if jobs is None else jobs
    )
    if sampling is not None and workers > 1:
        sampling = dataclasses.replace(sampling, threads=1)
    tasks = [
        _Task(
            path=item,
            index=i,
            params=params,
            method=method,
            integration=integration,
            confidence=confidence,
            options=options or ReadOptions(),
            track_points=track_points,
            debug=debug,
            effects=effects,
            sampling=sampling,
            start=start,
        )
        for i, item in enumerate(found)
        if not isinstance(item, MissingLog)
    ]
    if on_progress is not None:
        on_progress(0, len(tasks))
    if workers > 1:
        for kind in {log_kind(t.path) for t in tasks}:
            if kind is not None:
                import_reader(kind)  # here, not once in every worker
    outcomes = run_in_processes(
        _verify_one,
        tasks,
        workers,
        on_progress,
        None if debug else _crashed,
        work_batch=_verify_batch,
    )
    failures = [
        LogFailure(str(item.path), item.message, i)
        for i, item in enumerate(found)
        if isinstance(item, MissingLog)
    ]
    failures += [o for o in outcomes if isinstance(o, LogFailure)]
    runs = [o for o in outcomes if isinstance(o, RunCheck)]
    return summarize(
        runs,
        failures,
        method=method,
        integration=integration,
        confidence=confidence,
        alpha=alpha,
        strict=strict,
    )
