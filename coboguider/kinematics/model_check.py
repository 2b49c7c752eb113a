"""The model check: does the monitor's robot stand where the controller says it stands?

The controller streams its own TCP pose (RTDE ``actual_TCP_pose``, from its factory-calibrated
kinematics, in ``base``). The monitor computes the same point from the same ``q`` with its robot
model and the configured TCP (``[robot] tcp_xyz_m`` in ``tool0``). Beyond
``[robot] model_check_limit_m`` the two disagree by more than any factory calibration does
(a few mm): a wrong model, a wrong TCP or a wrong base frame, and every distance the monitor
computes would be wrong too, so the level is STOP with the disagreement in the reason.

Only the position is compared: a wrong model, TCP offset or base turn all move it.
Units: m, rad.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from coboguider.config import RobotConfig
from coboguider.io.traces import TCP_POSE_COLUMNS
from coboguider.kinematics.robot_models import load_robot
from coboguider.kinematics.ur10 import FLANGE_FRAME

class ModelCheck:
    """Forward kinematics of ``q`` with the configured model and TCP, against the controller's.

    Args:
        robot: the model, the TCP (``tcp_xyz_m`` in ``tool0``) and the limit.
    """

    def __init__(self, robot: RobotConfig):
        self.model, _, _ = load_robot(robot.model)
        self.data = self.model.createData()
        flange = self.model.frames[self.model.getFrameId(FLANGE_FRAME)]
        self._joint = flange.parentJoint
        self._tcp_in_joint = flange.placement.act(np.asarray(robot.tcp_xyz_m, dtype=float))
        self.limit_m = robot.model_check_limit_m
        self._what = f"{robot.ur_model.label}, TCP {tuple(robot.tcp_xyz_m)} m in tool0"

    def disagreement_m(self, q: np.ndarray, tcp_pose: np.ndarray) -> float:
        """Distance between the monitor's TCP at ``q`` (rad) and the controller's
        ``actual_TCP_pose`` (its first three values, m, ``base``), m."""
        pin.forwardKinematics(self.model, self.data, q)
        gap = self.data.oMi[self._joint].act(self._tcp_in_joint) - tcp_pose[:3]
        return math.sqrt(gap @ gap)

    def reason(self, q: np.ndarray, tcp_pose: np.ndarray) -> str | None:
        """The STOP reason when the model disagrees with the controller beyond the limit, else None
        (a non-finite pose disagrees: "by nan mm")."""
        d = self.disagreement_m(q, tcp_pose)
        if d <= self.limit_m:
            return None
        return self.message(d)

    def message(self, disagreement_m: float) -> str:
        """The STOP reason for a disagreement of ``disagreement_m`` (m)."""
        return (f"robot model disagrees with the controller by {disagreement_m * 1e3:.0f} mm: wrong model, "
                f"TCP or base? ({self._what}; limit {self.limit_m * 1e3:.0f} mm)")


@dataclass(frozen=True)
class TraceCheck:
    """The model check over a robot trace's recorded ``actual_TCP_pose`` columns.

    Attributes:
        samples: rows checked (rows with a non-numeric value are not).
        max_disagreement_m: the largest disagreement, m (NaN without any row checked).
        max_at_t_s: the trace time of that row, s.
        limit_m: the limit, m.
        beyond_t_s: trace times of the rows beyond the limit, s.
        reason: the STOP reason of the largest disagreement ("" within the limit).
    """

    samples: int
    max_disagreement_m: float
    max_at_t_s: float
    limit_m: float
    beyond_t_s: np.ndarray
    reason: str

    def summary(self) -> dict:
        """The check as it goes into ``summary.json``."""
        return {"samples": self.samples, "max_disagreement_m": self.max_disagreement_m,
                "max_at_t_s": self.max_at_t_s, "limit_m": self.limit_m,
                "samples_beyond_limit": len(self.beyond_t_s), "reason": self.reason}


def recorded_tcp_poses(path: str | Path):
    """``(t s, q rad (6,), actual_TCP_pose (6,))`` of every row of a robot trace in the ur_rtde
    recorder layout with finite values, streamed; None when it has no ``actual_TCP_pose`` columns."""
    f = open(path, newline="")
    rows = csv.reader(f)
    header = next(rows, [])
    if not set(TCP_POSE_COLUMNS) <= set(header):
        f.close()
        return None
    index = [header.index(n) for n in ("timestamp", *(f"actual_q_{i}" for i in range(6)), *TCP_POSE_COLUMNS)]

    def poses():
        with f:
            for row in rows:
                try:
                    values = np.array([float(row[i]) for i in index])
                except (ValueError, IndexError):
                    continue
                if np.all(np.isfinite(values)):
                    yield float(values[0]), values[1:7], values[7:]
    return poses()


def check_robot_trace(path: str | Path, robot: RobotConfig) -> TraceCheck | None:
    """Run the model check on every row of a robot trace in the ur_rtde recorder layout that has
    ``actual_TCP_pose`` columns; None when it has none. Streams the file (memory stays flat)."""
    rows = recorded_tcp_poses(path)
    if rows is None:
        return None
    check = ModelCheck(robot)
    samples, worst, worst_t, beyond = 0, -1.0, math.nan, []
    for t, q, tcp in rows:
        d = check.disagreement_m(q, tcp)
        samples += 1
        if d > worst:
            worst, worst_t = d, t
        if d > check.limit_m:
            beyond.append(t)
    reason = check.message(worst) if worst > check.limit_m else ""
    return TraceCheck(samples, worst if samples else math.nan, worst_t, check.limit_m, np.array(beyond), reason)
