"""Heap slack for threads that allocate large numpy temporaries (glibc).

Each worker thread allocates from a heap of its own (a glibc arena), and a block of the
sigma points' reckonings makes temporaries of half a megabyte each. With glibc's
default slack at the top of a heap (128 kB), every such heap grows and is trimmed
again block after block, paying its page faults each time (and, it seems, holding the
other threads up meanwhile): on a 10 M-message bag the threads' replay took 4.24-4.98 s
so, 3.0 s with 64 MB of slack (``MALLOC_TOP_PAD_``; alternating runs), and its peak RSS did not
grow (122 MB against 129 MB). :func:`pad_heaps` sets the same for the process, once,
when a long run starts threads.
"""

from __future__ import annotations

import functools
import sys

__all__ = ["TOP_PAD_BYTES", "pad_heaps"]

#: Bytes glibc keeps at the top of a heap when it grows or trims one (M_TOP_PAD).
TOP_PAD_BYTES = 64 << 20
_M_TOP_PAD = -2  # mallopt's parameter number (malloc.h)


@functools.cache
def pad_heaps() -> bool:
    """Ask glibc to keep TOP_PAD_BYTES of slack at the top of every heap (once per
    process); whether it took it. Elsewhere (another C library, not Linux): nothing."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes  # (only for a long run)

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_TOP_PAD, TOP_PAD_BYTES))
