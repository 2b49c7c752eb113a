"""State that flows through CoboGuider: sources -> monitor -> sinks.

All quantities are SI: metres, seconds, radians. Positions and velocities are
expressed in the controller's ``base`` frame (z up, as on the pendant) unless a
name says otherwise. Times are seconds on the monitor's clock (``time.monotonic``
in a live run, the trace's own time base in a replay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Literal, get_args

import numpy as np

from coboguider.core.reasons import Reason


class Level(IntEnum):
    """Warning level of an assessment, ordered by severity."""

    CLEAR = 0
    """No body part is inside any link's Haptic Potential Field."""
    WARN = 1
    """Some body part is inside a link's HPF (``d < d_ha``): haptic warning."""
    STOP = 2
    """Some body part is inside a link's protective separation distance
    (``d < d_ps``), or the input is stale, missing or malformed: stop the robot."""


LevelName = Literal["CLEAR", "WARN", "STOP"]
"""A level as files, summaries and the viewer name it (its :class:`Level` member's name)."""
LEVEL_NAMES: tuple[LevelName, ...] = get_args(LevelName)
"""The name of each level, by its value: ``LEVEL_NAMES[Level.WARN] == "WARN"``."""


@dataclass(frozen=True)
class RobotState:
    """One robot sample.

    Attributes:
        t: sample time, s.
        q: joint positions, rad, shape (6,), URDF order shoulder_pan,
            shoulder_lift, elbow, wrist_1, wrist_2, wrist_3.
        qd: joint velocities, rad/s, shape (6,), same order.
        tcp_pose: the controller's own TCP pose (RTDE ``actual_TCP_pose``, from its calibrated
            kinematics): x, y, z (m) and rotation vector (rad) in ``base``, shape (6,); None
            when the source has none. The monitor checks its model against it.
        guard_tripped: the heartbeat guard in the cell's program has stopped the robot and waits
            for a live monitor's STOP (``coboguider.io.robot.guard``): the monitor STOPs.
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    tcp_pose: np.ndarray | None = None
    guard_tripped: bool = False


@dataclass(frozen=True)
class BodyState:
    """One tracked body part sample (a sphere around the tracker).

    Attributes:
        name: body part name as configured (``"hand"``, ``"elbow"``...).
        t: sample time, s.
        position: sphere centre in the robot base frame, m, shape (3,).
        velocity: linear velocity in the robot base frame, m/s, shape (3,).
        orientation: optional unit quaternion (x, y, z, w) of the tracker in the
            robot base frame; used to tell the haptic device which side of the
            forearm faces the threat.
        optical: False while the tracker runs on its IMU alone (no optical fix).
        conflict: empty, or the two streams that both sent this body part within the stale
            limit (two bridges, or an old stream still arriving after a restart): STOP.
        angular_velocity: the tracker's angular velocity ``ω`` in the robot base frame, rad/s,
            shape (3,), filtered from the orientation stream; None when unknown. A part placed
            away from its tracker moves at ``v + ω × r`` (:mod:`coboguider.kinematics.body_parts`).
    """

    name: str
    t: float
    position: np.ndarray
    velocity: np.ndarray
    orientation: np.ndarray | None = None
    optical: bool = True
    conflict: str = ""
    angular_velocity: np.ndarray | None = None


@dataclass(frozen=True, slots=True)
class WorkerLevel:
    """One worker's level, from that worker's body parts alone: what the worker's bracelet says.

    Attributes:
        name: the worker's name.
        level: CLEAR / WARN / STOP of the worker's own parts, after hysteresis (STOP for every
            worker on bad input).
        intensity: the haptic intensity of the worker's deciding pair, in [0, 1] (1 at STOP).
        direction: unit vector from that pair's link witness point to the part, base frame, (3,).
        body, link: that pair's part and link ("" on bad input).
    """

    name: str
    level: Level
    intensity: float
    direction: np.ndarray
    body: str
    link: str


@dataclass(slots=True)
class Assessment:
    """What the monitor concluded from one robot sample and the body samples.

    Treat it as immutable (it is a plain slotted dataclass because it is built thousands
    of times a second). The scalar fields describe the *most threatening* (body, link) pair: the one
    with the smallest margin ``d - d_ha``. Per-pair arrays have shape
    (n_bodies, n_links) in the order of ``body_names`` and ``link_names``.

    Attributes:
        t: time of the assessment, s.
        level: CLEAR / WARN / STOP after hysteresis.
        reason: why the level: its kind and a short human-readable text (e.g. proximity,
            "hand inside forearm_link PSD"; stale, "hand sample stale: age 0.080 s outside
            ±0.050 s"), :class:`~coboguider.core.reasons.Reason`.
        body: name of the threatened body part ("" if none could be computed).
        link: name of the threatening link ("" if none could be computed).
        distance: signed distance body sphere <-> link hull, m (<= 0 inside).
        d_ps: protective separation distance used for that pair, m.
        d_ha: haptic activation distance of that pair, m.
        v_approach: approach speed V_a of that pair, m/s (> 0 approaching).
        direction: unit vector from the link's witness point to the body
            centre, base frame, shape (3,).
        intensity: haptic intensity in [0, 1], graded by depth in the field
            (0 outside the HPF, 1 at or inside the PSD).
        distances: signed distances for every pair, m.
        d_ha_all: activation distance for every pair, m.
        v_approach_all: approach speed for every pair, m/s.
        body_names, link_names: labels of the array axes.
        inputs_ok: False when the level was forced to STOP by bad/stale input.
        sample_times: ``t`` of the robot sample and of each body sample (``body_names``
            order) the assessment used, s; NaN where there was none. They identify the
            recorded samples behind a live step, so the step can be replayed exactly.
        speed_ratio: ISO speed and separation monitoring (``psd_mode = "iso"``): the share of
            its current speed towards the bodies the robot may keep so that ``S_p <= d`` for
            every pair (:func:`~coboguider.monitor.decision.speed_ratio`); ``inf`` when no link
            approaches or in ``"constant"`` mode, 0 on bad input.
        slider_ratio: with separation scaling, the same with the separation predicted as far ahead
            as a slider set now takes to be in force (:class:`~coboguider.core.stopping.SliderLead`,
            :func:`~coboguider.core.field.iso_allowed_robot_speed_ahead`): what the slider follows;
            ``inf`` without separation scaling, 0 on bad input.
        workers: each worker's own level (:class:`WorkerLevel`), in the configuration's order;
            the robot's level above is the most severe of any part of any worker.
        d_ps_all: protective separation distance of every pair, m, as the decision used it
            (``psd_m`` everywhere in ``"constant"`` mode; in ``"iso"`` mode each pair's ``S_p``,
            which depends on its speeds); None where unknown (a recording made before it was
            recorded).
    """

    t: float
    level: Level
    reason: Reason
    body: str
    link: str
    distance: float
    d_ps: float
    d_ha: float
    v_approach: float
    direction: np.ndarray
    intensity: float
    distances: np.ndarray
    d_ha_all: np.ndarray
    v_approach_all: np.ndarray
    body_names: tuple[str, ...] = field(default=())
    link_names: tuple[str, ...] = field(default=())
    inputs_ok: bool = True
    sample_times: tuple[float, ...] = field(default=())
    speed_ratio: float = math.inf
    slider_ratio: float = math.inf
    workers: tuple[WorkerLevel, ...] = field(default=())
    d_ps_all: np.ndarray | None = None
