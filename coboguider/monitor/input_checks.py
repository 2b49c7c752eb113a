"""The live step's input checks: is each sample there, fresh, well formed and plausible?

Fail-safe: any problem is a STOP with the reason these functions return (None: the input is
usable). The plausibility limits are :mod:`coboguider.monitor.limits`, shared with replay (which checks
the same limits over blocks of samples, :func:`~coboguider.offline.replay.on_time_base`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.reasons import Reason
from coboguider.core.state import BodyState, RobotState
from coboguider.kinematics.compiled import CORE
from coboguider.kinematics.model_check import ModelCheck
from coboguider.monitor.limits import (
    MAX_BODY_POSITION_M,
    MAX_BODY_SPEED_M_S,
    body_in_range,
    body_range_reason,
    joint_limits,
    robot_in_range,
    robot_range_reason,
)
from coboguider.monitor.time_alignment import MAX_JOINT_ACCEL_RAD_S2


class InputChecks:
    """The checks of one monitor, with the little state they keep (since when each body part
    has been tracked by its IMU only).

    Args:
        config: the cell configuration (stale and IMU-only limits, the robot model, its TCP).
    """

    def __init__(self, config: CellConfig):
        self.config = config
        self.model_check = ModelCheck(config.robot)
        self._joint_limits = joint_limits(config.robot.ur_model)
        self._optical_lost_since: dict[str, float] = {}

    @property
    def tracking_imu_only(self) -> bool:
        """Whether some body part is being timed as tracked by its IMU alone."""
        return bool(self._optical_lost_since)

    def core_inputs(self, body_names: Sequence[str]) -> Any:
        """These checks' limits for the compiled core's own pass over a step's inputs (``pair_core.Inputs``;
        ``Core.live_step`` accepts only what :meth:`robot_problem` and :meth:`body_problem` accept)."""
        assert CORE is not None
        inputs, check = CORE.Inputs(), self.model_check
        inputs.body_names = list(body_names)
        inputs.q_limit_rad, inputs.qd_limit_rad_s = (limit.tolist() for limit in self._joint_limits)
        inputs.body_position_sq_m2, inputs.body_speed_sq_m2_s2 = MAX_BODY_POSITION_M**2, MAX_BODY_SPEED_M_S**2
        inputs.reach_m, inputs.align_accel_rad_s2 = self.config.robot.ur_model.reach_m, MAX_JOINT_ACCEL_RAD_S2
        inputs.tcp_joint, inputs.tcp_in_joint_m = check.joint, check.tcp_in_joint_m.tolist()
        inputs.model_check_limit_m = check.limit_m
        return inputs

    def robot_problem(self, robot: RobotState | None, now: float) -> Reason | None:
        """Why the robot sample cannot be used at time ``now`` (s), or None."""
        if robot is None:
            return Reason("stale", "no robot sample")
        limit = self.config.safety.stale_limit_s
        age = now - robot.t
        if not -limit <= age <= limit:
            return Reason("stale", f"robot sample stale: age {age:.3f} s outside ±{limit:.3f} s")
        q, qd = robot.q, robot.qd
        if getattr(q, "shape", None) != (6,) or getattr(qd, "shape", None) != (6,):
            return Reason(
                "bad_input", f"robot sample malformed: q shape {np.shape(q)}, qd shape {np.shape(qd)}, expected (6,)"
            )
        if not robot_in_range(q, qd, self._joint_limits):
            return robot_range_reason(q, qd, self.config.robot.ur_model)
        if robot.guard_tripped:
            return Reason(
                "guard",
                "heartbeat guard tripped: the cell's program stopped the robot (its heartbeat stopped or said "
                "STOP); STOP until the monitor has seen valid input for the release hold",
            )
        if robot.tcp_pose is not None:
            return self.model_check.reason(q, robot.tcp_pose)
        return None

    def body_problem(self, name: str, body: BodyState | None, now: float) -> Reason | None:
        """Why the sample of body part ``name`` cannot be used at time ``now`` (s), or None.
        Call once per step and body part: it tracks how long the part has been IMU-only."""
        s = self.config.safety
        if body is None:
            return Reason("stale", f"no sample of body part {name!r}")
        age = now - body.t
        if not -s.stale_limit_s <= age <= s.stale_limit_s:
            return Reason("stale", f"{name} sample stale: age {age:.3f} s outside ±{s.stale_limit_s:.3f} s")
        if body.conflict:
            return Reason("bad_input", f"conflicting mocap streams for {name}: {body.conflict}")
        p, v = body.position, body.velocity
        if getattr(p, "shape", None) != (3,) or getattr(v, "shape", None) != (3,):
            return Reason(
                "bad_input", f"{name} sample malformed: position shape {np.shape(p)}, velocity shape {np.shape(v)}"
            )
        if not body_in_range(p, v):
            return body_range_reason(name, p, v)
        if not body.optical:
            since = self._optical_lost_since.setdefault(name, body.t)
            if body.t - since > s.imu_only_limit_s:
                return Reason(
                    "stale", f"{name} tracked by IMU only for {body.t - since:.3f} s > {s.imu_only_limit_s:.3f} s"
                )
        elif self._optical_lost_since:
            self._optical_lost_since.pop(name, None)
        return None


def sample_time(sample: RobotState | BodyState | None) -> float:
    """A sample's time, s, or NaN when there is none (or it has no usable time)."""
    t = getattr(sample, "t", math.nan)
    return float(t) if isinstance(t, (int, float)) else math.nan
