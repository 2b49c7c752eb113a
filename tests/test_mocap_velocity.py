"""Mocap velocity filter (coboguider.io.mocap.velocity)."""

from __future__ import annotations

import numpy as np

from coboguider.io.mocap import VelocityEstimator


def test_velocity_estimator_noise_and_constant_velocity():
    rng = np.random.default_rng(1)
    v = np.array([0.8, -0.3, 0.1])
    est = VelocityEstimator(window_s=0.02)
    assert est.update(0.0, np.zeros(3)) is None
    errors = []
    for k in range(1, 2000):
        t = k / 2000 + rng.uniform(-50e-6, 50e-6)
        got = est.update(t, v * t + rng.normal(0, 1e-4, 3))
        if k > 40:
            errors.append(np.linalg.norm(got - v))
    print(f"velocity estimate, 0.1 mm noise at 2 kHz: rms error {np.sqrt(np.mean(np.square(errors))) * 1e3:.1f} mm/s")
    assert np.sqrt(np.mean(np.square(errors))) < 0.01
    est.reset()
    assert est.update(2.0, np.zeros(3)) is None
