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
