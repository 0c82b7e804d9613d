"""Figures: real PNG files, not blank, for one run, a failing set and a thousand runs."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from odocov.params import ModelUncertainty
from odocov.report import plots
from odocov.simulate import parse_path, simulate_run
from odocov.verify import RunCheck, VerifyResult, check_run
from tests.vehicles import SEED_VEHICLE

FIGURES: dict[str, Callable[[Sequence[RunCheck]], bytes]] = {
    "path": plots.path_png,
    "endpoints": plots.endpoints_png,
    "d2": plots.d2_png,
}


def check_png(data: bytes, path: Path) -> None:
    from matplotlib import image

    path.write_bytes(data)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 10_000
    pixels = image.imread(path)
    height, width = pixels.shape[:2]
    assert width >= 600 and height >= 400
    rgb = pixels[..., :3]
    assert float(np.std(rgb)) > 0.02  # not a constant image
    # Drawn on, but mostly background: something other than a solid block.
    assert 0.02 < float(np.mean(np.any(rgb < 0.9, axis=-1))) < 0.6


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_single_run(single_result: VerifyResult, tmp_path: Path, name: str) -> None:
    check_png(FIGURES[name](single_result.runs), tmp_path / f"{name}.png")


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_thousand_runs(large_result: VerifyResult, tmp_path: Path, name: str) -> None:
    check_png(FIGURES[name](large_result.runs), tmp_path / f"{name}.png")


def test_failing_set_with_points_far_outside(failing_result: VerifyResult, tmp_path: Path) -> None:
    for name, render in FIGURES.items():
        check_png(render(failing_result.runs), tmp_path / f"{name}.png")


def test_no_runs_is_an_error() -> None:
    for render in FIGURES.values():
        with pytest.raises(ValueError):
            render([])


def test_matplotlib_is_imported_lazily_and_pyplot_never() -> None:
    code = (
        "import sys; import odocov.report.plots as p; import odocov.cli.main;"
        " assert 'matplotlib' not in sys.modules, 'imported eagerly';"
        " from odocov.report.plots import _figure, _png; _png(_figure(2, 2), 50);"
        " assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_an_infinite_d2_is_drawn_beyond_the_axes(
    single_result: VerifyResult, tmp_path: Path
) -> None:
    # No uncertainty declared and fixes without covariance: S = 0, so any innovation
    # (here eq. 1's own integration error on the spin) gives d2 = inf.
    exact = SEED_VEHICLE.with_uncertainty(sigma=[0.0, 0.0, 0.0], model=ModelUncertainty())
    run = simulate_run(
        parse_path("straight:1,spin:90,straight:1"),
        exact,
        np.random.default_rng(1),
        rate_hz=10,
        draw_parameters=False,
        model_noise=False,
        reference_sigma=(0.0, 0.0, 0.0),
    )
    checked = check_run(run.log, exact, track_points=50)
    assert math.isinf(checked.d2)
    runs = [checked, *single_result.runs]
    for name, render in FIGURES.items():
        check_png(render(runs), tmp_path / f"{name}.png")


def test_a_log_path_that_is_not_utf8_is_drawn(single_result: VerifyResult, tmp_path: Path) -> None:
    name = os.fsdecode(b"logs/run_\xff")  # matplotlib cannot draw the lone surrogate
    runs = [dataclasses.replace(single_result.runs[0], source=name)]
    for render in FIGURES.values():
        check_png(render(runs), tmp_path / "figure.png")


def test_fixes_without_heading_are_drawn(mixed_result: VerifyResult, tmp_path: Path) -> None:
    # The figures are of the x-y test, which every compared fix has.
    for name, render in FIGURES.items():
        check_png(render(mixed_result.runs), tmp_path / f"{name}.png")


# --- what the figures draw ----------------------------------------------------------------


def artists(fig: object) -> dict[str, object]:
    """The labelled artists of a figure's first axes: label -> artist (legend entries)."""
    from matplotlib.figure import Figure

    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    found: dict[str, object] = {}
    for artist in [*ax.lines, *ax.collections]:
        label = str(artist.get_label())
        if not label.startswith("_"):
            found[label] = artist
    return found


