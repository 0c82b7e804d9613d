"""How many processors this process may use (for workers and threads)."""

from __future__ import annotations

import os

__all__ = ["one_core_each", "spare_cores", "usable_cpus"]

#: Set in the worker processes of a pool, which share the processors among themselves.
_IN_A_POOL = False


def usable_cpus() -> int:
    """The CPU cores this process may run on (its affinity on Linux), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def spare_cores() -> int:
    """The cores this process may give threads of its own (a long log's parsing and
    sigma points): all it may use, or 1 in a worker of a pool (its siblings have the
    others)."""
    return 1 if _IN_A_POOL else usable_cpus()


def one_core_each() -> None:
    """Say that this process is one of a pool's workers (:func:`spare_cores` is 1)."""
    global _IN_A_POOL  # one flag for the process, set once at its start
    _IN_A_POOL = True
