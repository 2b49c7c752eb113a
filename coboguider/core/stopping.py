"""How a UR controller brakes and ramps its speed scaling: the one owner of these rates and of
UR's published stopping data.

Used by the emulated controller (:mod:`coboguider.emulators.ur_controller.controller`), the
simulated robot (:mod:`coboguider.sim.playback`), the monitor's ISO/TS 15066 ``S_p``
(:attr:`coboguider.core.field.IsoSeparation.stopping_time_s`) and the monitor's lead time for the
speed slider (:class:`SliderLead`).

The speed scaling ``s`` (RTDE ``speed_scaling``) follows what is asked of the robot within the
controller's acceleration limits, the leading joint gaining at most :data:`PROGRAM_ACCEL_RAD_S2`
and losing at most :data:`PROGRAM_STOP_DECEL_RAD_S2` per second (a pause, a program stop, a
lower slider). In a safety stop (protective or safeguard) the robot is at rest within its
stopping time ``T_s`` (:func:`stopping_time_s`), whatever its speed: ``s`` falls linearly from
its value at the stop to 0 in ``T_s`` (:func:`brake_per_s`), so a point moving at ``v`` travels
``v T_s / 2`` more (ISO/TS 15066's ``S_s``, the ``"linear"`` stopping model).

UR's stopping data (:data:`UR10_CB3_STOPPING`): the UR10/CB3 User Manual (the edition for
software 3.x/5.x on CB3, copyright 2009-2020, section 1.6.2 "Stopping times of the Safety
System", page 14) gives the worst-case stopping time (stop category 0) for each TCP speed limit
of the safety system, measured at 100 % extension with the maximum payload (10 kg). The same
manual (section 4, "Monitoring of safety inputs", figure 4.2) says how a category 1 or 2 stop
(a safeguard stop) is monitored: braking begins within 24 ms, and every joint stays below the
speed of a constant deceleration from its Normal-mode speed limit to rest in 500 ms, so the
robot is at rest within 524 ms at any speed (:data:`MONITORED_STOP_S`); the table's values at
the smallest limits (450 ms at 1.0 m/s) are below that, the ones above 1.5 m/s above it.

The UR10e user manual gives its stopping data (chapter "Stopping Time and Stopping Distance",
stop categories 0, 1 and 2; joints 0, 1 and 2; 33/66/100 % of speed, payload and extension) as
graphs only; they are not encoded here: the UR10/CB3 table stands in for the UR10e, and an
e-Series whose safety configuration sets a Stopping Time Limit (the controller then lowers the
program's speed to keep it; e-Series manuals, "Stopping Time and Stopping Distance") is
configured with that limit (``[safety.iso] robot_stopping_time_s``).

Units: s, m/s, kg, rad/s, rad/s^2; extension as a fraction of the reach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PROGRAM_STOP_DECEL_RAD_S2 = 4.0
"""Deceleration of the leading joint for a pause or stop of the program, and when the speed
slider is lowered, rad/s^2."""
PROGRAM_ACCEL_RAD_S2 = 2.0
"""... when the motion speeds up again (play after pause, safeguard released, a higher slider), rad/s^2."""
MONITORED_STOP_S = 0.524
"""UR10/CB3 User Manual, figure 4.2: a category 1 or 2 stop is monitored to begin braking within
24 ms and to bring every joint to rest within 24 + 500 ms, s (beyond it: a category 0 stop)."""


@dataclass(frozen=True)
class StoppingData:
    """A robot's published worst-case stopping times on a grid of payload, extension and speed.

    Attributes:
        source: where the values are from (manual, edition, section or figure, and how they
            were read: a table's values, or a graph's with the read-off uncertainty).
        payload_kg: the grid's payloads, kg, increasing.
        extension: the grid's extensions, fractions of the reach, increasing.
        tcp_speed_m_s: the grid's TCP speeds (the safety system's TCP speed limit), m/s, increasing.
        stopping_time_s: the stopping times, s, indexed [payload][extension][speed].
    """

    source: str
    payload_kg: tuple[float, ...]
    extension: tuple[float, ...]
    tcp_speed_m_s: tuple[float, ...]
    stopping_time_s: tuple[tuple[tuple[float, ...], ...], ...]

    def __post_init__(self) -> None:
        shape = (len(self.payload_kg), len(self.extension), len(self.tcp_speed_m_s))
        if np.shape(self.stopping_time_s) != shape:
            raise ValueError(f"{self.source}: stopping times must be {shape} (payload, extension, speed)")
        for axis in (self.payload_kg, self.extension, self.tcp_speed_m_s):
            if any(b <= a for a, b in zip(axis, axis[1:])):
                raise ValueError(f"{self.source}: grid axes must increase")


UR10_CB3_STOPPING = StoppingData(
    source=(
        "UR10/CB3 User Manual (CB3, copyright 2009-2020), 1.6.2 'Stopping times of the Safety System', p. 14: "
        "the worst-case stopping time (stop category 0) per TCP speed limit, 100 % extension, 10 kg; "
        "table values (the fourth row is printed '1.5 m/s', between 2.0 and 3.0 m/s: read as 2.5 m/s)"
    ),
    payload_kg=(10.0,),
    extension=(1.0,),
    tcp_speed_m_s=(1.0, 1.5, 2.0, 2.5, 3.0),
    stopping_time_s=(((0.45, 0.50, 0.55, 0.60, 0.65),),),
)
"""The UR10's stopping data (also used for the UR10e, whose data are graphs not encoded here)."""


