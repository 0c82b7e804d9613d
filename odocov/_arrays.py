"""Arrays handed out by odocov are fresh and read-only (STYLE: numerics)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def readonly_copy(a: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """A float64 copy of ``a`` that cannot be written to."""
    arr: npt.NDArray[np.float64] = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr
