"""Figures of ``odocov montecarlo``, rendered with matplotlib's Agg canvas to PNG bytes.

- :func:`cloud_png`: the runs' endpoints with the 95 % ellipses of the propagations and
  of the runs themselves, in the x-y, x-theta and y-theta planes (the paper's Figs. 5 and 7;
  with thermal or load effects, Figs. 8 and 9 with the declared C_p's ellipse);
- :func:`track_png`: the covariance along the run with and without model uncertainty
  (the paper's Fig. 10), with the runs' covariance at points along it;
- :func:`envelope_png`: the paths with one parameter at +-k sigma against the k sigma
  ellipses of the nominal path (the paper's Figs. 2-3);
- :func:`montecarlo_figures`: all of them for a run, by file name.

matplotlib is imported inside the functions, as in :mod:`odocov.report.plots`, whose
canvas helpers these figures share.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import PurePath
from typing import Any

import numpy as np
import numpy.typing as npt

from odocov.ellipse import confidence_ellipse
from odocov.montecarlo import MonteCarloRun
from odocov.montecarlo.compare import ENVELOPE_METHODS
from odocov.propagation import Method
from odocov.report.html import draw_figures
from odocov.report.plots import _ellipse_points, _figure, _nice_factor, _plan_view, _png
from odocov.report.text import percent, printable

FloatArray = npt.NDArray[np.float64]

__all__ = ["cloud_png", "envelope_png", "montecarlo_figures", "track_png"]

#: Colour (matplotlib's tab palette), line style, width and drawing order of each
#: covariance's ellipse: the broken lines on top, so that ellipses that coincide (the
#: runs', the exact method's and the sigma points') all stay visible.
STYLES: dict[str, tuple[str, str, float, int]] = {
    "paper": ("tab:orange", "-", 1.8, 3),
    "exact": ("tab:blue", "-", 2.4, 3),
    "declared": ("tab:purple", "-.", 1.6, 4),
    "sigma": ("tab:green", ":", 2.0, 5),
    "mc": ("black", "--", 1.4, 6),
}
#: How the legends name the propagations.
_METHOD_NAMES = {
    Method.PAPER: "paper method (the paper's eq. 4-5)",
    Method.EXACT: "exact method (first order)",
    Method.SIGMA: "sigma points",
}
#: Runs drawn in a cloud at most (evenly chosen among the kept ones).
CLOUD_POINTS = 20_000
#: Confidence of the ellipses drawn.
CONFIDENCE = 0.95

#: The three planes of the cloud: axes (indices into x, y, theta) and their labels.
_PLANES = ((0, 1), (0, 2), (1, 2))
_AXIS_LABELS = ("Δx [mm]", "Δy [mm]", "Δθ [deg]")
#: Display scale of x, y, theta: millimetres and degrees.
_SCALE = np.array([1e3, 1e3, 180.0 / math.pi])


def _title_name(source: str) -> str:
    return printable(PurePath(source).name)


def _effects_text(run: MonteCarloRun) -> str:
    return ", ".join(e.value for e in run.effects)


def _plane_outline(cov: FloatArray, centre: FloatArray, plane: tuple[int, int]) -> FloatArray:
    """(145, 2) the 95 % ellipse of a covariance's 2x2 block in one plane, display units."""
    i, j = plane
    scale = _SCALE[[i, j]]
    block = cov[np.ix_([i, j], [i, j])] * np.outer(scale, scale)
    return np.asarray(_ellipse_points(block, CONFIDENCE, points=145) + centre[[i, j]] * scale)


def _view(cloud: FloatArray, fitted: FloatArray, equal: bool) -> tuple[FloatArray, FloatArray]:
    """Axis limits that show the runs: their 0.05 to 99.95 % range and the runs' own
    ellipse, 15 % wider (an ellipse much larger than the cloud runs off the axes and
    says so), the same scale on both axes for x-y."""
    points = np.vstack((np.quantile(cloud, [0.0005, 0.9995], axis=0), fitted))
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.575 * (hi - lo)
    if equal:
        half[:] = half.max()
    half = np.where(half > 0.0, half, np.maximum(np.abs(centre), 1.0) * 1e-6)
    return centre - half, centre + half


