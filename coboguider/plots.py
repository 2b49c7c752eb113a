"""Plots of a recording (matplotlib, Agg backend: no display needed).

:func:`plot_distance`: distance to the nearest link over time with the PSD and PDD lines,
the level as a colour band (CLEAR green, WARN amber, STOP red, the viewer's colours) and,
below, the speed of each tracked body part. :func:`plot_series` draws the same from arrays,
e.g. a long replay's :class:`SeriesEnvelope`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from coboguider.state import Level  # noqa: E402
from coboguider.viewer import LEVEL_RGB  # noqa: E402
from coboguider.io.traces import read_body_traces  # noqa: E402
from coboguider.viewer.recording import read_assessments, read_recording  # noqa: E402

FIGSIZE_IN = (10.0, 6.0)
DPI = 100


@dataclass(frozen=True)
class DistancePlot:
    """Where things are in the written PNG (pixels, origin top-left).

    Attributes:
        path: the PNG.
        size_px: (width, height).
        band_px: level band box (left, top, right, bottom).
        t_range_s: times at the band's left and right edges, s.
    """

    path: Path
    size_px: tuple[int, int]
    band_px: tuple[float, float, float, float]
    t_range_s: tuple[float, float]

    def x_of(self, t_s: float) -> float:
        """Pixel column of time ``t_s`` on the time axes."""
        left, _, right, _ = self.band_px
        t0, t1 = self.t_range_s
        return left + (t_s - t0) / (t1 - t0) * (right - left)


@dataclass(frozen=True)
class DistanceSeries:
    """What :func:`plot_series` draws.

    Attributes:
        t: step times, s, (T,).
        nearest: distance to the nearest link, m, NaN where no data, (T,).
        level: :class:`~coboguider.state.Level` values, (T,).
        speeds: body part -> (times s, speed m/s).
    """

    t: np.ndarray
    nearest: np.ndarray
    level: np.ndarray
    speeds: dict[str, tuple[np.ndarray, np.ndarray]]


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
        self._names = body_names
        self._done = 0

    def add(self, nearest_m: np.ndarray, level: np.ndarray, speeds_m_s: np.ndarray) -> None:
        """The next steps: nearest distance (m, NaN: no data), level, speed per body (m/s, (T, bodies))."""
        bucket = (self._done + np.arange(len(nearest_m))) // self._per_bucket
        self._done += len(nearest_m)
        np.fmin.at(self._nearest, bucket, nearest_m)
        np.maximum.at(self._level, bucket, level)
        for j in range(len(self._names)):
            np.fmax.at(self._speeds[:, j], bucket, speeds_m_s[:, j])

    def series(self) -> DistanceSeries:
        return DistanceSeries(self._t, self._nearest, self._level,
                              {name: (self._t, self._speeds[:, j]) for j, name in enumerate(self._names)})


def plot_distance(recording_dir: str | Path, out_png: str | Path, *, psd_m: float, pdd_m: float,
                  assessment_csv: str | Path | None = None, bodies_csv: str | Path | None = None) -> DistancePlot:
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
    return plot_series(DistanceSeries(table.t, nearest, table.level, speeds), out_png, psd_m=psd_m, pdd_m=pdd_m)


def plot_series(series: DistanceSeries, out_png: str | Path, *, psd_m: float, pdd_m: float) -> DistancePlot:
    """Write the distance plot of ``series`` (see :func:`plot_distance`)."""
    t, nearest = series.t, series.nearest
    fig = plt.figure(figsize=FIGSIZE_IN, dpi=DPI)
    grid = fig.add_gridspec(3, 1, height_ratios=(3.0, 0.35, 1.6), hspace=0.12)
    ax_d = fig.add_subplot(grid[0])
    ax_band = fig.add_subplot(grid[1], sharex=ax_d)
    ax_v = fig.add_subplot(grid[2], sharex=ax_d)
    ax_d.plot(t, nearest, color="black", lw=1.2, label="distance to nearest link")
    ax_d.axhline(psd_m, color=np.array(LEVEL_RGB[Level.STOP]) / 255, ls="--", label=f"PSD {psd_m:.2f} m")
    ax_d.axhline(pdd_m, color="0.4", ls=":", label=f"PDD {pdd_m:.2f} m")
    ax_d.set_ylabel("distance, m")
    ax_d.legend(loc="upper right", fontsize=8)
    ax_d.grid(alpha=0.3)
    colours = ListedColormap([np.array(LEVEL_RGB[lv]) / 255 for lv in Level])
    edges = np.append(t, t[-1] + (t[-1] - t[-2] if len(t) > 1 else 1.0))
    ax_band.pcolormesh(edges, [0, 1], series.level[None, :].astype(float), cmap=colours,
                       vmin=-0.5, vmax=len(Level) - 0.5, shading="flat", rasterized=True)
    ax_band.set_yticks([])
    ax_band.set_ylabel("level", rotation=0, ha="right", va="center")
    for name, (t_speed, speed) in series.speeds.items():
        ax_v.plot(t_speed, speed, lw=1.0, label=f"{name} speed")
    ax_v.set_ylabel("speed, m/s")
    ax_v.set_xlabel("time, s")
    ax_v.legend(loc="upper right", fontsize=8)
    ax_v.grid(alpha=0.3)
    ax_d.set_xlim(edges[0], edges[-1])
    for ax in (ax_d, ax_band):
        ax.tick_params(labelbottom=False)
    fig.canvas.draw()
    box = ax_band.get_window_extent()
    height = fig.bbox.height
    out = Path(out_png)
    fig.savefig(out, dpi=DPI)
    size = (int(round(fig.bbox.width)), int(round(height)))
    plt.close(fig)
    return DistancePlot(out, size, (box.x0, height - box.y1, box.x1, height - box.y0),
                        (float(edges[0]), float(edges[-1])))
