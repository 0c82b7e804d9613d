"""odocov.runner.verify_paths: a set of logs on disk, verified in worker processes.

The runner must give what the pieces give (read_log, check_run, summarize), keep
the input order, count a log named twice once, lose nothing to one broken log, and
give the same results in one process and in two.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from odocov import runner
from odocov._cpus import spare_cores, usable_cpus
from odocov.errors import LogFormatError
from odocov.io import find_logs, read_log
from odocov.io.bag.writer import write_bag
from odocov.io.tables import write_run
from odocov.propagation import Method
from odocov.propagation.stacked import MAX_STEPS
from odocov.report.document import verify_document
from odocov.runner import WorkerDied, run_in_processes, verify_paths
from odocov.simulate import parse_path, simulate_run
from odocov.verify import (
    PendingCheck,
    RunCheck,
    begin_check,
    check_run,
    propagate_checks,
    summarize,
)
from tests.vehicles import REPO, SEED_VEHICLE

SAMPLES = REPO / "sample_logs"

PARAMS = SEED_VEHICLE
RUNS = 6

# Python 3.12+ warns that fork() in a process with threads (numpy's) may deadlock; the
# default start method is kept because spawning workers costs seconds each.
parallel = pytest.mark.filterwarnings("ignore:.*fork.*:DeprecationWarning")


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """RUNS simulated CSV logs of a forward-and-back run, in logs/run_000 ..."""
    root = tmp_path_factory.mktemp("runner") / "logs"
    rng = np.random.default_rng(21)
    paths = []
    for i in range(RUNS):
        run = simulate_run(parse_path("fb:1"), PARAMS, rng, rate_hz=10)
        paths.append(write_run(root / f"run_{i:03d}", run.log, run.truth_t_s, run.truth_pose))
    return paths


@pytest.fixture
def bad(tmp_path: Path) -> dict[str, Path]:
    """A log with a malformed line, one without fixes, a missing path, an empty folder."""
    malformed = tmp_path / "malformed"
    malformed.mkdir()
    (malformed / "encoders.csv").write_text("t,left,right\n0,0,0\nzero,1,1\n", encoding="utf-8")
    nofix = tmp_path / "nofix"
    nofix.mkdir()
    (nofix / "encoders.csv").write_text("t,left,right\n0,0,0\n1,10,10\n", encoding="utf-8")
    empty = tmp_path / "empty"
    empty.mkdir()
    return {"malformed": malformed, "nofix": nofix, "missing": tmp_path / "nowhere", "empty": empty}


@parallel
@pytest.mark.parametrize("jobs", [1, 2])
def test_run_in_processes_keeps_the_order(jobs: int) -> None:
    calls: list[tuple[int, int]] = []
    items = [12, 3, 0, 7, 5]
    out = run_in_processes(math.factorial, items, jobs, lambda *c: calls.append(c))
    assert out == [479001600, 6, 1, 5040, 120]
    assert calls == [(k, 5) for k in range(1, 6)]
    with pytest.raises(ValueError):
        run_in_processes(math.factorial, [3, -1], jobs)  # an error in the work is raised
    assert run_in_processes(math.factorial, [], jobs) == []


def _spare(_: int) -> int:
    return spare_cores()


@parallel
def test_a_pool_s_workers_keep_to_one_core_each() -> None:
    """A worker of a pool starts no threads of its own (its siblings have the other
    cores); a process working alone may use all it is given."""
    assert run_in_processes(_spare, [0, 1, 2], 2) == [1, 1, 1]
    assert run_in_processes(_spare, [0], 1) == [usable_cpus()]


def test_the_runner_gives_what_the_pieces_give(logs: list[Path]) -> None:
    result = verify_paths(logs, PARAMS, method=Method.PAPER, confidence=0.9, jobs=1)
    runs = [
        check_run(read_log(p), PARAMS, Method.PAPER, confidence=0.9, index=i)
        for i, p in enumerate(logs)
    ]
    expected = summarize(runs, method=Method.PAPER, confidence=0.9)
    assert verify_document(result) == verify_document(expected)
    assert result.method is Method.PAPER and result.confidence == 0.9
    assert result.failures == ()


def test_results_in_input_order(logs: list[Path]) -> None:
    order = [3, 0, 5, 1, 4, 2]
    result = verify_paths([logs[i] for i in order], PARAMS, jobs=1)
    assert [r.source for r in result.runs] == [str(logs[i]) for i in order]
    assert [r.index for r in result.runs] == list(range(RUNS))


def test_a_log_named_twice_is_verified_once(logs: list[Path]) -> None:
    root = logs[0].parent
    result = verify_paths([logs[2], logs[2], root, logs[0]], PARAMS, jobs=1)
    assert [r.source for r in result.runs] == [str(logs[2])] + [
        str(p) for p in logs if p != logs[2]
    ]
    assert result.statistics is not None and result.statistics.runs == RUNS


def test_a_failure_costs_only_itself(logs: list[Path], bad: dict[str, Path]) -> None:
    paths = [logs[0], bad["malformed"], bad["missing"], logs[1], bad["empty"], bad["nofix"]]
    result = verify_paths(paths, PARAMS, jobs=1)
    assert [r.source for r in result.runs] == [str(logs[0]), str(logs[1])]
    assert [r.index for r in result.runs] == [0, 3]
    assert [(f.source, f.index) for f in result.failures] == [
        (str(bad["malformed"]), 1),
        (str(bad["missing"]), 2),
        (str(bad["empty"]), 4),
        (str(bad["nofix"]), 5),
    ]
    messages = [f.message for f in result.failures]
    assert "line 3" in messages[0] and str(bad["malformed"] / "encoders.csv") in messages[0]
    assert messages[1] == f"{bad['missing']}: no such file or directory"
    assert messages[2].startswith(f"{bad['empty']}: no logs found in this directory")
    assert messages[3].startswith(f"{bad['nofix']}: no reference fixes")
    # the two good runs give the same numbers as without the bad ones
    alone = verify_paths([logs[0], logs[1]], PARAMS, jobs=1)
    np.testing.assert_array_equal(result.d2, alone.d2)


def test_an_unexpected_error_is_a_failure_that_asks_for_debug(
    logs: list[Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    def begin_failing_on_the_second(*args: Any, **kwargs: Any) -> PendingCheck:
        if kwargs["index"] == 1:
            raise ZeroDivisionError("division by zero")
        return begin_check(*args, **kwargs)

    monkeypatch.setattr(runner, "begin_check", begin_failing_on_the_second)
    result = verify_paths(logs[:3], PARAMS, jobs=1)
    assert [r.index for r in result.runs] == [0, 2]
    (failure,) = result.failures
    assert failure.message == (
        f"{logs[1]}: unexpected error (ZeroDivisionError: division by zero);"
        " rerun with --debug for the traceback and please report it"
    )
    with pytest.raises(ZeroDivisionError):
        verify_paths(logs[:3], PARAMS, jobs=1, debug=True)


@pytest.mark.parametrize("stage", ["stack", "finish"])
def test_an_error_in_a_stack_costs_only_its_log(
    logs: list[Path], monkeypatch: pytest.MonkeyPatch, stage: str
) -> None:
    """The short logs are propagated in one stack and finished one by one: an error in
    either stage is the failure of the log at fault (the stack is then propagated log by
    log), and the others' results are those of a clean run."""
    clean = verify_paths(logs[:4], PARAMS, jobs=1)

    def propagate_failing_with_the_third(pending: list[PendingCheck]) -> None:
        if any(p.index == 2 for p in pending):
            raise ZeroDivisionError("division by zero")
        propagate_checks(pending)

    finish = PendingCheck.finish

    def finish_failing_on_the_third(self: PendingCheck) -> RunCheck:
        if self.index == 2:
            raise ZeroDivisionError("division by zero")
        return finish(self)

    if stage == "stack":
        monkeypatch.setattr(runner, "propagate_checks", propagate_failing_with_the_third)
    else:
        monkeypatch.setattr(PendingCheck, "finish", finish_failing_on_the_third)
    result = verify_paths(logs[:4], PARAMS, jobs=1)
    assert [r.index for r in result.runs] == [0, 1, 3]
    (failure,) = result.failures
    assert failure.message.startswith(f"{logs[2]}: unexpected error (ZeroDivisionError")
    for got in result.runs:
        (want,) = [r for r in clean.runs if r.index == got.index]
        assert got.fixes.d2.tobytes() == want.fixes.d2.tobytes()
        assert got.linearisation.first_order_coverage == want.linearisation.first_order_coverage
    with pytest.raises(ZeroDivisionError):
        verify_paths(logs[:4], PARAMS, jobs=1, debug=True)


