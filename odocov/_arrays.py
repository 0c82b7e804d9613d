"""Arrays handed out by odocov are fresh and read-only (STYLE: numerics)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt


def readonly_copy(a: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """A float64 copy of ``a`` that cannot be written to."""
    arr: npt.NDArray[np.float64] = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def _distinct(values: npt.NDArray[Any]) -> npt.NDArray[Any]:
    """The values of a 1-D array, sorted, each once."""
    values = np.sort(values)
    if values.size:
        values = values[np.concatenate(([True], values[1:] != values[:-1]))]
    return values


def unique_indices(a: npt.ArrayLike) -> npt.NDArray[np.intp]:
    """The distinct values of integer indices, increasing: ``numpy.unique`` by sorting
    (numpy 2's hash-based ``unique`` of integers took 0.8 s for 10^6 indices, a sort
    0.01 s)."""
    return _distinct(np.asarray(a, dtype=np.intp).reshape(-1))


def distinct_sorted(a: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The distinct values of finite numbers, increasing: ``numpy.unique`` without its
    first call's import of ``numpy.ma`` (8-12 ms, for every process that verifies)."""
    return _distinct(np.asarray(a, dtype=np.float64).reshape(-1))


def step_indices(at: npt.ArrayLike | None, steps: int) -> npt.NDArray[np.intp]:
    """The step indices k wanted of a run of ``steps`` steps (any order, repeats allowed;
    None: the endpoint alone, ``[steps]``).

    Raises:
        ValueError: an index outside 0..steps.
    """
    index = np.array([steps] if at is None else at, dtype=np.intp).reshape(-1)
    if index.size and (index.min() < 0 or index.max() > steps):
        raise ValueError(f"step indices must lie in 0..{steps}")
    return index
