"""The JSON schemas of the exported MCAP messages (schema encoding ``jsonschema``, message
encoding ``json``).

Foxglove recognises a message by its schema's name: ``foxglove.FrameTransforms``,
``foxglove.PoseInFrame`` and ``foxglove.SceneUpdate`` are its own (docs.foxglove.dev, "Message
schemas"), drawn by its 3D panel without a plugin; the schemas here describe the fields the export
writes, with Foxglove's field names. ``coboguider.JointState`` (the fields of ROS'
``sensor_msgs/JointState``), ``coboguider.PairDistances`` and ``coboguider.Level`` are plain JSON
that Foxglove's Plot and Raw Messages panels read by field path. Times are
``{"sec": s, "nsec": ns}``; lengths m, angles rad, speeds m/s and rad/s.
"""

from __future__ import annotations

import json
from typing import Any

from coboguider.core.reasons import REASON_KINDS

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
_VECTOR3 = {
    "type": "object",
    "title": "foxglove.Vector3",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z")},
}
_QUATERNION = {
    "type": "object",
    "title": "foxglove.Quaternion",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")},
}
_POSE = {"type": "object", "title": "foxglove.Pose", "properties": {"position": _VECTOR3, "orientation": _QUATERNION}}
_COLOR = {"type": "object", "title": "foxglove.Color", "properties": {k: {"type": "number"} for k in "rgba"}}
_FRAME_TRANSFORM = {
    "type": "object",
    "title": "foxglove.FrameTransform",
    "properties": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VECTOR3,
        "rotation": _QUATERNION,
    },
}
_SHAPE_PROPERTIES: dict[str, Any] = {"pose": _POSE, "size": _VECTOR3, "color": _COLOR}
_SHAPE = {"type": "object", "properties": _SHAPE_PROPERTIES}
_CYLINDER = {
    "type": "object",
    "title": "foxglove.CylinderPrimitive",
    "properties": {**_SHAPE_PROPERTIES, "bottom_scale": {"type": "number"}, "top_scale": {"type": "number"}},
}
_LINE = {
    "type": "object",
    "title": "foxglove.LinePrimitive",
    "properties": {
        "type": {"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
        "pose": _POSE,
        "thickness": {"type": "number"},
        "scale_invariant": {"type": "boolean"},
        "points": {"type": "array", "items": _VECTOR3},
        "color": _COLOR,
        "colors": {"type": "array", "items": _COLOR},
        "indices": {"type": "array", "items": {"type": "integer"}},
    },
}
_ENTITY = {
    "type": "object",
    "title": "foxglove.SceneEntity",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": {**_TIME, "title": "duration"},
        "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array", "items": {"type": "object"}},
        "spheres": {"type": "array", "items": {**_SHAPE, "title": "foxglove.SpherePrimitive"}},
        "cylinders": {"type": "array", "items": _CYLINDER},
        "lines": {"type": "array", "items": _LINE},
    },
}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransforms": {
        "type": "object",
        "title": "foxglove.FrameTransforms",
        "properties": {"transforms": {"type": "array", "items": _FRAME_TRANSFORM}},
    },
    "foxglove.PoseInFrame": {
        "type": "object",
        "title": "foxglove.PoseInFrame",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    },
    "foxglove.SceneUpdate": {
        "type": "object",
        "title": "foxglove.SceneUpdate",
        "properties": {
            "deletions": {"type": "array", "items": {"type": "object"}},
            "entities": {"type": "array", "items": _ENTITY},
        },
    },
    "coboguider.JointState": {
        "type": "object",
        "title": "coboguider.JointState",
        "description": "The fields of sensor_msgs/JointState: joint angles, rad, and speeds, rad/s, by name",
        "properties": {
            "header": {"type": "object", "properties": {"stamp": _TIME, "frame_id": {"type": "string"}}},
            "name": {"type": "array", "items": {"type": "string"}},
            "position": {"type": "array", "items": {"type": "number"}},
            "velocity": {"type": "array", "items": {"type": "number"}},
            "effort": {"type": "array", "items": {"type": "number"}},
        },
    },
    "coboguider.PairDistances": {
        "type": "object",
        "title": "coboguider.PairDistances",
        "description": "Every (body part, link) pair's signed distance and d_ha at one monitor step, m "
        "(null: the step had missing data)",
        "properties": {
            "timestamp": _TIME,
            "nearest_m": {"type": ["number", "null"]},
            "pairs": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "body": {"type": "string"},
                        "link": {"type": "string"},
                        "distance_m": {"type": ["number", "null"]},
                        "d_ha_m": {"type": ["number", "null"]},
                    },
                },
            },
        },
    },
    "coboguider.Level": {
        "type": "object",
        "title": "coboguider.Level",
        "description": "The monitor's level at one step and why",
        "properties": {
            "timestamp": _TIME,
            "level": {"type": "string", "enum": ["CLEAR", "WARN", "STOP"]},
            "level_value": {"type": "integer", "description": "0 CLEAR, 1 WARN, 2 STOP"},
            "reason": {"type": "string"},
            "reason_kind": {"type": "string", "enum": list(REASON_KINDS)},
            "body": {"type": "string"},
            "link": {"type": "string"},
            "distance_m": {"type": ["number", "null"]},
            "intensity": {"type": ["number", "null"]},
        },
    },
}
"""Schema name -> JSON schema."""


def schema_bytes(name: str) -> bytes:
    """A schema as the MCAP file holds it (UTF-8 JSON)."""
    return json.dumps(SCHEMAS[name], sort_keys=True).encode()
