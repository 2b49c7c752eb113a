"""The controller's modes as the newest RTDE package reports them."""

from __future__ import annotations

from dataclasses import dataclass

from coboguider.io.robot.ur_protocol import SAFETY_PROTECTIVE_STOP


@dataclass(frozen=True)
class RobotStatus:
    """Controller modes from the newest RTDE package (UR's codes: :mod:`coboguider.io.robot.ur_protocol`).

    Attributes:
        robot_mode: 7 running, 5 idle, 3 power off...
        safety_mode: 1 normal, 3 protective stop, 5 safeguard stop, 7 system emergency stop...
        runtime_state: program state: 1 stopped, 2 playing, 4 paused.
        speed_scaling: actual speed scaling, 0..1.
        target_speed_fraction: speed slider, 0..1.
    """

    robot_mode: int
    safety_mode: int
    runtime_state: int
    speed_scaling: float
    target_speed_fraction: float

    @property
    def protective_stop(self) -> bool:
        """True while the controller is protectively stopped."""
        return self.safety_mode == SAFETY_PROTECTIVE_STOP
