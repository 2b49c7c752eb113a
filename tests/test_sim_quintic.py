"""Quintic segments of the simulated cell (:mod:`coboguider.sim.quintic`)."""

import numpy as np

from coboguider.sim import quintic


def test_quintic_meets_its_boundary_conditions():
    rng = np.random.default_rng(7)
    start, end = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    seg = quintic(1.5, 0.7, start, end)
    for t, expected in ((1.5, start), (2.2, end)):
        for got, want in zip(seg.at(t), expected):
            np.testing.assert_allclose(got, want, atol=1e-12)
    h = 1e-6
    for t in (1.6, 1.9, 2.1):
        p0, v0, a0 = seg.at(t - h)
        p1, v1, _ = seg.at(t + h)
        np.testing.assert_allclose((p1 - p0) / (2 * h), seg.at(t)[1], atol=1e-6)
        np.testing.assert_allclose((v1 - v0) / (2 * h), seg.at(t)[2], atol=1e-5)
