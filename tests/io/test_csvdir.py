"""The CSV log directory reader and writer: good logs, counters, and one-line errors."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odocov.errors import LogFormatError, OdocovError
from odocov.io import csvdir, read_log
from odocov.io.csvdir import read_csv_log, write_csv_log
from odocov.io.options import CountsMode, ReadOptions
from odocov.log import EncoderSamples, Fixes, Log, WheelStream, WheelUnit, steps_from
from odocov.wheels import encoder_counts
from tests.io.bags import samples, whole
from tests.io.csvlogs import ENCODERS, FIXES, FIXES_COV, make_log
from tests.vehicles import SEED_VEHICLE


def encoders_text(t: npt.ArrayLike, left: npt.ArrayLike, right: npt.ArrayLike) -> str:
    columns = (np.asarray(t).tolist(), np.asarray(left).tolist(), np.asarray(right).tolist())
    rows = [f"{float(ti)!r},{int(li)},{int(ri)}" for ti, li, ri in zip(*columns, strict=True)]
    return "t,left,right\n" + "\n".join(rows) + "\n"


def log_error(root: Path, options: ReadOptions | None = None) -> str:
    with pytest.raises(LogFormatError) as info:
        read_csv_log(root, options)
    message = str(info.value)
    assert "\n" not in message.strip(), "error messages are one line"
    return message


# --- reading good logs ------------------------------------------------------------------------


def test_read_good_log_without_covariance(tmp_path: Path) -> None:
    root = make_log(tmp_path, fixes=FIXES)
    log = read_csv_log(root)
    assert isinstance(log, Log)
    assert log.source == str(root)
    np.testing.assert_array_equal(samples(log).t_s, [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(samples(log).left, [0, 10, 21, 33])
    np.testing.assert_array_equal(samples(log).right, [0, 12, 25, 39])
    assert len(samples(log)) == 4
    assert samples(log).unit is WheelUnit.COUNTS
    assert len(log.fixes) == 2
    np.testing.assert_array_equal(log.fixes.t_s, [0.0, 0.3])
    np.testing.assert_array_equal(log.fixes.pose, [[1.0, 2.0, 0.5], [1.5, 2.25, 0.75]])
    np.testing.assert_array_equal(log.fixes.cov, np.zeros((2, 3, 3)))
    np.testing.assert_array_equal(log.fixes.has_cov, [False, False])


def test_read_good_log_with_covariance_and_empty_cells(tmp_path: Path) -> None:
    log = read_csv_log(make_log(tmp_path, fixes=FIXES_COV))
    np.testing.assert_array_equal(log.fixes.has_cov, [True, False, True])
    expected0 = [[4e-4, 1e-5, 2e-6], [1e-5, 9e-4, 3e-6], [2e-6, 3e-6, 1e-4]]
    np.testing.assert_array_equal(log.fixes.cov[0], expected0)
    np.testing.assert_array_equal(log.fixes.cov[1], np.zeros((3, 3)))
    np.testing.assert_array_equal(log.fixes.cov[2], np.diag([1e-4, 1e-4, 1e-5]))
    np.testing.assert_array_equal(log.fixes.pose[1], [1.1, 2.1, 0.55])


def test_all_zero_covariance_row_counts_as_none(tmp_path: Path) -> None:
    fixes = FIXES_COV.replace("0.1,1.1,2.1,0.55,,,,,,", "0.1,1.1,2.1,0.55,0,0,0,0,0,0")
    log = read_csv_log(make_log(tmp_path, fixes=fixes))
    np.testing.assert_array_equal(log.fixes.has_cov, [True, False, True])


def test_whitespace_and_column_order_are_tolerated(tmp_path: Path) -> None:
    encoders = "right, t , left\n0, 0.0, 5\n7, 0.5, 9\n"
    log = read_csv_log(make_log(tmp_path, encoders=encoders))
    np.testing.assert_array_equal(samples(log).t_s, [0.0, 0.5])
    np.testing.assert_array_equal(samples(log).left, [5, 9])
    np.testing.assert_array_equal(samples(log).right, [0, 7])


def test_arrays_are_read_only(tmp_path: Path) -> None:
    log = read_csv_log(make_log(tmp_path, fixes=FIXES_COV))
    for arr in (samples(log).t_s, samples(log).left, log.fixes.pose, log.fixes.cov):
        assert not arr.flags.writeable
    assert not log.fixes.has_cov.flags.writeable


def test_fixes_absent_means_no_fixes(tmp_path: Path) -> None:
    log = read_csv_log(make_log(tmp_path))
    assert len(log.fixes) == 0
    assert log.fixes.pose.shape == (0, 3)
    assert log.fixes.cov.shape == (0, 3, 3)


def test_counters_at_an_arbitrary_offset(tmp_path: Path) -> None:
    offset_left, offset_right = 123_456_789, -987_654
    t = np.arange(5) * 0.02
    steps = np.array([0, 3, 4, -2, 7])
    left = offset_left + np.cumsum(steps)
    right = offset_right + np.cumsum(2 * steps)
    log = read_csv_log(make_log(tmp_path, encoders=encoders_text(t, left, right)))
    np.testing.assert_array_equal(samples(log).left, left)
    np.testing.assert_array_equal(samples(log).right, right)
    series = steps_from(samples(log))
    np.testing.assert_array_equal(series.n_left, steps[1:])
    np.testing.assert_array_equal(series.n_right, 2 * steps[1:])


def wrapping_run() -> np.ndarray:
    """True cumulative counts that run forward past +2**15 and back below -2**15."""
    up = np.arange(30_000, 100_001, 3_001)
    down = np.arange(up[-1], -70_001, -2_999)
    return np.concatenate((up, down[1:]))


def test_signed_int16_counter_wraps_both_ways(tmp_path: Path) -> None:
    true = wrapping_run()
    register = ((true + 2**15) % 2**16) - 2**15  # what an int16 register reads
    assert register.min() >= -(2**15) and register.max() < 2**15
    assert np.any(np.diff(register) > 2**15) and np.any(np.diff(register) < -(2**15))
    t = np.arange(true.size) * 0.01
    root = make_log(tmp_path, encoders=encoders_text(t, register, -register))
    log = read_csv_log(root, ReadOptions(counter_bits=16))
    np.testing.assert_array_equal(samples(log).left, true)
    np.testing.assert_array_equal(samples(log).right, -true)


def test_unsigned_uint16_counter_wraps_both_ways(tmp_path: Path) -> None:
    true = wrapping_run()
    register = true % 2**16  # what a uint16 register reads
    assert register.min() >= 0 and register.max() < 2**16
    t = np.arange(true.size) * 0.01
    root = make_log(tmp_path, encoders=encoders_text(t, register, register))
    log = read_csv_log(root, ReadOptions(counter_bits=16))
    # counts start at the first reading; here that is the true count itself
    np.testing.assert_array_equal(samples(log).left, true)
    np.testing.assert_array_equal(samples(log).right, true)


def test_without_counter_bits_wraps_are_taken_literally(tmp_path: Path) -> None:
    register = np.array([65_530, 65_535, 3])
    root = make_log(tmp_path, encoders=encoders_text(np.arange(3.0), register, register))
    np.testing.assert_array_equal(samples(read_csv_log(root)).left, register)


def test_integral_floats_are_accepted_with_counter_bits(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders="t,left,right\n0,65535.0,1\n1,2.0,1e1\n")
    log = read_csv_log(root, ReadOptions(counter_bits=16))
    np.testing.assert_array_equal(samples(log).left, [65535, 65538])
    np.testing.assert_array_equal(samples(log).right, [1, 10])


def test_delta_mode_is_a_cumulative_sum(tmp_path: Path) -> None:
    encoders = "t,left,right\n0.0,5,1\n0.1,10,-2\n0.2,0,3\n0.3,7,7\n"
    log = read_csv_log(make_log(tmp_path, encoders=encoders), ReadOptions(counts=CountsMode.DELTA))
    np.testing.assert_array_equal(samples(log).left, [5, 15, 15, 22])
    np.testing.assert_array_equal(samples(log).right, [1, -1, 2, 9])
    series = steps_from(samples(log))
    np.testing.assert_array_equal(series.n_left, [10, 0, 7])
    np.testing.assert_array_equal(series.n_right, [-2, 3, 7])


def test_comment_lines_are_skipped(tmp_path: Path) -> None:
    encoders = "# recorded by a test\n" + ENCODERS
    log = read_csv_log(make_log(tmp_path, encoders=encoders))
    np.testing.assert_array_equal(samples(log).left, [0, 10, 21, 33])


# --- errors: file, line and column ---------------------------------------------------------


@pytest.mark.parametrize(
    ("cell", "column", "line"),
    [("abc", "left", 3), ("", "right", 4), ("0x10", "left", 5), ("1.2.3", "t", 3)],
)
def test_non_number_cell(tmp_path: Path, cell: str, column: str, line: int) -> None:
    lines = ENCODERS.splitlines()
    fields = lines[line - 1].split(",")
    fields[["t", "left", "right"].index(column)] = cell
    lines[line - 1] = ",".join(fields)
    root = make_log(tmp_path, encoders="\n".join(lines) + "\n")
    message = log_error(root)
    assert str(root / "encoders.csv") in message
    assert f"line {line}" in message
    assert repr(column) in message


@pytest.mark.parametrize("cell", ["inf", "-inf", "nan", "NaN", "Infinity"])
def test_non_finite_cell(tmp_path: Path, cell: str) -> None:
    encoders = ENCODERS.replace("0.2,21,25", f"0.2,21,{cell}")
    root = make_log(tmp_path, encoders=encoders)
    message = log_error(root)
    assert str(root / "encoders.csv") in message
    assert "line 4" in message
    assert "'right'" in message
    assert "finite" in message


def test_non_finite_time(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.3,33,39", "inf,33,39"))
    message = log_error(root)
    assert "line 5" in message
    assert "'t'" in message


@pytest.mark.parametrize("column", ["t", "left", "right"])
def test_missing_encoder_column(tmp_path: Path, column: str) -> None:
    header = ",".join(c for c in ("t", "left", "right") if c != column)
    root = make_log(tmp_path, encoders=f"{header}\n0,1\n1,2\n")
    message = log_error(root)
    assert str(root / "encoders.csv") in message
    assert "missing column" in message
    assert repr(column) in message


def test_misspelt_column(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders="time,left,right\n0,0,0\n")
    message = log_error(root)
    assert "missing column 't'" in message
    assert "time,left,right" in message  # shows what the header actually is


@pytest.mark.parametrize("t3", ["0.05", "-1"])
def test_time_going_back(tmp_path: Path, t3: str) -> None:
    encoders = ENCODERS.replace("0.2,21,25", f"{t3},21,25")
    root = make_log(tmp_path, encoders=encoders)
    message = log_error(root)
    assert message == (
        f"{root / 'encoders.csv'}: line 4, column 't': time {float(t3)!r} s does not increase"
        " (line 3 has 0.1 s)"
    )


def test_time_repeated_with_other_counts_names_both_lines(tmp_path: Path) -> None:
    """issue 10: the same time with different values cannot be resolved."""
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.2,21,25", "0.1,21,25"))
    assert log_error(root) == (
        f"{root / 'encoders.csv'}: line 3 and line 4 have the same time 0.1 s but different values"
    )


def test_fix_time_going_back_or_repeated(tmp_path: Path) -> None:
    back = make_log(tmp_path, fixes=FIXES.replace("0.3,1.5", "-0.5,1.5"), name="back")
    message = log_error(back)
    assert message.startswith(f"{back / 'fixes.csv'}: line 3, column 't': time -0.5 s")
    same = make_log(tmp_path, fixes=FIXES.replace("0.3,1.5", "0.0,1.5"), name="same")
    assert log_error(same) == (
        f"{same / 'fixes.csv'}: line 2 and line 3 have the same time 0.0 s but different values"
    )


@pytest.mark.parametrize("text", ["", "\n", "\n\n  \n"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    root = make_log(tmp_path, encoders=text)
    message = log_error(root)
    assert str(root / "encoders.csv") in message
    assert "empty" in message


def test_header_only(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders="t,left,right\n")
    message = log_error(root)
    assert str(root / "encoders.csv") in message
    assert "no data rows" in message


def test_fixes_header_only_is_an_error(tmp_path: Path) -> None:
    root = make_log(tmp_path, fixes="t,x,y,theta\n")
    message = log_error(root)
    assert str(root / "fixes.csv") in message


@pytest.mark.parametrize("column", ["x", "y", "t"])
def test_missing_fix_column(tmp_path: Path, column: str) -> None:
    header = [c for c in ("t", "x", "y", "theta") if c != column]
    fixes = ",".join(header) + "\n" + ",".join("0" for _ in header) + "\n"
    root = make_log(tmp_path, fixes=fixes)
    message = log_error(root)
    assert str(root / "fixes.csv") in message
    assert repr(column) in message


def test_bad_fix_cell(tmp_path: Path) -> None:
    root = make_log(tmp_path, fixes=FIXES.replace("2.25", "two"))
    message = log_error(root)
    assert str(root / "fixes.csv") in message
    assert "line 3" in message
    assert "'y'" in message


@pytest.mark.parametrize("cell", ["1.5", "-0.25", "1e-3"])
@pytest.mark.parametrize("bits", [None, 16])
def test_fractional_counts_are_refused(tmp_path: Path, cell: str, bits: int | None) -> None:
    """Counters count whole steps, with or without --counter-bits."""
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.2,21,25", f"0.2,{cell},25"))
    message = log_error(root, ReadOptions(counter_bits=bits))
    assert message == (
        f"{root / 'encoders.csv'}: line 4, column 'left': {cell!r} is not a whole count"
        " (counters count whole steps)"
    )


@pytest.mark.parametrize("keep", [1, 3, 5])
def test_partial_covariance_columns(tmp_path: Path, keep: int) -> None:
    cov_columns = ["cov_xx", "cov_xy", "cov_xtheta", "cov_yy", "cov_ytheta", "cov_thetatheta"]
    header = ",".join(["t", "x", "y", "theta", *cov_columns[:keep]])
    row = ",".join(["0", "0", "0", "0"] + ["1e-4"] * keep)
    root = make_log(tmp_path, fixes=f"{header}\n{row}\n")
    message = log_error(root)
    assert str(root / "fixes.csv") in message
    assert repr(cov_columns[keep]) in message
    assert "all six" in message


def test_non_psd_covariance_row(tmp_path: Path) -> None:
    # |cov_xy| > sqrt(cov_xx cov_yy): the x-y block has a negative eigenvalue
    fixes = FIXES_COV.replace("1e-4,0,0,1e-4,0,1e-5", "1e-4,2e-4,0,1e-4,0,1e-5")
    root = make_log(tmp_path, fixes=fixes)
    message = log_error(root)
    assert str(root / "fixes.csv") in message
    assert "line 4" in message
    assert "positive semi-definite" in message


def test_negative_variance_in_fix(tmp_path: Path) -> None:
    fixes = FIXES_COV.replace("4e-4,1e-5", "-4e-4,1e-5")
    root = make_log(tmp_path, fixes=fixes)
    assert "line 2" in log_error(root)


def test_nan_text_in_covariance_is_not_an_empty_cell(tmp_path: Path) -> None:
    fixes = FIXES_COV.replace("0.1,1.1,2.1,0.55,,,,,,", "0.1,1.1,2.1,0.55,nan,,,,,")
    root = make_log(tmp_path, fixes=fixes)
    message = log_error(root)
    assert "line 3" in message
    assert "'cov_xx'" in message


def test_missing_encoders_csv(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders=None, fixes=FIXES)
    message = log_error(root)
    assert str(root) in message
    assert "encoders.csv" in message


def test_too_many_fields_names_the_file(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.2,21,25", "0.2,21,25,9"))
    with pytest.raises(LogFormatError) as info:
        read_csv_log(root)
    assert str(root / "encoders.csv") in str(info.value)
    assert "line 4" in str(info.value)


def test_too_many_fields_message_is_one_line(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.2,21,25", "0.2,21,25,9"))
    log_error(root)


@pytest.mark.parametrize(
    "encoders",
    [
        "# a comment line\nt,left,right\n0,0,0\n1,x,1\n",
        "t,left,right\n0,0,0\n\n1,x,1\n",
        "t,left,right\n# paused here\n0,0,0\n1,x,1\n",
    ],
    ids=["comment-before-header", "blank-line", "comment-between-rows"],
)
def test_line_numbers_count_physical_lines(tmp_path: Path, encoders: str) -> None:
    message = log_error(make_log(tmp_path, encoders=encoders))
    assert "line 4," in message


def test_log_format_error_is_an_odocov_error() -> None:
    assert issubclass(LogFormatError, OdocovError)


# --- writing --------------------------------------------------------------------------------


def sample_fixes(with_cov: bool) -> Fixes:
    t = np.array([0.0, 0.5, 1.25])
    pose = np.array([[1.0, -2.0, 0.25], [1.5, -1.75, 0.3], [2.0, -1.5, -3.0]])
    cov = np.zeros((3, 3, 3))
    has_cov = np.array([with_cov, False, with_cov])
    if with_cov:
        cov[0] = [[4e-4, 1e-5, 2e-6], [1e-5, 9e-4, 3e-6], [2e-6, 3e-6, 1e-4]]
        cov[2] = np.diag([1e-6, 2e-6, 3e-7])
    return Fixes(t, pose, cov, has_cov)


@pytest.mark.parametrize("with_cov", [False, True])
def test_write_read_round_trip(tmp_path: Path, with_cov: bool) -> None:
    t = np.array([0.0, 0.01, 0.02, 0.5, 1.25, 2.0])
    left = np.array([0, 5, -7, 1000, 123_456_789, -(2**40)])
    right = np.array([3, 2, 1, 0, -1, 2**40])
    fixes = sample_fixes(with_cov)
    root = tmp_path / "new" / "log"  # parents are created
    write_csv_log(root, t, left, right, fixes)
    log = read_csv_log(root)
    np.testing.assert_allclose(samples(log).t_s, t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(samples(log).left, left)
    np.testing.assert_array_equal(samples(log).right, right)
    np.testing.assert_allclose(log.fixes.t_s, fixes.t_s, rtol=1e-12)
    np.testing.assert_allclose(log.fixes.pose, fixes.pose, rtol=1e-12)
    np.testing.assert_allclose(log.fixes.cov, fixes.cov, rtol=1e-11, atol=0)
    np.testing.assert_array_equal(log.fixes.has_cov, fixes.has_cov)
    header = (root / "fixes.csv").read_text().splitlines()[0]
    assert header.startswith("t,x,y,theta")
    assert ("cov_xx" in header) == with_cov


def test_write_without_fixes(tmp_path: Path) -> None:
    write_csv_log(tmp_path / "log", [0.0, 1.0], [0, 1], [0, 2])
    assert not (tmp_path / "log" / "fixes.csv").exists()
    log = read_csv_log(tmp_path / "log")
    assert len(log.fixes) == 0
    assert (tmp_path / "log" / "encoders.csv").read_text().splitlines()[0] == "t,left,right"


def test_write_read_round_trip_with_empty_fixes(tmp_path: Path) -> None:
    write_csv_log(tmp_path / "log", [0.0, 1.0], [0, 1], [0, 2], Fixes.empty())
    assert len(read_csv_log(tmp_path / "log").fixes) == 0


def test_write_refuses_to_overwrite(tmp_path: Path) -> None:
    root = tmp_path / "log"
    write_csv_log(root, [0.0, 1.0], [0, 1], [0, 2])
    before = (root / "encoders.csv").read_bytes()
    with pytest.raises(FileExistsError):
        write_csv_log(root, [0.0, 5.0], [9, 9], [9, 9])
    assert (root / "encoders.csv").read_bytes() == before


def test_write_refuses_to_overwrite_fixes(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders=None, fixes=FIXES)
    with pytest.raises(FileExistsError):
        write_csv_log(root, [0.0, 1.0], [0, 1], [0, 2], sample_fixes(False))
    assert (root / "fixes.csv").read_text() == FIXES


# --- counters are int64 ---------------------------------------------------------------------


def test_counters_beyond_2_53_are_exact(tmp_path: Path) -> None:
    """issue 8: counters above 2^53 lost counts as float64; int64 keeps every one."""
    left = 2**62 + np.array([1, 2, 5, 6, 9])
    right = -(2**53) - np.array([1, 4, 5, 10, 11])
    root = make_log(tmp_path, encoders=encoders_text(np.arange(5) * 0.1, left, right))
    counts = samples(read_csv_log(root))
    assert counts.left.dtype == np.int64
    np.testing.assert_array_equal(counts.left, left)
    np.testing.assert_array_equal(counts.right, right)
    series = steps_from(counts)
    np.testing.assert_array_equal(series.n_left, [1, 3, 1, 3])
    np.testing.assert_array_equal(series.n_right, [-3, -1, -5, -1])


def test_int64_extremes_are_read(tmp_path: Path) -> None:
    encoders = f"t,left,right\n0,{2**63 - 1},{-(2**63)}\n0.1,{2**63 - 1},{-(2**63)}\n"
    counts = samples(read_csv_log(make_log(tmp_path, encoders=encoders)))
    assert int(counts.left[0]) == 2**63 - 1
    assert int(counts.right[0]) == -(2**63)


@pytest.mark.parametrize("cell", [str(2**63), str(-(2**63) - 1), "1" * 30])
def test_counter_beyond_int64_is_refused(tmp_path: Path, cell: str) -> None:
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.2,21,25", f"0.2,21,{cell}"))
    assert log_error(root) == (
        f"{root / 'encoders.csv'}: line 4, column 'right': {cell!r} does not fit a 64-bit"
        " counter (beyond ±2^63)"
    )


@pytest.mark.parametrize("cell", ["21.0", "2.1e1", "+21.", "21e0", " 21.000 "])
def test_whole_counts_written_as_decimals_are_read(tmp_path: Path, cell: str) -> None:
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.2,21,25", f"0.2,{cell},25"))
    counts = samples(read_csv_log(root))
    assert counts.left.dtype == np.int64
    np.testing.assert_array_equal(counts.left, [0, 10, 21, 33])


@pytest.mark.parametrize("cell", ["1e18", "9007199254740993.0", "-1.5e300"])
def test_decimal_counters_beyond_2_53_are_refused(tmp_path: Path, cell: str) -> None:
    """issue 9: a cell of 1e18 is not a count that float64 can hold exactly."""
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.2,21,25", f"0.2,{cell},25"))
    message = log_error(root)
    assert message.startswith(f"{root / 'encoders.csv'}: line 4, column 'left': {cell!r}")
    assert "write counter values as whole numbers" in message


@pytest.mark.parametrize("value", [65_536, -32_769])
def test_reading_outside_the_register_is_refused(tmp_path: Path, value: int) -> None:
    root = make_log(tmp_path, encoders=ENCODERS.replace("0.2,21,25", f"0.2,21,{value}"))
    assert log_error(root, ReadOptions(counter_bits=16)) == (
        f"{root / 'encoders.csv'}: line 4, column 'right': {value} does not fit a 16-bit"
        " counter register (--counter-bits 16)"
    )


def test_ticks_that_sum_beyond_int64_are_refused(tmp_path: Path) -> None:
    big = 2**62
    encoders = f"t,left,right\n0,{big},0\n0.1,{big},0\n0.2,{big},0\n"
    root = make_log(tmp_path, encoders=encoders)
    assert log_error(root, ReadOptions(counts=CountsMode.DELTA)) == (
        f"{root / 'encoders.csv'}: line 3, column 'left': the ticks summed pass the 64-bit range"
    )


# --- layout of the tables --------------------------------------------------------------------


@pytest.mark.parametrize(
    "encoders",
    [
        "\ufefft,left,right\n0,0,0\n0.1,10,12\n",  # a byte-order mark
        "t,left,right\r\n0,0,0\r\n0.1,10,12\r\n",  # CR LF line ends
        '"t","left","right"\n0,0,0\n0.1,10,12\n',  # a quoted header
        " t ,\tleft , right\n 0 ,\t0, 0\n0.1 , 10 ,12 \n",  # spaces and tabs
        "t,left,right\n0,0,0\n0.1,10,12",  # no line end at the end
        "note,right,t,left,extra\nstart,0,0,0,1.5\nx y,12,0.1,10,\n",  # other columns
    ],
    ids=["bom", "crlf", "quoted-header", "spaces", "no-final-newline", "extra-columns"],
)
def test_table_variants(tmp_path: Path, encoders: str) -> None:
    counts = samples(read_csv_log(make_log(tmp_path, encoders=encoders)))
    np.testing.assert_array_equal(counts.t_s, [0.0, 0.1])
    np.testing.assert_array_equal(counts.left, [0, 10])
    np.testing.assert_array_equal(counts.right, [0, 12])


def test_rows_must_have_the_header_s_fields_even_in_other_columns(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders="t,left,right,note\n0,0,0,a\n0.1,10,12\n")
    assert log_error(root) == (
        f"{root / 'encoders.csv'}: line 3: 3 fields, but the header has 4 (t,left,right,note)"
    )


def test_a_column_named_twice_is_refused(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders="t,left,right,left\n0,0,0,0\n")
    assert "column 'left' appears twice" in log_error(root)


def test_lines_ending_in_cr_alone_are_refused(tmp_path: Path) -> None:
    root = make_log(tmp_path, encoders="t,left,right\r0,0,0\r0.1,1,1\r")
    assert "carriage return" in log_error(root)


def test_the_origin_says_where_rows_came_from_and_how_they_were_read(tmp_path: Path) -> None:
    encoders = "# made by hand\nt,left,right\n0,0,0\n\n0.1,10,12\n0.2,21,25\n"
    options = ReadOptions(counts=CountsMode.DELTA, counter_bits=32, max_wheel_speed_mps=3.0)
    origin = samples(read_csv_log(make_log(tmp_path, encoders=encoders), options)).origin
    assert origin is not None
    assert origin.source == "encoders.csv"
    assert [origin.positions.of(i) for i in range(3)] == [3, 5, 6]
    assert origin.deltas_summed and origin.counts_given
    assert origin.counter_bits == 32
    assert origin.max_wheel_speed_mps == 3.0
    default = samples(read_csv_log(make_log(tmp_path, name="plain"))).origin
    assert default is not None
    assert not default.counts_given and default.positions.numbers is None


# --- comments, blank lines and physical lines -----------------------------------------------


@pytest.mark.parametrize(
    "encoders",
    [
        "t,left,right\n0,0,0\n   # an indented comment\n1,x,1\n",  # issue 9
        "t,left,right\n0,0,0\n\t#tab-indented\n1,x,1\n",
        "t,left,right\n0,0,0 # the start\n \n1,x,1\n",
        "t,left,right\r\n0,0,0\r\n\r\n1,x,1\r\n",
        "#\n# two comments\nt,left,right\n1,x,1\n",
    ],
    ids=["indented-comment", "tab-comment", "inline-comment-and-spaces", "crlf-blank", "preamble"],
)
def test_errors_name_the_physical_line(tmp_path: Path, encoders: str) -> None:
    message = log_error(make_log(tmp_path, encoders=encoders))
    assert message == (
        f"{tmp_path / 'run' / 'encoders.csv'}: line 4, column 'left': 'x' is not a whole count"
        " (an integer)"
    )


def test_positions_skip_comments_and_blank_lines(tmp_path: Path) -> None:
    encoders = "# a\nt,left,right\n\n0,0,0\n   # b\n0.1,10,12 # c\n\n\n0.2,21,25\n"
    origin = samples(read_csv_log(make_log(tmp_path, encoders=encoders))).origin
    assert origin is not None
    assert [origin.where(i) for i in range(3)] == [
        "encoders.csv, line 4",
        "encoders.csv, line 6",
        "encoders.csv, line 9",
    ]


# --- duplicates -----------------------------------------------------------------------------


def test_exact_duplicate_rows_are_dropped_with_a_note(tmp_path: Path) -> None:
    """issue 10: the LEGO encoder file has 61 exact duplicate rows."""
    rows = ["t,left,right"]
    for k in range(100):
        rows.append(f"{k * 0.25:.3f},{7 * k},{9 * k}")
        if k % 3 == 1 and len(rows) < 100:
            rows.append(rows[-1])  # written twice
    root = make_log(tmp_path, encoders="\n".join(rows) + "\n")
    log = read_csv_log(root)
    counts = samples(log)
    np.testing.assert_array_equal(counts.left, 7 * np.arange(100))
    assert len(log.notes) == 1
    duplicates = len(rows) - 1 - 100
    assert log.notes[0] == (
        f"{root / 'encoders.csv'}: {duplicates} exact duplicate rows dropped (same time and"
        " values as the one before; the first at line 4)"
    )
    assert counts.origin is not None
    assert counts.origin.positions.of(2) == 5  # line 4 was the repeat of line 3


def test_duplicate_fixes_are_dropped_with_a_note(tmp_path: Path) -> None:
    fixes = "t,x,y\n0,1,2\n0,1,2\n0.3,1.5,2.25\n"
    log = read_csv_log(make_log(tmp_path, fixes=fixes))
    assert len(log.fixes) == 2
    assert log.notes[0].endswith("1 exact duplicate rows dropped (same time and values as the"
                                 " one before; the first at line 3)")  # fmt: skip


# --- fixes that do not know their heading ---------------------------------------------------


def test_fixes_without_a_theta_column(tmp_path: Path) -> None:
    """issue 10: a reference with only t,x,y (the LEGO data)."""
    log = read_csv_log(make_log(tmp_path, fixes="t,x,y\n0.0,1.0,2.0\n0.3,1.5,2.25\n"))
    np.testing.assert_array_equal(log.fixes.known, [[True, True, False]] * 2)
    np.testing.assert_array_equal(log.fixes.pose[:, :2], [[1.0, 2.0], [1.5, 2.25]])
    assert np.isnan(log.fixes.pose[:, 2]).all()
    np.testing.assert_array_equal(log.fixes.has_cov, [False, False])


def test_empty_theta_cells_keep_the_x_y_covariance(tmp_path: Path) -> None:
    fixes = (
        "t,x,y,theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta\n"
        "0.0,1.0,2.0,,4e-4,1e-5,,9e-4,,\n"
        "0.1,1.1,2.1,0.5,1e-4,0,0,1e-4,0,1e-5\n"
        "0.3,1.5,2.25, ,1e-4,0,1,1e-4,1,1\n"  # theta unknown: its terms are not used
    )
    log = read_csv_log(make_log(tmp_path, fixes=fixes))
    np.testing.assert_array_equal(log.fixes.known[:, 2], [False, True, False])
    np.testing.assert_array_equal(log.fixes.has_cov, [True, True, True])
    np.testing.assert_array_equal(log.fixes.cov[0], [[4e-4, 1e-5, 0], [1e-5, 9e-4, 0], [0, 0, 0]])
    np.testing.assert_array_equal(log.fixes.cov[2], np.diag([1e-4, 1e-4, 0.0]))
    np.testing.assert_array_equal(log.fixes.cov[1], np.diag([1e-4, 1e-4, 1e-5]))


def test_covariance_columns_without_theta_column(tmp_path: Path) -> None:
    fixes = (
        "t,x,y,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta\n0,1,2,1e-4,0,,1e-4,,\n"
    )
    log = read_csv_log(make_log(tmp_path, fixes=fixes))
    np.testing.assert_array_equal(log.fixes.cov[0], np.diag([1e-4, 1e-4, 0.0]))
    assert log.fixes.has_cov[0]


@pytest.mark.parametrize(
    "row",
    ["0.1,1.1,2.1,0.5,1e-4,0,,1e-4,,", "0.1,1.1,2.1,,1e-4,,,1e-4,,"],
    ids=["theta-terms-missing-where-theta-is-known", "x-y-terms-in-part"],
)
def test_covariance_in_part_is_refused(tmp_path: Path, row: str) -> None:
    header = "t,x,y,theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta"
    root = make_log(tmp_path, fixes=f"{header}\n0,1,2,0.5,,,,,,\n{row}\n")
    message = log_error(root)
    assert message.startswith(f"{root / 'fixes.csv'}: line 3: covariance given in part only")


def test_nan_text_is_no_unknown_theta(tmp_path: Path) -> None:
    root = make_log(tmp_path, fixes="t,x,y,theta\n0,1,2,nan\n")
    assert log_error(root) == (
        f"{root / 'fixes.csv'}: line 2, column 'theta': 'nan' is not a finite number"
    )


# --- what is not a table --------------------------------------------------------------------


def read_in_thread(root: Path, seconds: float = 10.0) -> BaseException | None:
    """Read ``root`` in a thread; fail the test if the read does not finish in time."""
    outcome: list[BaseException | None] = []

    def target() -> None:
        try:
            read_csv_log(root)
            outcome.append(None)
        except BaseException as err:  # handed to the test
            outcome.append(err)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert outcome, "the reader blocked"
    return outcome[0]


@pytest.mark.parametrize("name", ["encoders.csv", "fixes.csv"])
def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path: Path, name: str) -> None:
    """issue 9: a FIFO as input hangs."""
    root = make_log(tmp_path, encoders=None if name == "encoders.csv" else ENCODERS)
    os.mkfifo(root / name)
    err = read_in_thread(root)
    assert isinstance(err, LogFormatError)
    assert str(err) == f"{root / name}: is a FIFO, not a regular file; a table must be a file"


@pytest.mark.parametrize("name", ["encoders.csv", "fixes.csv"])
def test_a_directory_in_the_place_of_a_table_is_refused(tmp_path: Path, name: str) -> None:
    """issue 9: a fixes.csv that is a directory silently meant 'no fixes'."""
    root = make_log(tmp_path, encoders=None if name == "encoders.csv" else ENCODERS)
    (root / name).mkdir()
    assert log_error(root) == (
        f"{root / name}: is a directory, not a regular file; a table must be a file"
    )


def test_dev_zero_is_refused(tmp_path: Path) -> None:
    """issue 9: /dev/zero reads without bound."""
    root = make_log(tmp_path, encoders=None)
    (root / "encoders.csv").symlink_to("/dev/zero")
    err = read_in_thread(root)
    assert isinstance(err, LogFormatError)
    assert "a character device, not a regular file" in str(err)
    with pytest.raises(LogFormatError, match="/dev/zero"):
        read_log("/dev/zero")


def test_a_link_to_nothing_is_refused(tmp_path: Path) -> None:
    root = make_log(tmp_path)
    (root / "fixes.csv").symlink_to(tmp_path / "gone.csv")
    assert log_error(root) == f"{root / 'fixes.csv'}: no such file (or a link to nothing)"


# --- long files: the whole file, blocks, and the line reader ---------------------------------

TRICKY = (
    "# preamble\n\n t , left,right,note\r\n"
    "0.0,0,0,a\n0.25,1,2,b # inline\n\n   # indented\n0.5,3.0,4,c\r\n0.5,3,4,c\n"
    "0.75,5,6,\n" + "".join(f"{1 + k * 0.25},{7 + k},{8 + 2 * k},x\n" for k in range(40))
)
PLAIN = "t,left,right\n" + "".join(f"{k * 0.25},{7 + k},{8 + 2 * k}\n" for k in range(40))

#: How a table is read: numpy on the whole file, pandas in segments (a long file; here
#: of a row or two, so that a refused segment hands the rest to the blocks mid-file),
#: numpy block by block, line by line.
PATHS = ("whole", "large", "blocks", "lines")


def read_by(root: Path, path: str, monkeypatch: pytest.MonkeyPatch) -> Log:
    """``read_csv_log`` with the faster ways than ``path`` switched off."""
    with monkeypatch.context() as patch:
        patch.setattr(csvdir, "WHOLE_FILE_BYTES", 0)
        if path == "large":
            patch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
            patch.setattr(csvdir, "LARGE_SEGMENT_BYTES", 16)
        if path in ("blocks", "lines"):
            patch.setattr(csvdir, "_parse_file", lambda *_: None)
        if path == "lines":
            patch.setattr(csvdir, "_parse_fast", lambda *_: None)
        return read_csv_log(root)


def assert_same_log(log: Log, expected: Log) -> None:
    for name in ("t_s", "left", "right"):
        actual, wanted = getattr(whole(log), name), getattr(whole(expected), name)
        assert actual.dtype == wanted.dtype
        np.testing.assert_array_equal(actual, wanted)
    assert log.notes == expected.notes
    origin, reference = whole(log).origin, whole(expected).origin
    assert origin is not None and reference is not None
    n = len(log.wheels)
    assert [origin.positions.of(i) for i in range(n)] == [
        reference.positions.of(i) for i in range(n)
    ]


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("text", [TRICKY, PLAIN], ids=["tricky", "plain"])
@pytest.mark.parametrize("block_bytes", [1, 7, 64, 300, 1 << 23])
def test_every_way_and_block_size_reads_the_same(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, block_bytes: int, text: str, path: str
) -> None:
    root = make_log(tmp_path, encoders=text)
    expected = read_by(root, "lines", monkeypatch)
    monkeypatch.setattr(csvdir, "BLOCK_BYTES", block_bytes)
    log = read_by(root, path, monkeypatch)
    assert_same_log(log, expected)
    origin = whole(log).origin
    assert origin is not None
    lines = [origin.positions.of(i) for i in range(5)]
    assert lines == ([4, 5, 8, 10, 11] if text == TRICKY else [2, 3, 4, 5, 6])  # 9 repeats 8


def test_a_plain_file_is_read_whole_by_numpy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The fastest way is the one plain files take (and the others are not called)."""
    root = make_log(tmp_path, encoders=PLAIN)
    monkeypatch.setattr(csvdir, "WHOLE_FILE_BYTES", 0)
    monkeypatch.setattr(csvdir, "_parse_fast", None)  # would fail if called
    monkeypatch.setattr(csvdir, "_parse_lines", None)
    assert len(read_csv_log(root).wheels) == 40


