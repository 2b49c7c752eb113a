"""The scenario of ``coboguider bench --live``: three workers with five body parts each, each
worker's parts on one forearm tracker streamed at 2 kHz by a sender process of its own, the first
worker's forearm swinging through the robot's warning band so that its bracelet gets cues.

Frames: the mocap frame is the robot base frame (the configuration's identity transform);
positions m, velocities m/s, times s.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from coboguider.config import BodyPart, CellConfig, Worker

WORKERS = 3
"""Workers in the scenario, each with :data:`ARM_PARTS` on one tracker (mocap id = worker index)."""

ARM_PARTS = (
    BodyPart("hand", 0.09, xyz_m=(0.12, 0.0, 0.0)),
    BodyPart("wrist", 0.05, xyz_m=(0.02, 0.0, 0.0)),
    BodyPart("forearm", 0.05, shape="capsule", length_m=0.22, xyz_m=(-0.09, 0.0, 0.0), rpy_rad=(0.0, math.pi / 2, 0.0)),
    BodyPart("elbow", 0.06, xyz_m=(-0.25, 0.0, 0.0)),
    BodyPart("upper_arm", 0.06, shape="capsule", length_m=0.25, xyz_m=(-0.42, 0.0, 0.0), rpy_rad=(0.0, 0.0, 0.0)),
)
"""Five parts carried by one forearm tracker (tracker frame: +x from elbow to hand): the paper's
hand sphere and forearm capsule, a wrist and an elbow sphere, and the upper arm as a capsule
(vertical, hanging from the elbow)."""

SWING_CENTRE_M = (-0.47, 0.47, 0.3)
"""Centre of the first worker's swing, beside the robot's path."""
SWING_AXIS = (0.6, -0.8, 0.0)
"""Direction of the swing (towards the robot's base), unit vector."""
SWING_AMPLITUDE_M, SWING_HZ = 0.12, 1.2
"""The swing's amplitude, m, and frequency, Hz: up to 0.9 m/s towards the robot, which widens the
warning band (``d_ha``) past the hand's distance on most approaches; away, the band closes. Replayed
(the hand alone, 20 s of the robot program): WARN 56 % of the time with 48 level changes, never
inside the PSD, so the graded cue changes all through each WARN (a cue every ``min_interval_s``)."""

BYSTANDERS_M = ((-1.3, 1.3, 0.3), (1.3, 1.3, 0.3))
"""Where the other two workers stand (beyond the robot's warning field), each moving on a
small circle (0.05 m, 0.5 Hz)."""


def fleet_config(base: CellConfig) -> CellConfig:
    """``base`` with :data:`WORKERS` workers of :data:`ARM_PARTS` each (parts ``w<k>_<part>`` on
    tracker ``w<k>_forearm``, mocap id ``k - 1``); the first worker wears ``base``'s bracelet (the
    one the emulated cell emulates), the others none (their parts still raise the level)."""
    bodies, workers = [], []
    for k in range(WORKERS):
        name = f"w{k + 1}"
        workers.append(Worker(name, bracelet_port=base.workers[0].bracelet_port if k == 0 else ""))
        bodies += [
            dataclasses.replace(p, name=f"{name}_{p.name}", mocap_id=k, tracker=f"{name}_forearm", worker=name)
            for p in ARM_PARTS
        ]
    return dataclasses.replace(base, bodies=tuple(bodies), workers=tuple(workers))


def write_motion_csv(path: Path, worker: int, duration_s: float = 10.0, rate_hz: float = 500.0) -> Path:
    """The tracker motion of worker ``worker`` (0-based) as the mocap sender's ``--csv --loop``
    trace ``timestamp,x,y,z,vx,vy,vz`` (a whole number of periods, so the loop is smooth)."""
    t = np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    if worker == 0:
        w = 2.0 * math.pi * SWING_HZ
        axis = np.asarray(SWING_AXIS)
        x = np.asarray(SWING_CENTRE_M) + SWING_AMPLITUDE_M * np.sin(w * t)[:, None] * axis
        v = SWING_AMPLITUDE_M * w * np.cos(w * t)[:, None] * axis
    else:
        w, r = 2.0 * math.pi * 0.5, 0.05
        ring = np.column_stack([np.cos(w * t), np.sin(w * t), np.zeros_like(t)])
        x = np.asarray(BYSTANDERS_M[(worker - 1) % len(BYSTANDERS_M)]) + r * ring
        v = r * w * np.column_stack([-np.sin(w * t), np.cos(w * t), np.zeros_like(t)])
    np.savetxt(path, np.column_stack([t, x, v]), delimiter=",", header="timestamp,x,y,z,vx,vy,vz", comments="")
    return path
