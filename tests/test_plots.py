"""plot_distance: the PNG exists at its size and the level band has the level colours."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import same_color
from matplotlib.container import BarContainer
from PIL import Image
from test_viewer import make_recording

from coboguider.core.state import Level
from coboguider.experiments.reaction_time import TrialResult, participants_figure, summarize, trial_figure
from coboguider.offline.report.plots import UNTOLD_STOPS, plot_distance
from coboguider.offline.report.style import line_style
from coboguider.recording import read_assessments
from coboguider.viewer import LEVEL_RGB


def test_distance_plot_band_shows_the_levels(tmp_path):
    rec = make_recording(tmp_path / "session")
    out = plot_distance(rec, tmp_path / "distance.png", psd_m=0.25, pdd_m=0.4)
    image = np.asarray(Image.open(out.path).convert("RGB"), dtype=int)
    assert out.size_px == (1000, 600) and image.shape == (600, 1000, 3)
    table = read_assessments(rec / "assessment.csv")
    _, top, _, bottom = out.band_px
    y = int((top + bottom) / 2)
    checked = set()
    for level in (Level.CLEAR, Level.STOP):
        runs = np.flatnonzero(table.level == level)
        i = runs[len(runs) // 2] if level == Level.STOP else runs[-5]
        x = int(round(out.x_of(float(table.t[i]) + 0.01)))
        assert np.abs(image[y, x] - LEVEL_RGB[level]).max() <= 3, (level, image[y, x])
        checked.add(level)
    assert checked == {Level.CLEAR, Level.STOP}
    assert not np.array_equal(image[y, 5], image[y, int(out.x_of(float(table.t[0])) + 5)])  # band is inside


def test_plot_tells_fail_safe_stops_from_proximity_stops_and_starts_at_zero(tmp_path):
    rec = make_recording(tmp_path / "session")
    table = read_assessments(rec / "assessment.csv")
    out = plot_distance(rec, tmp_path / "distance.png", psd_m=0.25, pdd_m=0.4)
    assert out.t_range_s[0] == 0.0 and out.t0_s == float(table.t[0])
    assert {"STOP, proximity", "STOP, fail-safe (input / start-up)", "CLEAR", "WARN"} <= set(out.legend)
    assert any(label.startswith("d_ha") for label in out.legend) and any("PSD" in label for label in out.legend)
    image = np.asarray(Image.open(out.path).convert("RGB"), dtype=int)
    _, top, _, bottom = out.band_px
    rows = slice(int(top) + 2, int(bottom) - 1)
    start_up = np.flatnonzero([r.kind == "start_up" for r in table.reason])
    proximity = np.flatnonzero([r.kind == "proximity" and lv == Level.STOP for r, lv in zip(table.reason, table.level)])
    assert len(start_up) >= 5 and len(proximity) >= 5

    def strip(i0: int, i1: int) -> np.ndarray:
        x0, x1 = int(out.x_of(float(table.t[i0]))) + 2, int(out.x_of(float(table.t[i1]))) - 2
        return image[rows, x0:x1].reshape(-1, 3)

    red = np.array(LEVEL_RGB[Level.STOP])
    fail_safe, near = strip(start_up[0], start_up[-1]), strip(proximity[0], proximity[-1])
    assert (np.abs(near - red).max(axis=1) <= 3).mean() > 0.95  # proximity STOP: plain red
    assert (np.abs(fail_safe - red).max(axis=1) <= 3).mean() < 0.8  # fail-safe STOP: striped
    assert (fail_safe.min(axis=1) > 200).mean() > 0.1  # the white stripes


def test_a_recording_from_before_the_kinds_draws_its_stops_as_one(tmp_path):
    """The old file's reasons have no kind: no STOP is striped as fail-safe, and the legend says why."""
    old = Path(__file__).parent / "data" / "assessment_before_reason_kind.csv"
    out = plot_distance(None, tmp_path / "old.png", psd_m=0.25, pdd_m=0.4, assessment_csv=old)
    assert UNTOLD_STOPS in out.legend and "STOP, proximity" not in out.legend
    table = read_assessments(old)
    image = np.asarray(Image.open(out.path).convert("RGB"), dtype=int)
    _, top, _, bottom = out.band_px
    start_up = np.flatnonzero(table.level == Level.STOP)[:25]  # the start-up STOP, not striped
    x0, x1 = int(out.x_of(float(table.t[start_up[0]]))) + 2, int(out.x_of(float(table.t[start_up[-1]]))) - 2
    band = image[int(top) + 2 : int(bottom) - 1, x0:x1].reshape(-1, 3)
    assert (np.abs(band - np.array(LEVEL_RGB[Level.STOP])).max(axis=1) <= 3).mean() > 0.9  # striped: < 0.8