def test_logs_already_searched_are_taken_as_they_are(
    logs: list[Path], bad: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """searched=True takes find_logs' result (MissingLog included) without a second
    search, with the result of searching the paths; a MissingLog among plain paths is
    searched again by its path."""
    paths = [logs[0], bad["missing"], logs[0].parent, bad["empty"]]
    expected = verify_paths(paths, PARAMS, jobs=1)
    found = find_logs(paths)
    monkeypatch.setattr("odocov.runner.find_logs", lambda _: pytest.fail("searched again"))
    given = verify_paths(found, PARAMS, jobs=1, searched=True)
    assert verify_document(given) == verify_document(expected)
    monkeypatch.undo()
    again = verify_paths(found, PARAMS, jobs=1)
    assert verify_document(again) == verify_document(expected)


def test_debug_lets_a_bad_log_through(logs: list[Path], bad: dict[str, Path]) -> None:
    with pytest.raises(LogFormatError, match="line 3"):
        verify_paths([logs[0], bad["malformed"]], PARAMS, jobs=1, debug=True)


@parallel
def test_one_process_and_two_give_the_same_results(logs: list[Path], bad: dict[str, Path]) -> None:
    paths = [*logs[:3], bad["malformed"], bad["missing"], *logs[3:]]
    serial = verify_paths(paths, PARAMS, jobs=1, track_points=20)
    two = verify_paths(paths, PARAMS, jobs=2, track_points=20)
    assert verify_document(two) == verify_document(serial)
    for a, b in zip(two.runs, serial.runs, strict=True):
        np.testing.assert_array_equal(a.track_cov, b.track_cov)
    assert len(two.runs) == RUNS and len(two.failures) == 2


@parallel
@pytest.mark.parametrize("jobs", [1, 2])
def test_progress_counts_every_log(logs: list[Path], bad: dict[str, Path], jobs: int) -> None:
    calls: list[tuple[int, int]] = []
    verify_paths(
        [*logs[:3], bad["missing"]], PARAMS, jobs=jobs, on_progress=lambda *c: calls.append(c)
    )
    assert calls == [(0, 3), (1, 3), (2, 3), (3, 3)]  # the missing path is no work


def test_a_log_not_stacked_counts_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """In one process, logs go in batches whose short logs wait for their stack; a long
    log is checked as it comes, and the progress says so before the stack is made."""
    long_log, short_log = SAMPLES / "fb_4m", SAMPLES / "fb_2m"  # 1335 and 669 rows
    assert len(read_log(long_log).wheels) > MAX_STEPS
    calls: list[tuple[int, int]] = []
    at_stack: list[list[tuple[int, int]]] = []

    def propagate_seen(pending: list[PendingCheck]) -> None:
        at_stack.append(list(calls))
        propagate_checks(pending)

    monkeypatch.setattr(runner, "propagate_checks", propagate_seen)
    paths = [long_log, short_log, SAMPLES / "curve_90"]
    verify_paths(paths, PARAMS, jobs=1, on_progress=lambda *c: calls.append(c))
    assert calls == [(0, 3), (1, 3), (2, 3), (3, 3)]
    assert at_stack == [[(0, 3), (1, 3)]]  # the long log counted, the two short ones not


@pytest.mark.parametrize(
    ("confidence", "alpha", "track_points"), [(1.0, 0.05, 9), (0.0, 0.05, 9), (0.95, 1.5, 9),
                                              (0.95, 0.05, 0)]
)  # fmt: skip
def test_bad_settings_are_refused_before_any_work(
    logs: list[Path], confidence: float, alpha: float, track_points: int
) -> None:
    calls: list[tuple[int, int]] = []
    with pytest.raises(ValueError):
        verify_paths(
            logs, PARAMS, confidence=confidence, alpha=alpha, track_points=track_points,
            on_progress=lambda *c: calls.append(c),
        )  # fmt: skip
    assert calls == []


# --- a worker that dies, batches, no process left behind ------------------------------------


def double_or_die(item: int) -> int:
    """Twice the item; the worker process kills itself on 3 (as the OOM killer would)."""
    if item == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    return 2 * item


def raise_on_two(item: int) -> int:
    if item == 2:
        raise FileNotFoundError(f"item {item} is missing")
    return item


def unpicklable_on_four(item: int) -> Any:
    """The item, or on 4 a result that cannot cross back to the parent (a lambda)."""
    return (lambda: item) if item == 4 else item


def die_on_thirteen(item: int) -> int:
    if item == 13:
        os.kill(os.getpid(), signal.SIGKILL)
    return item + 100


def children() -> set[int]:
    """The pids of this process's living children (from /proc)."""
    me = os.getpid()
    found = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[1]) == me and fields[0] != "Z":
            found.add(int(entry))
    return found


