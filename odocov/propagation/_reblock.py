"""Steps that arrive in blocks of any size, handed on in blocks of one size from the start.

The batch propagations work on blocks of steps and sum within a block in a way that
depends on where the block begins and ends (pairwise sums, and whether a pose is kept
in it). :class:`Reblocker` cuts the steps of a run into the same blocks however they
arrive -- all at once from an array, or block by block from a log read in pieces -- so
the numbers do not depend on how the log was read.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

#: ``process(start, n_right, n_left, keep)``: steps start+1 .. start+n of the run, and
#: the poses k (start <= k <= start + n, increasing) to keep among them.
Process = Callable[[int, FloatArray, FloatArray, IndexArray], None]


class Reblocker:
    """Hand the steps of a run on in blocks of ``size`` steps, counted from its start.

    A block is handed on once a later step has arrived, so that the last block (which
    holds the run's last step, or all of it when the steps end on a block boundary) is
    handed on by :meth:`finish`, when the end of the run is known.

    Args:
        size: steps per block.
        process: called with each block (see :data:`Process`).
    """

    def __init__(self, size: int, process: Process) -> None:
        if size < 1:
            raise ValueError("block_steps must be at least 1")
        self.size = size
        self.process = process
        self.done = 0  # steps handed on
        self._parts: deque[tuple[FloatArray, FloatArray]] = deque()
        self._pending = 0  # steps received and not handed on
        self._keep: list[IndexArray] = []

    @property
    def steps(self) -> int:
        """Steps received so far."""
        return self.done + self._pending

    def add(self, n_right: FloatArray, n_left: FloatArray, keep: npt.ArrayLike = ()) -> None:
        """Take the next steps, and the poses among them to keep (indices k of the run,
        increasing, k <= the steps received so far)."""
        if n_right.shape[0]:
            self._parts.append((n_right, n_left))
            self._pending += int(n_right.shape[0])
        self._keep.append(np.asarray(keep, dtype=np.intp).reshape(-1))
        while self._pending > self.size:
            self._hand_on(self.size)

    def finish(self, keep: npt.ArrayLike = ()) -> IndexArray:
        """Hand on the rest (``keep``: more poses to keep, e.g. the last).

        Returns:
            The poses to keep that no block held: X_0 of a run without steps.
        """
        self._keep.append(np.asarray(keep, dtype=np.intp).reshape(-1))
        while self._pending:
            self._hand_on(min(self.size, self._pending))
        left = np.concatenate(self._keep)
        self._keep = []
        return left

    def _hand_on(self, count: int) -> None:
        rights, lefts = [], []
        need = count
        while need:
            right, left = self._parts[0]
            if right.shape[0] <= need:
                self._parts.popleft()
            else:
                self._parts[0] = (right[need:], left[need:])
                right, left = right[:need], left[:need]
            rights.append(right)
            lefts.append(left)
            need -= int(right.shape[0])
        keep = np.concatenate(self._keep) if self._keep else np.zeros(0, dtype=np.intp)
        start, stop = self.done, self.done + count
        here = keep <= stop
        self._keep = [keep[~here]]
        n_right = rights[0] if len(rights) == 1 else np.concatenate(rights)
        n_left = lefts[0] if len(lefts) == 1 else np.concatenate(lefts)
        self.process(start, n_right, n_left, keep[here])
        self.done = stop
        self._pending -= count
