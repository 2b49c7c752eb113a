"""Quaternion rotation: the one place CoboGuider composes orientations and rotates vectors.

Quaternions are unit, Hamilton convention, ordered (x, y, z, w) like the mocap wire format and
``scipy.spatial.transform.Rotation.as_quat``. A quaternion ``q`` of a tracker in a frame maps a
vector given in the tracker frame into that frame.

These are written out in numpy rather than through ``scipy.spatial.transform.Rotation``: on the
live path (one orientation per mocap datagram, one cue per step) scipy costs ~100 us per call
against ~10 us here (this VM); tests/test_quaternions.py checks both against scipy.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def quaternion_multiply(a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (x, y, z, w): the rotation ``b``, then ``a``.

    Args:
        a: quaternion (x, y, z, w), shape (4,).
        b: quaternion (x, y, z, w), shape (4,).

    Returns:
        The product, shape (4,) (unit when both are).
    """
    ax, ay, az, aw = np.asarray(a, dtype=float)
    bx, by, bz, bw = np.asarray(b, dtype=float)
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def rotate_vector(q_xyzw: npt.ArrayLike, v: npt.ArrayLike) -> np.ndarray:
    """The vector ``v`` rotated by the unit quaternion ``q_xyzw``: ``R(q) @ v``.

    Args:
        q_xyzw: unit quaternion (x, y, z, w), shape (4,) (not normalised here).
        v: vector, shape (3,) (any unit: the result has the same).

    Returns:
        The rotated vector, shape (3,).
    """
    x, y, z, w = np.asarray(q_xyzw, dtype=float)
    rotation = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return rotation @ np.asarray(v, dtype=float)