def cloud_png(run: MonteCarloRun, *, dpi: int = 120) -> bytes:
    """The runs' endpoints against the propagated 95 % ellipses (the paper's Figs. 5, 7, 8, 9).

    Positions are shown relative to the dead-reckoned endpoint (nominal parameters) in
    millimetres, headings in degrees; each ellipse is centred on its own mean (the
    first-order methods on the nominal pose, the runs and the sigma points on theirs).
    The x-theta and y-theta planes show the paper's finding that the paper method
    misses the correlation of the heading with the position.
    """
    from matplotlib.collections import PathCollection

    end = run.endpoint
    cloud = run.cloud
    chosen = np.unique(np.round(np.linspace(0, cloud.shape[0] - 1, CLOUD_POINTS)).astype(int))
    shown = cloud[chosen] * _SCALE
    fig = _figure(15.0, 5.6, left=0.05, right=0.99, bottom=0.25, top=0.86, wspace=0.25)
    axes = fig.subplots(1, 3)
    ellipses: list[tuple[FloatArray, FloatArray, str, str]] = [
        (
            end.cov,
            end.mean - end.nominal,
            "mc",
            f"Monte Carlo: sample covariance of {run.samples} runs",
        )
    ]
    for method in (Method.PAPER, Method.EXACT, Method.SIGMA):
        mean, cov = end.propagated[method]
        ellipses.append((cov, mean - end.nominal, method.value, _METHOD_NAMES[method]))
    if run.declared is not None:
        ellipses.append(
            (
                run.declared.cov[0],
                np.zeros(3),
                "declared",
                "exact method, declared C_p only (no thermal / load)",
            )
        )
    beyond: set[str] = set()
    lines: dict[str, list[Any]] = {}
    for ax, plane in zip(axes, _PLANES, strict=True):
        i, j = plane
        ax.scatter(
            shown[:, i],
            shown[:, j],
            s=1.5,
            c="0.55",
            alpha=0.25,
            linewidths=0,
            rasterized=True,
            zorder=1,
            label=f"endpoints of {chosen.shape[0]} of the runs",
        )
        outlines = {key: _plane_outline(cov, centre, plane) for cov, centre, key, _ in ellipses}
        lo, hi = _view(shown[:, [i, j]], outlines["mc"], equal=plane == (0, 1))
        for _, _, key, label in ellipses:
            outline = outlines[key]
            if np.any((outline < lo) | (outline > hi)):
                beyond.add(key)
            colour, style, width, order = STYLES[key]
            lines.setdefault(key, []).extend(
                ax.plot(outline[:, 0], outline[:, 1], color=colour, ls=style, lw=width,
                        label=f"{percent(CONFIDENCE)} ellipse, {label}", zorder=order)
            )  # fmt: skip
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.plot(0.0, 0.0, "k+", ms=10, mew=1.2, zorder=7, label="dead-reckoned endpoint")
        ax.set_xlabel(_AXIS_LABELS[i])
        ax.set_ylabel(_AXIS_LABELS[j])
        ax.grid(True, lw=0.4, alpha=0.6)
        ax.ticklabel_format(useOffset=False)
        c = end.comparison
        if plane == (0, 1):
            ax.set_aspect("equal", adjustable="box")
            if not end.no_spread:
                ax.set_title(
                    f"x–y: 2-norm vs MC: paper {100 * c[Method.PAPER].norm2_xy:+.1f} %,"
                    f" exact {100 * c[Method.EXACT].norm2_xy:+.1f} %",
                    fontsize="medium",
                )
        elif not end.no_spread:
            names = "xy"[i] + "–θ"
            ax.set_title(
                f"{names}: correlation MC {_correlation(end.cov, i, j)},"
                f" paper {_correlation(end.propagated[Method.PAPER][1], i, j)},"
                f" exact {_correlation(end.propagated[Method.EXACT][1], i, j)}",
                fontsize="medium",
            )
    for key in beyond:  # said once, in the legend
        first = lines[key][0]
        first.set_label(f"{first.get_label()} — runs off the axes")
    handles, labels = axes[0].get_legend_handles_labels()
    legend = fig.legend(
        handles, labels, loc="lower center", ncol=3, fontsize="small", frameon=False
    )
    dots = legend.legend_handles[0]  # the cloud's, made visible in the legend
    if isinstance(dots, PathCollection):
        dots.set_sizes([25.0])
        dots.set_alpha(1.0)
    drawn = "parameters, start pose and model noise" if run.model_noise else "parameters"
    if end.no_spread:
        verdict = f"every run ends at one pose (x-y spread {end.spread_m:.2g} m)"
    else:
        verdict = (
            f"3×3 2-norm vs MC: paper {100 * end.comparison[Method.PAPER].norm2:+.1f} %,"
            f" exact {100 * end.comparison[Method.EXACT].norm2:+.1f} %"
        )
    fig.suptitle(
        f"{_title_name(run.source)}: endpoint of {run.samples} Monte Carlo runs ({drawn} drawn:"
        f" {_effects_text(run)}; {run.integration.value} integration), {verdict}",
        fontsize="large",
    )
    return _png(fig, dpi)


