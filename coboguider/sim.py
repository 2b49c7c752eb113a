"""A simulated collaborative cell, after the paper's gearbox study (sec. V).

The UR10 runs a part-supply cycle (:class:`RobotProgram`): it fetches a part from a tray,
carries it over to the worker's bench and puts it down at the drop point. The worker's hand
(:class:`HandModel`) assembles at the bench, takes each part once the robot has gone, now and
then reaches for it impatiently while the robot is still arriving, and in some cycles reaches
up to an overhead parts shelf right next to the robot's elbow path, far from the TCP: the
case a TCP-only monitor misses. The hand reacts to a stimulus (haptic, visual or none) after
a reaction delay drawn from the paper's measured distribution (sec. IV).

:func:`simulate` closes the loop at the robot rate: the :class:`~coboguider.monitor.Monitor`
assesses robot and hand, a warning onset stimulates the hand, a STOP freezes the robot
program. It writes a recording (``robot.csv`` in the ur_rtde recorder layout, ``bodies.csv``,
``truth.json`` with the injected events and the reaction delays drawn) that replays like a
real one. Everything is deterministic given the seed: the same seed gives byte-identical files.

Run::

    python -m coboguider.sim --out DIR [--duration 20] [--seed 0] [--feedback haptic]

Units: SI (m, s, rad, m/s, rad/s); positions in the controller's ``base`` frame.
"""

from __future__ import annotations

import argparse
import bisect
import json
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from coboguider.config import CellConfig, RobotConfig, load_config
from coboguider.errors import UsageError
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
from coboguider.kinematics.distances import TcpQuery, WholeArmQuery
from coboguider.kinematics.robot_models import load_robot
from coboguider.kinematics.ur10 import FLANGE_FRAME
from coboguider.monitor import Monitor
from coboguider.state import BodyState, Level, RobotState

log = logging.getLogger(__name__)

HAND = "hand"
"""Body part name of the simulated hand (the cell configuration must track exactly this part)."""

WAYPOINTS_RAD: dict[str, tuple[float, ...]] = {
    "home": (-0.373, -2.013, 2.168, -1.725, -1.571, -1.944),  # TCP ~ (-0.45, 0.00, 0.50) m
    "tray_up": (1.22, -1.363, 1.882, -2.09, -1.571, -0.351),  # TCP ~ (-0.10, -0.75, 0.35) m
    "tray": (1.22, -1.137, 2.015, -2.449, -1.571, -0.351),  # TCP ~ (-0.10, -0.75, 0.15) m
    "drop_up": (-0.019, -1.351, 1.867, -2.087, -1.571, -1.589),  # TCP ~ (-0.75, -0.15, 0.35) m
    "drop": (-0.019, -1.085, 2.007, -2.493, -1.571, -1.589),  # TCP ~ (-0.75, -0.15, 0.12) m
}
"""Taught joint waypoints, rad (URDF joint order), found by IK for a tool pointing down."""

CYCLE: tuple[tuple[str, str, str, float], ...] = (
    ("to_tray_up", "home", "tray_up", 1.8),
    ("descend_tray", "tray_up", "tray", 0.6),
    ("grip", "tray", "tray", 0.5),
    ("lift_tray", "tray", "tray_up", 0.6),
    ("transfer", "tray_up", "drop_up", 1.6),
    ("descend_drop", "drop_up", "drop", 0.6),
    ("release", "drop", "drop", 0.5),
    ("lift_drop", "drop", "drop_up", 0.6),
    ("to_home", "drop_up", "home", 1.0),
    ("home_dwell", "home", "home", 1.2),
)
"""The part-supply cycle: (segment name, from waypoint, to waypoint, duration s); 9 s in all."""

ASSEMBLY_POINT_M = (-0.85, 0.25, 0.05)
"""Where the worker's hand assembles on the bench, base frame, m."""
DROP_POINT_M = (-0.75, -0.15, 0.05)
"""Where the worker picks a delivered part up (on the bench under the drop pose), m."""
SHELF_OFFSET_M = (0.0, 0.0, 0.30)
"""The overhead shelf point: this far from the elbow at the middle of the transfer, m."""


# --------------------------------------------------------------------------- quintic segments


