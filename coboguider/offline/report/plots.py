"""Plots of a recording (matplotlib, Agg backend: no display needed), in the shared style
(:mod:`coboguider.offline.report.style`).

:func:`plot_distance`: over the time from the start of the recording (s), the distance to the
nearest link with the threatening pair's ``d_ha``, the PSD and PDD lines (and the paper's
TCP-only distance when known); the level as a colour strip (CLEAR green, WARN amber, STOP red,
a fail-safe STOP -- input or start-up, not proximity -- striped) with its legend; below, the
speed of each tracked body part. :func:`plot_series` draws the same from arrays, e.g. a long
replay's :class:`SeriesEnvelope`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from coboguider.core.reasons import UNRECORDED, Reason, is_fail_safe
from coboguider.core.state import Level
from coboguider.io.traces import read_body_traces
from coboguider.offline.report.figures import new_figure, save_figure
from coboguider.offline.report.style import FAIL_SAFE_HATCH, level_rgb01, line_style
from coboguider.recording import read_assessments, read_recording

FIGSIZE_IN = (10.0, 6.0)
UNTOLD_STOPS = "STOP (reason kinds not recorded: proximity and fail-safe not told apart)"
"""The STOP legend of a recording made before the reasons' kinds were recorded."""
MIN_SPEED_AXIS_M_S = 0.1
"""Smallest top of the speed axis, m/s (a still hand does not draw an axis of 1e-13)."""


@dataclass(frozen=True)
class DistancePlot:
    """Where things are in the written PNG (pixels, origin top-left).

    Attributes:
        path: the PNG.
        size_px: (width, height).
        band_px: level band box (left, top, right, bottom).
        t_range_s: times at the band's left and right edges, s from the start of the run.
        t0_s: the run's first time on its own clock, s (``x_of`` takes times on that clock).
        legend: every legend label of the figure.
    """

    path: Path
    size_px: tuple[int, int]
    band_px: tuple[float, float, float, float]
    t_range_s: tuple[float, float]
    t0_s: float
    legend: tuple[str, ...]

    def x_of(self, t_s: float) -> float:
        """Pixel column of time ``t_s`` on the time axes."""
        left, _, right, _ = self.band_px
        t0, t1 = self.t_range_s
        return left + (t_s - self.t0_s - t0) / (t1 - t0) * (right - left)


@dataclass(frozen=True)
class DistanceSeries:
    """What :func:`plot_series` draws.

    Attributes:
        t: step times, s, (T,).
        nearest: distance to the nearest link, m, NaN where no data, (T,).
        level: :class:`~coboguider.core.state.Level` values, (T,).
        speeds: body part -> (times s, speed m/s).
        d_ha: the threatening pair's activation distance, m, NaN where none, (T,) or None.
        fail_safe: True where a STOP is fail-safe (input or start-up), (T,) or None.
        tcp_nearest: the paper's TCP-only distance, m, (T,) or None.
        kinds_recorded: False for an ``assessment.csv`` made before the reasons' kinds were
            recorded: its STOPs are drawn as one (proximity and fail-safe not told apart).
    """

    t: np.ndarray
    nearest: np.ndarray
    level: np.ndarray
    speeds: dict[str, tuple[np.ndarray, np.ndarray]]
    d_ha: np.ndarray | None = None
    fail_safe: np.ndarray | None = None
    tcp_nearest: np.ndarray | None = None
    kinds_recorded: bool = True


def fail_safe_stops(levels: np.ndarray, reasons: Sequence[Reason]) -> np.ndarray:
    """True where the level is STOP for a fail-safe reason (by the reason's kind)."""
    return (np.asarray(levels) == Level.STOP) & np.array([is_fail_safe(r.kind) for r in reasons], dtype=bool)