def _correlation(cov: FloatArray, i: int, j: int) -> str:
    """The correlation of two coordinates for a title ("–" when one does not vary)."""
    denominator = math.sqrt(max(float(cov[i, i] * cov[j, j]), 0.0))
    return f"{float(cov[i, j]) / denominator:+.3f}" if denominator > 0 else "–"


def _semi_axes(covs: FloatArray) -> FloatArray:
    """(T, 2) semi-major and semi-minor axes [mm] of the 95 % x-y ellipses."""
    out = np.empty((covs.shape[0], 2))
    for t, c in enumerate(covs):
        e = confidence_ellipse(c[:2, :2], CONFIDENCE)
        out[t] = (1e3 * e.semi_major_m, 1e3 * e.semi_minor_m)
    return out


def _legs(xy: FloatArray) -> list[tuple[int, int, str]]:
    """The run cut at its point farthest from the start: (first, last, name) of each leg.

    A forward-and-back run (the paper's Fig. 10) retraces its way out, so the two legs are
    drawn apart; a run that ends farthest from its start is one leg.
    """
    far = int(np.argmax(np.hypot(xy[:, 0] - xy[0, 0], xy[:, 1] - xy[0, 1])))
    if far >= 0.9 * (xy.shape[0] - 1):
        return [(0, xy.shape[0] - 1, "the run")]
    return [(0, far, "way out"), (far, xy.shape[0] - 1, "way back")]


