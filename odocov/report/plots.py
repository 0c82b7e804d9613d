"""Figures of ``odocov verify`` and ``replay``, rendered with matplotlib's Agg canvas to PNG bytes.

The paper is De Cecco, Baglivo & Angrilli (IEEE TIM 2007); C_odo is the propagated
covariance of the odometric pose, C_fix the covariance of a reference fix.

- :func:`path_png`: the odometric path with confidence ellipses along it (the paper's
  Fig. 12) and the ellipse its endpoint was tested against;
- :func:`endpoints_png`: endpoint innovations of all runs against their ellipses,
  in millimetres and whitened (the paper's Figs. 11 and 13);
- :func:`d2_png`: the endpoint d2 of all runs against the chi-square distribution;
- :func:`replay_png`: one replayed track with its ellipses (``odocov replay --out``;
  :func:`track_figure` draws it from arrays);
- for ``odocov calibrate --report``: :func:`d2_change_png` (each run's d2 before and
  after), :func:`profile_png` (the profile likelihood of the model variances) and
  :func:`umbmark_png` (the return errors of the squares, Borenstein & Feng 1996).

``track_figure``, ``path_figure`` and ``endpoints_figure`` give the matplotlib Figure
itself (what the tests look into).

matplotlib is imported inside the functions (it is slow to import and only reports
need it), figures are built on an Agg canvas without pyplot (no global state), and
the functions return the PNG bytes; writing them is the caller's business. Every
figure stays readable from 1 run to thousands: many runs are drawn thin and
translucent, ellipses and tracks are decimated, and points far outside the axes are
pinned to the border and counted rather than squeezing everything else.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import PurePath
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

from odocov.ellipse import chi2_quantile, confidence_ellipse
from odocov.propagation import Method
from odocov.replay import Replay
from odocov.report.text import percent, printable
from odocov.umbmark import Umbmark
from odocov.verify import DOF_XY, RunCheck

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.cm import ScalarMappable
    from matplotlib.figure import Figure

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "d2_change_png",
    "d2_png",
    "endpoints_figure",
    "endpoints_png",
    "path_figure",
    "path_png",
    "profile_png",
    "replay_png",
    "track_figure",
    "umbmark_png",
]

#: Colours (matplotlib's tab palette): inside, outside, ellipses, other runs.
INSIDE = "tab:blue"
OUTSIDE = "tab:red"
ELLIPSE = "tab:orange"
OTHERS = "0.55"


def _figure(width_in: float, height_in: float, **margins: float) -> Figure:
    """A figure on its own Agg canvas; fixed margins (a layout engine doubles the render time)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    fig.subplots_adjust(**{"left": 0.1, "right": 0.97, "bottom": 0.1, "top": 0.93, **margins})
    return fig


def _png(fig: Figure, dpi: int) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": "odocov"})
    return buf.getvalue()


def _spread(count: int, at_most: int) -> npt.NDArray[np.intp]:
    """Up to ``at_most`` indices spread evenly over range(count), first and last included."""
    if count <= at_most:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, at_most)).astype(np.intp))


def _ellipse_points(cov_xy: FloatArray, confidence: float, points: int = 73) -> FloatArray:
    """(points, 2) outline of the confidence ellipse of a (2, 2) covariance, centred at 0."""
    e = confidence_ellipse(cov_xy, confidence)
    t = np.linspace(0.0, 2.0 * math.pi, points)
    c, s = math.cos(e.orientation_rad), math.sin(e.orientation_rad)
    u = e.semi_major_m * np.cos(t)
    v = e.semi_minor_m * np.sin(t)
    return np.stack((c * u - s * v, s * u + c * v), axis=1)