def _along(axis: tuple[float, ...], x: float, values: np.ndarray) -> np.ndarray:
    """``values`` (first axis along ``axis``) interpolated at ``x``: linear inside the grid, the
    first grid value below it (never extrapolated downward: a stop is not assumed quicker than
    the data show), and above it the last segment's slope when that grows, else the last value."""
    grid = np.asarray(axis)
    if len(grid) == 1 or x <= grid[0]:
        return values[0]
    if x >= grid[-1]:
        slope = (values[-1] - values[-2]) / (grid[-1] - grid[-2])
        return values[-1] + np.maximum(slope, 0.0) * (x - grid[-1])
    i = int(np.searchsorted(grid, x)) - 1
    w = (x - grid[i]) / (grid[i + 1] - grid[i])
    return values[i] * (1.0 - w) + values[i + 1] * w


def stopping_time_s(
    tcp_speed_m_s: float, payload_kg: float, extension: float = 1.0, data: StoppingData = UR10_CB3_STOPPING
) -> float:
    """The robot's stopping time ``T_s`` from its published data, s: interpolated in payload,
    extension and TCP speed; below the data's smallest value of each the value there (never
    extrapolated downward), above the largest extrapolated upward where the time grows.

    Args:
        tcp_speed_m_s: the TCP speed limit of the robot's safety configuration, m/s (UR's
            table is per limit; a robot moving slower stops no later).
        payload_kg: the payload at the tool flange, kg.
        extension: the arm's extension, a fraction of its reach (1: fully extended, the worst).
        data: the model's :class:`StoppingData`.
    """
    times = np.asarray(data.stopping_time_s, dtype=float)
    times = _along(data.payload_kg, payload_kg, times)
    times = _along(data.extension, extension, times)
    return float(_along(data.tcp_speed_m_s, tcp_speed_m_s, times))


def brake_per_s(scaling: float, stopping_time_s: float) -> float:
    """How fast the speed scaling falls in a safety stop, 1/s: from ``scaling`` (its value at the
    stop) to rest in ``stopping_time_s`` (> 0, s), linearly (a constant deceleration of every
    joint along the path)."""
    return scaling / stopping_time_s


def joint_brake_rad_s2(joint_speeds_rad_s: np.ndarray, stopping_time_s: float) -> float:
    """The deceleration that brings the leading joint of a motion that speed scaling does not ramp
    (speedj, servoj) to rest in ``stopping_time_s`` (s), rad/s^2 (> 0, also for a robot at rest)."""
    return max(float(np.max(np.abs(joint_speeds_rad_s))), 1e-6) / stopping_time_s


@dataclass(frozen=True, slots=True)
class SliderLead:
    """How far ahead a speed slider set now must look: ``T_lead = fixed_s + ramp_s * (1 - rho)``
    for a slider that keeps the share ``rho`` of the current speed (<= 1; a rise has no ramp
    to wait for).

    Attributes:
        fixed_s: the robot's reaction (from the command to the controller acting on it) plus one
            monitor period (the next chance to correct), s; a float, or (T,) for a block.
        ramp_s: the slider's ramp at the controller's limits from the joints' current speeds to
            rest (:data:`PROGRAM_STOP_DECEL_RAD_S2` on the leading joint; a ramp to the share
            ``rho`` takes ``1 - rho`` of it), s; a float, or (T,).
    """

    fixed_s: float | np.ndarray
    ramp_s: float | np.ndarray

    @property
    def longest_s(self) -> float | np.ndarray:
        """``T_lead`` for a slider down to rest, the longest, s."""
        return self.fixed_s + self.ramp_s

    def per_sample(self) -> SliderLead:
        """A block's lead with a trailing axis, to broadcast against (T, n_pairs)."""
        return SliderLead(np.asarray(self.fixed_s)[..., None], np.asarray(self.ramp_s)[..., None])


def slider_lead(robot_reaction_time_s: float, joint_speeds_rad_s: np.ndarray, period_s: float) -> SliderLead:
    """The :class:`SliderLead` of one robot sample.

    Args:
        robot_reaction_time_s: the robot's reaction time, s (``[safety.iso] robot_reaction_time_s``).
        joint_speeds_rad_s: the joints' current speeds, rad/s, (6,).
        period_s: the monitor's period, s (one robot sample).
    """
    lead_rad_s = max(abs(float(x)) for x in joint_speeds_rad_s)
    return SliderLead(robot_reaction_time_s + period_s, lead_rad_s / PROGRAM_STOP_DECEL_RAD_S2)
