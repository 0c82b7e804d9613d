"""A long run's sigma-point reckonings on worker threads: the same numbers, and no thread left.

The threshold is lowered so that short runs take the threaded path; the reference is
the same run with the threads off (the threshold out of reach), compared bit for bit.
"""

from __future__ import annotations

import itertools
import platform
import random
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from odocov import _heap
from odocov.errors import LogFormatError
from odocov.io import read_log
from odocov.params import ModelUncertainty
from odocov.propagation import BlockPropagation, Integration, Method, kinematics, propagate
from odocov.propagation import _background as bg
from odocov.propagation.sigma import SigmaReckoning
from odocov.replay import replay
from tests.vehicles import SEED_VEHICLE

FloatArray = npt.NDArray[np.float64]

PARAMS = SEED_VEHICLE.with_uncertainty(model=ModelUncertainty(xy=1e-6, heading=1e-6))
#: Steps of the runs: several blocks of the sigma points' reckoning (6553 steps each).
STEPS = 40_000


def _counts(seed: int = 7, steps: int = STEPS) -> tuple[FloatArray, FloatArray]:
    """Integer counts of a wandering path (turns both ways, some spins)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 60, steps).astype(np.float64)
    turn = np.round(20.0 * np.sin(np.arange(steps) / 900.0) + rng.normal(0.0, 3.0, steps))
    return base + turn, base - turn


def _workers() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("odocov-reckoning")]


@pytest.fixture
def threaded(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Worker threads from the 1000th step on, as on a machine with two processors."""
    monkeypatch.setattr(bg, "THREAD_AFTER_STEPS", 1000)
    monkeypatch.setattr(bg, "second_core", lambda: True)
    yield
    assert not _workers(), "a worker thread outlived its run"


def _inline(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bg, "THREAD_AFTER_STEPS", 1 << 62)