def _nice_factor(raw: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above ``raw`` (at least 1)."""
    if not math.isfinite(raw) or raw <= 1.0:
        return 1.0
    exponent = math.floor(math.log10(raw))
    for mantissa in (5.0, 2.0, 1.0):
        if mantissa * 10.0**exponent <= raw:
            return mantissa * 10.0**exponent
    return 10.0**exponent


def _alpha_for(count: int) -> float:
    """Line/marker opacity that keeps overlapping runs readable."""
    return float(np.clip(3.0 / math.sqrt(max(count, 1)), 0.08, 0.9))


def _pin(points: FloatArray, limit: float) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Points clipped into the square [-limit, limit]^2, and which ones were moved."""
    beyond = np.any(~np.isfinite(points) | (np.abs(points) > limit), axis=1)
    pinned = np.clip(np.nan_to_num(points, nan=0.0, posinf=limit, neginf=-limit), -limit, limit)
    return pinned, beyond


def _short(source: str, parts: int = 2, width: int = 48) -> str:
    """The last ``parts`` components of a log's path (what tells runs apart), for a legend."""
    source = printable(source)  # a file name that is not UTF-8 cannot be drawn
    name = "/".join(PurePath(source).parts[-parts:]) or source
    return name if len(name) <= width else "…" + name[-(width - 1) :]


@dataclass(frozen=True)
class _Ellipses:
    """What :func:`_draw_ellipses` drew: the magnification and the colour scale by time."""

    factor: float
    colours: ScalarMappable


def _magnification(xy: FloatArray, semi_major: FloatArray) -> float:
    """A round factor that makes the ellipses along a path metres long visible.

    The typical (median) ellipse is made about 8 % of the path's extent, but the
    largest at most 25 % of it; never below 1 (true scale).
    """
    extent = max(float(np.ptp(xy[:, 0])), float(np.ptp(xy[:, 1])), 1e-3)
    largest, typical = float(np.max(semi_major)), float(np.median(semi_major))
    if not largest > 0:
        return 1.0
    raw = 0.25 * extent / largest
    if typical > 0:
        raw = min(raw, 0.08 * extent / typical)
    return _nice_factor(raw)


def _draw_ellipses(
    ax: Axes,
    xy: FloatArray,
    covs: FloatArray,
    times: FloatArray,
    confidence: float,
    count: int,
) -> _Ellipses:
    """About ``count`` confidence ellipses of C_odo along a track, coloured by time.

    Ellipses too small to see on a path metres long are magnified about their centres
    by a round factor, which the legend states; the colour (by time) tells the legs of
    a path that runs back over itself apart. The last pose always gets its ellipse.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    idx = _spread(xy.shape[0] - 1, count) + 1  # skip the start: C_0 only
    outlines = [_ellipse_points(covs[i, :2, :2], confidence) for i in idx]
    semi_major = np.array([float(np.max(np.hypot(o[:, 0], o[:, 1]))) for o in outlines])
    factor = _magnification(xy, semi_major)
    norm = Normalize(float(times[0]), float(max(times[-1], times[0] + 1e-9)))
    colours = ScalarMappable(norm=norm, cmap="viridis")
    lines = LineCollection(
        [xy[i] + factor * o for i, o in zip(idx, outlines, strict=True)],
        cmap=colours.get_cmap(),
        norm=norm,
        linewidths=1.2,
        label=f"{percent(confidence)} ellipses of C_odo"
        + (f", magnified ×{factor:g}" if factor != 1 else "")
        + ", coloured by time",
        zorder=3,
    )
    lines.set_array(times[idx])
    ax.add_collection(lines)
    return _Ellipses(factor, colours)


def _plan_view(
    ax: Axes, margin: float | None, adjustable: Literal["box", "datalim"] = "datalim"
) -> None:
    """Axes of a path seen from above: x and y in metres at one scale, a light grid."""
    ax.set_aspect("equal", adjustable=adjustable)
    ax.autoscale_view()
    if margin is not None:
        ax.margins(margin)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.4, alpha=0.6)


def _finish_path_axes(fig: Figure, ax: Axes, title: str, colours: ScalarMappable) -> None:
    _plan_view(ax, 0.08)
    ax.set_title(title)
    fig.colorbar(colours, ax=ax, label="time of the ellipse [s]", fraction=0.04, pad=0.02)
    # Below the axes, so that it never covers a trace; labels are never cut.
    ax.legend(
        loc="upper center",
        bbox_to_anchor=(0.5, -0.1),
        ncol=2,
        fontsize="small",
        frameon=False,
    )


def _end_ellipse(
    ax: Axes, centre: FloatArray, cov_xy: FloatArray, confidence: float, factor: float,
    *, colour: str, label: str,
) -> None:  # fmt: skip
    """The ellipse at the end, drawn over the markers so that nothing hides it."""
    outline = centre + factor * _ellipse_points(cov_xy, confidence, points=145)
    ax.plot(outline[:, 0], outline[:, 1], color=colour, lw=1.8, label=label, zorder=6)


def track_figure(
    track_pose: FloatArray,
    track_cov: FloatArray,
    *,
    title: str,
    track_t_s: FloatArray | None = None,
    fixes_xy: FloatArray | None = None,
    confidence: float = 0.95,
    ellipses: int = 12,
) -> Figure:
    """One replayed track with confidence ellipses along it (the paper's Fig. 12), for ``replay``.

    The path is drawn through every pose given (pass the track at full resolution,
    not thinned for a table); the ellipses are about ``ellipses`` of them, coloured by
    time and magnified when they would be too small to see (the legend says by how
    much); the ellipse at the end is drawn in black over the markers; reference fixes
    are drawn where they are.

    Args:
        track_pose: (T, 3) poses along the track, T >= 2.
        track_cov: (T, 3, 3) their covariances.
        title: the figure's title.
        track_t_s: (T,) their times [s]; None: the pose index stands for the time.
        fixes_xy: (M, 2) positions of reference fixes [m] (NaN where unknown), or None.
        confidence: probability of the ellipses.
        ellipses: about how many ellipses along the track.
    """
    if track_pose.shape[0] < 2:
        raise ValueError("a track needs at least two poses")
    times = np.arange(track_pose.shape[0], dtype=np.float64) if track_t_s is None else track_t_s
    fig = _figure(8.0, 6.6, left=0.09, right=0.9, bottom=0.2, top=0.93)
    ax = fig.add_subplot()
    xy = track_pose[:, :2]
    ax.plot(xy[:, 0], xy[:, 1], color=INSIDE, lw=1.4, label="odometry", zorder=2)
    drawn = _draw_ellipses(ax, xy, track_cov, times, confidence, ellipses)
    factor = drawn.factor
    if fixes_xy is not None:
        known = np.all(np.isfinite(fixes_xy), axis=1)
        if np.any(known):
            ax.plot(
                fixes_xy[known, 0], fixes_xy[known, 1], "k+", ms=9, mew=1.4, ls="none",
                label="reference fixes" + (" (true positions)" if factor != 1 else ""),
                zorder=4,
            )  # fmt: skip
    ax.plot(*xy[0], "ko", ms=6, mfc="none", label="start", zorder=5)
    ax.plot(*xy[-1], "k.", ms=5, label="end", zorder=5)
    magnified = f" (×{factor:g})" if factor != 1 else ""
    _end_ellipse(
        ax, xy[-1], track_cov[-1, :2, :2], confidence, factor, colour="k",
        label=f"{percent(confidence)} ellipse at the end{magnified}",
    )  # fmt: skip
    _finish_path_axes(fig, ax, title, drawn.colours)
    return fig


def replay_png(result: Replay, fixes_xy: FloatArray | None = None) -> bytes | None:
    """The track of a replay (:func:`track_figure`) as PNG bytes; None without a track of
    two poses or more."""
    if result.track is None or result.track.pose.shape[0] < 2:
        return None  # a run of no steps has no path to draw
    title = f"{printable(PurePath(result.source).name)}: odometry, {result.method.value} method"
    fig = track_figure(
        result.track.pose, result.track.cov, title=title, track_t_s=result.track_t_s,
        fixes_xy=fixes_xy,
    )  # fmt: skip
    return _png(fig, dpi=120)


def path_figure(
    runs: Sequence[RunCheck],
    *,
    ellipses: int = 12,
    max_tracks: int = 300,
) -> Figure:
    """The odometric path with confidence ellipses along it (the paper's Fig. 12).

    Of the runs with a track, the one with the largest endpoint d2 is drawn with
    its ellipses of C_odo along the path (magnified by a round factor when they would
    be too small to see on a path metres long; the factor is in the legend), its
    reference fixes (drawn at odometry + factor x innovation, so that they sit against
    the magnified ellipses as the real fixes sit against the real ones) and the ellipse
    the endpoint was tested against, C_odo + C_fix (red when the fix is outside); the
    tracks of the other runs are drawn thin behind it.

    Args:
        runs: checked runs; those with a track (``check_run(track_points=...)``) are drawn.
        ellipses: about how many ellipses along the shown run.
        max_tracks: draw at most this many tracks (evenly chosen).

    Raises:
        ValueError: no run has a track.
    """
    from matplotlib.collections import LineCollection

    tracked = [r for r in runs if r.track_pose.shape[0] >= 2]
    if not tracked:
        raise ValueError("no run has a track to draw (check runs with track_points)")
    # The run with the largest endpoint d2 is the one worth a look (the first of equals).
    worst = int(np.argmax([r.d2 for r in tracked]))
    shown = tracked[worst]
    fig = _figure(8.0, 6.6, left=0.09, right=0.9, bottom=0.2, top=0.93)
    ax = fig.add_subplot()
    others = [tracked[i] for i in _spread(len(tracked), max_tracks) if i != worst]
    if others:
        drawn_of = (
            f"{len(others)} of {len(tracked) - 1} drawn"
            if len(others) < len(tracked) - 1
            else f"{len(others)}"
        )
        lines = LineCollection(
            [r.track_pose[:, :2] for r in others],
            colors=OTHERS,
            linewidths=0.8,
            alpha=float(np.clip(6.0 / math.sqrt(len(others)), 0.2, 0.8)),
            label=f"odometry of the other runs ({drawn_of})",
            zorder=1,
        )
        ax.add_collection(lines)
    xy = shown.track_pose[:, :2]
    label = f"odometry of {_short(shown.source)}"
    label += " (largest endpoint d²)" if len(tracked) > 1 else ""
    ax.plot(xy[:, 0], xy[:, 1], color=INSIDE, lw=1.6, label=label, zorder=2)

    drawn = _draw_ellipses(ax, xy, shown.track_cov, shown.track_t_s, shown.confidence, ellipses)
    factor = drawn.factor
    magnified = f" ×{factor:g}" if factor != 1 else ""
    ref = shown.fixes.odometry[:, :2] + factor * shown.fixes.innovation[:, :2]
    ax.plot(
        ref[:-1, 0], ref[:-1, 1], "k+", ms=9, mew=1.4, ls="none",
        label="reference fixes" + (f" (offset from odometry{magnified})" if factor != 1 else ""),
        zorder=4,
    )  # fmt: skip
    end = shown.endpoint
    colour = "k" if end.inside else OUTSIDE
    ax.plot(
        *ref[-1], "+", color=colour, ms=12, mew=2.0, ls="none",
        label="endpoint fix, " + ("inside" if end.inside else "outside"), zorder=7,
    )  # fmt: skip
    ax.plot(*shown.start.pose[:2], "ko", ms=6, mfc="none", label="start", zorder=5)
    _end_ellipse(
        ax, end.odometry[:2], end.cov_test[:2, :2], shown.confidence, factor, colour=colour,
        label=f"{percent(shown.confidence)} ellipse of the endpoint test, C_odo + C_fix{magnified}",
    )  # fmt: skip
    title = f"Odometric path, {shown.method.value} method"
    if len(tracked) > 1:
        title += f" ({len(tracked)} runs)"
    _finish_path_axes(fig, ax, title, drawn.colours)
    return fig


def path_png(
    runs: Sequence[RunCheck],
    *,
    ellipses: int = 12,
    max_tracks: int = 300,
    dpi: int = 120,
) -> bytes:
    """:func:`path_figure` as PNG bytes at ``dpi`` dots per inch."""
    return _png(path_figure(runs, ellipses=ellipses, max_tracks=max_tracks), dpi)


def _whiten(e: FloatArray, s: FloatArray) -> FloatArray:
    """S^-1/2 e for each run: (n, 2) from (n, 2) and (n, 2, 2); inf along zero variance."""
    out = np.empty_like(e)
    for i in range(e.shape[0]):
        values, vectors = np.linalg.eigh(0.5 * (s[i] + s[i].T))
        proj = vectors.T @ e[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            scaled = np.where(values > 0, proj / np.sqrt(np.maximum(values, 0.0)), np.inf)
        scaled = np.where((values <= 0) & (proj == 0), 0.0, scaled)
        if np.all(np.isfinite(scaled)):
            out[i] = vectors @ scaled
        else:  # infinitely far along a direction of zero variance: beyond the axes, toward e
            out[i] = np.where(e[i] == 0.0, 0.0, np.copysign(np.inf, e[i]))
    return out


def _scatter_runs(ax: Axes, pts: FloatArray, inside: npt.NDArray[np.bool_], limit: float) -> None:
    pinned, beyond = _pin(pts, limit)
    n = pts.shape[0]
    size = 36.0 if n <= 20 else (14.0 if n <= 200 else 7.0)
    alpha = 1.0 if n <= 50 else 0.6
    for mask, colour, marker, label in (
        (inside, INSIDE, "o", "inside"),
        (~inside, OUTSIDE, "X", "outside"),
    ):
        keep = mask & ~beyond
        if np.any(mask):
            ax.scatter(
                pinned[keep, 0],
                pinned[keep, 1],
                s=size,
                c=colour,
                marker=marker,
                alpha=alpha,
                linewidths=0,
                label=f"{label} ({int(mask.sum())})",
                zorder=3,
            )
        out = mask & beyond
        if np.any(out):
            ax.scatter(
                pinned[out, 0],
                pinned[out, 1],
                s=size * 1.5,
                facecolors="none",
                edgecolors=colour,
                marker="D",
                label=f"{label}, beyond the axes ({int(out.sum())})",
                zorder=3,
            )
    ax.set_xlim(-limit * 1.02, limit * 1.02)
    ax.set_ylim(-limit * 1.02, limit * 1.02)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.axhline(0.0, color="0.3", lw=0.5)
    ax.axvline(0.0, color="0.3", lw=0.5)


def _limit(pts: FloatArray, floor: float) -> float:
    finite = np.abs(pts[np.all(np.isfinite(pts), axis=1)])
    spread = float(np.quantile(finite, 0.99)) if finite.size else 0.0
    return max(floor, 1.1 * spread, 1e-12)


def endpoints_figure(
    runs: Sequence[RunCheck], *, max_ellipses: int = 100, heading: str | None = None
) -> Figure:
    """Endpoint innovations of all runs against their ellipses (the paper's Figs. 11 and 13).

    Left: e_xy = fix - odometry in millimetres with each run's own confidence ellipse
    of its test covariance S = C_odo + C_fix (thin; at most ``max_ellipses``; red for
    the runs outside, so that each red cross has its red ellipse). No mean ellipse:
    over runs of different paths it would mean nothing. Right: the whitened
    innovations S^-1/2 e_xy against the circle of radius sqrt(chi2_2(p)), where every
    run is tested against the same circle.

    Raises:
        ValueError: no runs.
    """
    from matplotlib.collections import LineCollection

    if not runs:
        raise ValueError("no runs to draw")
    confidence = runs[0].confidence
    ends = [r.endpoint for r in runs]
    e_mm = 1e3 * np.array([f.innovation[:2] for f in ends])
    s_xy = np.array([f.cov_test[:2, :2] for f in ends])
    inside = np.array([f.inside for f in ends], dtype=bool)
    n = len(runs)

    top = 0.93 if heading is None else 0.88
    fig = _figure(11.5, 5.4, left=0.07, right=0.985, wspace=0.2, top=top)
    if heading is not None:
        fig.suptitle(heading, fontsize="medium")
    ax_mm, ax_w = fig.subplots(1, 2)
    chosen = _spread(n, max_ellipses)
    outlines = [1e3 * _ellipse_points(s_xy[i], confidence) for i in chosen]
    alpha = 1.0 if n == 1 else max(_alpha_for(len(outlines)), 0.25)
    for mask, colour, what in (
        (inside[chosen], ELLIPSE, "inside"),
        (~inside[chosen], OUTSIDE, "outside"),
    ):
        drawn = [o for o, keep in zip(outlines, mask, strict=True) if keep]
        if not drawn:
            continue
        many = f"{len(drawn)} runs {what}" if n > 1 else f"the run, {what}"
        if n > 1 and len(outlines) < n:
            many += f", of {len(outlines)} drawn"
        ax_mm.add_collection(
            LineCollection(
                drawn,
                colors=colour,
                linewidths=1.6 if n == 1 else 0.7,
                alpha=alpha,
                label=f"{percent(confidence)} ellipse of C_odo + C_fix ({many})",
                zorder=1,
            )
        )
    reach = float(np.max(np.abs(np.concatenate(outlines))))
    _scatter_runs(ax_mm, e_mm, inside, _limit(e_mm, 1.15 * reach))
    # The sigma method tests against the sigma-point mean of the odometric pose.
    mean = "mean " if runs[0].method is Method.SIGMA else ""
    ax_mm.set_xlabel(f"Δx = x_ref − {mean}x_odo [mm]")
    ax_mm.set_ylabel(f"Δy = y_ref − {mean}y_odo [mm]")
    ax_mm.set_title("Endpoint innovation, each run against its own ellipse")
    ax_mm.legend(loc="upper left", fontsize="small", framealpha=0.85)

    z = _whiten(e_mm * 1e-3, s_xy)
    radius = math.sqrt(chi2_quantile(confidence, DOF_XY))
    t = np.linspace(0.0, 2.0 * math.pi, 145)
    ax_w.plot(
        radius * np.cos(t),
        radius * np.sin(t),
        color="k",
        lw=1.6,
        label=f"{percent(confidence)}: radius √χ²₂ = {radius:.3f}",
        zorder=2,
    )
    _scatter_runs(ax_w, z, inside, _limit(z, 1.3 * radius))
    ax_w.set_xlabel("whitened Δ along x  (S^-1/2 e) [1]")
    ax_w.set_ylabel("whitened Δ along y [1]")
    ax_w.set_title(f"Whitened: {int(inside.sum())} of {n} inside ({percent(float(inside.mean()))})")
    ax_w.legend(loc="upper left", fontsize="small", framealpha=0.85)
    return fig


def endpoints_png(
    runs: Sequence[RunCheck],
    *,
    max_ellipses: int = 100,
    dpi: int = 120,
    heading: str | None = None,
) -> bytes:
    """:func:`endpoints_figure` as PNG bytes at ``dpi`` dots per inch."""
    return _png(endpoints_figure(runs, max_ellipses=max_ellipses, heading=heading), dpi)


def _chi2_2_cdf(x: npt.ArrayLike) -> FloatArray:
    """CDF of the chi-square distribution with 2 dof (the x-y d2): 1 - exp(-x/2)."""
    return np.asarray(-np.expm1(-0.5 * np.asarray(x)), dtype=np.float64)


def _chi2_2_pdf(x: npt.ArrayLike) -> FloatArray:
    """Density of the chi-square distribution with 2 dof: exp(-x/2) / 2."""
    return np.asarray(0.5 * np.exp(-0.5 * np.asarray(x)), dtype=np.float64)


def _chi2_cdf_axes(ax: Axes, lo: float, hi: float, n: int, alpha: float, xlabel: str) -> None:
    """A log-scale axes from ``lo`` to ``hi`` for empirical CDFs of d2: the chi2_2 CDF and,
    for n > 1 runs, its Dvoretzky-Kiefer-Wolfowitz band at 1 - alpha (the empirical CDF of
    n draws lies within eps = sqrt(ln(2 / alpha) / (2 n)) of it everywhere with
    probability at least 1 - alpha), with its scales, limits, labels and title."""
    grid = np.geomspace(lo, hi, 400)
    ax.plot(grid, _chi2_2_cdf(grid), color="k", lw=1.4, label="χ²₂ CDF", zorder=2)
    if n > 1:
        eps = math.sqrt(math.log(2.0 / alpha) / (2.0 * n))
        ax.fill_between(
            grid,
            np.clip(_chi2_2_cdf(grid) - eps, 0, 1),
            np.clip(_chi2_2_cdf(grid) + eps, 0, 1),
            color="k",
            alpha=0.1,
            lw=0,
            label=f"{percent(1 - alpha)} band for {n} runs (Dvoretzky–Kiefer–Wolfowitz)",
        )
    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of runs with d² ≤ value")
    ax.set_title("Empirical CDF against χ² with 2 dof")
    ax.grid(True, lw=0.3, alpha=0.5)


def _ecdf(values: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Step points (x, F) of the empirical CDF over all values (inf counts, off the axis)."""
    n = values.shape[0]
    x = np.sort(values[np.isfinite(values)])
    f = np.arange(1, x.shape[0] + 1) / n
    return x, f


def d2_png(runs: Sequence[RunCheck], *, alpha: float = 0.05, dpi: int = 120) -> bytes:
    """The endpoint d2 of all runs against the chi-square distribution with 2 dof.

    Left: the empirical CDF of the endpoint d2 (and of the d2 at every compared fix,
    when runs have more than one) against the chi2_2 CDF, with the Dvoretzky-Kiefer-
    Wolfowitz band (where the empirical CDF of n draws from chi2_2 lies) at
    1 - ``alpha`` for n runs, on a logarithmic d2 axis. Right: the histogram of the
    endpoint d2 (a rug of the values for fewer than 20 runs) against the chi2_2
    density; values beyond the axis are counted.

    Raises:
        ValueError: no runs.
    """
    if not runs:
        raise ValueError("no runs to draw")
    confidence = runs[0].confidence
    d2 = np.array([r.d2 for r in runs], dtype=np.float64)
    all_d2 = np.concatenate([r.fixes.d2 for r in runs])
    n = d2.shape[0]
    threshold = chi2_quantile(confidence, DOF_XY)
    finite = d2[np.isfinite(d2)]
    anees = float(np.mean(d2))

    fig = _figure(11.5, 5.6, left=0.065, right=0.985, bottom=0.25, top=0.93, wspace=0.16)
    ax_cdf, ax_pdf = fig.subplots(1, 2)

    positive = finite[finite > 0]
    lo = min(1e-3, float(positive.min()) * 0.5) if positive.size else 1e-3
    hi = max(chi2_quantile(0.999, DOF_XY) * 1.3, float(finite.max()) * 1.5 if finite.size else 0.0)
    _chi2_cdf_axes(ax_cdf, lo, hi, n, alpha, "d² (x–y, squared Mahalanobis distance) [1]")
    if all_d2.shape[0] > n:
        x_all, f_all = _ecdf(all_d2)
        ax_cdf.step(
            np.maximum(np.concatenate(([lo], x_all)), lo),
            np.concatenate(([0.0], f_all)),
            where="post",
            color=OTHERS,
            lw=1.0,
            ls="--",
            label=f"all {all_d2.shape[0]} compared fixes",
        )
    x_end, f_end = _ecdf(d2)
    ax_cdf.step(
        np.maximum(np.concatenate(([lo], x_end, [hi])), lo),
        np.concatenate(([0.0], f_end, [f_end[-1] if f_end.size else 0.0])),
        where="post",
        color=INSIDE,
        lw=1.6,
        label=f"endpoints ({n} run{'s' if n > 1 else ''})",
        zorder=3,
    )
    if n <= 20:
        ax_cdf.plot(np.maximum(x_end, lo), f_end, "o", color=INSIDE, ms=4, zorder=3)
    ax_cdf.axvline(
        threshold, color=OUTSIDE, ls=":", lw=1.2, label=f"χ²₂({confidence:g}) = {threshold:.3f}"
    )
    below = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.13), "ncol": 2, "frameon": False}
    ax_cdf.legend(fontsize="small", **below)  # below the axes: never over a curve

    top = max(1.6 * threshold, 1.05 * float(np.quantile(finite, 0.99)) if finite.size else 0.0)
    x_pdf = np.linspace(0.0, top, 300)
    ax_pdf.plot(x_pdf, _chi2_2_pdf(x_pdf), color="k", lw=1.4, label="χ²₂ density", zorder=2)
    over = int(np.count_nonzero(~(d2 <= top)))
    shown = d2[d2 <= top]
    heights = np.zeros(0)
    if n >= 20:
        bins = int(np.clip(math.sqrt(n) * 1.5, 10, 60))
        heights, _, _ = ax_pdf.hist(
            shown,
            bins=np.linspace(0.0, top, bins + 1),
            weights=np.full(shown.shape[0], 1.0 / (n * top / bins)),
            color=INSIDE,
            alpha=0.55,
            label="endpoints (density)",
            zorder=1,
        )
    else:
        inside = shown <= threshold
        for mask, colour, label in ((inside, INSIDE, "inside"), (~inside, OUTSIDE, "outside")):
            if np.any(mask):
                ax_pdf.vlines(
                    shown[mask],
                    -0.03,
                    0.03,
                    colors=colour,
                    linewidths=2,
                    label=f"endpoint d², {label} ({int(mask.sum())})",
                )
    ax_pdf.axvline(
        threshold, color=OUTSIDE, ls=":", lw=1.2,
        label=f"{percent(confidence)} limit χ²₂({confidence:g}) = {threshold:.3f}",
    )  # fmt: skip
    ax_pdf.set_xlim(0.0, top)
    # The whole density (its peak is 1/2 at 0) and the whole histogram, whichever is taller.
    peak = float(np.max(heights)) if heights.size else 0.0
    ax_pdf.set_ylim(-0.03 if n < 20 else 0.0, 1.08 * max(peak, float(_chi2_2_pdf(0.0))))
    ax_pdf.set_xlabel("d² (x–y) [1]")
    ax_pdf.set_ylabel("density [1]")
    anees_text = "inf" if not math.isfinite(anees) else f"{anees:.3g}"
    title = f"Endpoint d²: ANEES = {anees_text} (expected 2)"
    ax_pdf.set_title(title)
    if over:
        ax_pdf.text(
            0.98,
            0.6,
            f"{over} run{'s' if over > 1 else ''} beyond d² = {top:.3g} →",
            transform=ax_pdf.transAxes,
            ha="right",
            fontsize="small",
            color=OUTSIDE,
        )
    ax_pdf.grid(True, lw=0.3, alpha=0.5)
    ax_pdf.legend(fontsize="small", **below)
    return _png(fig, dpi)


# --- odocov calibrate ----------------------------------------------------------------


def d2_change_png(
    before: Sequence[RunCheck], after: Sequence[RunCheck], *, alpha: float = 0.05, dpi: int = 120
) -> bytes:
    """Each run's endpoint d2 before and after calibration, and their distributions.

    Left: the d2 of every run with the input params (grey) and with the calibrated
    params (blue inside, red outside its ellipse), joined by a line, against the limit
    chi2_2(p), on a logarithmic axis. Right: the empirical CDFs of both against the chi2_2
    CDF with the Dvoretzky-Kiefer-Wolfowitz band for n runs.

    Args:
        before: the runs checked with the input params.
        after: the same runs, in the same order, checked with the calibrated params.
        alpha: 1 - the confidence of that band.
        dpi: resolution of the PNG.

    Raises:
        ValueError: no runs, or the two lists differ in length.
    """
    from matplotlib.ticker import MaxNLocator

    if not before or len(before) != len(after):
        raise ValueError("before and after need the same runs, at least one")
    confidence = before[0].confidence
    threshold = chi2_quantile(confidence, DOF_XY)
    d2_in = np.array([r.d2 for r in before], dtype=np.float64)
    d2_out = np.array([r.d2 for r in after], dtype=np.float64)
    n = d2_in.shape[0]
    both = np.concatenate((d2_in, d2_out))
    finite = both[np.isfinite(both) & (both > 0)]
    lo = min(1e-2, float(finite.min()) * 0.5) if finite.size else 1e-2
    hi = max(threshold * 3.0, float(finite.max()) * 2.0 if finite.size else 0.0)
    # The runs' panel gets a third of its height above the data for its legend (log scale).
    top = lo * (hi / lo) ** 1.5

    fig = _figure(11.5, 5.6, left=0.065, right=0.985, bottom=0.25, top=0.89, wspace=0.18)
    ax_runs, ax_cdf = fig.subplots(1, 2)
    x = np.arange(1, n + 1)
    shown_in = np.clip(np.nan_to_num(d2_in, posinf=hi), lo, hi)
    shown_out = np.clip(np.nan_to_num(d2_out, posinf=hi), lo, hi)
    ax_runs.vlines(
        x,
        np.minimum(shown_in, shown_out),
        np.maximum(shown_in, shown_out),
        colors=OTHERS,
        linewidths=0.8,
        alpha=0.7,
        zorder=1,
    )
    size = 30.0 if n <= 30 else (14.0 if n <= 200 else 6.0)
    inside_in = int(np.count_nonzero(d2_in <= threshold))
    ax_runs.scatter(
        x,
        shown_in,
        s=size,
        facecolors="none",
        edgecolors="0.35",
        zorder=2,
        label=f"input params: {inside_in} of {n} inside",
    )
    inside = d2_out <= threshold
    for mask, colour, marker, word in (
        (inside, INSIDE, "o", "inside"),
        (~inside, OUTSIDE, "X", "outside"),
    ):
        if np.any(mask):
            ax_runs.scatter(
                x[mask],
                shown_out[mask],
                s=size,
                c=colour,
                marker=marker,
                linewidths=0,
                zorder=3,
                label=f"calibrated params: {int(mask.sum())} of {n} {word}",
            )
    ax_runs.axhline(
        threshold,
        color=OUTSIDE,
        ls=":",
        lw=1.2,
        label=f"limit χ²₂({confidence:g}) = {threshold:.3f}",
    )
    ax_runs.set_yscale("log")
    ax_runs.set_ylim(lo, top)
    ax_runs.set_xlim(0.3, n + 0.7)
    ax_runs.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax_runs.set_xlabel("run (input order)")
    ax_runs.set_ylabel("endpoint d² (x–y) [1]")
    ax_runs.set_title("Endpoint d² of each run, before and after")
    ax_runs.grid(True, axis="y", lw=0.3, alpha=0.5)
    ax_runs.legend(loc="upper left", fontsize="small", framealpha=0.85)

    _chi2_cdf_axes(ax_cdf, lo, hi, n, alpha, "endpoint d² (x–y) [1]")
    for values, colour, style, label in (
        (d2_in, "0.35", "--", "input params"),
        (d2_out, INSIDE, "-", "calibrated params"),
    ):
        xs, fs = _ecdf(values)
        ax_cdf.step(
            np.maximum(np.concatenate(([lo], xs, [hi])), lo),
            np.concatenate(([0.0], fs, [fs[-1] if fs.size else 0.0])),
            where="post",
            color=colour,
            ls=style,
            lw=1.6,
            label=label,
            zorder=3,
        )
    ax_cdf.axvline(threshold, color=OUTSIDE, ls=":", lw=1.2)
    below = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.13), "ncol": 2, "frameon": False}
    ax_cdf.legend(fontsize="small", **below)  # below the axes: never over a curve
    fig.suptitle(
        "The calibration runs themselves (in-sample): held-out runs tell the coverage",
        fontsize="medium",
    )
    return _png(fig, dpi)


