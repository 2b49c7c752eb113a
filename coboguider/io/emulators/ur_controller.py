"""Protocol-level emulator of a UR10 controller for the real ``ur_rtde`` client.

Run it as its own process (ur_rtde's constructors hold the GIL while they block)::

    python -m coboguider.io.emulators.ur_controller --host 127.0.0.1 \
        [--frequency 500] [--trajectory FILE.csv] [--controller-major 5]

It serves, on ``--host``:

* RTDE on TCP 30004: handshake ``V`` / ``v`` / ``O`` / ``I`` / ``S`` / ``P`` and ``U``
  data packages streamed at each output recipe's frequency (clamped to the
  controller frequency), with UR's documented field types.
* The dashboard on TCP 29999: ``PolyscopeVersion``, ``get serial number``,
  ``robotmode``, ``safetystatus``, ``power on|off``, ``brake release``, ``play``,
  ``pause``, ``stop``, ``unlock protective stop``... plus fault-injection
  commands: ``emulator silence`` (RTDE sockets stay open, nothing is sent),
  ``emulator drop`` (RTDE sockets and the 30004 listener are closed),
  ``emulator resume`` (back to normal), ``emulator status``.
* The script port TCP 30003: the uploaded ``rtde_control`` URScript is
  recognised and its register handshake is run by this process: command id in
  ``input_int_register_0``, arguments in ``input_double_register_*``, state in
  ``output_int_register_0`` (1 ready, 2 done).

Kinematics (joint space, SI units: s, rad, rad/s, rad/s^2): the robot plays a
joint trajectory (CSV ``t,q0..q5``, looping; a return segment closes an open
trajectory) at a playback rate scaled by the speed slider, unless commanded.
``moveJ``, ``speedJ``, ``servoJ``, ``stopJ``, ``speedStop``, ``servoStop`` and
``triggerProtectiveStop`` act on the model. A stop during playback decelerates
*along the path* and pauses playback; any other stop decelerates each joint.
Playback resumes only on dashboard ``play`` (after ``unlock protective stop``
for a protective stop): the arm first returns to the paused path point with a
joint move if a command moved it away. A slider step from exactly 0 to a
non-zero value triggers a protective stop, as on real controllers.

Program state: ``runtime_state`` / the program-running status bit describe the
uploaded rtde_control script only; the trajectory playback stands for the
cell's own motion and is not a program. Dashboard ``stop`` ends the script and
stops script-commanded motion but not playback; ``pause`` pauses both.
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import re
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

RTDE_PORT = 30004
DASHBOARD_PORT = 29999
SCRIPT_PORT = 30003

UR10_SPEED_LIMITS_RAD_S = np.array([2.094, 2.094, 3.142, 3.142, 3.142, 3.142])
"""UR10 joint speed limits, rad/s (120 deg/s base/shoulder, 180 deg/s the others)."""

# --- RTDE wire format ------------------------------------------------------

STRUCT_OF_TYPE = {
    "BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
    "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I",
}


def _register_types(prefix: str) -> dict[str, str]:
    types = {f"{prefix}_bit_registers0_to_31": "UINT32", f"{prefix}_bit_registers32_to_63": "UINT32"}
    types.update({f"{prefix}_bit_register_{i}": "BOOL" for i in range(64, 128)})
    types.update({f"{prefix}_int_register_{i}": "INT32" for i in range(48)})
    types.update({f"{prefix}_double_register_{i}": "DOUBLE" for i in range(48)})
    return types


OUTPUT_TYPES: dict[str, str] = {
    "timestamp": "DOUBLE", "actual_execution_time": "DOUBLE", "robot_mode": "INT32",
    "joint_mode": "VECTOR6INT32", "safety_mode": "INT32", "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D", "speed_scaling": "DOUBLE",
    "target_speed_fraction": "DOUBLE", "actual_momentum": "DOUBLE", "actual_main_voltage": "DOUBLE",
    "actual_robot_voltage": "DOUBLE", "actual_robot_current": "DOUBLE",
    "actual_digital_input_bits": "UINT64", "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32", "robot_status_bits": "UINT32", "safety_status_bits": "UINT32",
    "analog_io_types": "UINT32", "standard_analog_input0": "DOUBLE", "standard_analog_input1": "DOUBLE",
    "standard_analog_output0": "DOUBLE", "standard_analog_output1": "DOUBLE", "io_current": "DOUBLE",
    "elbow_position": "VECTOR3D", "elbow_velocity": "VECTOR3D", "tool_mode": "UINT32",
    "tool_analog_input_types": "UINT32", "tool_analog_input0": "DOUBLE", "tool_analog_input1": "DOUBLE",
    "tool_output_voltage": "INT32", "tool_output_current": "DOUBLE", "tool_temperature": "DOUBLE",
    "tcp_force_scalar": "DOUBLE", "payload": "DOUBLE", "payload_cog": "VECTOR3D",
    "payload_inertia": "VECTOR6D", "script_control_line": "UINT32", "tool_output_mode": "UINT8",
    "tool_digital_output0_mode": "UINT8", "tool_digital_output1_mode": "UINT8",
    "euromap67_input_bits": "UINT32", "euromap67_output_bits": "UINT32",
    "euromap67_24V_voltage": "DOUBLE", "euromap67_24V_current": "DOUBLE",
}
OUTPUT_TYPES.update({name: "VECTOR6D" for name in (
    "target_q", "target_qd", "target_qdd", "target_current", "target_moment", "actual_q", "actual_qd",
    "actual_qdd", "actual_current", "actual_current_as_torque", "actual_moment", "joint_control_output",
    "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose", "target_TCP_speed",
    "joint_temperatures", "actual_joint_voltage", "ft_raw_wrench")})
OUTPUT_TYPES.update(_register_types("output"))
OUTPUT_TYPES.update(_register_types("input"))

INPUT_TYPES: dict[str, str] = {
    "speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE",
    "standard_digital_output_mask": "UINT8", "standard_digital_output": "UINT8",
    "configurable_digital_output_mask": "UINT8", "configurable_digital_output": "UINT8",
    "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE", "standard_analog_output_1": "DOUBLE",
    "external_force_torque": "VECTOR6D",
}
INPUT_TYPES.update(_register_types("input"))

MSG_PROTOCOL_VERSION, MSG_CONTROL_VERSION = ord("V"), ord("v")
MSG_SETUP_OUTPUTS, MSG_SETUP_INPUTS = ord("O"), ord("I")
MSG_START, MSG_PAUSE, MSG_DATA = ord("S"), ord("P"), ord("U")


def pack_message(msg_type: int, payload: bytes = b"") -> bytes:
    """RTDE package: big-endian uint16 size (header included), uint8 type, payload."""
    return struct.pack(">HB", len(payload) + 3, msg_type) + payload


def recipe_format(types: list[str]) -> struct.Struct:
    """Big-endian struct for a recipe's field types (raises KeyError on an unknown type)."""
    return struct.Struct(">" + "".join(STRUCT_OF_TYPE[t] for t in types))