class SeriesEnvelope:
    """A long run's series in at most ``points`` buckets of consecutive steps, kept while the
    run streams (memory does not grow with it): per bucket the smallest distance, the highest
    level and the largest speed of each body part, so no close call or STOP is hidden.

    Args:
        t0_s, period_s, steps: the run's time base (first time s, period s, number of steps).
        body_names: the body parts whose speeds are kept.
        points: most buckets.
    """

    def __init__(self, t0_s: float, period_s: float, steps: int, body_names: tuple[str, ...], points: int = 4000):
        self._per_bucket = max(1, -(-steps // points))
        n = -(-steps // self._per_bucket)
        self._t = t0_s + np.arange(n) * self._per_bucket * period_s
        self._nearest = np.full(n, np.nan)
        self._level = np.zeros(n, dtype=int)
        self._speeds = np.full((n, len(body_names)), np.nan)
        self._d_ha = np.full(n, np.nan)
        self._tcp = np.full(n, np.nan)
        self._fail_safe = np.zeros(n, dtype=bool)
        self._names = body_names
        self._done = 0

    def add(
        self,
        nearest_m: np.ndarray,
        level: np.ndarray,
        speeds_m_s: np.ndarray,
        *,
        d_ha_m: np.ndarray | None = None,
        fail_safe: np.ndarray | None = None,
        tcp_nearest_m: np.ndarray | None = None,
    ) -> None:
        """The next steps: nearest distance (m, NaN: no data), level, speed per body (m/s,
        (T, bodies)); optionally the threatening pair's ``d_ha`` (m, smallest per bucket),
        fail-safe STOP flags (any per bucket) and the TCP-only distance (m, smallest)."""
        bucket = (self._done + np.arange(len(nearest_m))) // self._per_bucket
        self._done += len(nearest_m)
        np.fmin.at(self._nearest, bucket, nearest_m)
        np.maximum.at(self._level, bucket, level)
        for j in range(len(self._names)):
            np.fmax.at(self._speeds[:, j], bucket, speeds_m_s[:, j])
        if d_ha_m is not None:
            np.fmin.at(self._d_ha, bucket, d_ha_m)
        if fail_safe is not None:
            np.logical_or.at(self._fail_safe, bucket, fail_safe)
        if tcp_nearest_m is not None:
            np.fmin.at(self._tcp, bucket, tcp_nearest_m)

    def series(self) -> DistanceSeries:
        return DistanceSeries(
            self._t,
            self._nearest,
            self._level,
            {name: (self._t, self._speeds[:, j]) for j, name in enumerate(self._names)},
            self._d_ha,
            self._fail_safe & (self._level == Level.STOP),
            self._tcp if np.isfinite(self._tcp).any() else None,
        )


def plot_distance(
    recording_dir: str | Path,
    out_png: str | Path,
    *,
    psd_m: float,
    pdd_m: float,
    assessment_csv: str | Path | None = None,
    bodies_csv: str | Path | None = None,
) -> DistancePlot:
    """Plot distance to the nearest link (m) over time (s), PSD and PDD lines, level band and
    body-part speeds (m/s) of a recording; write ``out_png`` (1000 x 600 px).

    ``assessment_csv`` / ``bodies_csv`` read those files instead of the recording's own;
    ``recording_dir`` may then be None. (A replay plots its run while it streams, see
    :class:`SeriesEnvelope`.)
    """
    if assessment_csv is None:
        rec = read_recording(recording_dir)
        table, bodies = rec.assessments, rec.bodies
    else:
        table = read_assessments(assessment_csv)
        bodies = read_body_traces(bodies_csv) if bodies_csv is not None else {}
    nearest = np.nanmin(table.distances.reshape(len(table.t), -1), axis=1, initial=np.inf)
    nearest[~np.isfinite(nearest)] = np.nan
    speeds = {name: (body.t, np.linalg.norm(body.velocity, axis=1)) for name, body in bodies.items()}
    series = DistanceSeries(
        table.t,
        nearest,
        table.level,
        speeds,
        table.d_ha,
        fail_safe_stops(table.level, table.reason),
        kinds_recorded=all(r.kind != UNRECORDED for r in table.reason),
    )
    return plot_series(series, out_png, psd_m=psd_m, pdd_m=pdd_m)


def _line(ax, t, y, name: str, label: str | None = None) -> None:
    ax.plot(t, y, **line_style(name, label))


def plot_series(series: DistanceSeries, out_png: str | Path, *, psd_m: float, pdd_m: float) -> DistancePlot:
    """Write the distance plot of ``series`` (see :func:`plot_distance`)."""
    t0 = float(series.t[0])
    t = series.t - t0
    fig = new_figure(FIGSIZE_IN)
    grid = fig.add_gridspec(3, 1, height_ratios=(3.0, 0.35, 1.6))
    ax_d = fig.add_subplot(grid[0])
    ax_band = fig.add_subplot(grid[1], sharex=ax_d)
    ax_v = fig.add_subplot(grid[2], sharex=ax_d)
    _line(ax_d, t, series.nearest, "distance")
    if series.tcp_nearest is not None:
        _line(ax_d, t, series.tcp_nearest, "tcp_distance")
    if series.d_ha is not None:
        _line(ax_d, t, series.d_ha, "d_ha", "d_ha of the threatening pair (HPF boundary)")
    _line(ax_d, t[[0, -1]], [psd_m, psd_m], "psd", f"PSD {psd_m:.2f} m (stop boundary)")
    _line(ax_d, t[[0, -1]], [pdd_m, pdd_m], "pdd", f"PDD {pdd_m:.2f} m")
    finite = series.nearest[np.isfinite(series.nearest)]
    top = max(pdd_m, float(np.percentile(finite, 99)) if finite.size else pdd_m) * 1.15
    ax_d.set_ylim(0.0, top)
    ax_d.set_ylabel("distance, m")
    ax_d.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    colours = ListedColormap([level_rgb01(lv) for lv in Level])
    edges = np.append(t, t[-1] + (t[-1] - t[-2] if len(t) > 1 else 1.0))
    ax_band.pcolormesh(
        edges,
        [0, 1],
        series.level[None, :].astype(float),
        cmap=colours,
        vmin=-0.5,
        vmax=len(Level) - 0.5,
        shading="flat",
        rasterized=True,
    )
    if series.fail_safe is not None and series.fail_safe.any():
        mask = np.append(series.fail_safe, series.fail_safe[-1])
        ax_band.fill_between(
            edges,
            0,
            1,
            where=mask,
            step="post",
            facecolor="none",
            edgecolor="white",
            hatch=FAIL_SAFE_HATCH,
            linewidth=0.0,
        )
    ax_band.set_yticks([])
    ax_band.grid(False)
    ax_band.set_ylabel("level", rotation=0, ha="right", va="center")
    patches = [
        Patch(facecolor=level_rgb01(Level.CLEAR), label="CLEAR"),
        Patch(facecolor=level_rgb01(Level.WARN), label="WARN"),
        Patch(facecolor=level_rgb01(Level.STOP), label="STOP, proximity"),
        Patch(
            facecolor=level_rgb01(Level.STOP),
            edgecolor="white",
            hatch=FAIL_SAFE_HATCH,
            label="STOP, fail-safe (input / start-up)",
        ),
    ]
    if not series.kinds_recorded:
        patches[2:] = [Patch(facecolor=level_rgb01(Level.STOP), label=UNTOLD_STOPS)]
    ax_band.legend(handles=patches, loc="upper left", bbox_to_anchor=(1.01, 1.6), borderaxespad=0.0)
    peak = 0.0
    for name, (t_speed, speed) in series.speeds.items():
        ax_v.plot(t_speed - t0, speed, lw=1.0, label=f"{name} speed")
        if np.isfinite(speed).any():
            peak = max(peak, float(np.nanmax(speed)))
    ax_v.set_ylim(0.0, max(MIN_SPEED_AXIS_M_S, 1.1 * peak))
    ax_v.set_ylabel("speed, m/s")
    ax_v.set_xlabel("time from the start, s")
    if series.speeds:
        ax_v.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax_d.set_xlim(edges[0], edges[-1])
    for ax in (ax_d, ax_band):
        ax.tick_params(labelbottom=False)
    fig.canvas.draw()
    box = ax_band.get_window_extent()
    height = fig.bbox.height
    legends = [legend for ax in (ax_d, ax_band, ax_v) if (legend := ax.get_legend()) is not None]
    labels = tuple(text.get_text() for legend in legends for text in legend.get_texts())
    size = (int(round(fig.bbox.width)), int(round(height)))
    out = save_figure(fig, out_png)
    return DistancePlot(
        out, size, (box.x0, height - box.y1, box.x1, height - box.y0), (float(edges[0]), float(edges[-1])), t0, labels
    )
