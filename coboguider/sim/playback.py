"""How the simulated UR plays its program: the speed scaling of its trajectory limiter, with ramps.

A UR runs its program at a *speed scaling* ``s`` in [0, 1] (RTDE guide: ``speed_scaling``,
"speed scaling of the trajectory limiter"; ur_rtde ``RTDEReceiveInterface.getSpeedScaling``):
the program counter advances ``s`` program seconds per second and every joint moves at ``s``
times its programmed speed. ``s`` follows what is asked of the robot, never at once:

- *The speed slider* (RTDE ``target_speed_fraction``, set with ur_rtde's
  ``RTDEIOInterface.setSpeedSlider``): ``s`` moves towards the slider within the controller's
  own acceleration limits, the leading joint gaining at most :data:`PROGRAM_ACCEL_RAD_S2` and
  losing at most :data:`PROGRAM_STOP_DECEL_RAD_S2` per second (the controller's rates,
  :mod:`coboguider.core.stopping`, which the controller emulator uses too). Where the program asks for no
  joint speed (a dwell) nothing accelerates, and ``s`` takes the slider's value at once.
- *A stop* (the reactions of stop category 1 and 2: protective stop, safeguard stop, pause,
  ``stopJ``): the robot brakes along its path and is at rest within its stopping time ``T_s``
  (:attr:`coboguider.core.field.IsoSeparation.stopping_time_s`: UR's published stopping data,
  :mod:`coboguider.core.stopping`; the UR10/CB3 user manual, 1.6.2 "Stopping times of the Safety
  System", gives 450-650 ms for TCP speed limits of 1.0-3.0 m/s at full extension and 10 kg).
  The simulated robot takes the whole of ``T_s``, whatever its speed, as the emulated controller
  does (:func:`coboguider.core.stopping.brake_per_s`): ``s`` falls linearly from its value at the
  command to 0 in ``T_s``, so a point moving at ``v`` travels ``v T_s / 2`` more, the
  ``"linear"`` stopping model of ISO/TS 15066's ``S_s`` (:class:`coboguider.core.field.IsoSeparation`).
- *After a stop* ``s`` ramps back up to the slider at the acceleration limit, as above.
- *Every command* (stop, release, slider) takes effect the robot's reaction time after it was
  sent (:class:`DelayedCommands`; ``[safety.iso] robot_reaction_time_s``, the robot's part of
  ISO/TS 15066's ``T_r``: from the stop signal to the start of braking).

Units: SI (s; joint speeds rad/s, accelerations rad/s^2); ``s`` and the slider are fractions.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from coboguider.core.stopping import PROGRAM_ACCEL_RAD_S2, PROGRAM_STOP_DECEL_RAD_S2, brake_per_s

REST_FRACTION_OF_A_STEP = 1e-9
"""Braking, a scaling left below this fraction of one step's fall is rest (rounding of the sum), 1."""
SLOWEST_PROGRAMMED_RAD_S = 1e-6
"""Programmed joint speeds below this count as a dwell (the scaling's ramp is then immediate), rad/s."""


@dataclass(frozen=True)
class Playback:
    """The robot's speed scaling and, while it brakes for a stop, how fast it falls.

    Attributes:
        scaling: the actual speed scaling ``s``, in [0, 1] (0: the program stands still).
        brake_per_s: while a stop is in force, the fall of ``s`` per second (its value at the
            stop command over ``T_s``); 0 otherwise.
    """

    scaling: float = 1.0
    brake_per_s: float = 0.0

    @property
    def at_rest(self) -> bool:
        """The program stands still (``s == 0``)."""
        return self.scaling == 0.0


def next_playback(
    now: Playback, slider: float, stop: bool, programmed_rad_s: float, dt_s: float, stopping_time_s: float
) -> Playback:
    """The playback ``dt_s`` seconds later.

    Args:
        now: the playback at the start of the interval.
        slider: the speed slider in force, in [0.01, 1].
        stop: a stop is in force (the robot brakes to rest and stays there).
        programmed_rad_s: the leading joint's programmed speed (at ``s = 1``) here, rad/s.
        dt_s: the interval, s.
        stopping_time_s: ``T_s``, the robot's stopping time, s (> 0).
    """
    if stop:
        brake = now.brake_per_s if now.brake_per_s > 0.0 else brake_per_s(now.scaling, stopping_time_s)
        left = now.scaling - brake * dt_s
        return Playback(left if left > REST_FRACTION_OF_A_STEP * brake * dt_s else 0.0, brake)
    lead = max(programmed_rad_s, SLOWEST_PROGRAMMED_RAD_S)
    if slider < now.scaling:
        return Playback(max(slider, now.scaling - PROGRAM_STOP_DECEL_RAD_S2 * dt_s / lead))
    return Playback(min(slider, now.scaling + PROGRAM_ACCEL_RAD_S2 * dt_s / lead))


@dataclass
class DelayedCommands:
    """The robot's side of the commands: each takes effect ``delay_s`` after it was sent.

    Attributes:
        delay_s: the robot's reaction time, s (>= 0; 0: at the next step).
        slider: the speed slider in force at the robot, in [0.01, 1].
        stop: a stop is in force at the robot (it starts so: a cell starts stopped).
    """

    delay_s: float
    slider: float = 1.0
    stop: bool = True
    _pending: deque[tuple[float, float, bool]] = field(default_factory=deque, init=False, repr=False)

    def send(self, t_s: float, slider: float, stop: bool) -> None:
        """Send the policy's newest slider and stop at ``t_s`` (s); what is due by ``t_s`` takes effect."""
        self._pending.append((t_s + self.delay_s, slider, stop))
        while self._pending and self._pending[0][0] <= t_s + 1e-9:
            _, self.slider, self.stop = self._pending.popleft()
