"""How many processors this process may use (for workers and threads).

Two things limit it: the processors it may run on (its affinity) and, in a container or
a CI job, the CPU time its control group may take (a quota of 1.5 processors lets two
workers run, and each at three quarters of the speed). odocov counts the smaller.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["cpu_quota", "one_core_each", "spare_cores", "usable_cpus"]

#: Set in the worker processes of a pool, which share the processors among themselves.
_IN_A_POOL = False
#: Where the control groups are mounted, and where a process finds its own.
CGROUP_ROOT = Path("/sys/fs/cgroup")
SELF_CGROUP = Path("/proc/self/cgroup")


def usable_cpus() -> int:
    """The CPU cores this process may use: its affinity (on Linux), no more than its
    control group's CPU quota rounded up, at least 1."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    quota = cpu_quota()
    if quota is not None:
        cores = min(cores, math.ceil(quota))
    return max(1, cores)


def spare_cores() -> int:
    """The cores this process may give threads of its own (a long log's parsing and
    sigma points): all it may use, or 1 in a worker of a pool (its siblings have the
    others)."""
    return 1 if _IN_A_POOL else usable_cpus()


def one_core_each() -> None:
    """Say that this process is one of a pool's workers (:func:`spare_cores` is 1)."""
    global _IN_A_POOL  # one flag for the process, set once at its start
    _IN_A_POOL = True


def cpu_quota(root: Path = CGROUP_ROOT, own: Path = SELF_CGROUP) -> float | None:
    """The CPU time this process's control group and those above it may take, in
    processors (the smallest quota on the way up), or None: no quota, or none found.

    cgroup v2: ``cpu.max`` holds "QUOTA PERIOD" or "max PERIOD"; v1: ``cpu.cfs_quota_us``
    (-1 for none) over ``cpu.cfs_period_us`` in the ``cpu`` hierarchy.
    """
    try:
        lines = own.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    quotas: list[float] = []
    for line in lines:
        _, controllers, path = (line.split(":", 2) + ["", ""])[:3]
        if controllers == "":  # v2, the unified hierarchy
            quotas += _on_the_way_up(root, path, _v2_quota)
        elif "cpu" in controllers.split(","):
            for name in (controllers, "cpu", "cpu,cpuacct"):
                if (root / name).is_dir():
                    quotas += _on_the_way_up(root / name, path, _v1_quota)
                    break
    return min(quotas) if quotas else None


def _on_the_way_up(base: Path, path: str, quota_of: Callable[[Path], float | None]) -> list[float]:
    """The quotas found from ``base/path`` up to ``base`` (a container sees "/" only)."""
    here = base / path.strip("/")
    levels = [here, *here.parents]
    if base not in levels:
        return []
    found = (quota_of(d) for d in levels[: levels.index(base) + 1])
    return [q for q in found if q is not None]


def _v2_quota(directory: Path) -> float | None:
    try:
        quota, period = (directory / "cpu.max").read_text(encoding="utf-8").split()[:2]
        return None if quota == "max" else _ratio(quota, period)
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _v1_quota(directory: Path) -> float | None:
    try:
        quota = (directory / "cpu.cfs_quota_us").read_text(encoding="utf-8").strip()
        period = (directory / "cpu.cfs_period_us").read_text(encoding="utf-8").strip()
        return _ratio(quota, period)
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _ratio(quota: str, period: str) -> float | None:
    q, p = int(quota), int(period)
    return q / p if q > 0 and p > 0 else None
