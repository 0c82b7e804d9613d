"""The exact median of values read block by block, in bounded memory.

A log read block by block (:class:`odocov.log.WheelStream`) cannot be sorted whole.
The median is found by radix selection instead: each float is mapped to an unsigned
64-bit key in the same order (:func:`_keys`), and each pass over the blocks fixes the
next 16 bits of the keys of the wanted order statistics from a histogram of the
candidates (at most four passes), or, once few candidates are left, collects them and
picks the answer with ``numpy.partition``. The result is bit for bit that of
``numpy.partition`` on all values (NaN sorts last, as there).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
KeyArray = npt.NDArray[np.uint64]

#: Key bits fixed per pass.
_DIGIT_BITS = 16
#: Candidates collected and partitioned at most, instead of another histogram pass.
_COLLECT = 1 << 16
_SIGN = np.uint64(1 << 63)


def _keys(values: FloatArray) -> KeyArray:
    """Unsigned keys in the order of the floats: the sign bit flipped for positives,
    every bit for negatives (so that -inf < ... < -0 < +0 < ... < +inf < NaN)."""
    floats = np.ascontiguousarray(values, dtype=np.float64)
    bits = floats.view(np.int64)
    flip = (bits >> np.int64(63)).view(np.uint64) | _SIGN
    keys: KeyArray = bits.view(np.uint64) ^ flip
    nan = np.isnan(floats)
    if nan.any():  # every NaN last, whatever its sign bit
        keys[nan] = np.iinfo(np.uint64).max
    return keys


def _value(key: int) -> float:
    """The float of a key (:func:`_keys` undone)."""
    k = np.array([key], dtype=np.uint64)
    bits = k ^ _SIGN if key >> 63 else ~k
    return float(bits.view(np.float64)[0])


class _Search:
    """One order statistic being found: the key bits fixed so far and its rank among
    the keys that share them."""

    def __init__(self, rank: int) -> None:
        self.rank = rank
        self.prefix = 0  # the fixed high bits of the key
        self.fixed = 0  # how many
        self.count = -1  # keys sharing the prefix (-1: unknown)
        self.value: float | None = None

    def matches(self, keys: KeyArray) -> npt.NDArray[np.bool_]:
        if self.fixed == 0:
            return np.ones(keys.shape[0], dtype=bool)
        return np.asarray((keys >> np.uint64(64 - self.fixed)) == np.uint64(self.prefix))

    @property
    def collecting(self) -> bool:
        return 0 <= self.count <= _COLLECT


def order_statistics(
    passes: Callable[[], Iterable[FloatArray]], ranks: Iterable[int], count: int | None = None
) -> list[float]:
    """The values of the given ranks (0 = smallest) among all values of the blocks.

    Args:
        passes: called once per pass; returns the same blocks of values each time.
        ranks: ranks in 0..n-1, n the number of values.
        count: n, when known: few values are collected in one pass.

    Returns:
        The value of each rank, as ``numpy.partition`` of all values would place it.
    """
    searches = [_Search(r) for r in ranks]
    for s in searches:
        s.count = -1 if count is None else count
    while any(s.value is None for s in searches):
        open_ = [s for s in searches if s.value is None]
        histograms = [np.zeros(1 << _DIGIT_BITS, dtype=np.int64) for _ in open_]
        collected: list[list[KeyArray]] = [[] for _ in open_]
        for block in passes():
            keys = _keys(block)
            for s, hist, kept in zip(open_, histograms, collected, strict=True):
                mine = keys[s.matches(keys)]
                if s.collecting:
                    kept.append(mine)
                else:
                    shift = np.uint64(64 - s.fixed - _DIGIT_BITS)
                    digits = ((mine >> shift) & np.uint64((1 << _DIGIT_BITS) - 1)).astype(np.intp)
                    hist += np.bincount(digits, minlength=1 << _DIGIT_BITS)
        for s, hist, kept in zip(open_, histograms, collected, strict=True):
            if s.collecting:
                keys = np.concatenate(kept) if kept else np.zeros(0, dtype=np.uint64)
                s.value = _value(int(np.partition(keys, s.rank)[s.rank]))
                continue
            below = np.cumsum(hist)
            digit = int(np.searchsorted(below, s.rank, side="right"))
            s.rank -= int(below[digit - 1]) if digit else 0
            s.count = int(hist[digit])
            s.prefix = (s.prefix << _DIGIT_BITS) | digit
            s.fixed += _DIGIT_BITS
            if s.fixed == 64:  # every bit fixed: all candidates are this value
                s.value = _value(s.prefix)
    return [float(s.value) for s in searches if s.value is not None]


def median(passes: Callable[[], Iterable[FloatArray]], count: int) -> float:
    """The median of ``count`` values read in blocks: the mean of the two middle values
    for an even count, as ``0.5 * (a + b)``.

    Raises:
        ValueError: no values.
    """
    if count < 1:
        raise ValueError("the median of no values")
    low, high = order_statistics(passes, [(count - 1) // 2, count // 2], count)
    return 0.5 * (low + high)