def test_a_long_plain_file_is_read_by_pandas_in_segments(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Above WHOLE_FILE_MAX_BYTES plain rows go to pandas segment by segment, two at a
    time on threads (the blocks are not read), and come out as the line reader gives
    them, in order: types, values, lines."""
    root = make_log(tmp_path, encoders=PLAIN)
    expected = read_by(root, "lines", monkeypatch)
    monkeypatch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
    monkeypatch.setattr(csvdir, "LARGE_SEGMENT_BYTES", 64)
    monkeypatch.setattr(csvdir, "_parse_fast", None)  # would fail if called
    monkeypatch.setattr(csvdir, "_parse_lines", None)
    log = read_csv_log(root)
    assert isinstance(log.wheels, WheelStream)  # 40 rows in 7 segments
    assert_same_log(log, expected)


@pytest.mark.parametrize(
    ("lines", "refused"),
    [
        ("\n5.0,27,48 # a comment\n", True),
        ("\n5.0,27,48\n\n  \n# between\n", True),
        ("\n5.0,27.0,48\n", False),  # pandas takes the segment's counts as floats: checked
    ],
    ids=["comment", "blank-lines", "decimal-count"],
)
def test_a_refused_segment_hands_the_rest_to_the_blocks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, lines: str, refused: bool
) -> None:
    """A segment pandas refuses is read again by the blocks from its first line on: the
    same log, the same lines, as the line reader gives."""
    root = make_log(tmp_path, encoders=PLAIN.replace("\n5.0,27,48\n", lines))
    expected = read_by(root, "lines", monkeypatch)
    monkeypatch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
    monkeypatch.setattr(csvdir, "LARGE_SEGMENT_BYTES", 40)  # 3 to 5 rows
    text = (root / "encoders.csv").read_bytes()
    resumed: list[int] = []  # rows after the header where the block reader starts
    blocks = csvdir._blocks

    def recorded(stream: Any) -> Iterator[bytes]:
        start = stream.tell()
        if start > 0:  # not the header's reading, from the first byte
            assert text[start - 1 : start] == b"\n"  # at a line's beginning
            resumed.append(text[:start].count(b"\n") - 1)
        return blocks(stream)

    monkeypatch.setattr(csvdir, "_blocks", recorded)
    assert_same_log(read_csv_log(root), expected)
    if refused:  # 5.0 is row 20 from 0: the blocks go on from its segment's first row
        assert len(resumed) == 1 and 15 <= resumed[0] <= 20
    else:
        assert resumed == []


@pytest.mark.parametrize(
    "text",
    [PLAIN, PLAIN.replace("\n", "\r\n"), PLAIN.rstrip("\n")],
    ids=["lf", "crlf", "no-final-newline"],
)
def test_pandas_reads_every_line_ending_as_the_line_reader(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, text: str
) -> None:
    root = make_log(tmp_path, encoders=text)
    expected = read_by(root, "lines", monkeypatch)
    monkeypatch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
    monkeypatch.setattr(csvdir, "LARGE_SEGMENT_BYTES", 160)
    monkeypatch.setattr(csvdir, "_parse_fast", None)  # would fail if called: no segment refused
    assert_same_log(read_csv_log(root), expected)


def test_a_lone_carriage_return_is_the_same_error_through_pandas(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """pandas ends lines at LF only here: two rows joined by a CR alone are one bad line."""
    root = make_log(tmp_path, encoders=PLAIN.replace("\n5.25,", "\r5.25,"))
    expected = log_error(root)
    monkeypatch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
    monkeypatch.setattr(csvdir, "LARGE_SEGMENT_BYTES", 40)
    assert log_error(root) == expected
    assert "line 22: 5 fields, but the header has 3" in expected


@pytest.mark.parametrize(
    ("first", "why"),
    [("0.0,7,8,\n", "a trailing comma"), ("0.0,7,8,9\n", "a fourth field")],
)
def test_pandas_never_sees_a_first_row_wider_than_the_header(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, first: str, why: str
) -> None:
    """pandas would drop a first row's extra fields without a word: such a file goes to
    the blocks, which name the line."""
    root = make_log(tmp_path, encoders=PLAIN.replace("\n0.0,7,8\n", "\n" + first))
    monkeypatch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
    assert log_error(root) == (
        f"{root / 'encoders.csv'}: line 2: 4 fields, but the header has 3 (t,left,right)"
    ), why


@pytest.mark.parametrize("segment_bytes", [8, 16, 24, 40, 64])
def test_pandas_never_sees_a_segment_whose_first_row_is_wider(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, segment_bytes: int
) -> None:
    """A wide row mid-file, the first of a segment or not: the line reader's message."""
    root = make_log(tmp_path, encoders=PLAIN.replace("\n5.0,27,48\n", "\n5.0,27,48,9\n"))
    expected = log_error(root)
    assert "line 22: 4 fields, but the header has 3" in expected
    monkeypatch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
    monkeypatch.setattr(csvdir, "LARGE_SEGMENT_BYTES", segment_bytes)
    assert log_error(root) == expected


@pytest.mark.parametrize("size", [0, 1, 8191, 8192, 8193, 1 << 20])
def test_lines_are_counted_alike_by_bytes_and_by_numpy(size: int) -> None:
    """Short data are counted by ``bytes.count``, long by numpy: the same count of
    physical lines, with or without the last line's end, blank lines and CR LF among them."""
    rng = np.random.default_rng(size)
    data = bytes(rng.choice(np.frombuffer(b"0123456789.,\n\r", dtype=np.uint8), size))
    for text in (data, data + b"\n", data + b"7"):
        expected = text.count(b"\n") + (0 if not text or text.endswith(b"\n") else 1)
        assert csvdir._count_lines(text) == expected
    assert (len(data) >= csvdir._NUMPY_COUNT_BYTES) == (size >= 8192)


def test_a_long_file_read_in_large_segments_keeps_every_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Segments counted by numpy (above its threshold): the same log as one read whole."""
    rows = 5000
    t = np.arange(rows) * 0.01
    counts = np.cumsum(np.arange(rows) % 7)
    write_csv_log(tmp_path / "run", t, counts, 2 * counts)
    whole = read_csv_log(tmp_path / "run")
    monkeypatch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
    monkeypatch.setattr(csvdir, "LARGE_SEGMENT_BYTES", 1 << 14)  # 5 segments above 8 KiB
    parsed: list[int] = []
    parse = csvdir._parse_segment

    def spy(layout: Any, data: bytes) -> Any:
        parsed.append(len(data))
        return parse(layout, data)

    monkeypatch.setattr(csvdir, "_parse_segment", spy)
    segmented = read_csv_log(tmp_path / "run")
    assert len(parsed) >= 4 and min(parsed[:-1]) >= csvdir._NUMPY_COUNT_BYTES
    written = np.array([float(f"{v:.9f}") for v in t])  # the times as written, 9 decimals
    for log in (whole, segmented):
        wheels = log.wheels.materialize() if isinstance(log.wheels, WheelStream) else log.wheels
        assert isinstance(wheels, EncoderSamples)
        np.testing.assert_array_equal(wheels.left, counts)
        np.testing.assert_array_equal(wheels.right, 2 * counts)
        np.testing.assert_array_equal(wheels.t_s, written)


def test_segments_are_whole_lines_and_the_whole_file(tmp_path: Path) -> None:
    """Cut anywhere, the segments end at line ends (the last as the file ends) and join
    to the file again; a line longer than a segment is not cut; each says where it
    begins."""
    text = b"a,b\n" + b"".join(b"%d,%d\n" % (k, k * k) for k in range(300)) + b"9" * 50
    (tmp_path / "f").write_bytes(text)
    for size in (1, 7, 64, 1000, 1 << 16):
        with pytest.MonkeyPatch.context() as patch, open(tmp_path / "f", "rb") as stream:
            patch.setattr(csvdir, "LARGE_SEGMENT_BYTES", size)
            segments = list(csvdir._segments(stream, 4))
        parts = [data for _, data in segments]
        assert all(text[start : start + len(data)] == data for start, data in segments)
        assert b"".join(parts) == text[4:]
        assert all(p.endswith(b"\n") for p in parts[:-1]) and parts[-1] == b"9" * 50


@pytest.mark.parametrize("path", ["blocks", "large"])
@pytest.mark.parametrize("block_bytes", [1, 13, 1 << 23])
def test_an_error_after_many_blocks_names_its_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, block_bytes: int, path: str
) -> None:
    monkeypatch.setattr(csvdir, "BLOCK_BYTES", block_bytes)
    monkeypatch.setattr(csvdir, "WHOLE_FILE_BYTES", 0)
    if path == "large":  # segments of 2 or 3 rows; the bad one goes to the blocks
        monkeypatch.setattr(csvdir, "WHOLE_FILE_MAX_BYTES", -1)
        monkeypatch.setattr(csvdir, "LARGE_SEGMENT_BYTES", 30)
    root = make_log(tmp_path, encoders=TRICKY.replace("\n3.5,17,28,x\n", "\n3.5,17,2 8,x\n"))
    assert log_error(root) == (
        f"{root / 'encoders.csv'}: line 21, column 'right': '2 8' is not a whole count (an integer)"
    )
    plain = make_log(tmp_path, encoders=PLAIN.replace("\n5.0,27,48\n", "\n5.0,27,4 8\n"), name="p")
    assert log_error(plain).endswith(
        "line 22, column 'right': '4 8' is not a whole count (an integer)"
    )


@st.composite
def valid_tables(draw: st.DrawFn) -> str:
    """Encoder tables odocov must read: comments, blanks, spaces, CR LF, other columns."""
    n = draw(st.integers(1, 30))
    order = draw(st.permutations(["t", "left", "right", "note"]))[: draw(st.integers(3, 4))]
    if "note" in order[:3]:
        order = ["t", "left", "right", "note"]
    end = draw(st.sampled_from(["\n", "\r\n"]))
    pad = st.sampled_from(["", " ", "\t", "  "])
    counts = st.integers(-(2**63), 2**63 - 1)
    lines = [
        draw(st.sampled_from(["", "# c", "   # indented", " "]))
        for _ in range(draw(st.integers(0, 2)))
    ]
    lines.append(",".join(draw(pad) + c + draw(pad) for c in order))
    for k in range(n):
        cells = {"t": repr(k * 0.5 + 0.125), "left": str(draw(counts)), "right": str(draw(counts)),
                 "note": draw(st.sampled_from(["", "x", "1e5", "a b", "nan"]))}  # fmt: skip
        lines.append(",".join(draw(pad) + cells[c] + draw(pad) for c in order))
        if draw(st.booleans()) and draw(st.booleans()):
            lines.append(draw(st.sampled_from(["", "  ", "# between", "\t# tabbed"])))
    return end.join(lines) + end


@settings(max_examples=150, deadline=None)
@given(text=valid_tables())
def test_the_three_ways_agree(text: str) -> None:
    with tempfile.TemporaryDirectory() as tmp, pytest.MonkeyPatch.context() as patch:
        root = make_log(Path(tmp), encoders=text)
        logs = [read_by(root, path, patch) for path in PATHS]
    for log in logs[1:]:
        assert_same_log(log, logs[0])


GOOD_FIXES = FIXES_COV


@settings(max_examples=300, deadline=None)
@given(
    table=st.sampled_from(["encoders", "fixes"]),
    row=st.integers(0, 3),
    column=st.integers(0, 9),
    cell=st.one_of(
        st.text(max_size=12),
        st.from_regex(r"[-+]?[0-9]{0,25}(\.[0-9]{0,5})?([eE][-+]?[0-9]{1,4})?", fullmatch=True),
        st.integers(-(2**70), 2**70).map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.sampled_from(["", " ", "#", ",", "\r", '"', "nan", "inf", "0x10", "1_0", "１"]),
    ),
    path=st.sampled_from(PATHS),
)
def test_any_cell_gives_a_log_or_one_line_naming_the_file(
    table: str, row: int, column: int, cell: str, path: str
) -> None:
    """A random cell anywhere, read each way: never another exception, never a second line.

    Errors of the plausibility check name the file within the log (replay puts the
    log in front).
    """
    text = ENCODERS if table == "encoders" else GOOD_FIXES
    lines = text.splitlines()
    fields = lines[min(row, len(lines) - 1)].split(",")
    fields[min(column, len(fields) - 1)] = cell
    lines[min(row, len(lines) - 1)] = ",".join(fields)
    changed = "\n".join(lines) + "\n"
    with tempfile.TemporaryDirectory() as tmp, pytest.MonkeyPatch.context() as patch:
        root = (
            make_log(Path(tmp), encoders=changed)
            if table == "encoders"
            else make_log(Path(tmp), fixes=changed)
        )
        try:
            log = read_by(root, path, patch)
            assert isinstance(log, Log)
            encoder_counts(log.wheels, SEED_VEHICLE)  # the plausibility check too
        except OdocovError as err:
            message = str(err)
            assert "\n" not in message
            assert message.startswith(str(root)) or message.startswith("encoders.csv")


def test_the_read_path_does_not_import_pandas(tmp_path: Path) -> None:
    """issue 14: pandas costs 0.45 s to import; reading a CSV log must not pay it."""
    root = make_log(tmp_path, fixes=FIXES_COV)
    code = (
        "import sys\nfrom odocov.io import read_log\n"
        f"read_log({str(root)!r})\nprint('pandas' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# --- writing (continued) ----------------------------------------------------------------------


def test_write_read_round_trip_without_theta(tmp_path: Path) -> None:
    t = np.array([0.0, 0.5])
    pose = np.array([[1.0, 2.0, np.nan], [1.5, 2.5, 0.25]])
    cov = np.array([np.diag([1e-4, 2e-4, 0.0]), np.diag([1e-4, 1e-4, 1e-5])])
    known = np.array([[True, True, False], [True, True, True]])
    fixes = Fixes(t, pose, cov, np.array([True, True]), known)
    root = tmp_path / "log"
    write_csv_log(root, [0.0, 0.5], [0, 2**60 + 1], [0, -(2**60) - 1], fixes)
    text = (root / "fixes.csv").read_text()
    assert text.splitlines()[1] == "0,1,2,,0.0001,0,,0.0002,,"
    log = read_csv_log(root)
    np.testing.assert_array_equal(log.fixes.known, known)
    np.testing.assert_array_equal(log.fixes.cov, cov)
    assert int(samples(log).left[1]) == 2**60 + 1


def test_write_refuses_fractional_counts(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="whole numbers"):
        write_csv_log(tmp_path / "log", [0.0, 1.0], [0.0, 1.5], [0, 1])
    assert not (tmp_path / "log" / "encoders.csv").exists()


@pytest.mark.parametrize(
    ("encoders", "error"),
    [
        ("t,left,right\n0,0,0\n0.1,1\U0007caf6,1\n", repr("1\U0007caf6") + " is not a whole count"),
        ("t,left,right\n0,0,0\n0.1,1,1\xe9\n", "'1é' is not a whole count"),
        ("t,left,note,right\n0,0,Müller,0\n0.1,1,\U0001f600,1\n", None),
        ("# Müller's robot\nt,left,right\n0,0,0\n0.1,1,1\n", None),
        ("\ufefft,left,right\n0,0,0\n0.1,1,1\n", None),
    ],
    ids=["plane-7-in-a-count", "latin-in-a-count", "other-column", "preamble", "bom"],
)
def test_numpy_is_given_ascii_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, encoders: str, error: str | None
) -> None:
    """numpy 2.4's loadtxt can crash (SIGSEGV) on some characters in an int64 cell.

    Text that is not ASCII goes to the line reader; numpy sees ASCII only.
    """
    original = np.loadtxt

    def ascii_only(source: Any, *args: Any, **kwargs: Any) -> Any:
        data = source.getvalue() if isinstance(source, io.BytesIO) else Path(source).read_bytes()
        assert data.isascii()
        return original(source, *args, **kwargs)

    monkeypatch.setattr(np, "loadtxt", ascii_only)
    monkeypatch.setattr(csvdir, "WHOLE_FILE_BYTES", 0)
    root = make_log(tmp_path, encoders=encoders)
    if error is None:
        np.testing.assert_array_equal(samples(read_csv_log(root)).left, [0, 1])
    else:
        assert error in log_error(root)
