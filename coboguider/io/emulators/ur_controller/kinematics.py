"""Joint trajectories and motion profiles of the emulated controller (SI units: s, rad)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass

import numpy as np

UR10_SPEED_LIMITS_RAD_S = np.array([2.094, 2.094, 3.142, 3.142, 3.142, 3.142])
"""UR10 joint speed limits, rad/s (120 deg/s base/shoulder, 180 deg/s the others)."""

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

