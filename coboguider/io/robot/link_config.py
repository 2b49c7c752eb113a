"""Settings of the ur_rtde link and the reactions a STOP can send (docs/cell-setup.md says what
each needs on the cell).

The cell's own program stays in charge in the first three, which send no script:

- ``safeguard_output``: a standard digital output wired to a safeguard-stop safety input,
  driven low to stop (``RTDEIOInterface.setStandardDigitalOut``), high to release;
- ``pause``: dashboard ``pause``; the release sends ``play`` only when CoboGuider paused the
  program and the dashboard says it is PAUSED (never to a stopped program);
- ``slider``: speed slider to its minimum 0.01 (never 0);
- ``stop_j``, ``speed_stop``, ``protective_stop``: ur_rtde's control script (``stopJ``
  asynchronous, ``speedStop``, ``triggerProtectiveStop``). ``RTDEControlInterface`` uploads that
  script, and a script replaces the program the cell runs: these are refused unless CoboGuider
  drives the robot itself (``drives_robot``, the reaction-time protocol) or the program embeds
  ur_rtde's External Control URCap (``external_control_urcap``: the interface is built with
  ur_rtde's ``FLAG_USE_EXT_UR_CAP`` and uploads nothing);
- ``observe``: nothing is sent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import get_args

from coboguider.config import CellConfig, Reaction, RobotConfig, SafetyConfig
from coboguider.errors import UsageError

SCRIPT_REACTIONS = ("stop_j", "speed_stop", "protective_stop")
"""Reactions sent through ur_rtde's control script."""
DASHBOARD_REACTIONS = ("pause", "protective_stop")
"""Reactions sent (or released) through the dashboard server."""
IO_REACTIONS = ("safeguard_output", "slider")
"""Reactions sent through ur_rtde's ``RTDEIOInterface`` (its input recipes)."""
REACTIONS: tuple[str, ...] = get_args(Reaction)
"""What a stop can send (see the module docstring)."""


@dataclass(frozen=True)
class URLinkConfig:
    """Settings of the robot link: the cell's robot configuration, and what only the link adds (SI units).

    Attributes:
        robot: the robot and how CoboGuider talks to it (``[robot]``,
            :class:`~coboguider.config.RobotConfig`): the controller's address, model and RTDE
            rate, the reactions and their deadlines, the registers, the heartbeat.
        drives_robot: CoboGuider moves the robot itself (the reaction-time protocol): a control
            interface is opened (its script replaces the cell's program).
        stale_limit_s: the link is dead when the controller timestamp has not advanced
            for longer than this, s; a cell's link takes the monitor's (``[safety] stale_limit_s``,
            :meth:`of`), and the default is the monitor's default.
        speed_slider: the link sets the speed slider (slider reaction, speed scaling): it
            needs ``RTDEIOInterface`` even without an IO reaction (:func:`sets_slider`).
        deceleration_rad_s2: deceleration of the leading joint for ``stop_j`` / ``speed_stop``, rad/s^2.
        connect_deadline_s: deadline of each probe and each constructor, s.
        disconnect_deadline_s: deadline of each ``disconnect()`` (ur_rtde sleeps 0.5 s in it), s.
    """

    robot: RobotConfig = field(default_factory=RobotConfig)
    drives_robot: bool = False
    stale_limit_s: float = SafetyConfig.stale_limit_s
    speed_slider: bool = False
    deceleration_rad_s2: float = 4.0
    connect_deadline_s: float = 2.0
    disconnect_deadline_s: float = 1.5

    @classmethod
    def of(cls, config: CellConfig, drives_robot: bool = False) -> URLinkConfig:
        """The link settings of a cell configuration (``drives_robot``: CoboGuider moves the robot
        itself, as in the reaction-time protocol).

        Raises:
            UsageError: a script reaction on a cell whose program does not embed the URCap (one line).
        """
        return cls(config.robot, drives_robot, config.safety.stale_limit_s, sets_slider(config))

    def __post_init__(self) -> None:
        for mode in self.modes:
            if mode not in REACTIONS:
                raise ValueError(f"reaction {mode!r} is not one of {REACTIONS}")
        why = script_refusal(self.modes, self.robot.external_control_urcap, self.drives_robot)
        if why:
            raise UsageError(why)

    @property
    def modes(self) -> tuple[str, ...]:
        """The reaction, then its escalation chain."""
        return (self.robot.reaction, *self.robot.escalation)

    @property
    def heartbeat_register(self) -> int | None:
        """RTDE input integer register the heartbeat counter is written to
        (:mod:`coboguider.io.robot.guard`); None: no heartbeat (disabled, or an observe-only link)."""
        beat = self.robot.heartbeat
        return beat.input_register if beat.enabled and self.robot.reaction != "observe" else None

    @property
    def guard_register(self) -> int | None:
        """RTDE output integer register the guard reports its state in; None: not read."""
        return self.robot.heartbeat.guard_register if self.robot.heartbeat.enabled else None

    @property
    def heartbeat_output(self) -> int | None:
        """Standard digital output toggled at each heartbeat (a square wave for a watchdog
        relay); None: none."""
        output = self.robot.heartbeat.output
        return output if self.heartbeat_register is not None and output >= 0 else None

    @property
    def uses_dashboard(self) -> bool:
        """True when a reaction is sent or released through the dashboard server."""
        return any(m in DASHBOARD_REACTIONS for m in self.modes)

    @property
    def uses_io(self) -> bool:
        """True when ur_rtde's ``RTDEIOInterface`` (and the input fields it claims) is needed."""
        beat = self.heartbeat_register is not None or self.heartbeat_output is not None
        return beat or self.speed_slider or any(m in IO_REACTIONS for m in self.modes)

    @property
    def uses_script(self) -> bool:
        """True when a control interface (ur_rtde's control script) is needed."""
        return self.drives_robot or any(m in SCRIPT_REACTIONS for m in self.modes)


def script_refusal(modes: tuple[str, ...], external_control_urcap: bool, drives_robot: bool) -> str | None:
    """Why these reactions must not be used on a cell that runs its own program, or None."""
    script = [m for m in modes if m in SCRIPT_REACTIONS]
    if not script or external_control_urcap or drives_robot:
        return None
    return (
        f"robot reaction {script[0]} needs ur_rtde's control script, and uploading it stops the program the "
        f"cell runs: use safeguard_output, pause or slider, or set robot.external_control_urcap = true if the "
        f"program embeds ur_rtde's External Control URCap"
    )


def sets_slider(config: CellConfig) -> bool:
    """True when the reactions may set the speed slider: the slider reaction, speed or separation
    scaling, or a bracelet whose loss slows the robot (``[haptic] on_lost = "slow"``)."""
    r = config.robot
    bracelet_slows = config.haptic.on_lost == "slow" and any(w.bracelet_port for w in config.workers)
    return "slider" in (r.reaction, *r.escalation) or r.speed_scaling or r.separation_scaling or bracelet_slows