# --- Trajectory and kinematics ---------------------------------------------


@dataclass(frozen=True)
class JointTrajectory:
    """Looping joint trajectory: times ``t_s`` (N,), s, and positions ``q_rad`` (N, 6), rad."""

    t_s: np.ndarray
    q_rad: np.ndarray

    @property
    def period_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def sample(self, tau_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (rad) and path slope dq/dtau (rad/s) at playback time ``tau_s`` (looped)."""
        tau = self.t_s[0] + (tau_s - self.t_s[0]) % self.period_s
        i = int(np.clip(np.searchsorted(self.t_s, tau, side="right") - 1, 0, len(self.t_s) - 2))
        h = self.t_s[i + 1] - self.t_s[i]
        slope = (self.q_rad[i + 1] - self.q_rad[i]) / h
        return self.q_rad[i] + slope * (tau - self.t_s[i]), slope


def close_loop(t_s: np.ndarray, q_rad: np.ndarray, speed_fraction: float = 0.5) -> JointTrajectory:
    """Append a cosine-blended return segment from the last to the first point if they differ.

    The return segment's peak joint speed is ``speed_fraction`` of the UR10 limits.
    """
    gap = q_rad[0] - q_rad[-1]
    if np.max(np.abs(gap)) < 1e-6:
        return JointTrajectory(t_s, q_rad)
    duration = max(0.5, float(np.max(np.abs(gap) * math.pi / 2 / (speed_fraction * UR10_SPEED_LIMITS_RAD_S))))
    s = np.linspace(0.0, 1.0, max(10, int(duration * 100)))[1:]
    ret_q = q_rad[-1] + np.outer((1 - np.cos(np.pi * s)) / 2, gap)
    return JointTrajectory(np.concatenate([t_s, t_s[-1] + s * duration]), np.vstack([q_rad, ret_q]))


def load_trajectory_csv(path: str) -> JointTrajectory:
    """Read ``t,q0..q5`` rows (s, rad); a header row is allowed. Times must strictly increase."""
    rows = []
    with open(path, newline="") as f:
        for row in csv.reader(f):
            try:
                rows.append([float(x) for x in row[:7]])
            except ValueError:
                continue
    data = np.array(rows, dtype=float)
    if data.ndim != 2 or data.shape[0] < 2 or data.shape[1] != 7 or np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"{path}: need >= 2 rows of t,q0..q5 with strictly increasing t")
    return close_loop(data[:, 0], data[:, 1:])


def default_trajectory() -> JointTrajectory:
    """Built-in part-supply cycle (8 s): pick at the side, swing, place in front, swing back."""
    pick = np.array([-1.2, -1.9, 1.9, -1.6, -1.57, 0.0])
    place = np.array([0.4, -1.4, 1.5, -1.7, -1.57, 0.6])
    t = np.linspace(0.0, 8.0, 801)
    blend = (1 - np.cos(2 * np.pi * t / 8.0)) / 2
    lift = 0.25 * np.sin(2 * np.pi * t / 4.0) ** 2
    q = pick + np.outer(blend, place - pick)
    q[:, 1] -= lift
    q[:, 2] += 0.5 * lift
    return JointTrajectory(t, q)


_UR10_DH = (  # d, a, alpha (m, m, rad)
    (0.1273, 0.0, math.pi / 2), (0.0, -0.612, 0.0), (0.0, -0.5723, 0.0),
    (0.163941, 0.0, math.pi / 2), (0.1157, 0.0, -math.pi / 2), (0.0922, 0.0, 0.0))


def tcp_pose(q: np.ndarray) -> list[float]:
    """UR10 flange pose in the base frame from the DH model: x, y, z (m), rotation vector (rad)."""
    T = np.eye(4)
    for qi, (d, a, alpha) in zip(q, _UR10_DH):
        ct, st, ca, sa = math.cos(qi), math.sin(qi), math.cos(alpha), math.sin(alpha)
        T = T @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                          [0, sa, ca, d], [0, 0, 0, 1]])
    R = T[:3, :3]
    angle = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2)))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    n = np.linalg.norm(axis)
    rotvec = axis / n * angle if n > 1e-9 else np.zeros(3)
    return [*T[:3, 3], *rotvec]


def trapezoid(distance: float, v_max: float, a_max: float) -> tuple[float, float, float]:
    """Time-optimal rest-to-rest profile: (cruise speed, accel time, total time), SI units."""
    if distance <= 0.0:
        return 0.0, 0.0, 0.0
    v = min(v_max, math.sqrt(distance * a_max))
    t_acc = v / a_max
    return v, t_acc, 2 * t_acc + (distance - v * t_acc) / v


def trapezoid_position(t: float, distance: float, v: float, t_acc: float, t_total: float) -> tuple[float, float]:
    """Travelled distance and speed at time ``t`` of a :func:`trapezoid` profile."""
    if t >= t_total:
        return distance, 0.0
    a = v / t_acc
    if t < t_acc:
        return 0.5 * a * t * t, a * t
    if t > t_total - t_acc:
        r = t_total - t
        return distance - 0.5 * a * r * r, a * r
    return 0.5 * v * t_acc + v * (t - t_acc), v


# --- Controller model --------------------------------------------------------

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

    def field_value(self, name: str):
        """Value of output field ``name`` in UR's documented type."""
        if name == "timestamp":
            return self.timestamp_s
        if name in ("actual_q", "target_q"):
            return list(self.q)
        if name in ("actual_qd", "target_qd"):
            return list(self.qd)
        if name in ("actual_TCP_pose", "target_TCP_pose"):
            return tcp_pose(self.q)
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


# --- Servers -----------------------------------------------------------------


def _listen(host: str, port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((host, port))
    s.listen(8)
    return s


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("peer closed")
        buf += chunk
    return buf


class RTDEConnection:
    """One RTDE client connection: answers requests, streams the output recipe after ``S``."""

    def __init__(self, sock: socket.socket, server: "Emulator") -> None:
        self.sock, self.server, self.c = sock, server, server.controller
        self.send_lock = threading.Lock()
        self.output: tuple[list[str], struct.Struct, int, int] | None = None  # names, fmt, id, decimation
        self.inputs: dict[int, tuple[list[str], struct.Struct]] = {}
        self.streaming = False
        self.closed = False
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        threading.Thread(target=self._serve, daemon=True).start()
        threading.Thread(target=self._stream, daemon=True).start()

    def send(self, data: bytes) -> None:
        if self.server.silent:
            return
        with self.send_lock:
            self.sock.sendall(data)

    def close(self) -> None:
        self.closed = True
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()

    def _serve(self) -> None:
        try:
            while not self.closed:
                size, msg_type = struct.unpack(">HB", _recv_exact(self.sock, 3))
                self._handle(msg_type, _recv_exact(self.sock, size - 3))
        except (ConnectionError, OSError, struct.error) as exc:
            log.info("RTDE connection ended: %s", exc)
        finally:
            self.close()
            self.server.forget(self)

    def _handle(self, msg_type: int, payload: bytes) -> None:
        c = self.c
        if msg_type == MSG_PROTOCOL_VERSION:
            version = struct.unpack(">H", payload)[0]
            self.send(pack_message(msg_type, struct.pack(">B", int(version in (1, 2)))))
        elif msg_type == MSG_CONTROL_VERSION:
            major = self.server.controller_major
            version = (5, 11, 1, 108318) if major > 3 else (3, 15, 7, 106331)
            self.send(pack_message(msg_type, struct.pack(">IIII", major, *version[1:])))
        elif msg_type == MSG_SETUP_OUTPUTS:
            frequency = struct.unpack(">d", payload[:8])[0]
            names = [n for n in payload[8:].decode().split(",") if n]
            types = [OUTPUT_TYPES.get(n, "NOT_FOUND") for n in names]
            recipe_id = 0
            if "NOT_FOUND" in types:
                log.warning("output recipe asks for unknown fields: %s",
                            [n for n, t in zip(names, types) if t == "NOT_FOUND"])
            else:
                recipe_id = 1
                decimation = max(1, round(c.frequency_hz / min(max(frequency, 1.0), c.frequency_hz)))
                self.output = (names, recipe_format(types), recipe_id, decimation)
                log.info("output recipe %.0f Hz (every %d ticks): %d fields", frequency, decimation, len(names))
            self.send(pack_message(msg_type, struct.pack(">B", recipe_id) + ",".join(types).encode()))
        elif msg_type == MSG_SETUP_INPUTS:
            names = [n for n in payload.decode().split(",") if n]
            log.debug("input recipe %d: %s", len(self.inputs) + 1, names)
            types = [INPUT_TYPES.get(n, "NOT_FOUND") for n in names]
            recipe_id = 0
            if "NOT_FOUND" not in types:
                recipe_id = len(self.inputs) + 1
                self.inputs[recipe_id] = (names, recipe_format(types))
            else:
                log.warning("input recipe asks for unknown fields: %s", names)
            self.send(pack_message(msg_type, struct.pack(">B", recipe_id) + ",".join(types).encode()))
        elif msg_type == MSG_START:
            self.streaming = self.output is not None
            self.send(pack_message(msg_type, struct.pack(">B", int(self.streaming))))
        elif msg_type == MSG_PAUSE:
            self.streaming = False
            self.send(pack_message(msg_type, struct.pack(">B", 1)))
        elif msg_type == MSG_DATA:
            recipe = self.inputs.get(payload[0])
            if recipe is None:
                log.warning("data package for unknown input recipe %d", payload[0])
                return
            names, fmt = recipe
            values = dict(zip(names, fmt.unpack(payload[1:1 + fmt.size])))
            with c.lock:
                c.on_inputs(values)
        else:
            log.warning("unhandled RTDE message type %r", chr(msg_type))

    def _stream(self) -> None:
        c = self.c
        with c.lock:
            next_tick = c.ticks + 1
        while not self.closed:
            with c.lock:
                while c.ticks < next_tick and not self.closed:
                    c.tick.wait(0.1)
                if self.closed:
                    return
                if not self.streaming or self.output is None:
                    next_tick = c.ticks + 1
                    continue
                names, fmt, recipe_id, decimation = self.output
                next_tick = (c.ticks // decimation + 1) * decimation
                values = []
                for name in names:
                    v = c.field_value(name)
                    values.extend(v) if isinstance(v, list) else values.append(v)
            try:
                self.send(pack_message(MSG_DATA, struct.pack(">B", recipe_id) + fmt.pack(*values)))
            except OSError:
                return


class Emulator:
    """The three servers and the control loop of one emulated controller."""

    def __init__(self, host: str, controller: Controller, controller_major: int) -> None:
        self.host, self.controller, self.controller_major = host, controller, controller_major
        self.silent = False
        self.dropped = False
        self.connections: list[RTDEConnection] = []
        self.conn_lock = threading.Lock()
        self.rtde_listener: socket.socket | None = _listen(host, RTDE_PORT)
        self.dashboard_listener = _listen(host, DASHBOARD_PORT)
        self.script_listener = _listen(host, SCRIPT_PORT)

    def forget(self, conn: RTDEConnection) -> None:
        with self.conn_lock:
            if conn in self.connections:
                self.connections.remove(conn)

    def run(self) -> None:
        threading.Thread(target=self._accept_rtde, daemon=True).start()
        threading.Thread(target=self._accept, args=(self.dashboard_listener, self._dashboard), daemon=True).start()
        threading.Thread(target=self._accept, args=(self.script_listener, self._script), daemon=True).start()
        log.info("UR controller emulator on %s (RTDE %d, dashboard %d, script %d), %.0f Hz",
                 self.host, RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT, self.controller.frequency_hz)
        self._control_loop()

    def _control_loop(self) -> None:
        c = self.controller
        dt = 1.0 / c.frequency_hz
        next_t = time.monotonic()
        while True:
            next_t += dt
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                log.warning("control loop %.3f s late: resynchronising", -delay)
                next_t = time.monotonic()
            with c.lock:
                c.step(dt)
                c.ticks += 1
                c.tick.notify_all()

    def _accept_rtde(self) -> None:
        while True:
            listener = self.rtde_listener
            if listener is None:
                time.sleep(0.01)
                continue
            try:
                sock, _ = listener.accept()
            except OSError:
                continue
            if self.dropped:
                sock.close()
                continue
            with self.conn_lock:
                self.connections.append(RTDEConnection(sock, self))

    @staticmethod
    def _accept(listener: socket.socket, handler) -> None:
        while True:
            sock, _ = listener.accept()
            threading.Thread(target=handler, args=(sock,), daemon=True).start()

    # -- fault injection
    def fault(self, what: str) -> str:
        if what == "silence":
            self.silent = True
        elif what == "drop":
            self.dropped = True
            listener, self.rtde_listener = self.rtde_listener, None
            if listener is not None:
                listener.shutdown(socket.SHUT_RDWR)  # wakes the blocked accept()
                listener.close()
            with self.conn_lock:
                conns = list(self.connections)
            for conn in conns:
                conn.close()
        elif what == "resume":
            self.silent = False
            if self.dropped:
                self.rtde_listener = _listen(self.host, RTDE_PORT)
                self.dropped = False
        elif what != "status":
            return f"emulator: unknown fault '{what}' (silence, drop, resume, status)"
        with self.controller.lock:
            c = self.controller
            return (f"emulator: silent={self.silent} dropped={self.dropped} motion={c.motion.kind} "
                    f"safety_mode={c.safety_mode} slider={c.slider:.3f} script={c.script_running} "
                    f"t={c.timestamp_s:.3f}")

    # -- dashboard
    def _dashboard(self, sock: socket.socket) -> None:
        f = sock.makefile("rwb", buffering=0)
        try:
            f.write(b"Connected: Universal Robots Dashboard Server\n")
            for raw in f:
                line = raw.decode(errors="replace").strip()
                reply = self.dashboard_reply(line)
                log.debug("dashboard %r -> %r", line, reply)
                f.write(reply.encode() + b"\n")
                if line == "quit":
                    break
        except OSError as exc:
            log.info("dashboard connection ended: %s", exc)
        finally:
            sock.close()

    def dashboard_reply(self, line: str) -> str:
        """Answer one dashboard command line like a PolyScope 5 (or 3) dashboard server."""
        c = self.controller
        cmd = line.lower()
        if cmd.startswith("emulator"):
            reply = self.fault(cmd[len("emulator"):].strip())
            log.warning("dashboard %r -> %s", line, reply)
            return reply
        with c.lock:
            if cmd == "polyscopeversion":
                return "URSoftware 5.11.1.108318 (Mar 22 2021)" if self.controller_major > 3 \
                    else "URSoftware 3.15.7.106331 (Nov 27 2021)"
            if cmd == "get serial number":
                return "20185500042"
            if cmd == "get robot model":
                return "UR10"
            if cmd == "is in remote control":
                return "true"
            if cmd == "robotmode":
                return "Robotmode: " + {3: "POWER_OFF", 5: "IDLE", 7: "RUNNING"}[c.robot_mode]
            if cmd == "safetystatus":
                return "Safetystatus: " + ("NORMAL" if c.safety_mode == SAFETY_NORMAL else "PROTECTIVE_STOP")
            if cmd == "safetymode":
                return "Safetymode: " + ("NORMAL" if c.safety_mode == SAFETY_NORMAL else "PROTECTIVE_STOP")
            if cmd == "power on":
                c.robot_mode = max(c.robot_mode, ROBOT_MODE_IDLE)
                return "Powering on"
            if cmd == "power off":
                c.robot_mode = ROBOT_MODE_POWER_OFF
                return "Powering off"
            if cmd == "brake release":
                if c.robot_mode == ROBOT_MODE_POWER_OFF:
                    return "Brake release failed: robot is powered off"
                c.robot_mode = ROBOT_MODE_RUNNING
                return "Brake releasing"
            if cmd == "unlock protective stop":
                if c.safety_mode != SAFETY_PROTECTIVE_STOP:
                    return "Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective stop before unlocking"
                c.safety_mode = SAFETY_NORMAL
                c.script_paused = c.script_running
                return "Protective stop releasing"
            if cmd == "close safety popup":
                return "closing safety popup"
            if cmd == "play":
                return "Starting program" if c.play() else "Failed to execute: play"
            if cmd == "pause":
                c.stop(2.0)
                c.script_paused = c.script_running
                return "Pausing program"
            if cmd == "stop":
                if c.motion.kind != "playback":
                    c.stop(2.0)
                c.script_running = False
                return "Stopped"
            if cmd == "running":
                return f"Program running: {str(c.runtime_state == RUNTIME_PLAYING).lower()}"
            if cmd == "programstate":
                return {RUNTIME_PLAYING: "PLAYING", RUNTIME_PAUSED: "PAUSED"}.get(c.runtime_state, "STOPPED") \
                    + " rtde_control"
            if cmd == "quit":
                return "Disconnected"
        return f"could not understand: '{line}'"

    # -- script port
    def _script(self, sock: socket.socket) -> None:
        buf = b""
        try:
            while True:
                ready, _, _ = select.select([sock], [], [], 0.2)
                if ready:
                    chunk = sock.recv(65536)
                    if not chunk:
                        break
                    buf += chunk
                if buf and (buf.rstrip().endswith(b"\nend") or not ready):
                    self._run_script(buf.decode(errors="replace"))
                    buf = b""
        except OSError as exc:
            log.info("script connection ended: %s", exc)
        finally:
            sock.close()

    def _run_script(self, text: str) -> None:
        log.debug("script of %d bytes received", len(text))
        if "def rtde_control():" not in text:
            log.warning("script of %d bytes is not the rtde_control script: ignored", len(text))
            return
        offsets = [re.search(rf"global reg_offset_{kind}\s*=\s*(\d+)", text) for kind in ("int", "float")]
        with self.controller.lock:
            self.controller.start_script(*(int(m.group(1)) if m else 0 for m in offsets))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    parser.add_argument("--frequency", type=float, default=None,
                        help="controller frequency, Hz (default 500 e-Series, 125 CB3)")
    parser.add_argument("--trajectory", help="CSV t,q0..q5 (s, rad) played in a loop")
    parser.add_argument("--controller-major", type=int, default=5, help="controller major version (3 = CB3)")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    frequency = args.frequency or (500.0 if args.controller_major > 3 else 125.0)
    trajectory = load_trajectory_csv(args.trajectory) if args.trajectory else default_trajectory()
    Emulator(args.host, Controller(trajectory, frequency), args.controller_major).run()


if __name__ == "__main__":
    main()