@dataclass(frozen=True)
class Quintic:
    """A quintic polynomial segment ``p(t) = sum c_i (t - t0)^i`` on ``[t0, t0 + duration_s]``.

    Attributes:
        t0_s: start time, s.
        duration_s: length, s (> 0).
        coeffs: polynomial coefficients, shape (6, dim), lowest order first.
    """

    t0_s: float
    duration_s: float
    coeffs: np.ndarray

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``t_s`` (clamped to the segment)."""
        u = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        c = self.coeffs
        p = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))))
        v = c[1] + u * (2 * c[2] + u * (3 * c[3] + u * (4 * c[4] + u * 5 * c[5])))
        a = 2 * c[2] + u * (6 * c[3] + u * (12 * c[4] + u * 20 * c[5]))
        return p, v, a


def quintic(t0_s: float, duration_s: float, start: Sequence[np.ndarray], end: Sequence[np.ndarray]) -> Quintic:
    """The quintic from ``start = (p0, v0, a0)`` at ``t0_s`` to ``end = (p1, v1, a1)`` after
    ``duration_s``; with zero end velocities and accelerations it is the minimum-jerk move."""
    p0, v0, a0 = (np.asarray(x, dtype=float) for x in start)
    p1, v1, a1 = (np.asarray(x, dtype=float) for x in end)
    T = duration_s
    h = p1 - p0
    c3 = (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
    c4 = (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
    c5 = (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T**2) / (2 * T**5)
    return Quintic(t0_s, duration_s, np.array([p0, v0, a0 / 2, c3, c4, c5]))


def _at_rest(p: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.asarray(p, dtype=float)
    return p, np.zeros_like(p), np.zeros_like(p)


# --------------------------------------------------------------------------- robot program


class RobotProgram:
    """The UR10's looping part-supply cycle: minimum-jerk joint moves between taught waypoints.

    Args:
        waypoints_rad: waypoint name -> joint positions, rad.
        cycle: (segment, from, to, duration s) rows; a row with from == to is a dwell.
            The cycle must end where it starts.
        model: the robot model (``[robot] model``) whose kinematics place the arm.
    """

    def __init__(self, waypoints_rad: dict[str, Sequence[float]] = WAYPOINTS_RAD,
                 cycle: Sequence[tuple[str, str, str, float]] = CYCLE, model: str = RobotConfig.model):
        if cycle[0][1] != cycle[-1][2]:
            raise ValueError(f"cycle must end where it starts: {cycle[0][1]!r} != {cycle[-1][2]!r}")
        self.waypoints_rad = {k: np.asarray(v, dtype=float) for k, v in waypoints_rad.items()}
        self.segment_names = tuple(row[0] for row in cycle)
        self._segments: list[Quintic] = []
        t = 0.0
        for _, a, b, duration in cycle:
            self._segments.append(quintic(t, duration, _at_rest(self.waypoints_rad[a]),
                                          _at_rest(self.waypoints_rad[b])))
            t = round(t + duration, 9)  # 9.0, not 8.999999999999998
        self.period_s = t
        """Cycle length, s."""
        self._starts = [s.t0_s for s in self._segments]
        self._model, _, _ = load_robot(model)
        self._data = self._model.createData()

    def segment(self, name: str) -> tuple[float, float]:
        """Start and end of a named segment within the cycle, s."""
        s = self._segments[self.segment_names.index(name)]
        return s.t0_s, s.t1_s

    def state(self, tau_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (rad) and velocities (rad/s) at program time ``tau_s`` (looping)."""
        phase = tau_s % self.period_s
        seg = self._segments[max(bisect.bisect_right(self._starts, phase) - 1, 0)]
        p, v, _ = seg.at(phase)
        return p, v

    def sample(self, rate_hz: float, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Times ``k / rate_hz`` (s) in ``[0, duration_s]`` and the joint positions there (rad)."""
        t = np.arange(int(math.floor(duration_s * rate_hz + 1e-9)) + 1) / rate_hz
        return t, np.array([self.state(tk)[0] for tk in t])

    def write_trajectory_csv(self, path: str | Path, rate_hz: float = 125.0) -> Path:
        """Write one cycle as ``t,q0..q5`` (s, rad), first and last row both home, for the
        controller emulator (``ur_controller --trajectory``), which loops it."""
        t, q = self.sample(rate_hz, self.period_s)
        lines = ["t," + ",".join(f"q{i}" for i in range(6))]
        lines += [",".join(repr(float(x)) for x in (tk, *qk)) for tk, qk in zip(t, q)]
        path = Path(path)
        path.write_text("\n".join(lines) + "\n")
        return path

    def joint_position(self, tau_s: float, joint: str) -> np.ndarray:
        """Position of a joint's origin (e.g. ``"elbow_joint"``) at ``tau_s``, base frame, m."""
        pin.forwardKinematics(self._model, self._data, self.state(tau_s)[0])
        return self._data.oMi[self._model.getJointId(joint)].translation.copy()

    def tcp_position(self, tau_s: float) -> np.ndarray:
        """Position of the flange frame ``tool0`` at ``tau_s``, base frame, m."""
        pin.framesForwardKinematics(self._model, self._data, self.state(tau_s)[0])
        return self._data.oMf[self._model.getFrameId(FLANGE_FRAME)].translation.copy()

    def shelf_point(self) -> np.ndarray:
        """The overhead shelf the worker reaches to: the elbow at the middle of the transfer,
        raised by :data:`SHELF_OFFSET_M`, base frame, m."""
        t0, t1 = self.segment("transfer")
        return self.joint_position((t0 + t1) / 2, "elbow_joint") + np.asarray(SHELF_OFFSET_M)


@dataclass(frozen=True)
class ShelfGeometry:
    """Nominal geometry of the shelf reach: hand fixed at the shelf point, robot on its transfer.

    Attributes:
        point_m: the shelf point, base frame, m.
        nearest_link: the link that comes closest.
        min_whole_arm_m: minimum signed distance hand sphere <-> link hulls, m.
        min_tcp_m: minimum distance hand sphere <-> TCP point (centre distance less radius), m.
    """

    point_m: tuple[float, float, float]
    nearest_link: str
    min_whole_arm_m: float
    min_tcp_m: float


def shelf_geometry(program: RobotProgram, robot: RobotConfig, radius_m: float, samples: int = 200) -> ShelfGeometry:
    """Sample the transfer with the hand at :meth:`RobotProgram.shelf_point` (nominal program)."""
    point = program.shelf_point()
    arm, tcp = WholeArmQuery(robot, (radius_m,)), TcpQuery(robot, (radius_m,))
    t0, t1 = program.segment("transfer")
    best_arm, best_link, best_tcp = math.inf, "", math.inf
    for tau in np.linspace(t0, t1, samples):
        q, qd = program.state(float(tau))
        d = arm.compute(q, qd, point[None]).distance
        k = int(d.argmin())
        if d[k] < best_arm:
            best_arm, best_link = float(d[k]), arm.link_names[k]
        best_tcp = min(best_tcp, float(tcp.compute(q, qd, point[None]).distance[0]))
    return ShelfGeometry(tuple(float(x) for x in point), best_link, best_arm, best_tcp)


# --------------------------------------------------------------------------- the hand


@dataclass(frozen=True)
class Feedback:
    """How the worker perceives a warning.

    Attributes:
        name: ``"haptic"``, ``"visual"`` or ``"none"``.
        reaction_mean_s, reaction_sd_s: normal distribution of the reaction delay, s.
        miss_rate: probability that a stimulus goes unnoticed, in [0, 1].
        min_reaction_s: drawn delays are clipped to at least this, s.
    """

    name: str
    reaction_mean_s: float = 0.3243
    reaction_sd_s: float = 0.0715
    miss_rate: float = 0.0
    min_reaction_s: float = 0.1

    def __post_init__(self) -> None:
        if self.name not in FEEDBACK_NAMES:
            raise ValueError(f"feedback must be one of {', '.join(FEEDBACK_NAMES)}, got {self.name!r}")
        if not (self.reaction_mean_s > 0 and self.reaction_sd_s >= 0 and 0 <= self.miss_rate <= 1
                and self.min_reaction_s > 0):
            raise ValueError(f"bad reaction model {self}")


FEEDBACK_NAMES = ("haptic", "visual", "none")
HAPTIC = Feedback("haptic")
"""Haptic bracelet: the paper's measured reaction time, 0.3243 +- 0.0715 s (sec. IV)."""
VISUAL = Feedback("visual", 0.6, 0.2, 0.3)
"""Watching the robot only: slower and less reliable (an assumption, not a measurement)."""
NONE = Feedback("none")
"""No feedback: the worker never reacts."""

WITHDRAW_S = 0.35
"""Duration of the startled withdrawal, s: the hand jerks up to ``WITHDRAW_M`` away ..."""
WITHDRAW_M = 0.3
"""... from where it was towards the assembly point, m (peak speed 1.875 d / T ~ 1.6 m/s) ..."""
RETURN_SPEED_M_S = 0.5
"""... then goes calmly on to the assembly point at about this mean speed, m/s."""


def withdrawal_waypoint(start_m: np.ndarray, end_m: np.ndarray) -> np.ndarray:
    """Where the startled jerk ends: ``WITHDRAW_M`` from ``start_m`` towards ``end_m`` (or there)."""
    offset = np.asarray(end_m) - np.asarray(start_m)
    distance = float(np.linalg.norm(offset))
    return np.asarray(end_m) if distance <= WITHDRAW_M else np.asarray(start_m) + offset * (WITHDRAW_M / distance)


@dataclass(frozen=True)
class Reach:
    """A scripted reach: out from the assembly point to ``target_m``, hold, and back.

    Attributes:
        kind: ``"take"`` (the delivered part), ``"impatient"`` (for the part while the robot
            is still arriving) or ``"shelf"`` (the overhead shelf next to the elbow path).
        cycle: robot cycle it belongs to.
        trigger_tau_s: robot program time at which the worker starts it, s.
        target_m: where the hand goes, base frame, m.
        reach_s, hold_s, back_s: durations of the three phases, s.
    """

    kind: str
    cycle: int
    trigger_tau_s: float
    target_m: tuple[float, float, float]
    reach_s: float
    hold_s: float
    back_s: float


@dataclass(frozen=True)
class Action:
    """A reach as it happened (compiled from the schedule and the reactions).

    Attributes:
        reach: the scripted reach.
        t_start_s: when the hand left (later than requested if it was busy), s.
        t_end_s: when it was back at the assembly motion, s.
        withdrawn_at_s: start of a reaction withdrawal that cut it short, s, or None.
    """

    reach: Reach
    t_start_s: float
    t_end_s: float
    withdrawn_at_s: float | None

    @property
    def back_start_s(self) -> float:
        """Start of the scheduled return (the end of the hold), s."""
        return self.t_start_s + self.reach.reach_s + self.reach.hold_s


@dataclass(frozen=True)
class Stimulus:
    """One stimulus and what the worker did about it.

    Attributes:
        t_s: onset, s.
        delay_s: the reaction delay drawn, s (None when missed or without feedback).
        outcome: ``"withdrew"``, ``"not_reaching"`` (hand already at or going back to the
            bench when the reaction came), ``"missed"``, ``"no_feedback"`` or
            ``"already_reacting"`` (a reaction to an earlier stimulus was pending).
    """

    t_s: float
    delay_s: float | None
    outcome: str


class HandModel:
    """The worker's hand: a sphere centre (base frame, m) with scripted reaches and reactions.

    :meth:`state` is a pure function of time given what was scheduled so far (reaches through
    :meth:`follow_program`, reactions through :meth:`stimulate`); scheduling only changes the
    future. It is independent of the monitor: a mocap sender can stream it as it is, calling
    ``follow_program(tau, t)`` with the robot's program time (``follow_program(t, t)`` for a
    robot assumed never to stop) and ``stimulate(t)`` when the bracelet receives a cue.
    Schedule from one thread; :meth:`state` may be called from another meanwhile.

    Args:
        program: the robot program whose cycle the worker follows.
        seed: seed of every random choice (impatient reaches, reaction delays, misses,
            the phases of the assembly motion).
        feedback: :class:`Feedback` model or one of ``"haptic"``, ``"visual"``, ``"none"``.
        impatient_probability: chance per cycle of an impatient reach.
        shelf_every: a shelf reach in cycle 0 and every ``shelf_every``-th cycle (0: never).
    """

    def __init__(self, program: RobotProgram, seed: int = 0, feedback: Feedback | str = "haptic",
                 impatient_probability: float = 0.5, shelf_every: int = 3):
        if isinstance(feedback, str):
            feedback = {f.name: f for f in (HAPTIC, VISUAL, NONE)}.get(feedback) or Feedback(feedback)
        if not 0 <= impatient_probability <= 1 or shelf_every < 0:
            raise ValueError("impatient_probability must be in [0, 1] and shelf_every >= 0")
        self.program, self.seed, self.feedback = program, seed, feedback
        self.impatient_probability, self.shelf_every = impatient_probability, shelf_every
        self.assembly_point_m = np.asarray(ASSEMBLY_POINT_M)
        self.shelf_point_m = program.shelf_point()
        phases = np.random.default_rng([seed, 3]).uniform(0.0, 2 * math.pi, 3)
        self._omega = 2 * math.pi * np.array([0.9, 1.1, 1.3])
        self._amplitude_m = np.array([0.015, 0.012, 0.008])
        self._phase = phases
        self._reaction_rng = np.random.default_rng([seed, 2])
        self._reaches: list[tuple[float, Reach]] = []  # (requested start s, reach)
        self._withdrawals: list[float] = []
        self._stimuli: list[tuple[float, float | None, str | None]] = []
        self._tau_scheduled_s = -math.inf
        self._scripts: dict[int, tuple[Reach, ...]] = {}
        self._compile()

    # ---------------------------------------------------------------- the script

    def script(self, cycle: int) -> tuple[Reach, ...]:
        """The reaches planned for a robot cycle (seeded per cycle, whatever happened before)."""
        if cycle not in self._scripts:
            self._scripts[cycle] = self._plan(cycle)
        return self._scripts[cycle]

    def _plan(self, cycle: int) -> tuple[Reach, ...]:
        p = self.program
        base = cycle * p.period_s
        impatient = np.random.default_rng([self.seed, 1, cycle]).random() < self.impatient_probability
        shelf = self.shelf_every > 0 and cycle % self.shelf_every == 0
        drop = tuple(float(x) for x in DROP_POINT_M)
        plan = []
        if shelf:
            # Out during the transfer, at the shelf when the elbow passes under it, back after.
            transfer_start, transfer_end = p.segment("transfer")
            reach_s = 1.2
            middle = (transfer_start + transfer_end) / 2
            plan.append(Reach("shelf", cycle, base + middle - reach_s,
                              tuple(float(x) for x in self.shelf_point_m),
                              reach_s, transfer_end - middle + 0.2, 1.0))
        elif impatient:
            plan.append(Reach("impatient", cycle, base + p.segment("descend_drop")[0] - 0.3,
                              drop, 0.6, 0.8, 0.6))
        plan.append(Reach("take", cycle, base + p.segment("to_home")[0] + 0.8, drop, 0.6, 0.4, 0.6))
        return tuple(plan)

    def follow_program(self, tau_s: float, t_s: float) -> list[Reach]:
        """The robot program has reached ``tau_s`` at time ``t_s``: start every scripted reach
        triggered since the last call, at the time the robot passed its trigger (assuming it
        ran in real time since). Returns the reaches started."""
        started = []
        first = 0 if self._tau_scheduled_s == -math.inf else int(self._tau_scheduled_s // self.program.period_s)
        for cycle in range(first, int(tau_s // self.program.period_s) + 1):
            for reach in self.script(cycle):
                if self._tau_scheduled_s < reach.trigger_tau_s <= tau_s:
                    self._reaches.append((t_s - (tau_s - reach.trigger_tau_s), reach))
                    started.append(reach)
        self._tau_scheduled_s = max(self._tau_scheduled_s, tau_s)
        if started:
            self._compile()
        return started

    def stimulate(self, t_s: float) -> Stimulus:
        """A warning stimulus at ``t_s``: if noticed, the hand withdraws to the assembly point
        after a drawn reaction delay, provided it is then reaching out or holding."""
        fb = self.feedback
        if fb.name == "none":
            entry: tuple[float, float | None, str | None] = (t_s, None, "no_feedback")
        elif any(t_s < w for w in self._withdrawals):
            entry = (t_s, None, "already_reacting")
        elif fb.miss_rate > 0 and self._reaction_rng.random() < fb.miss_rate:
            entry = (t_s, None, "missed")
        else:
            delay = max(fb.min_reaction_s, float(self._reaction_rng.normal(fb.reaction_mean_s, fb.reaction_sd_s)))
            self._withdrawals.append(t_s + delay)
            entry = (t_s, delay, None)
        self._stimuli.append(entry)
        self._compile()
        return self.stimuli[-1]

    # ---------------------------------------------------------------- motion

    def rest(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The assembly motion at the bench: position, velocity, acceleration (m, m/s, m/s^2)."""
        w, arg = self._omega, self._omega * t_s + self._phase
        s, c = np.sin(arg), np.cos(arg)
        amp = self._amplitude_m
        return self.assembly_point_m + amp * s, amp * w * c, -amp * w * w * s

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Hand sphere centre (m) and velocity (m/s), base frame, at ``t_s``."""
        starts, segments = self._track  # one reference: safe while another thread schedules
        k = bisect.bisect_right(starts, t_s) - 1
        if k >= 0 and t_s <= segments[k].t1_s:
            p, v, _ = segments[k].at(t_s)
            return p, v
        p, v, _ = self.rest(t_s)
        return p, v

    def reaching(self, t_s: float) -> bool:
        """True while the hand is out on a reach (going out or holding), not returning."""
        return any(a.t_start_s <= t_s < (a.back_start_s if a.withdrawn_at_s is None else a.withdrawn_at_s)
                   for a in self.actions)

    @property
    def stimuli(self) -> list[Stimulus]:
        """Every stimulus so far with the delay drawn and the outcome."""
        return list(self._stimulus_records)

    def _compile(self) -> None:
        """Rebuild the piecewise motion from the reaches and withdrawals scheduled so far."""
        segments: list[Quintic] = []
        actions: list[Action] = []
        used: set[float] = set()
        t_free = -math.inf
        for requested, reach in sorted(self._reaches, key=lambda item: item[0]):
            start = max(requested, t_free)
            target = _at_rest(reach.target_m)
            out = quintic(start, reach.reach_s, self.rest(start), target)
            hold = quintic(out.t1_s, reach.hold_s, target, target)
            back_end = hold.t1_s + reach.back_s
            withdraw = next((w for w in sorted(self._withdrawals) if start <= w < hold.t1_s and w not in used), None)
            if withdraw is None:
                segments += [out, hold, quintic(hold.t1_s, reach.back_s, target, self.rest(back_end))]
                t_free = back_end
            else:
                used.add(withdraw)
                cut = out if withdraw < out.t1_s else hold
                if cut is hold:
                    segments.append(out)
                segments.append(Quintic(cut.t0_s, withdraw - cut.t0_s, cut.coeffs))
                start_state = cut.at(withdraw)
                jerk_end = withdraw + WITHDRAW_S
                waypoint = withdrawal_waypoint(start_state[0], self.assembly_point_m)
                rest_m = np.linalg.norm(self.assembly_point_m - waypoint)
                t_free = jerk_end + max(0.2, rest_m / RETURN_SPEED_M_S)
                at_waypoint = (waypoint, np.zeros(3), np.zeros(3))
                segments.append(quintic(withdraw, WITHDRAW_S, start_state, at_waypoint))
                segments.append(quintic(jerk_end, t_free - jerk_end, at_waypoint, self.rest(t_free)))
            actions.append(Action(reach, start, t_free, withdraw))
        segments = [s for s in segments if s.duration_s > 0]
        self._track = ([s.t0_s for s in segments], segments)
        self.actions = actions
        """Every reach started so far, as it happened (or is scheduled to happen)."""
        records = []
        for t, delay, outcome in self._stimuli:
            if outcome is None:
                outcome = "withdrew" if t + delay in used else "not_reaching"
            records.append(Stimulus(t, delay, outcome))
        self._stimulus_records = records


# --------------------------------------------------------------------------- closed loop


@dataclass(frozen=True)
class SimConfig:
    """Parameters of a simulation run.

    Attributes:
        duration_s: simulated time, s.
        robot_rate_hz: robot sample and monitor rate, Hz (500: e-Series RTDE).
        mocap_rate_hz: hand sample rate, Hz.
        seed: seed of every random choice.
        feedback: ``"haptic"``, ``"visual"`` or ``"none"``.
        haptic_reaction_mean_s, haptic_reaction_sd_s, haptic_miss_rate: haptic reaction model.
        visual_reaction_mean_s, visual_reaction_sd_s, visual_miss_rate: visual reaction model.
        min_reaction_s: reaction delays are clipped to at least this, s.
        impatient_probability: chance per cycle of an impatient reach.
        shelf_every: shelf reach in cycle 0 and every ``shelf_every``-th cycle (0: never).
    """

    duration_s: float = 20.0
    robot_rate_hz: float = 500.0
    mocap_rate_hz: float = 500.0
    seed: int = 0
    feedback: str = "haptic"
    haptic_reaction_mean_s: float = HAPTIC.reaction_mean_s
    haptic_reaction_sd_s: float = HAPTIC.reaction_sd_s
    haptic_miss_rate: float = HAPTIC.miss_rate
    visual_reaction_mean_s: float = VISUAL.reaction_mean_s
    visual_reaction_sd_s: float = VISUAL.reaction_sd_s
    visual_miss_rate: float = VISUAL.miss_rate
    min_reaction_s: float = HAPTIC.min_reaction_s
    impatient_probability: float = 0.5
    shelf_every: int = 3

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and self.robot_rate_hz > 0 and self.mocap_rate_hz > 0):
            raise ValueError("duration_s, robot_rate_hz and mocap_rate_hz must be positive")
        self.feedback_model()  # validates the feedback name and the reaction parameters

    def feedback_model(self) -> Feedback:
        """The :class:`Feedback` model selected by ``feedback``."""
        if self.feedback == "haptic":
            return Feedback("haptic", self.haptic_reaction_mean_s, self.haptic_reaction_sd_s,
                            self.haptic_miss_rate, self.min_reaction_s)
        if self.feedback == "visual":
            return Feedback("visual", self.visual_reaction_mean_s, self.visual_reaction_sd_s,
                            self.visual_miss_rate, self.min_reaction_s)
        return Feedback(self.feedback, min_reaction_s=self.min_reaction_s)


@dataclass(frozen=True)
class SimResult:
    """What a simulation wrote and what happened.

    Attributes:
        robot_csv, bodies_csv, truth_json: the files written.
        n_robot_samples, n_body_samples: rows written.
        actions: the hand's reaches as they happened.
        stimuli: the stimuli with the reaction delays drawn.
        shelf: nominal shelf-reach geometry.
        time_stopped_s: simulated time the robot program stood frozen by STOP, s.
        min_distance_m: smallest monitored distance hand <-> robot over the run, m.
        cycles_completed: robot cycles finished.
    """

    robot_csv: Path
    bodies_csv: Path
    truth_json: Path
    n_robot_samples: int
    n_body_samples: int
    actions: list[Action]
    stimuli: list[Stimulus]
    shelf: ShelfGeometry
    time_stopped_s: float
    min_distance_m: float
    cycles_completed: int


def simulate(config: CellConfig, sim: SimConfig, out_dir: str | Path) -> SimResult:
    """Run the closed-loop cell and write ``robot.csv``, ``bodies.csv`` and ``truth.json``.

    Each robot step: the program gives ``q`` and ``qd`` at program time ``tau``; the hand is
    sampled at the mocap rate (the monitor sees the newest sample); the monitor assesses both.
    A rise from CLEAR stimulates the hand; while the level is STOP the program is frozen: tau
    stops advancing and ``qd = 0`` from the next step on. This is an instantaneous stop, a
    simplification of the UR's protective stop, which decelerates along the path.

    Raises:
        ValueError: the configuration does not track exactly one body part ``"hand"``, or the
            mocap period is longer than the monitor's stale limit.
        FileExistsError: a file of the recording already exists (a recording is never overwritten).
    """
    if tuple(b.name for b in config.bodies) != (HAND,):
        raise UsageError(f"the simulated cell tracks one body part {HAND!r}; the configuration has "
                         f"{[b.name for b in config.bodies]}")
    if 1.0 / sim.mocap_rate_hz > config.safety.stale_limit_s:
        raise UsageError(f"mocap period {1 / sim.mocap_rate_hz:.4f} s exceeds the stale limit "
                         f"{config.safety.stale_limit_s} s: the monitor would always STOP")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    truth_path = out / "truth.json"
    if truth_path.exists():
        raise FileExistsError(f"{truth_path} exists: a recording is never overwritten")
    program = RobotProgram(model=config.robot.model)
    hand = HandModel(program, sim.seed, sim.feedback_model(), sim.impatient_probability, sim.shelf_every)
    shelf = shelf_geometry(program, config.robot, config.bodies[0].radius_m)
    monitor = Monitor(config)
    n_steps = int(math.floor(sim.duration_s * sim.robot_rate_hz + 1e-9)) + 1
    robot_dt = 1.0 / sim.robot_rate_hz
    level = monitor.level
    advanced = 0  # robot steps the program has advanced: tau = advanced / rate
    frozen = True
    stopped_steps, n_body, j = 0, 0, 0
    min_distance = math.inf
    body = None
    with RobotTraceWriter(out / "robot.csv") as robot_out, BodyTraceWriter(out / "bodies.csv") as body_out:
        for k in range(n_steps):
            t = k / sim.robot_rate_hz
            tau = advanced / sim.robot_rate_hz
            q, qd = program.state(tau)
            if frozen:
                qd = np.zeros(6)
                stopped_steps += 1
            hand.follow_program(tau, t)
            while j / sim.mocap_rate_hz <= t + 1e-9:
                t_body = j / sim.mocap_rate_hz
                p, v = hand.state(t_body)
                body = BodyState(HAND, t_body, p, v)
                body_out.write_state(body)
                n_body, j = n_body + 1, j + 1
            robot = RobotState(t, q, qd)
            robot_out.write_state(robot)
            assessment = monitor.step(robot, {HAND: body}, t)
            if assessment.inputs_ok:
                min_distance = min(min_distance, float(assessment.distances.min()))
            if level == Level.CLEAR and assessment.level > Level.CLEAR:
                stimulus = hand.stimulate(t)
                log.info("t=%.3f s: %s onset (%s): stimulus, %s", t, assessment.level.name,
                         assessment.reason, stimulus.outcome)
            level = assessment.level
            frozen = level == Level.STOP
            if not frozen:
                advanced += 1
    stimuli = hand.stimuli
    actions = [a for a in hand.actions if a.t_start_s <= sim.duration_s]
    truth = {
        "seed": sim.seed,
        "sim_config": asdict(sim),
        "feedback_model": asdict(sim.feedback_model()),
        "program": {"period_s": program.period_s,
                    "segments": [[name, *program.segment(name)] for name in program.segment_names],
                    "waypoints_rad": {k: list(v) for k, v in WAYPOINTS_RAD.items()}},
        "assembly_point_m": list(ASSEMBLY_POINT_M),
        "events": [_event(a, shelf) for a in actions],
        "stimuli": [asdict(s) for s in stimuli],
        "reaction_delays_s": [s.delay_s for s in stimuli if s.delay_s is not None],
        "robot_stopped_s": stopped_steps * robot_dt,
    }
    with open(truth_path, "x") as f:
        json.dump(truth, f, indent=1, sort_keys=True)
        f.write("\n")
    return SimResult(out / "robot.csv", out / "bodies.csv", truth_path, n_steps, n_body, actions,
                     stimuli, shelf, stopped_steps * robot_dt, min_distance,
                     int(advanced / sim.robot_rate_hz // program.period_s))


def _event(action: Action, shelf: ShelfGeometry) -> dict:
    r = action.reach
    event = {"kind": r.kind, "cycle": r.cycle, "t_start_s": action.t_start_s, "t_end_s": action.t_end_s,
             "target_m": list(r.target_m), "reach_s": r.reach_s, "hold_s": r.hold_s, "back_s": r.back_s,
             "withdrawn_at_s": action.withdrawn_at_s}
    if r.kind == "shelf":
        event.update(expected_nearest_link=shelf.nearest_link, nominal_min_whole_arm_m=shelf.min_whole_arm_m,
                     nominal_min_tcp_m=shelf.min_tcp_m)
    return event


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m coboguider.sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="output folder (robot.csv, bodies.csv, truth.json)")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated time, s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--feedback", choices=FEEDBACK_NAMES, default="haptic")
    parser.add_argument("--robot-rate", type=float, default=500.0, help="robot and monitor rate, Hz")
    parser.add_argument("--mocap-rate", type=float, default=500.0, help="hand sample rate, Hz")
    parser.add_argument("--config", help="cell configuration TOML (default: the embedded defaults)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s %(levelname)s %(message)s")
    sim = SimConfig(duration_s=args.duration, robot_rate_hz=args.robot_rate, mocap_rate_hz=args.mocap_rate,
                    seed=args.seed, feedback=args.feedback)
    started = time.perf_counter()
    result = simulate(load_config(args.config), sim, args.out)
    withdrew = sum(s.outcome == "withdrew" for s in result.stimuli)
    print(f"{result.n_robot_samples} robot + {result.n_body_samples} hand samples in "
          f"{time.perf_counter() - started:.1f} s; {len(result.stimuli)} stimuli, {withdrew} withdrawals; "
          f"robot stopped {result.time_stopped_s:.2f} s; min distance {result.min_distance_m:.3f} m; "
          f"wrote {result.robot_csv.parent}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