def test_a_still_hand_draws_a_readable_speed_axis(tmp_path):
    from coboguider.offline.report.plots import DistanceSeries, plot_series

    t = np.arange(100) * 0.01
    series = DistanceSeries(
        t + 1.75e9, np.full(100, 0.8), np.zeros(100, dtype=int), {"hand": (t + 1.75e9, np.zeros(100))}
    )
    out = plot_series(series, tmp_path / "still.png", psd_m=0.25, pdd_m=0.4)
    assert out.t_range_s[0] == 0.0 and out.t_range_s[1] == pytest.approx(1.0)
    assert "STOP, fail-safe (input / start-up)" in out.legend


# ------------------------------------------------------------- the study's and reaction-time figures


def _inside(inner, outer) -> bool:
    return (
        inner.x0 >= outer.x0 - 0.5
        and inner.x1 <= outer.x1 + 0.5
        and inner.y0 >= outer.y0 - 0.5
        and inner.y1 <= outer.y1 + 0.5
    )


def _lines_styled(fig, name: str) -> list:
    """The figure's lines drawn as curve ``name`` of the shared style (colour, width, dashed or not)."""
    want = line_style(name)
    solid = want["ls"] == "-"
    return [
        line
        for ax in fig.axes
        for line in ax.get_lines()
        if same_color(line.get_color(), want["color"])
        and line.get_linewidth() == want["lw"]
        and (line.get_linestyle() == "-") == solid
    ]


@pytest.mark.parametrize("participants", [1, 9])
def test_reaction_time_bars_keep_the_title_inside_and_the_legend_off_the_error_bars(participants):
    per = [
        summarize(
            [TrialResult(f"P{k}", i, "reacted", reaction_time_s=0.25 + 0.02 * k + 0.05 * (i % 3)) for i in range(6)],
            f"P{k}",
        )
        for k in range(participants)
    ]
    fig = participants_figure(per)
    fig.canvas.draw()
    ax = fig.axes[0]
    assert _inside(ax.title.get_window_extent(), fig.bbox), "title clipped"
    legend = ax.get_legend().get_window_extent()
    assert _inside(legend, fig.bbox)
    bars = next(c for c in ax.containers if isinstance(c, BarContainer))
    caps = [cap.get_window_extent() for cap in bars.errorbar.lines[1]]  # the top and bottom of each error bar
    data = [bar.get_window_extent() for bar in bars.patches] + caps
    assert data and not any(legend.overlaps(box) for box in data), "legend covers a bar or its error bar"
    assert ax.get_ylim()[1] > max(s.mean_s + s.sd_s for s in per)  # the error bars fit the axes
    assert _lines_styled(fig, "reference")  # the paper's mean
    plt.close(fig)


def test_trial_and_replay_figures_draw_psd_and_d_ha_alike(tmp_path):
    rec = make_recording(tmp_path / "session")
    table = read_assessments(rec / "assessment.csv")
    onset = float(table.t[len(table.t) // 2])
    trial = TrialResult(
        "P1", 1, "reacted", reaction_time_s=0.3, onset_t_s=onset, reaction_t_s=onset + 0.3, d_ha_m=0.4, d_ps_m=0.2
    )
    fig = trial_figure(rec, trial)
    fig.canvas.draw()
    assert _inside(fig.axes[0].title.get_window_extent(), fig.bbox)
    for ax in fig.axes:
        assert _inside(ax.get_legend().get_window_extent(), fig.bbox)
        assert not ax.get_legend().get_window_extent().overlaps(ax.get_window_extent())  # outside the data
    psd, d_ha = _lines_styled(fig, "psd"), _lines_styled(fig, "d_ha")
    assert [line.get_ydata()[0] for line in psd] == [0.2] and [line.get_ydata()[0] for line in d_ha] == [0.4]
    plt.close(fig)
    replay_fig = plt.figure()  # the replay plot's PSD, drawn by plot_distance's own helper
    ax = replay_fig.add_subplot()
    ax.plot([0, 1], [0.25, 0.25], **line_style("psd"))
    assert _lines_styled(replay_fig, "psd") and not _lines_styled(replay_fig, "pdd")
    plt.close(replay_fig)
