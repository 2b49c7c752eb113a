"""Mocap transform: mocap frame -> robot base frame (coboguider.io.mocap.transform)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coboguider.io.mocap import Transform


def test_transform():
    rot = Rotation.from_euler("zyx", [0.7, -0.2, 1.1])
    t = Transform.from_row_major(rot.as_matrix().ravel(), (0.5, -0.1, 0.8))
    np.testing.assert_allclose(t.point(np.array([1.0, 0.0, 0.0])), rot.apply([1.0, 0, 0]) + [0.5, -0.1, 0.8])
    np.testing.assert_allclose(t.vector(np.array([0.0, 2.0, 0.0])), rot.apply([0.0, 2.0, 0]))
    q = Rotation.from_euler("x", 0.4)
    got = Rotation.from_quat(t.orientation(q.as_quat()))
    assert (got.inv() * (rot * q)).magnitude() < 1e-12
    with pytest.raises(ValueError):
        Transform(np.diag([1.0, 1.0, -1.0]), np.zeros(3))  # a mirror
    with pytest.raises(ValueError):
        Transform(np.eye(3) * 1.1, np.zeros(3))
