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

import math

import numpy as np
import pinocchio as pin

from coboguider.config import RobotConfig
from coboguider.core.reasons import Reason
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
        self.joint = flange.parentJoint
        """The joint the TCP is fixed to (Pinocchio's id)."""
        self.tcp_in_joint_m = flange.placement.act(np.asarray(robot.tcp_xyz_m, dtype=float))
        """The TCP in that joint's frame, m, (3,)."""
        self.limit_m = robot.model_check_limit_m
        self._what = f"{robot.ur_model.label}, TCP {tuple(robot.tcp_xyz_m)} m in tool0"

    def disagreement_m(self, q: np.ndarray, tcp_pose: np.ndarray) -> float:
        """Distance between the monitor's TCP at ``q`` (rad) and the controller's
        ``actual_TCP_pose`` (its first three values, m, ``base``), m."""
        pin.forwardKinematics(self.model, self.data, q)
        gap = self.data.oMi[self.joint].act(self.tcp_in_joint_m) - tcp_pose[:3]
        return math.sqrt(gap @ gap)

    def reason(self, q: np.ndarray, tcp_pose: np.ndarray) -> Reason | None:
        """The STOP reason when the model disagrees with the controller beyond the limit, else None
        (a non-finite pose disagrees: "by nan mm")."""
        d = self.disagreement_m(q, tcp_pose)
        if d <= self.limit_m:
            return None
        return self.message(d)

    def message(self, disagreement_m: float) -> Reason:
        """The STOP reason for a disagreement of ``disagreement_m`` (m)."""
        return Reason(
            "model_check",
            f"robot model disagrees with the controller by {disagreement_m * 1e3:.0f} mm: wrong model, "
            f"TCP or base? ({self._what}; limit {self.limit_m * 1e3:.0f} mm)",
        )