def _count_starts(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A list that gains an item each time worker threads are started (InOrder made)."""
    started: list[int] = []
    real = bg.InOrder.__init__

    def spy(self: bg.InOrder, *args: object, **kwargs: object) -> None:
        started.append(1)
        real(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(bg.InOrder, "__init__", spy)
    return started


def _fields(p: object) -> list[FloatArray]:
    names = ("index", "pose", "cov", "mean_shift", "first_order_cov", "random_cov")
    return [np.asarray(getattr(p, n)) for n in names]


@pytest.mark.usefixtures("threaded")
@pytest.mark.parametrize("scheme", list(Integration))
def test_threaded_sigma_points_are_the_same_numbers(
    monkeypatch: pytest.MonkeyPatch, scheme: Integration
) -> None:
    """propagate() with poses kept in many blocks: bit for bit the numbers of one thread."""
    nr, nl = _counts()
    at = np.array([0, 1, 999, 1000, 1001, 6553, 6554, 13107, 20000, 33333, STEPS])
    started = _count_starts(monkeypatch)
    threaded = propagate(
        nr, nl, PARAMS, method=Method.SIGMA, integration=scheme, at=at, threads=True
    )
    assert started, "the threaded path was not taken"
    _inline(monkeypatch)
    inline = propagate(nr, nl, PARAMS, method=Method.SIGMA, integration=scheme, at=at, threads=True)
    for a, b in zip(_fields(threaded), _fields(inline), strict=True):
        assert np.array_equal(a, b)


@pytest.mark.usefixtures("threaded")
def test_threaded_blocks_fed_in_pieces_are_the_same_numbers(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A run fed in uneven pieces (a log read block by block), threads starting mid-run."""
    nr, nl = _counts(seed=11)
    cuts = [0, 7, 900, 1500, 9000, 9001, 25000, STEPS]
    keeps = [[0], [], [950, 1000], [1499, 1500, 6000], [], [9001], [STEPS]]

    def run() -> list[FloatArray]:
        prop = BlockPropagation(PARAMS, method=Method.SIGMA)
        for (lo, hi), keep in zip(itertools.pairwise(cuts), keeps, strict=True):
            prop.add(nr[lo:hi], nl[lo:hi], keep)
        return _fields(prop.finish())

    threaded = run()
    _inline(monkeypatch)
    for a, b in zip(threaded, run(), strict=True):
        assert np.array_equal(a, b)


def test_in_order_hands_results_on_in_order_and_bounds_the_work_in_flight() -> None:
    """Work that ends in a random order is handed on in the order given; at most DEPTH
    pieces wait."""
    rng = random.Random(3)
    pauses = [rng.uniform(0.0, 0.002) for _ in range(200)]
    seen: list[int] = []
    in_flight: list[int] = []
    pool = bg.InOrder(2, "odocov-test")

    def work(i: int) -> int:
        time.sleep(pauses[i])
        return i

    for i in range(len(pauses)):
        pool.put(work, (i,), seen.append)
        in_flight.append(i + 1 - len(seen))
    pool.drain()
    assert seen == list(range(len(pauses)))
    assert max(in_flight) <= bg.DEPTH


def test_in_order_raises_the_work_s_error_where_its_result_is_taken() -> None:
    pool = bg.InOrder(2, "odocov-test")
    seen: list[int] = []

    def work(i: int) -> int:
        if i == 5:
            raise ZeroDivisionError("block 5")
        return i

    with pytest.raises(ZeroDivisionError, match="block 5"):
        for i in range(10):
            pool.put(work, (i,), seen.append)
        pool.drain()
    pool.close()
    assert seen == [0, 1, 2, 3, 4]
    assert not [t for t in threading.enumerate() if t.name.startswith("odocov-test")]


@pytest.mark.usefixtures("threaded")
def test_an_error_on_a_worker_reaches_the_caller(monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure in a block worked on a thread is raised by propagate, threads stopped."""
    real = kinematics.BlockReckoning._moves
    calls: list[int] = []

    def failing(self: kinematics.BlockReckoning, *args: object) -> object:
        calls.append(1)
        if len(calls) == 3:
            raise MemoryError("no room for block 3")
        return real(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(kinematics.BlockReckoning, "_moves", failing)
    nr, nl = _counts()
    with pytest.raises(MemoryError, match="block 3"):
        propagate(nr, nl, PARAMS, method=Method.SIGMA, threads=True)


@pytest.mark.usefixtures("threaded")
def test_the_caller_s_numpy_error_state_goes_to_the_workers() -> None:
    """errstate(all='raise') in the caller makes an overflow on a worker raise (the
    context goes with the work); with 'ignore' the same run just overflows."""
    nr, nl = _counts()
    nr[30000] = np.inf  # the cosine of an infinite heading: only the workers take it
    with np.errstate(all="raise"), pytest.raises(FloatingPointError):
        reckoning = SigmaReckoning(PARAMS, Integration.ARC, (0.0, 0.0, 0.0))
        reckoning.add(nr, nl, [STEPS])
        reckoning.finish()
    with np.errstate(all="ignore"):
        reckoning = SigmaReckoning(PARAMS, Integration.ARC, (0.0, 0.0, 0.0))
        reckoning.add(nr, nl, [STEPS])
        assert not np.isfinite(reckoning.finish().cov).all()


@pytest.mark.usefixtures("threaded")
def test_a_log_given_up_midway_leaves_no_thread(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A step no wheel can make, found after the workers started: the replay's error,
    and the threads stopped (the fixture checks)."""
    monkeypatch.setattr("odocov.wheels.BLOCK_SAMPLES", 500)
    n = 20_000  # past the threshold and two blocks of the reckoning before the jump
    counts = np.cumsum(np.full(n, 40, dtype=np.int64))
    counts[15_000:] += 10**6  # a jump no wheel makes in 20 ms
    t = np.arange(n) * 0.02
    rows = "\n".join(f"{a:.2f},{b},{b}" for a, b in zip(t, counts, strict=True))
    (tmp_path / "encoders.csv").write_text("t,left,right\n" + rows + "\n")
    with pytest.raises(LogFormatError, match="line 15002"):
        replay(read_log(tmp_path), PARAMS)


@pytest.mark.parametrize(("spare", "threads"), [(2, 1), (3, 2), (4, 2), (64, 2)])
def test_worker_threads_leave_a_processor_to_the_caller(
    monkeypatch: pytest.MonkeyPatch, spare: int, threads: int
) -> None:
    monkeypatch.setattr(bg, "spare_cores", lambda: spare)
    assert bg.worker_threads() == threads


def test_one_processor_means_no_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bg, "THREAD_AFTER_STEPS", 1000)
    monkeypatch.setattr(bg, "second_core", lambda: False)
    started: list[int] = []
    monkeypatch.setattr(bg, "InOrder", lambda *a: started.append(1))
    nr, nl = _counts(steps=5000)
    propagate(nr, nl, PARAMS, method=Method.SIGMA, threads=True)
    assert not started


def test_propagate_on_arrays_starts_no_thread_unless_asked(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """propagate() keeps a long run on the caller's thread by default (threads cost more
    than they save where the caller has nothing else to do); threads=True starts them."""
    monkeypatch.setattr(bg, "THREAD_AFTER_STEPS", 1000)
    monkeypatch.setattr(bg, "second_core", lambda: True)
    started = _count_starts(monkeypatch)
    nr, nl = _counts(steps=5000)
    alone = propagate(nr, nl, PARAMS, method=Method.SIGMA)
    assert not started
    threaded = propagate(nr, nl, PARAMS, method=Method.SIGMA, threads=True)
    assert started == [1]
    assert np.array_equal(alone.cov, threaded.cov)
    assert not _workers()


def test_worker_threads_ask_glibc_for_heap_slack(monkeypatch: pytest.MonkeyPatch) -> None:
    """Starting the workers pads the heaps (their temporaries would page-fault block after
    block); glibc takes it, another C library is left alone."""
    asked: list[int] = []

    def pad() -> bool:
        asked.append(1)
        return True

    monkeypatch.setattr(bg, "pad_heaps", pad)
    bg.InOrder(2, "odocov-test").drain()
    assert asked == [1]
    assert _heap.pad_heaps() is (platform.libc_ver()[0] == "glibc")
