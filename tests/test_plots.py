"""plot_distance: the PNG exists at its size and the level band has the level colours."""

from __future__ import annotations

import numpy as np
from PIL import Image
from test_viewer import make_recording

from coboguider.plots import plot_distance
from coboguider.state import Level
from coboguider.viewer import LEVEL_RGB
from coboguider.viewer.recording import read_assessments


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