def profile_png(
    curves: Sequence[tuple[str, FloatArray, float, float, float, float]],
    *,
    confidence: float = 0.95,
    dpi: int = 120,
) -> bytes:
    """The profile likelihood of each model variance, with its estimate and interval.

    Args:
        curves: per variance (axis label, (2, P) values and deviances 2 (l_max - l_p),
            estimate, interval lower and upper end, the input's value).
        confidence: of the intervals (the deviance limit chi2_1(confidence)).
        dpi: resolution of the PNG.

    Raises:
        ValueError: no curves.
    """
    if not curves:
        raise ValueError("no profile to draw")
    limit = chi2_quantile(confidence, 1)
    fig = _figure(
        5.2 * len(curves),
        4.4,
        left=0.1 / len(curves) + 0.02,
        right=0.985,
        bottom=0.14,
        top=0.86,
        wspace=0.25,
    )
    axes = fig.subplots(1, len(curves), squeeze=False)[0]
    for ax, (label, profile, value, lower, upper, prior) in zip(axes, curves, strict=True):
        t, dev = profile
        top = max(2.5 * limit, 1.0)
        ax.plot(t, np.minimum(dev, top * 1.1), color=INSIDE, lw=1.6, label="profile deviance")
        ax.axhline(limit, color=OUTSIDE, ls=":", lw=1.2, label=f"χ²₁({confidence:g}) = {limit:.2f}")
        ax.axvline(value, color="k", lw=1.2, label=f"estimate {value:.3g}")
        ends = [v for v in (lower, upper) if math.isfinite(v)]
        for i, v in enumerate(ends):
            ax.axvline(
                v,
                color=OUTSIDE,
                ls="--",
                lw=1.0,
                label=f"{percent(confidence)} interval" if i == 0 else None,
            )
        if math.isfinite(prior) and t[0] <= prior <= t[-1]:
            ax.axvline(prior, color=OTHERS, ls="-.", lw=1.2, label=f"input {prior:.3g}")
        elif math.isfinite(prior):  # off the axis: named, not drawn
            side = "left" if prior < t[0] else "right"
            ax.plot([], [], " ", label=f"input {prior:.3g} (off the axis, {side})")
        ax.set_ylim(0.0, top)
        ax.set_xlim(float(t[0]), float(t[-1]))
        ax.set_xlabel(label)
        ax.set_ylabel("2 (max log L − profile log L) [1]")
        upper_text = f"{upper:.2g}" if math.isfinite(upper) else "∞"
        name = label.split(":", 1)[0]
        ax.set_title(
            f"{name} = {value:.3g}, {percent(confidence)} interval {lower:.2g} to {upper_text}",
            fontsize="medium",
        )
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.legend(loc="upper center", fontsize="small", framealpha=0.85)
    fig.suptitle("Model variances: profile likelihood of the stacked runs", fontsize="medium")
    return _png(fig, dpi)