def track_png(run: MonteCarloRun, *, ellipses: int = 8, dpi: int = 120) -> bytes:
    """The 95 % ellipses along the run with and without model uncertainty (the paper's Fig. 10).

    Top rows: the path with its ellipses (all magnified by one round factor), without
    and with the model uncertainty C_xi (and the start covariance C_0); a run that comes
    back over its way out is drawn in two legs, way out and way back. Bottom: the
    ellipses' semi-axes against time, with the Monte Carlo runs' at points along the run.

    Raises:
        ValueError: the run has no track.
    """
    from matplotlib.collections import LineCollection

    track = run.track
    if track is None or track.pose.shape[0] < 2:
        raise ValueError("the run has no track to draw")
    xy = track.pose[:, :2]
    t_rel = track.t_s - track.t_s[0]
    legs = _legs(xy)
    # a run of two legs: a row per case, a column per leg; a run of one leg: the two
    # cases side by side (a path as tall as it is wide would leave a wide panel empty)
    rows = 2 if len(legs) > 1 else 1
    fig = _figure(
        12.0,
        11.0 if rows == 2 else 8.5,
        left=0.07,
        right=0.98,
        bottom=0.14 if rows == 2 else 0.17,
        top=0.93 if rows == 2 else 0.9,
        hspace=0.45,
        wspace=0.15,
    )
    grid = fig.add_gridspec(rows + 1, 2, height_ratios=(1.0,) * rows + (1.2,))
    reach = max(
        float(np.max(np.hypot(*_ellipse_points(c[:2, :2], CONFIDENCE).T)))
        for c in np.concatenate((track.cov_model, track.cov_parameters))
    )
    extent = max(float(np.ptp(xy[:, 0])), float(np.ptp(xy[:, 1])), 1e-3)
    factor = _nice_factor(0.1 * extent / reach) if reach > 0 else 1.0
    cases = (
        (track.cov_parameters, "tab:blue", "without model uncertainty (C_ξ = 0, C_0 = 0)"),
        (track.cov_model, "tab:red", "with the declared model uncertainty C_ξ and C_0"),
    )
    for case, (covs, colour, title) in enumerate(cases):
        for col, (first, last, leg) in enumerate(legs):
            ax = fig.add_subplot(grid[case, col] if rows == 2 else grid[0, case])
            part = xy[first : last + 1]
            ax.plot(part[:, 0], part[:, 1], color="0.35", lw=1.0, label="odometry", zorder=1)
            pick = np.unique(np.round(np.linspace(first + 1, last, ellipses)).astype(int))
            outlines = [xy[i] + factor * _ellipse_points(covs[i, :2, :2], CONFIDENCE) for i in pick]
            ax.add_collection(
                LineCollection(
                    outlines,
                    colors=colour,
                    linewidths=1.4,
                    zorder=3,
                    label=f"{percent(CONFIDENCE)} ellipses ×{factor:g}",
                )
            )
            ax.plot(*xy[first], "ko", ms=5, mfc="none", zorder=4, label=f"t = {t_rel[first]:.1f} s")
            ax.plot(*xy[last], "ks", ms=5, mfc="none", zorder=4, label=f"t = {t_rel[last]:.1f} s")
            # one leg: the panel takes the path's shape; two legs (a straight out and
            # back): the panel keeps its height, the y range grows
            _plan_view(ax, 0.08, "box" if rows == 1 else "datalim")
            ax.set_title(f"{title}: {leg}", fontsize="medium")
            # out and back, the largest ellipses are at the turning point, the far end of
            # both legs: the legend goes to the start's corner ("best" ignores ellipses)
            ax.legend(loc="upper left" if rows == 2 else "best", fontsize="small", framealpha=0.85)
    ax = fig.add_subplot(grid[rows, :])
    for covs, colour, name in (
        (track.cov_parameters, "tab:blue", "C_ξ = 0"),
        (track.cov_model, "tab:red", "with C_ξ, C_0"),
    ):
        axes_mm = _semi_axes(covs)
        ax.plot(t_rel, axes_mm[:, 0], color=colour, lw=1.8, label=f"semi-major axis, {name}")
        ax.plot(
            t_rel, axes_mm[:, 1], color=colour, lw=1.2, ls="--", label=f"semi-minor axis, {name}"
        )
    mc_axes = _semi_axes(track.mc_cov)
    mc_t = track.mc_t_s - track.t_s[0]
    which = "with C_ξ, C_0" if run.model_noise else "C_ξ = 0"
    ax.plot(
        mc_t,
        mc_axes[:, 0],
        "ko",
        ms=5,
        label=f"Monte Carlo semi-major ({run.samples} runs, {which})",
    )
    ax.plot(mc_t, mc_axes[:, 1], "k^", ms=5, mfc="none", label="Monte Carlo semi-minor")
    if len(legs) > 1:
        ax.axvline(t_rel[legs[1][0]], color="0.5", lw=0.8, ls=":", label="turning point")
    ax.set_xlabel("time since the start [s]")
    ax.set_ylabel(f"{percent(CONFIDENCE)} ellipse semi-axis [mm]")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.set_xlim(0.0, max(float(t_rel[-1]), 1e-9))
    ax.set_ylim(bottom=0.0)
    ax.legend(
        loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize="small", ncol=4, frameon=False
    )  # below the axes: it hides no curve
    fig.suptitle(
        f"{_title_name(run.source)}: {percent(CONFIDENCE)} ellipses of the {track.method.value}"
        f" method along the run ({run.integration.value} integration; the paper's Fig. 10)",
        fontsize="large",
    )
    return _png(fig, dpi)


