"""The processors odocov counts: affinity, and a control group's CPU quota (v1 and v2)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from odocov import _cpus
from odocov._cpus import cpu_quota, usable_cpus


def _tree(tmp_path: Path, files: dict[str, str], own: str) -> tuple[Path, Path]:
    root = tmp_path / "cgroup"
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    root.mkdir(exist_ok=True)
    (tmp_path / "self").write_text(own)
    return root, tmp_path / "self"


@pytest.mark.parametrize(
    ("files", "own", "expected"),
    [
        ({"cpu.max": "max 100000\n"}, "0::/\n", None),
        ({"cpu.max": "150000 100000\n"}, "0::/\n", 1.5),
        ({"cpu.max": "50000 100000\n"}, "0::/\n", 0.5),
        # a job's group below a tighter parent, and one with no quota of its own
        (
            {"ci/cpu.max": "400000 100000\n", "ci/job/cpu.max": "max 100000\n"},
            "0::/ci/job\n",
            4.0,
        ),
        ({"cpu.max": "200000 100000", "ci/cpu.max": "300000 100000"}, "0::/ci\n", 2.0),
        ({"cpu/cpu.cfs_quota_us": "-1\n", "cpu/cpu.cfs_period_us": "100000\n"}, "2:cpu:/\n", None),
        (
            {
                "cpu,cpuacct/docker/x/cpu.cfs_quota_us": "200000\n",
                "cpu,cpuacct/docker/x/cpu.cfs_period_us": "100000\n",
            },
            "4:cpu,cpuacct:/docker/x\n1:name=systemd:/docker/x\n",
            2.0,
        ),
        ({"cpu.max": "garbage"}, "0::/\n", None),  # unreadable: no quota
        ({}, "0::/../../etc\n", None),  # a path out of the tree is not followed
    ],
    ids=["v2-none", "v2-1.5", "v2-half", "v2-parent", "v2-tighter-root", "v1-none",
         "v1-docker", "bad-file", "escape"],
)  # fmt: skip
def test_quotas_are_read_as_the_kernel_writes_them(
    tmp_path: Path, files: dict[str, str], own: str, expected: float | None
) -> None:
    root, self_file = _tree(tmp_path, files, own)
    assert cpu_quota(root, self_file) == expected


def test_no_cgroup_file_means_no_quota(tmp_path: Path) -> None:
    assert cpu_quota(tmp_path, tmp_path / "missing") is None


@pytest.mark.parametrize(("quota", "expected"), [(None, 2), (0.5, 1), (1.5, 2), (1.0, 1), (8.0, 2)])
def test_usable_cpus_is_the_smaller_of_affinity_and_quota(
    monkeypatch: pytest.MonkeyPatch, quota: float | None, expected: int
) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda _: {0, 1}, raising=False)
    monkeypatch.setattr(_cpus, "cpu_quota", lambda: quota)
    assert usable_cpus() == expected