def umbmark_png(before: Umbmark, after: Umbmark | None = None, *, dpi: int = 120) -> bytes:
    """UMBmark: the return errors of the squares driven each way, and their centres of gravity.

    Errors are reference minus odometry at the end of each square, in the start frame (x
    along the start heading), in millimetres; with ``after``, the same squares' errors with
    the calibrated params are drawn hollow beside them.
    """
    fig = _figure(7.2, 6.4, left=0.13, right=0.97, bottom=0.1, top=0.9)
    ax = fig.add_subplot()
    styles = (("clockwise", "tab:purple", "s"), ("counter-clockwise", "tab:green", "o"))
    for summary, filled, stage in ((before, True, "input params"), (after, False, "calibrated")):
        if summary is None:
            continue
        groups = (
            (summary.clockwise, summary.centre_cw),
            (summary.counter_clockwise, summary.centre_ccw),
        )
        for (name, colour, marker), (squares, centre) in zip(styles, groups, strict=True):
            if not squares:
                continue
            e = 1e3 * np.array([s.error for s in squares])
            ax.scatter(
                e[:, 0],
                e[:, 1],
                s=36,
                marker=marker,
                alpha=0.8 if filled else 0.9,
                facecolors=colour if filled else "none",
                edgecolors=colour,
                label=f"{name}, {stage} ({len(squares)})",
                zorder=3,
            )
            if centre is not None:
                c = 1e3 * np.asarray(centre)
                ax.plot(
                    c[0],
                    c[1],
                    marker="P",
                    ms=13 if filled else 10,
                    mew=1.2,
                    mfc=colour if filled else "white",
                    mec="k" if filled else colour,
                    ls="none",
                    zorder=4,
                )
    centres = "centres of gravity" + (", input params" if after is not None else "")
    ax.plot([], [], marker="P", ms=10, mfc="0.6", mec="k", ls="none", label=centres)
    if after is not None:
        ax.plot(
            [],
            [],
            marker="P",
            ms=9,
            mfc="white",
            mec="0.4",
            ls="none",
            label="centres of gravity, calibrated",
        )
    ax.axhline(0.0, color="0.3", lw=0.5)
    ax.axvline(0.0, color="0.3", lw=0.5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.15)
    ax.set_xlabel("ε_x = x_ref − x_odo, along the start heading [mm]")
    ax.set_ylabel("ε_y = y_ref − y_odo, to its left [mm]")
    title = f"UMBmark: return errors of {before.side_m:.2f} m squares"
    title += f"\nE_max,syst = {1e3 * before.e_max_syst_m:.3g} mm with the input params"
    if after is not None:
        title += f", {1e3 * after.e_max_syst_m:.3g} mm calibrated"
    ax.set_title(title, fontsize="medium")
    ax.grid(True, lw=0.4, alpha=0.6)
    ax.legend(loc="best", fontsize="small", framealpha=0.85)
    return _png(fig, dpi)
