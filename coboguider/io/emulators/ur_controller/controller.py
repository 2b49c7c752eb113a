"""The emulated controller's state and its motion model (SI units: s, rad, rad/s, rad/s^2)."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

import numpy as np

from coboguider.io.emulators.ur_controller.kinematics import (
    UR10_SPEED_LIMITS_RAD_S, JointTrajectory, calibrated_dh, tcp_pose, trapezoid, trapezoid_position)
from coboguider.io.emulators.ur_controller.wire import OUTPUT_TYPES
from coboguider.kinematics.ur_models import DH, UR10E

log = logging.getLogger(__name__)

ROBOT_MODE_POWER_OFF, ROBOT_MODE_IDLE, ROBOT_MODE_RUNNING = 3, 5, 7
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP = 1, 3
RUNTIME_STOPPED, RUNTIME_PLAYING, RUNTIME_PAUSED = 1, 2, 4
REALTIME_COMMANDS = {6, 9, 10, 11, 24, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71}
CMD_MOVEJ, CMD_SPEEDJ, CMD_SERVOJ, CMD_SPEED_STOP, CMD_SERVO_STOP = 1, 9, 11, 15, 16
CMD_PROTECTIVE_STOP, CMD_STOPL, CMD_STOPJ, CMD_STOP_SCRIPT = 31, 33, 34, 255
PROTECTIVE_STOP_DECEL_RAD_S2 = 8.0


@dataclass
class Motion:
    """Current motion command. ``kind``: playback, movej, speedj, servoj, stop, hold."""

    kind: str = "playback"
    decel_rad_s2: float = 0.0
    target: np.ndarray | None = None
    start_q: np.ndarray | None = None
    profile: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distance: float = 0.0
    elapsed_s: float = 0.0
    accel_rad_s2: float = 0.0
    lookahead_s: float = 0.1
    then_playback: bool = False
    sync_cmd: bool = False


@dataclass
class Controller:
    """Shared state of the emulated controller; every method is called with ``lock`` held."""

    trajectory: JointTrajectory
    frequency_hz: float
    dh: DH = field(default_factory=lambda: calibrated_dh(UR10E))
    tcp_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lock: threading.RLock = field(default_factory=threading.RLock)
    tick: threading.Condition = field(init=False)
    ticks: int = 0
    timestamp_s: float = 0.0
    q: np.ndarray = field(init=False)
    qd: np.ndarray = field(default_factory=lambda: np.zeros(6))
    tau_s: float = 0.0
    rate: float = 1.0
    rate_target: float = 1.0
    rate_accel: float = 1.0
    motion: Motion = field(default_factory=Motion)
    slider: float = 1.0
    robot_mode: int = ROBOT_MODE_RUNNING
    safety_mode: int = SAFETY_NORMAL
    script_running: bool = False
    script_paused: bool = False
    script_executing: bool = False
    reg_offset_int: int = 0
    reg_offset_float: int = 0
    inputs: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    pose_of_q: tuple[bytes, list[float]] = field(default=(b"", []), init=False, repr=False)

    def __post_init__(self) -> None:
        self.tick = threading.Condition(self.lock)
        self.q = self.trajectory.sample(0.0)[0].copy()

    # -- reported state
    @property
    def speed_scaling(self) -> float:
        return 0.0 if self.safety_mode != SAFETY_NORMAL else self.slider

    @property
    def runtime_state(self) -> int:
        """State of the URScript program (the rtde_control script); trajectory playback is not a program."""
        if not self.script_running:
            return RUNTIME_STOPPED
        return RUNTIME_PAUSED if self.script_paused or self.safety_mode != SAFETY_NORMAL else RUNTIME_PLAYING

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
            running = self.script_running and self.runtime_state == RUNTIME_PLAYING
            return int(power) | (int(running) << 1)
        if name == "safety_status_bits":
            return 1 if self.safety_mode == SAFETY_NORMAL else (1 << 2) | (1 << 10)
        if name == "speed_scaling":
            return self.speed_scaling
        if name == "target_speed_fraction":
            return self.slider
        if name in ("actual_main_voltage", "actual_robot_voltage"):
            return 48.0
        if name == "joint_temperatures":
            return [30.0] * 6
        if name.startswith(("output_", "input_")) and "register" in name:
            store = self.outputs if name.startswith("output_") else self.inputs
            return store.get(name, False if OUTPUT_TYPES[name] == "BOOL" else 0)
        kind = OUTPUT_TYPES[name]
        return [0.0] * (6 if "6" in kind else 3) if kind.startswith("VECTOR") else 0

    # -- script register handshake
    def _in_int(self, i: int) -> int:
        return int(self.inputs.get(f"input_int_register_{i + self.reg_offset_int}", 0))

    def _in_float(self, i: int) -> float:
        return float(self.inputs.get(f"input_double_register_{i + self.reg_offset_float}", 0.0))

    def _signal(self, value: int) -> None:
        self.outputs[f"output_int_register_{self.reg_offset_int}"] = value

    def start_script(self, reg_offset_int: int, reg_offset_float: int) -> None:
        self.reg_offset_int, self.reg_offset_float = reg_offset_int, reg_offset_float
        self.script_running, self.script_paused, self.script_executing = True, False, False
        self.outputs[f"output_int_register_{2 + reg_offset_int}"] = 0
        self._signal(1)
        log.info("rtde_control script running (register offsets int %d, float %d)", reg_offset_int, reg_offset_float)

    def on_inputs(self, values: dict) -> None:
        """Apply one input package (RTDEControlInterface / RTDEIOInterface recipes)."""
        if values.get("speed_slider_mask") == 1 and "speed_slider_fraction" in values:
            self.set_slider(float(values["speed_slider_fraction"]))
        self.inputs.update({k: v for k, v in values.items() if "register" in k})
        if not self.script_running or self.script_paused:
            return
        cmd = self._in_int(0)
        if cmd in REALTIME_COMMANDS:
            self.run_command(cmd)
            self._signal(1)
        elif cmd == 0:
            if self.script_executing and not self.motion.sync_cmd:
                self.script_executing = False
                self._signal(1)
        elif not self.script_executing:
            self.script_executing = True
            if self.run_command(cmd):
                self._signal(2)

    def set_slider(self, fraction: float) -> None:
        fraction = min(1.0, max(0.0, fraction))
        if self.slider == 0.0 and fraction > 0.0:
            log.warning("speed slider stepped from 0 to %.3f: protective stop (as a real controller)", fraction)
            self.protective_stop()
        self.slider = fraction

    def run_command(self, cmd: int) -> bool:
        """Execute script command ``cmd``; True when it is done now, False when done later."""
        q6 = np.array([self._in_float(i) for i in range(6)])
        if cmd == CMD_MOVEJ:
            async_ = self._in_int(1) == 1
            self.start_movej(q6, self._in_float(6), self._in_float(7), sync_cmd=not async_)
            return async_
        if cmd == CMD_SPEEDJ:
            self.motion = Motion("speedj", target=np.clip(q6, -UR10_SPEED_LIMITS_RAD_S, UR10_SPEED_LIMITS_RAD_S),
                                 accel_rad_s2=max(self._in_float(6), 1e-3))
        elif cmd == CMD_SERVOJ:
            self.motion = Motion("servoj", target=q6, lookahead_s=max(self._in_float(9), 1.0 / self.frequency_hz))
        elif cmd in (CMD_SPEED_STOP, CMD_SERVO_STOP, CMD_STOPJ, CMD_STOPL):
            self.stop(max(self._in_float(0), 0.1))
        elif cmd == CMD_PROTECTIVE_STOP:
            self.protective_stop()
        elif cmd == CMD_STOP_SCRIPT:
            self.script_running = self.script_executing = False
            log.info("rtde_control script stopped by the client")
            return False
        else:
            log.warning("script command %d has no effect in this emulator (acknowledged)", cmd)
        return True

    # -- motion
    def start_movej(self, target: np.ndarray, v: float, a: float, sync_cmd: bool = False,
                    then_playback: bool = False) -> None:
        distance = float(np.max(np.abs(target - self.q)))
        v = max(v, 1e-3) * max(self.speed_scaling, 1e-3)
        self.motion = Motion("movej", target=target.copy(), start_q=self.q.copy(), distance=distance,
                             profile=trapezoid(distance, v, max(a, 1e-3)), sync_cmd=sync_cmd,
                             then_playback=then_playback)

    def stop(self, decel_rad_s2: float) -> None:
        if self.motion.kind == "playback":
            self.rate_target, self.rate_accel = 0.0, decel_rad_s2
        elif self.motion.kind != "hold":
            self.motion = Motion("stop", decel_rad_s2=decel_rad_s2)

    def protective_stop(self) -> None:
        self.safety_mode = SAFETY_PROTECTIVE_STOP
        self.stop(PROTECTIVE_STOP_DECEL_RAD_S2)
        log.warning("protective stop")

    def play(self) -> bool:
        """Dashboard ``play``: resume playback (returning to the paused path point first)."""
        if self.safety_mode != SAFETY_NORMAL or self.robot_mode != ROBOT_MODE_RUNNING:
            return False
        self.script_paused = False
        path_q = self.trajectory.sample(self.tau_s)[0]
        if self.motion.kind == "playback":
            self.rate_target, self.rate_accel = 1.0, 1.5
        elif np.max(np.abs(path_q - self.q)) > 1e-4:
            self.start_movej(path_q, 0.5, 1.0, then_playback=True)
        else:
            self._to_playback()
        return True

    def _to_playback(self) -> None:
        self.motion = Motion("playback")
        self.rate, self.rate_target, self.rate_accel = 0.0, 1.0, 1.5

    def step(self, dt: float) -> None:
        """Advance the model by ``dt`` seconds."""
        self.timestamp_s += dt
        m = self.motion
        if self.robot_mode != ROBOT_MODE_RUNNING and m.kind not in ("hold", "stop"):
            self.stop(PROTECTIVE_STOP_DECEL_RAD_S2)
            m = self.motion
        if m.kind == "playback":
            slope = self.trajectory.sample(self.tau_s)[1] * self.speed_scaling
            peak = max(float(np.max(np.abs(slope))), 1e-6)
            delta = self.rate_accel * dt / peak
            self.rate = min(self.rate_target, self.rate + delta) if self.rate < self.rate_target \
                else max(self.rate_target, self.rate - delta)
            self.tau_s += self.rate * self.speed_scaling * dt
            q_new = self.trajectory.sample(self.tau_s)[0]
            self.qd = (q_new - self.q) / dt
            self.q = q_new
            if self.rate == 0.0 and self.rate_target == 0.0:
                self.motion = Motion("hold")
                self.qd = np.zeros(6)
            return
        if m.kind == "movej":
            m.elapsed_s += dt
            s, _ = trapezoid_position(m.elapsed_s, m.distance, *m.profile)
            frac = s / m.distance if m.distance > 0 else 1.0
            q_new = m.start_q + frac * (m.target - m.start_q)
            self.qd = (q_new - self.q) / dt
            self.q = q_new
            if m.elapsed_s >= m.profile[2]:
                self.qd = np.zeros(6)
                if m.then_playback:
                    self._to_playback()
                else:
                    self.motion = Motion("hold")
                if m.sync_cmd and self.script_running:
                    self._signal(2 if self._in_int(0) != 0 else 1)
                    self.script_executing = self._in_int(0) != 0
            return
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