def envelope_png(run: MonteCarloRun, *, ellipses: int = 16, dpi: int = 120) -> bytes:
    """Paths with one parameter at +-k sigma against the k sigma ellipses (the paper's Figs. 2-3).

    One panel per parameter: the nominal path, the two changed paths and the k sigma
    ellipses of the nominal path computed with that parameter's uncertainty alone, by
    the paper method (an ellipse) and by the exact method (a segment: one parameter
    moves the pose along one direction, to first order). Offsets from the nominal path
    are magnified by one round factor, stated in the legend.

    Raises:
        ValueError: the run has no envelope check.
    """
    env = run.envelope
    if env is None:
        raise ValueError("the run has no envelope check (--envelope)")
    names = ("right wheel radius RR", "left wheel radius RL", "wheelbase b")
    sigma = run.params.sigma
    fig = _figure(16.0, 6.6, left=0.05, right=0.99, bottom=0.15, top=0.8, wspace=0.22)
    axes = fig.subplots(1, 3)
    base = env.nominal[:, :2]
    pick = np.unique(np.round(np.linspace(1, base.shape[0] - 1, ellipses)).astype(int))
    extent = max(float(np.ptp(base[:, 0])), float(np.ptp(base[:, 1])), 1e-3)
    k = env.k
    k_sigma = -math.expm1(-0.5 * k * k)  # the probability whose chi2_2 is k^2
    for j, ax in enumerate(axes):
        offsets = float(np.abs(env.changed[j, :, :, :2] - base[None]).max())
        factor = _nice_factor(0.25 * extent / offsets) if offsets > 0 else 1.0
        ax.plot(base[:, 0], base[:, 1], color="k", lw=1.4, label="nominal path", zorder=2)
        for s, (sign, colour) in enumerate((("+", "tab:red"), ("−", "tab:purple"))):
            shifted = base + factor * (env.changed[j, s, :, :2] - base)
            ax.plot(
                shifted[:, 0],
                shifted[:, 1],
                color=colour,
                lw=1.3,
                zorder=4,
                label=f"re-integrated with {sign}{k:g}σ",
            )
        for method in ENVELOPE_METHODS:
            covs = env.cov[method][j]
            colour = STYLES[method.value][0]
            what = (
                "paper method: ellipses"
                if method is Method.PAPER
                else ("exact method: segments (one parameter, rank one)")
            )
            first = True
            for i in pick:
                c = covs[i, :2, :2]
                if not np.any(c):
                    continue
                outline = base[i] + factor * _ellipse_points(c, k_sigma)
                ax.plot(
                    outline[:, 0],
                    outline[:, 1],
                    color=colour,
                    lw=1.0 if method is Method.PAPER else 2.2,
                    zorder=5 if method is Method.PAPER else 3,
                    label=f"{k:g}σ, {what}" if first else None,
                )
                first = False
        summary = {m: env.summary(m)[j, :, 1] for m in ENVELOPE_METHODS}
        if np.all(~np.isfinite(summary[Method.EXACT])):
            result = "no effect on this path"
        else:
            result = (
                f"median √d²/k at ±{k:g}σ: exact {_pair(summary[Method.EXACT])},"
                f" paper {_pair(summary[Method.PAPER])}"
            )
        ax.set_title(
            f"{names[j]}, {k:g}σ = {1e3 * k * sigma[j]:.3g} mm (offsets from the nominal path"
            f" ×{factor:g})\n{result}",
            fontsize="medium",
        )
        _plan_view(ax, 0.06)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize="small", frameon=False)
    fig.suptitle(
        f"{_title_name(run.source)}: each parameter alone at ±{k:g}σ against the {k:g}σ ellipses"
        f" of the nominal path ({env.integration.value} integration)\n√d²/k = 1: the"
        " re-integrated path touches the ellipses (it is their envelope, the paper's Figs. 2-3)",
        fontsize="large",
    )
    return _png(fig, dpi)


def _pair(values: FloatArray) -> str:
    return "/".join("–" if not math.isfinite(v) else f"{v:.3f}" for v in values)


def montecarlo_figures(
    run: MonteCarloRun, *, debug: bool = False
) -> tuple[dict[str, bytes], list[str]]:
    """The figures of a Monte Carlo run by file name, and a line for each that failed.

    ``cloud.png`` always, ``track.png`` when the run has a track, ``envelope.png`` when
    it has the envelope check. A figure that cannot be drawn is left out rather than
    costing the others (``debug`` raises instead).
    """
    drawers: dict[str, Callable[[], bytes]] = {"cloud": lambda: cloud_png(run)}
    if run.track is not None:
        drawers["track"] = lambda: track_png(run)
    if run.envelope is not None:
        drawers["envelope"] = lambda: envelope_png(run)
    figures, problems = draw_figures(drawers, debug=debug)
    return {f"{stem}.png": png for stem, png in figures.items()}, problems