@parallel
def test_a_worker_that_dies_costs_only_its_item() -> None:
    before = children()
    crashed: list[tuple[int, str]] = []

    def on_crash(item: int, why: str) -> int:
        crashed.append((item, why))
        return -1

    out = run_in_processes(double_or_die, list(range(9)), 2, on_crash=on_crash)
    assert out == [0, 2, 4, -1, 8, 10, 12, 14, 16]
    assert crashed == [(3, "the worker process was killed by SIGKILL (the out-of-memory killer?)")]
    with pytest.raises(WorkerDied, match=r"killed by SIGKILL .* while working on item 3"):
        run_in_processes(double_or_die, list(range(9)), 2)
    assert children() == before


@parallel
def test_an_error_in_the_work_is_raised_with_the_workers_traceback() -> None:
    before = children()
    with pytest.raises(FileNotFoundError, match="item 2 is missing") as info:
        run_in_processes(raise_on_two, list(range(40)), 2)
    assert isinstance(info.value.__cause__, Exception)
    assert "raise FileNotFoundError" in str(info.value.__cause__)  # the worker's traceback
    assert children() == before


@parallel
def test_a_worker_that_dies_inside_a_batch_costs_only_its_item() -> None:
    # 40 items on 2 workers go in batches of 5, 5, 4, 4, ...: the one that dies on 13 (the
    # last of 10-13) answered nothing for that batch nor for the one it held behind it,
    # whose items are done again one at a time; the parent may have sent it a batch after
    # it died.
    crashed: list[int] = []

    def on_crash(item: int, why: str) -> int:
        crashed.append(item)
        return -1

    out = run_in_processes(die_on_thirteen, list(range(40)), 2, on_crash=on_crash)
    assert out == [-1 if i == 13 else i + 100 for i in range(40)]
    assert crashed == [13]


