"""The exported messages, as JSON-ready dicts (:mod:`.schemas` names their schemas): pure functions
of one sample. Positions m, angles rad, speeds rad/s, times s; frames as their ``frame_id``."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from coboguider.core.reasons import Reason
from coboguider.core.state import Level


def ros_time(t_s: float) -> dict[str, int]:
    """A time, s (>= 0), as ``{"sec", "nsec"}``, from the nanosecond it rounds to."""
    ns = time_ns(t_s)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def time_ns(t_s: float) -> int:
    """A time, s, as whole nanoseconds (an MCAP log time).

    Raises:
        ValueError: ``t_s`` is negative or not finite (an MCAP time is an unsigned count of ns).
    """
    if not (math.isfinite(t_s) and t_s >= 0.0):
        raise ValueError(f"time {t_s!r} s cannot be an MCAP log time (ns since 0, unsigned)")
    return round(t_s * 1e9)


def _vector(v: Sequence[float] | np.ndarray) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quaternion(q: Sequence[float] | np.ndarray) -> dict[str, float]:
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _number(value: float) -> float | None:
    """A float, or None (JSON null) for NaN and infinities."""
    return float(value) if math.isfinite(value) else None


def frame_transform(t_s: float, parent: str, child: str, xyz_m: Sequence[float], xyzw: Sequence[float]) -> dict:
    """A ``foxglove.FrameTransform``: ``child``'s origin (m) and orientation (unit quaternion x, y,
    z, w) in ``parent``."""
    return {
        "timestamp": ros_time(t_s),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": _vector(xyz_m),
        "rotation": _quaternion(xyzw),
    }


def pose_in_frame(t_s: float, frame: str, xyz_m: Sequence[float], xyzw: Sequence[float]) -> dict:
    """A ``foxglove.PoseInFrame``."""
    return {
        "timestamp": ros_time(t_s),
        "frame_id": frame,
        "pose": {"position": _vector(xyz_m), "orientation": _quaternion(xyzw)},
    }


def joint_state(t_s: float, names: Sequence[str], q_rad: np.ndarray, qd_rad_s: np.ndarray) -> dict:
    """A ``coboguider.JointState`` (``sensor_msgs/JointState``'s fields; ``effort`` empty)."""
    return {
        "header": {"stamp": ros_time(t_s), "frame_id": ""},
        "name": list(names),
        "position": [float(x) for x in q_rad],
        "velocity": [float(x) for x in qd_rad_s],
        "effort": [],
    }


def pair_distances(
    t_s: float, bodies: Sequence[str], links: Sequence[str], distance_m: np.ndarray, d_ha_m: np.ndarray
) -> dict:
    """A ``coboguider.PairDistances``: every pair's distance and ``d_ha`` (m; (bodies, links)
    arrays), and the nearest distance; null where the step had no data."""
    finite = distance_m[np.isfinite(distance_m)]
    return {
        "timestamp": ros_time(t_s),
        "nearest_m": float(finite.min()) if len(finite) else None,
        "pairs": [
            {"body": b, "link": link, "distance_m": _number(distance_m[i, j]), "d_ha_m": _number(d_ha_m[i, j])}
            for i, b in enumerate(bodies)
            for j, link in enumerate(links)
        ],
    }


def level_message(
    t_s: float, level: int, reason: Reason, body: str, link: str, distance_m: float, intensity: float
) -> dict:
    """A ``coboguider.Level``: the step's level (name and value), its reason (text and kind) and
    deciding pair."""
    return {
        "timestamp": ros_time(t_s),
        "level": Level(level).name,
        "level_value": int(level),
        "reason": reason.text,
        "reason_kind": reason.kind,
        "body": body,
        "link": link,
        "distance_m": _number(distance_m),
        "intensity": _number(intensity),
    }


ARM_COLOR = {"r": 0.55, "g": 0.6, "b": 0.65, "a": 1.0}
PART_COLOR = {"r": 0.95, "g": 0.6, "b": 0.2, "a": 0.8}
_IDENTITY_POSE = {"position": _vector((0.0, 0.0, 0.0)), "orientation": _quaternion((0.0, 0.0, 0.0, 1.0))}


def link_entity(t_s: float, frame: str, segment_m: Sequence[float] | np.ndarray, thickness_m: float = 0.06) -> dict:
    """A ``foxglove.SceneEntity`` drawing a link as a line from its frame's origin to the next
    link's origin (``segment_m``, in the link's frame), fixed to that frame."""
    return {
        "timestamp": ros_time(t_s),
        "frame_id": frame,
        "id": f"arm/{frame}",
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": True,
        "metadata": [],
        "lines": [
            {
                "type": 0,
                "pose": _IDENTITY_POSE,
                "thickness": thickness_m,
                "scale_invariant": False,
                "points": [_vector((0.0, 0.0, 0.0)), _vector(segment_m)],
                "color": ARM_COLOR,
                "colors": [],
                "indices": [],
            }
        ],
        "spheres": [],
        "cylinders": [],
    }


def part_entity(t_s: float, frame: str, radius_m: float, length_m: float) -> dict:
    """A ``foxglove.SceneEntity`` drawing a body part in its frame: a sphere, or a capsule (a
    cylinder of ``length_m`` along the frame's z and a sphere at each end), fixed to the frame."""
    diameter = 2.0 * radius_m
    ends = (0.0,) if length_m == 0 else (-length_m / 2, length_m / 2)
    spheres = [
        {
            "pose": {"position": _vector((0.0, 0.0, z)), "orientation": _quaternion((0.0, 0.0, 0.0, 1.0))},
            "size": _vector((diameter, diameter, diameter)),
            "color": PART_COLOR,
        }
        for z in ends
    ]
    cylinders = (
        [
            {
                "pose": _IDENTITY_POSE,
                "size": _vector((diameter, diameter, length_m)),
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": PART_COLOR,
            }
        ]
        if length_m
        else []
    )
    return {
        "timestamp": ros_time(t_s),
        "frame_id": frame,
        "id": frame,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": True,
        "metadata": [],
        "lines": [],
        "spheres": spheres,
        "cylinders": cylinders,
    }
