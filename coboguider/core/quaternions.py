"""Quaternion rotation: the one place CoboGuider composes orientations and rotates vectors.

Quaternions are unit, Hamilton convention, ordered (x, y, z, w) like the mocap wire format and
``scipy.spatial.transform.Rotation.as_quat``. A quaternion ``q`` of a tracker in a frame maps a
vector given in the tracker frame into that frame.

These are written out in numpy rather than through ``scipy.spatial.transform.Rotation``: on the
live path (one orientation and one turn per mocap datagram, one cue per step) scipy costs 10 to
30 times more (this VM, busy, best of 5 x 20000 calls: a product 102 us with ``Rotation`` against
3.4 us here, a vector rotated 42 against 5.3, the rotation vector between two orientations 219
against 8.0); tests/test_quaternions.py checks every function against scipy.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

QUATERNION_NORM_TOLERANCE = 0.1
"""A quaternion whose norm is further than this from 1 is treated as unknown (malformed)."""


def quaternion_multiply(a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (x, y, z, w): the rotation ``b``, then ``a``.

    Args:
        a: quaternion (x, y, z, w), shape (4,).
        b: quaternion (x, y, z, w), shape (4,).

    Returns:
        The product, shape (4,) (unit when both are).
    """
    # Python floats: faster than numpy scalars
    return np.array(multiply_floats(*np.asarray(a, dtype=float).tolist(), *np.asarray(b, dtype=float).tolist()))


def multiply_floats(
    ax: float, ay: float, az: float, aw: float, bx: float, by: float, bz: float, bw: float
) -> tuple[float, float, float, float]:
    """:func:`quaternion_multiply` on Python floats (x, y, z, w each; a hot path's own unpacking)."""
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def rotate_vector(q_xyzw: npt.ArrayLike, v: npt.ArrayLike) -> np.ndarray:
    """The vector ``v`` rotated by the unit quaternion ``q_xyzw``: ``R(q) @ v``.

    Args:
        q_xyzw: unit quaternion (x, y, z, w), shape (4,) (not normalised here).
        v: vector, shape (3,) (any unit: the result has the same).

    Returns:
        The rotated vector, shape (3,).
    """
    x, y, z, w = np.asarray(q_xyzw, dtype=float).tolist()
    return np.array(rotate_vector_floats(x, y, z, w, *np.asarray(v, dtype=float).tolist()))


def rotation_vector_between(q_from: npt.ArrayLike, q_to: npt.ArrayLike) -> np.ndarray:
    """The rotation vector of the turn from orientation ``q_from`` to ``q_to``, taken the short way.

    That is ``log(q_to * q_from^-1)``: axis times angle, rad, the angle in [0, pi], the axis in the
    frame both orientations are given in (so ``R_to = exp([r]x) R_from``). ``q`` and ``-q`` are the
    same orientation and give the same result.

    Args:
        q_from: unit quaternion (x, y, z, w), shape (4,).
        q_to: unit quaternion (x, y, z, w), shape (4,).

    Returns:
        The rotation vector, rad, shape (3,).
    """
    bx, by, bz, bw = np.asarray(q_from, dtype=float).tolist()
    x, y, z, w = quaternion_multiply(q_to, (-bx, -by, -bz, bw)).tolist()
    if w < 0.0 or (w == 0.0 and _first_nonzero(x, y, z) < 0.0):
        # the other of the two quaternions of this turn: the short way round. At a half turn
        # (w = 0, of either sign) +axis and -axis are the same turn: one of them, whatever the signs.
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0 / w  # angle / sin(angle / 2), -> 2 at 0
    return np.array([scale * x, scale * y, scale * z])


def _first_nonzero(*values: float) -> float:
    """The first of ``values`` that is not zero (0.0 if all are)."""
    return next((value for value in values if value != 0.0), 0.0)


def quaternion_from_rotation_vector(rotation_vector: npt.ArrayLike) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a rotation vector (axis times angle, rad): ``exp``.

    Args:
        rotation_vector: axis times angle, rad, shape (3,) (any angle; w < 0 beyond pi).

    Returns:
        The quaternion, shape (4,).
    """
    r = np.asarray(rotation_vector, dtype=float)
    half = 0.5 * float(np.linalg.norm(r))
    return np.append(r * 0.5 * np.sinc(half / math.pi), math.cos(half))  # sinc(x) = sin(pi x) / (pi x)


def rotation_matrix(q_xyzw: npt.ArrayLike) -> np.ndarray | None:
    """The rotation matrix of a quaternion (x, y, z, w), normalised first; None when it has not
    four finite values or its norm is further than :data:`QUATERNION_NORM_TOLERANCE` from 1 (a malformed sample).

    Args:
        q_xyzw: quaternion (x, y, z, w), shape (4,).

    Returns:
        The matrix, (3, 3), or None.
    """
    values = q_xyzw if isinstance(q_xyzw, np.ndarray) else np.asarray(q_xyzw, dtype=float)
    if values.shape != (4,):
        return None
    x, y, z, w = values.tolist()  # Python floats: a tenth of numpy's cost for 16 products
    norm_2 = x * x + y * y + z * z + w * w
    if not math.isfinite(norm_2) or abs(math.sqrt(norm_2) - 1.0) > QUATERNION_NORM_TOLERANCE:
        return None
    s = 2.0 / norm_2
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
        ]
    )


def rotate_vector_floats(
    x: float, y: float, z: float, w: float, vx: float, vy: float, vz: float
) -> tuple[float, float, float]:
    """:func:`rotate_vector` on Python floats (one vector per call on a hot path): the unit
    quaternion (x, y, z, w) applied to (vx, vy, vz), as ``v + 2 u × (u × v + w v)``."""
    cx, cy, cz = y * vz - z * vy + w * vx, z * vx - x * vz + w * vy, x * vy - y * vx + w * vz
    return (vx + 2.0 * (y * cz - z * cy), vy + 2.0 * (z * cx - x * cz), vz + 2.0 * (x * cy - y * cx))