def die_on_zero(item: int) -> int:
    if item == 0:
        os.kill(os.getpid(), signal.SIGKILL)
    return item


@parallel
def test_an_item_put_back_after_a_death_is_worked_alone() -> None:
    """The worker that dies on 0 held its first batch and the next one; their items go
    back one by one, and the worker that takes 0 again holds nothing beside it, so that
    its death names 0 (with a second batch beside it, the death would put both back,
    again and again)."""

    def too_long(*_: object) -> None:
        raise TimeoutError("the pool went round in circles")

    previous = signal.signal(signal.SIGALRM, too_long)
    signal.alarm(60)
    try:
        out = run_in_processes(die_on_zero, list(range(9)), 2, on_crash=lambda i, why: -1)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert out == [-1, *range(1, 9)]


@parallel
def test_a_batch_given_to_a_dead_worker_waits_for_the_death_to_be_seen() -> None:
    """Giving a batch to a worker that has just died does not raise: its items stay owed,
    for the pool to put back when it sees the death."""
    worker = runner._Worker(runner._context(), die_on_thirteen, None, list(range(20)))
    try:
        worker.give(range(13, 14))
        worker.process.join(10)
        assert worker.process.exitcode == -signal.SIGKILL
        worker.give(range(0, 2))
        assert list(worker.owed) == [13, 0, 1] and worker.batches == 2
    finally:
        worker.stop()


