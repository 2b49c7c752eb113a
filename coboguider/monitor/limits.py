"""The input checks of the safety decision: which robot and body states are plausible.

One set of limits, used by the live monitor (:class:`~coboguider.monitor.Monitor`), replay
(:func:`~coboguider.offline.replay.on_time_base`) and the mocap parser's defaults
(:class:`~coboguider.io.mocap.ParseLimits`), so a sample the live monitor STOPs on is a STOP in
replay too. The functions take arrays with any leading axes (one sample, or a block of them).
The trace readers' own range checks (:mod:`coboguider.io.traces`) are wider on purpose: they
only tell a file in the wrong units (degrees, millimetres) from one in SI units, and leave a
merely implausible sample to these checks.
"""

from __future__ import annotations

import numpy as np

from coboguider.core.reasons import Reason
from coboguider.core.ur_models import URModel
from coboguider.kinematics.ur10 import JOINT_NAMES

MAX_BODY_POSITION_M = 5.0
"""A body farther than this from the origin of its frame (robot base; mocap origin for the
parser) is a tracking error, m: STOP."""
MAX_BODY_SPEED_M_S = 10.0
"""A body faster than this is a tracking error, m/s: STOP."""
JOINT_POSITION_TOLERANCE_RAD = 0.01
"""A joint angle beyond the model's range by more than this is not a UR angle (degrees, garbage), rad: STOP."""
JOINT_SPEED_TOLERANCE = 1.1
"""A joint speed beyond this factor of the model's limit is not a real speed (noise on a real
controller's ``actual_qd`` stays well within 10 %): STOP."""


def joint_limits(model: URModel) -> tuple[np.ndarray, np.ndarray]:
    """The largest plausible ``|q|`` (rad) and ``|qd|`` (rad/s) per joint of ``model``, (6,) each."""
    return (
        np.asarray(model.joint_position_limit_rad) + JOINT_POSITION_TOLERANCE_RAD,
        np.asarray(model.joint_speed_limit_rad_s) * JOINT_SPEED_TOLERANCE,
    )


def robot_in_range(q: np.ndarray, qd: np.ndarray, limits: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Whether each robot state is within ``limits`` (:func:`joint_limits`) and finite; ``q``
    (rad) and ``qd`` (rad/s) have shape (..., 6), the result (...)."""
    q_limit, qd_limit = limits
    ok: np.ndarray = (np.abs(q) <= q_limit).all(axis=-1) & (np.abs(qd) <= qd_limit).all(axis=-1)
    return ok


def robot_range_reason(q: np.ndarray, qd: np.ndarray, model: URModel) -> Reason:
    """Why one robot state (``q`` rad, ``qd`` rad/s, (6,)) is out of range: the first joint beyond
    the model's range or speed, or not finite."""
    q_limit, qd_limit = joint_limits(model)
    for i, name in enumerate(JOINT_NAMES):
        if not abs(q[i]) <= q_limit[i]:
            return Reason(
                "bad_input",
                f"robot joint {name} at {q[i]:.3f} rad: out of range (not finite or beyond the "
                f"{model.label}'s ±{model.joint_position_limit_rad[i]:.3f} rad)",
            )
    i = int(np.argmax(~(np.abs(qd) <= qd_limit)))
    return Reason(
        "bad_input",
        f"robot joint {JOINT_NAMES[i]} at {qd[i]:.3f} rad/s: out of range (not finite or beyond the "
        f"{model.label}'s speed limit {model.joint_speed_limit_rad_s[i]:.3f} rad/s)",
    )


def body_in_range(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Whether each body state is within :data:`MAX_BODY_POSITION_M` and :data:`MAX_BODY_SPEED_M_S`
    and finite; ``position`` (m) and ``velocity`` (m/s) have shape (..., 3), the result (...)."""
    if position.ndim == 1 and velocity.ndim == 1:  # one sample (the live step, per part): Python floats
        x, y, z = position.tolist()
        vx, vy, vz = velocity.tolist()  # NaN and inf fail the comparisons: out of range
        return np.asarray(
            x * x + y * y + z * z <= MAX_BODY_POSITION_M**2 and vx * vx + vy * vy + vz * vz <= MAX_BODY_SPEED_M_S**2
        )
    # (x * x).sum: 4 us for one sample against einsum's 10 us
    ok: np.ndarray = ((position * position).sum(axis=-1) <= MAX_BODY_POSITION_M**2) & (
        (velocity * velocity).sum(axis=-1) <= MAX_BODY_SPEED_M_S**2
    )
    return ok


def body_range_reason(name: str, position: np.ndarray, velocity: np.ndarray) -> Reason:
    """Why one body state is out of range (the monitor's STOP reason)."""
    return Reason(
        "bad_input", f"{name} state not finite or out of range: position {position} m, velocity {velocity} m/s"
    )
