"""The emulated controller's state and motion model (SI units: s, rad, rad/s, rad/s^2).

Who moves the arm, as on a real controller:

- the *loaded program* (``cell.urp``, the program the cell runs, made on the teach pendant): the
  joint trajectory played with a program counter :attr:`Program.tau_s` (time along the program's
  motion at full speed, s). It is PLAYING when the emulator starts (started on the pendant).
- an *uploaded script* (script port 30003): a script replaces the program (the program stops);
  ur_rtde's ``rtde_control`` script is run by :mod:`.script`.

Speed scaling (RTDE ``speed_scaling``) time-scales the motion, as UR's trajectory limiter does:
the program counter advances at ``speed_scaling`` program seconds per second. It follows the
speed slider (``target_speed_fraction``) and falls to 0, with a decelerating ramp, for a pause,
a stop and every safety stop (protective stop, safeguard stop). A safety stop brings the robot
to rest within its stopping time from UR's published data (:func:`coboguider.core.stopping.stopping_time_s`:
the UR10/CB3 user manual, 1.6.2 "Stopping times of the Safety System": 450-650 ms for TCP speed
limits of 1.0-3.0 m/s at full extension and 10 kg), whatever its speed, as the simulated robot
does: the speed scaling falls linearly from its value at the stop to 0 in that time
(:func:`coboguider.core.stopping.brake_per_s`); a pause or a program stop ramps at the
controller's program limits (:data:`~coboguider.core.stopping.PROGRAM_STOP_DECEL_RAD_S2`).

Safety: a safeguard-stop safety input wired to a standard digital output (``safeguard_output``)
is active low, as UR's safety inputs are (an open circuit stops the robot): once that output is
low the safety status is SAFEGUARD_STOP. UR's CB3 manual: by default the Safeguard Reset function
is configured on inputs 0 and 1, so the stop lasts until the output is high again *and* the reset
input is pulsed (:meth:`Controller.safeguard_reset_pressed`, the dashboard's ``emulator reset``);
only with ``safeguard_reset = "automatic"`` (Safeguard Reset unconfigured) does the program
continue by itself once the output is high. Codes are UR's (RTDE guide: ``safety_mode`` /
``safety_status``, ``safety_status_bits``, ``runtime_state``), from :mod:`coboguider.io.robot.ur_protocol`.

The cell's program may write the same output (``program_writes_output``): it sets it high every
:data:`PROGRAM_WRITE_PERIOD_S` of program time, as a program line or thread would, while it runs.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from coboguider.core.stopping import (
    PROGRAM_ACCEL_RAD_S2,
    PROGRAM_STOP_DECEL_RAD_S2,
    brake_per_s,
    joint_brake_rad_s2,
    stopping_time_s,
)
from coboguider.core.ur_models import DH, UR10E
from coboguider.emulators.ur_controller.kinematics import (
    UR10_SPEED_LIMITS_RAD_S,
    JointTrajectory,
    calibrated_dh,
    tcp_pose,
    trapezoid,
    trapezoid_position,
)
from coboguider.emulators.ur_controller.wire import OUTPUT_TYPES
from coboguider.io.robot.ur_protocol import (
    ROBOT_MODE_IDLE,
    ROBOT_MODE_RUNNING,
    RUNTIME_PAUSED,
    RUNTIME_PAUSING,
    RUNTIME_PLAYING,
    RUNTIME_STOPPED,
    RUNTIME_STOPPING,
    SAFETY_BIT_NORMAL,
    SAFETY_BIT_PROTECTIVE,
    SAFETY_BIT_SAFEGUARD,
    SAFETY_BIT_STOPPED,
    SAFETY_NORMAL,
    SAFETY_PROTECTIVE_STOP,
    SAFETY_SAFEGUARD_STOP,
)

log = logging.getLogger(__name__)

PROGRAM_WRITE_PERIOD_S = 0.2
"""A program that writes the safeguard output sets it high this often (program time), s."""
DEFAULT_TCP_SPEED_LIMIT_M_S = 1.5
"""The emulated safety configuration's TCP speed limit, m/s (CoboGuider's ``robot_max_speed_m_s``
default): with :data:`DEFAULT_PAYLOAD_KG` it gives the stopping time (UR's table: 500 ms)."""
DEFAULT_PAYLOAD_KG = 10.0
"""The emulated arm's payload, kg (the UR10's rated payload: UR's table is measured with it)."""
PROTECTIVE_UNLOCK_DELAY_S = 5.0
"""A protective stop can be unlocked only this long after it occurred (dashboard manual), s."""


@dataclass
class Program:
    """The loaded program: its name, ``runtime_state`` code and program counter ``tau_s`` (s)."""

    name: str = "cell.urp"
    state: int = RUNTIME_PLAYING
    tau_s: float = 0.0


@dataclass
class Motion:
    """Current motion. ``kind``: program (follow the loaded program), movej, speedj, servoj,
    stop (decelerate each joint), hold. ``target``: joint targets (movej, servoj: rad) or speeds
    (speedj: rad/s), ``start_q``: where a movej started (rad); zeros for the other kinds."""

    kind: str = "program"
    decel_rad_s2: float = 0.0
    target: np.ndarray = field(default_factory=lambda: np.zeros(6))
    start_q: np.ndarray = field(default_factory=lambda: np.zeros(6))
    profile: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distance: float = 0.0
    elapsed_s: float = 0.0
    accel_rad_s2: float = 0.0
    lookahead_s: float = 0.1
    then_program: bool = False
    on_done: Callable[[], None] | None = None


@dataclass
class Controller:
    """Shared state of the emulated controller; every method is called with ``lock`` held.

    Attributes:
        safeguard_output: standard digital output wired to a safeguard-stop safety input
            (active low), or None when nothing is wired.
        safeguard_reset: ``"manual"`` (UR's default: a reset input must be pulsed after the
            output is high again) or ``"automatic"``.
        program_writes_output: a standard output the cell's program sets high (None: none).
        remote_control: an e-Series in remote control (False: local control, state-changing
            dashboard commands are refused).
        dh: the (calibrated) DH parameters of the emulated arm; tcp_m: TCP in the flange frame, m.
        stopping_time_s: how long a safety stop takes from full speed to rest, s (UR's stopping
            data at the safety configuration's TCP speed limit and the payload:
            :data:`DEFAULT_TCP_SPEED_LIMIT_M_S`, :data:`DEFAULT_PAYLOAD_KG` unless given).
    """

    trajectory: JointTrajectory
    frequency_hz: float
    safeguard_output: int | None = None
    safeguard_reset: str = "manual"
    program_writes_output: int | None = None
    remote_control: bool = True
    dh: DH = field(default_factory=lambda: calibrated_dh(UR10E))
    tcp_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stopping_time_s: float = field(
        default_factory=lambda: stopping_time_s(DEFAULT_TCP_SPEED_LIMIT_M_S, DEFAULT_PAYLOAD_KG)
    )
    lock: threading.RLock = field(default_factory=threading.RLock)
    tick: threading.Condition = field(init=False)
    ticks: int = 0
    timestamp_s: float = 0.0
    q: np.ndarray = field(init=False)
    qd: np.ndarray = field(default_factory=lambda: np.zeros(6))
    program: Program = field(default_factory=Program)
    motion: Motion = field(default_factory=Motion)
    scaling: float = 1.0
    safety_brake_per_s: float = 0.0
    """In a safety stop, the fall of the speed scaling per second (from its value at the stop to
    rest in :attr:`stopping_time_s`), 1/s."""
    slider: float = 1.0
    robot_mode: int = ROBOT_MODE_RUNNING
    safety_mode: int = SAFETY_NORMAL
    protective_stop_t: float = -np.inf
    digital_outputs: int = 0
    relay_open: bool = False
    """A watchdog relay in the safeguard circuit has opened it (:mod:`.watchdog`)."""
    script_running: bool = False
    script_paused: bool = False
    inputs: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    pose_of_q: tuple[bytes, list[float]] = field(default=(b"", []), init=False, repr=False)
    commands_received: int = 0
    """Requests that could change the robot's state (dashboard commands, scripts, RTDE inputs)."""
    next_write_tau_s: float = 0.0

    def __post_init__(self) -> None:
        self.tick = threading.Condition(self.lock)
        self.q = self.trajectory.sample(0.0)[0].copy()
        self._update_safety()

    # -- reported state
    @property
    def runtime_state(self) -> int:
        """``runtime_state`` of what runs: the uploaded script, else the loaded program."""
        if self.script_running:
            return RUNTIME_PAUSED if self.script_paused else RUNTIME_PLAYING
        return self.program.state

    def tcp_pose(self) -> list[float]:
        """``actual_TCP_pose`` at the current ``q`` (computed once per position: every client and
        both TCP fields of a tick share it)."""
        key = self.q.tobytes()
        if self.pose_of_q[0] != key:
            self.pose_of_q = (key, tcp_pose(self.dh, self.q, self.tcp_m))
        return self.pose_of_q[1]

    def field_value(self, name: str):
        """Value of output field ``name`` in UR's documented type."""
        if name == "timestamp":
            return self.timestamp_s
        if name in ("actual_q", "target_q"):
            return list(self.q)
        if name in ("actual_qd", "target_qd"):
            return list(self.qd)
        if name in ("actual_TCP_pose", "target_TCP_pose"):
            return self.tcp_pose()
        if name == "robot_mode":
            return self.robot_mode
        if name in ("safety_mode", "safety_status"):
            return self.safety_mode
        if name == "joint_mode":
            return [253 if self.robot_mode == ROBOT_MODE_RUNNING else 255] * 6
        if name == "runtime_state":
            return self.runtime_state
        if name == "robot_status_bits":
            power = self.robot_mode >= ROBOT_MODE_IDLE
            return int(power) | (int(self.runtime_state == RUNTIME_PLAYING) << 1)
        if name == "safety_status_bits":
            bit = {
                SAFETY_NORMAL: SAFETY_BIT_NORMAL,
                SAFETY_PROTECTIVE_STOP: SAFETY_BIT_PROTECTIVE,
                SAFETY_SAFEGUARD_STOP: SAFETY_BIT_SAFEGUARD,
            }[self.safety_mode]
            return (1 << bit) | (0 if self.safety_mode == SAFETY_NORMAL else 1 << SAFETY_BIT_STOPPED)
        if name == "speed_scaling":
            return self.scaling
        if name == "target_speed_fraction":
            return self.slider
        if name == "actual_digital_output_bits":
            return self.digital_outputs
        if name in ("actual_main_voltage", "actual_robot_voltage"):
            return 48.0
        if name == "joint_temperatures":
            return [30.0] * 6
        if name.startswith(("output_", "input_")) and "register" in name:
            store = self.outputs if name.startswith("output_") else self.inputs
            return store.get(name, False if OUTPUT_TYPES[name] == "BOOL" else 0)
        kind = OUTPUT_TYPES[name]
        return [0.0] * (6 if "6" in kind else 3) if kind.startswith("VECTOR") else 0

    # -- inputs from RTDE clients (RTDEIOInterface recipes)
    def set_slider(self, fraction: float) -> None:
        fraction = min(1.0, max(0.0, fraction))
        if self.slider == 0.0 and fraction > 0.0:
            log.warning("speed slider stepped from 0 to %.3f: protective stop (as a real controller)", fraction)
            self.protective_stop()
        self.slider = fraction

    def set_digital_outputs(self, mask: int, bits: int) -> None:
        """Standard digital outputs 0..7: those in ``mask`` take their value from ``bits``."""
        self.digital_outputs = (self.digital_outputs & ~mask) | (bits & mask)
        self._update_safety()

    def set_relay_open(self, is_open: bool) -> None:
        """A watchdog relay in the safeguard circuit opens (True) or closes it."""
        self.relay_open = is_open
        self._update_safety()

    def _output_low(self) -> bool:
        return self.safeguard_output is not None and not (self.digital_outputs >> self.safeguard_output) & 1

    def _safeguard_input_low(self) -> bool:
        """The safeguard circuit is open: the wired output low, or the watchdog relay in series open."""
        return self._output_low() or self.relay_open

    def _update_safety(self) -> None:
        """The safeguard-stop input follows its circuit: the wired output and a watchdog relay in
        series (active low: either open stops the robot); with automatic reset the stop ends when
        the circuit is closed again, else at the reset (:meth:`safeguard_reset_pressed`)."""
        if self.safety_mode == SAFETY_PROTECTIVE_STOP:
            return
        output_low = self._output_low()
        low = self._safeguard_input_low()
        if low and self.safety_mode == SAFETY_NORMAL:
            why = f"digital output {self.safeguard_output} is low" if output_low else "the watchdog relay is open"
            log.warning("safeguard stop: %s", why)
            self.safety_mode = SAFETY_SAFEGUARD_STOP
            self._start_safety_braking()
        elif not low and self.safety_mode == SAFETY_SAFEGUARD_STOP and self.safeguard_reset == "automatic":
            log.warning("safeguard stop reset (automatic): the safeguard circuit is closed again")
            self.safety_mode = SAFETY_NORMAL

    def safeguard_reset_pressed(self) -> bool:
        """The Safeguard Reset input pulsed (the reset button): ends a safeguard stop whose input is
        high again; True if it did."""
        if self.safety_mode != SAFETY_SAFEGUARD_STOP or self._safeguard_input_low():
            return False
        log.warning("safeguard stop reset (manual): the reset input was pulsed")
        self.safety_mode = SAFETY_NORMAL
        return True

    def _program_writes(self) -> None:
        """The cell's program sets its output high every PROGRAM_WRITE_PERIOD_S of program time."""
        n = self.program_writes_output
        if n is None or self.program.state != RUNTIME_PLAYING or self.program.tau_s < self.next_write_tau_s:
            return
        self.next_write_tau_s = self.program.tau_s + PROGRAM_WRITE_PERIOD_S
        if not (self.digital_outputs >> n) & 1:
            log.warning("the cell's program sets digital output %d high", n)
        self.set_digital_outputs(1 << n, 1 << n)

    def _start_safety_braking(self) -> None:
        """A safety stop begins: the speed scaling and the motions it does not ramp (speedj,
        servoj) brake to rest in :attr:`stopping_time_s` from where they are now."""
        self.safety_brake_per_s = brake_per_s(self.scaling, self.stopping_time_s)
        self._stop_unscaled_motion(self.safety_stop_decel_rad_s2())

    def safety_stop_decel_rad_s2(self) -> float:
        """The joints' deceleration in a safety stop of a motion speed scaling does not ramp: the
        leading joint at rest in :attr:`stopping_time_s`, rad/s^2."""
        return joint_brake_rad_s2(self.qd, self.stopping_time_s)

    def _stop_unscaled_motion(self, decel_rad_s2: float) -> None:
        """Motions that speed scaling does not ramp (speedj, servoj) decelerate at once."""
        if self.motion.kind in ("speedj", "servoj"):
            self.motion = Motion("stop", decel_rad_s2=decel_rad_s2)

    def protective_stop(self) -> None:
        """Protective stop: motion ramps down; what runs (script or program) is paused."""
        self.safety_mode = SAFETY_PROTECTIVE_STOP
        self.protective_stop_t = self.timestamp_s
        if self.script_running:
            self.script_paused = True
            self.motion = Motion("stop", decel_rad_s2=self.safety_stop_decel_rad_s2())
        elif self.program.state in (RUNTIME_PLAYING, RUNTIME_PAUSING):
            self.program.state = RUNTIME_PAUSED
        self._start_safety_braking()
        log.warning("protective stop")

    def unlock_protective_stop(self) -> bool:
        """Dashboard ``unlock protective stop``: False until 5 s after the stop occurred."""
        if self.timestamp_s - self.protective_stop_t < PROTECTIVE_UNLOCK_DELAY_S:
            return False
        self.safety_mode = SAFETY_NORMAL
        self._update_safety()
        return True

    # -- the loaded program (dashboard play / pause / stop)
    def play(self) -> bool:
        """Dashboard ``play``: continue what is paused (a script, or the loaded program), start the
        loaded program from its beginning when it is stopped. False when the robot cannot run."""
        if self.safety_mode != SAFETY_NORMAL or self.robot_mode != ROBOT_MODE_RUNNING:
            return False
        if self.script_running:
            self.script_paused = False
            return True
        p = self.program
        if p.state in (RUNTIME_PAUSED, RUNTIME_PAUSING):
            p.state = RUNTIME_PLAYING
            log.info("program %s continues at %.3f s", p.name, p.tau_s)
        elif p.state in (RUNTIME_STOPPED, RUNTIME_STOPPING):
            p.state, p.tau_s = RUNTIME_PLAYING, 0.0
            log.info("program %s starts from its beginning", p.name)
            start = self.trajectory.sample(0.0)[0]
            if np.max(np.abs(start - self.q)) > 1e-4:
                self.start_movej(start, 0.5, 1.0, then_program=True)
            else:
                self.motion = Motion("program")
        return True

    def pause(self) -> bool:
        if self.script_running and not self.script_paused:
            self.script_paused = True
            self._stop_unscaled_motion(PROGRAM_STOP_DECEL_RAD_S2)
            return True
        if self.program.state == RUNTIME_PLAYING:
            self.program.state = RUNTIME_PAUSING
            return True
        return False

    def stop_program(self) -> bool:
        if self.script_running:
            self.end_script("stopped from the dashboard")
            self.motion = Motion("stop", decel_rad_s2=PROGRAM_STOP_DECEL_RAD_S2)
            return True
        if self.program.state in (RUNTIME_PLAYING, RUNTIME_PAUSING, RUNTIME_PAUSED):
            self.program.state = RUNTIME_STOPPING
            return True
        return False

    # -- scripts
    def start_script(self) -> None:
        """A script arrived on the script port: it replaces the loaded program, which stops."""
        if self.program.state != RUNTIME_STOPPED:
            log.warning("script received: program %s stopped at %.3f s", self.program.name, self.program.tau_s)
        self.program.state = RUNTIME_STOPPED
        self.motion = Motion("stop", decel_rad_s2=PROGRAM_STOP_DECEL_RAD_S2)
        self.script_running, self.script_paused = True, False

    def end_script(self, why: str) -> None:
        self.script_running = self.script_paused = False
        log.info("script ended: %s", why)

    def start_movej(
        self,
        target: np.ndarray,
        v: float,
        a: float,
        then_program: bool = False,
        on_done: Callable[[], None] | None = None,
    ) -> None:
        distance = float(np.max(np.abs(target - self.q)))
        self.motion = Motion(
            "movej",
            target=target.copy(),
            start_q=self.q.copy(),
            distance=distance,
            profile=trapezoid(distance, max(v, 1e-3), max(a, 1e-3)),
            then_program=then_program,
            on_done=on_done,
        )

    def stop_joints(self, decel_rad_s2: float) -> None:
        """Decelerate every joint (a script's stopj); no effect when already holding."""
        if self.motion.kind != "hold":
            self.motion = Motion("stop", decel_rad_s2=decel_rad_s2)

    # -- time step
    def _target_scaling(self) -> float:
        if self.safety_mode != SAFETY_NORMAL or self.robot_mode != ROBOT_MODE_RUNNING or self.script_paused:
            return 0.0
        if self.motion.kind == "program" or self.motion.then_program:
            return self.slider if self.program.state == RUNTIME_PLAYING else 0.0
        return self.slider

    def _ramp_scaling(self, dt: float, peak_rad_s: float) -> None:
        target = self._target_scaling()
        if target < self.scaling:
            if self.safety_mode != SAFETY_NORMAL:
                fall = self.safety_brake_per_s * dt
            else:
                fall = PROGRAM_STOP_DECEL_RAD_S2 * dt / max(peak_rad_s, 1e-6)
            # a ramp that ends within rounding of its target ends on it (1 - n * fall leaves ~1e-16)
            fallen = self.scaling - fall
            self.scaling = target if fallen <= target + 1e-12 else fallen
        else:
            self.scaling = min(target, self.scaling + PROGRAM_ACCEL_RAD_S2 * dt / max(peak_rad_s, 1e-6))

    def step(self, dt: float) -> None:
        """Advance the model by ``dt`` seconds; log the moment the robot comes to rest outside
        normal running (after a safety stop, a pause or a program stop: ``robot at rest``)."""
        moving = bool(np.any(self.qd))
        self._advance(dt)
        if (
            moving
            and not np.any(self.qd)
            and (self.safety_mode != SAFETY_NORMAL or self.runtime_state != RUNTIME_PLAYING)
        ):
            log.info("robot at rest (safety mode %d, runtime state %d)", self.safety_mode, self.runtime_state)

    def _advance(self, dt: float) -> None:
        self.timestamp_s += dt
        m = self.motion
        if m.kind == "program":
            slope = self.trajectory.sample(self.program.tau_s)[1]
            self._ramp_scaling(dt, float(np.max(np.abs(slope))))
            self.program.tau_s += self.scaling * dt
            self._program_writes()
            q_new = self.trajectory.sample(self.program.tau_s)[0]
            self.qd, self.q = (q_new - self.q) / dt, q_new
            if self.scaling == 0.0:
                self.qd = np.zeros(6)
                p = self.program
                p.state = {RUNTIME_PAUSING: RUNTIME_PAUSED, RUNTIME_STOPPING: RUNTIME_STOPPED}.get(p.state, p.state)
                if p.state == RUNTIME_STOPPED:
                    self.motion = Motion("hold")
            return
        if m.kind == "movej":
            self._ramp_scaling(dt, m.profile[0])
            m.elapsed_s += self.scaling * dt
            s, _ = trapezoid_position(m.elapsed_s, m.distance, *m.profile)
            q_new = m.start_q + (s / m.distance if m.distance > 0 else 1.0) * (m.target - m.start_q)
            self.qd, self.q = (q_new - self.q) / dt, q_new
            if m.elapsed_s >= m.profile[2]:
                self.qd = np.zeros(6)
                self.motion = Motion("program") if m.then_program else Motion("hold")
                if m.on_done is not None:
                    m.on_done()
            return
        self._ramp_scaling(dt, 1.0)
        if m.kind == "speedj":
            self.qd = self.qd + np.clip(m.target - self.qd, -m.accel_rad_s2 * dt, m.accel_rad_s2 * dt)
        elif m.kind == "servoj":
            self.qd = np.clip((m.target - self.q) / m.lookahead_s, -UR10_SPEED_LIMITS_RAD_S, UR10_SPEED_LIMITS_RAD_S)
        elif m.kind == "stop":
            self.qd = self.qd - np.clip(self.qd, -m.decel_rad_s2 * dt, m.decel_rad_s2 * dt)
            if not np.any(self.qd):
                self.motion = Motion("hold")
        else:
            self.qd = np.zeros(6)
        self.q = self.q + self.qd * dt
