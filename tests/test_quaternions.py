"""Quaternion rotation (coboguider.quaternions), against scipy's Rotation as the oracle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from coboguider.quaternions import quaternion_multiply, rotate_vector

unit_quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: np.asarray(q) / np.linalg.norm(q))
vectors = st.lists(st.floats(-10, 10), min_size=3, max_size=3).map(np.asarray)


@settings(max_examples=200, deadline=None)
@given(unit_quaternions, unit_quaternions)
def test_product_is_the_rotation_b_then_a(a, b):
    got = Rotation.from_quat(quaternion_multiply(a, b))
    assert (got.inv() * (Rotation.from_quat(a) * Rotation.from_quat(b))).magnitude() < 1e-9
    assert np.linalg.norm(quaternion_multiply(a, b)) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(unit_quaternions, vectors)
def test_rotate_vector_is_scipys_rotation(q, v):
    np.testing.assert_allclose(rotate_vector(q, v), Rotation.from_quat(q).apply(v), rtol=0, atol=1e-9)


def test_identity_and_a_quarter_turn():
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    q = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # +90 deg about z
    np.testing.assert_array_equal(quaternion_multiply(identity, q), q)
    np.testing.assert_array_equal(rotate_vector(identity, [1.0, 2.0, 3.0]), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(rotate_vector(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quaternion_multiply(q, q), [0.0, 0.0, 1.0, 0.0], atol=1e-15)  # half turn
