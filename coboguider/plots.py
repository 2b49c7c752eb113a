"""Plots of a recording (matplotlib, Agg backend: no display needed).

:func:`plot_distance`: distance to the nearest link over time with the PSD and PDD lines,
the level as a colour band (CLEAR green, WARN amber, STOP red, the viewer's colours) and,
below, the speed of each tracked body part.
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


def plot_distance(recording_dir: str | Path, out_png: str | Path, *, psd_m: float, pdd_m: float,
                  assessment_csv: str | Path | None = None, bodies_csv: str | Path | None = None) -> DistancePlot:
    """Plot distance to the nearest link (m) over time (s), PSD and PDD lines, level band and
    body-part speeds (m/s) of a recording; write ``out_png`` (1000 x 600 px).

    ``assessment_csv`` / ``bodies_csv`` read those files instead of the recording's own (a
    replay writes its ``assessment.csv`` to another folder); ``recording_dir`` may then be None.
    """
    if assessment_csv is None:
        rec = read_recording(recording_dir)
        table, bodies = rec.assessments, rec.bodies
    else:
        table = read_assessments(assessment_csv)
        bodies = read_body_traces(bodies_csv) if bodies_csv is not None else {}
    t = table.t
    nearest = np.nanmin(table.distances.reshape(len(t), -1), axis=1, initial=np.inf)
    nearest[~np.isfinite(nearest)] = np.nan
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
    ax_band.pcolormesh(edges, [0, 1], table.level[None, :].astype(float), cmap=colours,
                       vmin=-0.5, vmax=len(Level) - 0.5, shading="flat", rasterized=True)
    ax_band.set_yticks([])
    ax_band.set_ylabel("level", rotation=0, ha="right", va="center")
    for name, body in bodies.items():
        ax_v.plot(body.t, np.linalg.norm(body.velocity, axis=1), lw=1.0, label=f"{name} speed")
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