def labelled(found: dict[str, object], start: str) -> object:
    (match,) = [a for label, a in found.items() if label.startswith(start)]
    return match


def test_the_track_figure_draws_every_pose_and_the_fixes() -> None:
    from matplotlib.lines import Line2D

    t = np.linspace(0.0, 10.0, 501)
    pose = np.stack((np.cos(t / 10 * math.pi), np.sin(t / 10 * math.pi), t), axis=1)
    cov = np.tile(np.diag([1e-6, 4e-6, 1e-6]), (t.size, 1, 1)) * (1 + t)[:, None, None]
    fixes = np.array([[1.0, 0.0], [0.0, 1.0], [np.nan, np.nan]])
    fig = plots.track_figure(pose, cov, title="arc", track_t_s=t, fixes_xy=fixes)
    found = artists(fig)
    path = labelled(found, "odometry")
    assert isinstance(path, Line2D)
    np.testing.assert_array_equal(
        np.asarray(path.get_xydata(), dtype=np.float64), pose[:, :2]
    )  # every pose, not thinned
    marks = labelled(found, "reference fixes")
    assert isinstance(marks, Line2D)
    np.testing.assert_array_equal(
        np.asarray(marks.get_xydata(), dtype=np.float64), fixes[:2]
    )  # the unknown one left out
    # The end ellipse is C at the end, magnified by the factor the legend states.
    end = labelled(found, "95 % ellipse at the end")
    assert isinstance(end, Line2D)
    label = str(end.get_label())
    factor = float(label.split("×")[1].rstrip(")")) if "×" in label else 1.0
    outline = np.asarray(end.get_xydata(), dtype=np.float64) - pose[-1, :2]
    semi_major = float(np.max(np.hypot(outline[:, 0], outline[:, 1])))
    expected = factor * math.sqrt(
        5.991464547107979 * float(np.linalg.eigvalsh(cov[-1, :2, :2])[-1])
    )
    assert semi_major == pytest.approx(expected, rel=1e-3)
    assert factor > 1  # mm-sized ellipses on a path of metres are magnified
    assert f"magnified ×{factor:g}" in " ".join(found)


def test_the_path_figure_draws_the_tested_ellipse(failing_result: VerifyResult) -> None:
    from matplotlib.lines import Line2D

    fig = plots.path_figure(failing_result.runs)
    found = artists(fig)
    shown = max(failing_result.runs, key=lambda r: r.d2)
    assert any(shown.source in label for label in found)
    tested = labelled(found, "95 % ellipse of the endpoint test, C_odo + C_fix")
    assert isinstance(tested, Line2D)
    label = str(tested.get_label())
    factor = float(label.split("×")[1]) if "×" in label else 1.0
    end = shown.endpoint
    outline = (np.asarray(tested.get_xydata(), dtype=np.float64) - end.odometry[:2]) / factor
    # Every point of the outline lies on the 95 % contour of C_odo + C_fix (what was tested).
    s_inv = np.linalg.inv(end.cov_test[:2, :2])
    d2 = np.einsum("ni,ij,nj->n", outline, s_inv, outline)
    np.testing.assert_allclose(d2, 5.991464547107979, rtol=1e-6)
    fix = labelled(found, "endpoint fix, outside" if not end.inside else "endpoint fix, inside")
    assert isinstance(fix, Line2D)
    offset = (np.asarray(fix.get_xydata(), dtype=np.float64)[0] - end.odometry[:2]) / factor
    np.testing.assert_allclose(offset, end.innovation[:2], rtol=1e-9, atol=1e-12)


def test_the_path_figure_says_how_many_other_runs_it_draws(large_result: VerifyResult) -> None:
    found = artists(plots.path_figure(large_result.runs, max_tracks=300))
    assert any(label.startswith("odometry of the other runs (") and "of 999 drawn" in label
               for label in found)  # fmt: skip


def test_the_endpoints_figure_has_no_mean_ellipse(failing_result: VerifyResult) -> None:
    labels = " ".join(artists(plots.endpoints_figure(failing_result.runs)))
    assert "mean" not in labels
    outside = sum(not r.endpoint.inside for r in failing_result.runs)
    assert f"({outside} runs outside" in labels