@parallel
def test_a_result_that_cannot_be_pickled_is_an_error() -> None:
    before = children()
    with pytest.raises(RuntimeError, match="pickle"):
        run_in_processes(unpicklable_on_four, list(range(10)), 2)
    assert children() == before


def test_batches_cover_the_items_once_in_order() -> None:
    for count, workers in [(1000, 2), (10, 2), (7, 3), (3, 8), (100_000, 4)]:
        batches = runner._batches(count, workers)
        assert [i for b in batches for i in b] == list(range(count))
        for batch in batches:  # a quarter of a share of what is left, 1..MAX_BATCH
            left = count - batch.start
            assert len(batch) == max(1, min(runner.MAX_BATCH, math.ceil(left / (4 * workers))))
        sizes = [len(b) for b in batches]
        assert sizes == sorted(sizes, reverse=True)
    assert [len(b) for b in runner._batches(1000, 2)[:2]] == [32, 32]
    assert [len(b) for b in runner._batches(1000, 2)[-7:]] == [1] * 7


@parallel
def test_each_worker_holds_the_next_batch(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two batches in each worker's pipe from the start, topped up as answers come; a
    worker of a pool of two gets one even when there are only two batches."""
    given: list[tuple[int, range]] = []
    original = runner._Worker.give

    def give(self: runner._Worker[int], indices: range) -> None:
        given.append((self.process.pid or 0, indices))
        original(self, indices)

    monkeypatch.setattr(runner._Worker, "give", give)
    items = list(range(40))
    assert run_in_processes(math.factorial, items, 2) == [math.factorial(i) for i in items]
    first = [pid for pid, _ in given[:4]]
    assert len(set(first[:2])) == 2 and first[2:] == first[:2]  # one each, then the next
    assert sorted(i for _, b in given for i in b) == list(range(40))
    given.clear()
    assert run_in_processes(math.factorial, [3, 4], 2) == [6, 24]
    assert len({pid for pid, _ in given}) == 2


@parallel
def test_a_worker_that_dies_on_a_log_costs_only_that_log(
    logs: list[Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    def begin_dying_on_the_second(*args: Any, **kwargs: Any) -> PendingCheck:
        if kwargs["index"] == 1:
            os.kill(os.getpid(), signal.SIGKILL)
        return begin_check(*args, **kwargs)

    monkeypatch.setattr(runner, "begin_check", begin_dying_on_the_second)  # inherited by fork
    result = verify_paths(logs, PARAMS, jobs=2)
    assert [r.index for r in result.runs] == [0, 2, 3, 4, 5]
    (failure,) = result.failures
    assert failure.message == (
        f"{logs[1]}: the worker process was killed by SIGKILL (the out-of-memory killer?) while"
        " reading or checking this log"
    )


# --- numbers that are not finite cost only their log ----------------------------------------


@pytest.fixture
def nonfinite(logs: list[Path], tmp_path: Path) -> dict[str, Path]:
    """An MCAP whose last fix has x = NaN, and a CSV log with an encoder cell of 1e100."""
    log = read_log(logs[1])
    pose = np.array(log.fixes.pose)
    pose[-1, 0] = math.nan  # what a motion-capture system sends when it loses tracking
    fixes = dataclasses.replace(log.fixes, pose=pose)
    nan_fix = tmp_path / "nan_fix.mcap"
    write_bag(
        dataclasses.replace(log, fixes=fixes),
        nan_fix,
        "mcap",
        counts_per_revolution=PARAMS.counts_per_revolution,
    )
    huge = tmp_path / "huge"
    huge.mkdir()
    lines = (logs[2] / "encoders.csv").read_text(encoding="utf-8").splitlines()
    t, _, right = lines[5].split(",")
    lines[5] = f"{t},1e100,{right}"
    (huge / "encoders.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (huge / "fixes.csv").write_bytes((logs[2] / "fixes.csv").read_bytes())
    return {"nan_fix": nan_fix, "huge": huge}


@parallel
@pytest.mark.parametrize("jobs", [1, 2])
def test_numbers_that_are_not_finite_cost_only_their_log(
    logs: list[Path], nonfinite: dict[str, Path], jobs: int
) -> None:
    paths = [logs[0], nonfinite["nan_fix"], logs[3], nonfinite["huge"]]
    result = verify_paths(paths, PARAMS, jobs=jobs)
    assert [r.index for r in result.runs] == [0, 2]
    nan_fix, huge = result.failures
    last_fix = read_log(logs[1]).fixes
    assert nan_fix.message == (
        f"{nonfinite['nan_fix']}: reference fix {len(last_fix)} of {len(last_fix)}"
        f" (t = {last_fix.t_s[-1]:.3f} s): x is nan (a reference system sends NaN when it"
        " loses track)"
    )
    assert huge.message.startswith(
        f"{nonfinite['huge']}/encoders.csv: line 6, column 'left': '1e100' is not exact"
    )
    alone = verify_paths([logs[0], logs[3]], PARAMS, jobs=1)
    assert [r.source for r in result.runs] == [r.source for r in alone.runs]
    np.testing.assert_array_equal(result.d2, alone.d2)
    assert result.statistics == alone.statistics


def test_warnings_while_reading_become_notes_of_the_run(
    logs: list[Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    def read_log_warning(*args: Any, **kwargs: Any) -> Any:
        warnings.warn("clock jumped\nby 3 s", UserWarning, stacklevel=1)
        return read_log(*args, **kwargs)

    monkeypatch.setattr(runner, "read_log", read_log_warning)
    result = verify_paths(logs[:2], PARAMS, jobs=1)
    assert [r.notes for r in result.runs] == [("warning: clock jumped by 3 s",)] * 2


def test_without_jobs_a_small_set_stays_in_this_process(
    logs: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(os, "getloadavg", lambda: (0.2, 0.2, 0.2))  # an idle machine
    assert runner.jobs_for(logs) == 1
    assert runner.jobs_for(logs * 6) == runner.default_jobs()  # 36 logs
    big = tmp_path / "big.mcap"
    with big.open("wb") as stream:  # a sparse file: the size counts, not the blocks
        stream.truncate(runner.PARALLEL_FROM_BYTES)
    assert runner.jobs_for([logs[0], big]) == runner.default_jobs()
    assert runner.jobs_for([tmp_path / "missing"]) == 1


def test_without_jobs_a_busy_machine_gets_one_process(
    logs: list[Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    cores = runner.default_jobs()
    monkeypatch.setattr(os, "getloadavg", lambda: (cores - 0.5, 0.0, 0.0))
    assert runner.parallel_jobs() == cores
    assert runner.jobs_for(logs * 6) == cores
    monkeypatch.setattr(os, "getloadavg", lambda: (float(cores), 0.0, 0.0))
    assert runner.parallel_jobs() == 1
    assert runner.jobs_for(logs * 6) == 1

    def no_load() -> tuple[float, float, float]:
        raise OSError("no load average")

    monkeypatch.setattr(os, "getloadavg", no_load)
    assert runner.parallel_jobs() == cores
