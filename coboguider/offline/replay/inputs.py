"""A recording's traces as the monitor is given them: on one time base, checked, in chunks.

The monitor's time base is a uniform grid at the robot trace's mean rate over its span.
Robot and body samples are interpolated onto it; a sample falling in a gap longer than
``stale_limit_s`` (or outside a trace) is missing data, and so is a sample that fails the live
monitor's input checks (:mod:`coboguider.monitor.limits`): the monitor STOPs there, with the live
monitor's reason. Memory does not grow with the recording (``chunk`` steps at a time).

A capsule part's orientation is interpolated as its position is, spherically (slerp) between
the samples around each step; a step next to a sample recorded without one is missing data. A
capsule part whose trace has no orientation at all (a recording made before orientations were
recorded) is an error before anything is computed (:func:`check_orientations`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from coboguider.config import CellConfig
from coboguider.core.reasons import Reason
from coboguider.errors import UsageError
from coboguider.io.mocap import Transform
from coboguider.io.traces import (
    DEFAULT_ROBOT_TOPIC,
    BodyTrace,
    Resampler,
    TraceSource,
    is_bag,
    open_bag_traces,
    open_body_traces,
    open_robot_trace,
)
from coboguider.kinematics.ur10 import JOINT_NAMES
from coboguider.monitor.limits import body_in_range, body_range_reason, joint_limits, robot_in_range, robot_range_reason
from coboguider.offline.replay.trace_check import TraceCheck
from coboguider.recording import FRAME, to_base

CHUNK = 2048
"""Samples processed per vectorised chunk."""


logger = logging.getLogger(__name__)


@dataclass
class GridChunk:
    """Robot and body samples interpolated onto a chunk of the monitor's time base.

    Attributes:
        t: step times, s, (T,).
        q, qd: joint positions (rad) and velocities (rad/s), (T, 6).
        centres, v_body: body part centres (m) and velocities (m/s), robot base frame, (T, n_bodies, 3).
        missing: per step, None or why its data is missing (the monitor STOPs there).
        rotations: body part orientations (rotation matrices, robot base frame; the identity for
            a sphere), (T, n_bodies, 3, 3); None when no part is a capsule.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    centres: np.ndarray
    v_body: np.ndarray
    missing: list[Reason | None]
    rotations: np.ndarray | None = None


def check_orientations(bodies: Mapping[str, TraceSource | BodyTrace], config: CellConfig) -> None:
    """Every capsule part that has a trace has orientations in it.

    Raises:
        UsageError: naming the part and its file.
    """
    for part in config.bodies:
        if part.shape == "capsule" and part.name in bodies and not bodies[part.name].has_orientation:
            raise UsageError(
                f"{bodies[part.name].source}: body part {part.name!r} is a capsule and its trace has no "
                "orientation (qx,qy,qz,qw columns; recorded before orientations were): "
                "configure it as a sphere to replay this recording"
            )


def time_base(robot: TraceSource) -> tuple[float, float, int]:
    """The monitor's time base: a uniform grid over the robot trace's span at its mean rate,
    as (first time s, period s, samples); the period is 0 for a single sample."""
    n = robot.samples
    return robot.t_first_s, (robot.t_last_s - robot.t_first_s) / (n - 1) if n > 1 else 0.0, n


def on_time_base(
    robot: TraceSource,
    bodies: Mapping[str, TraceSource],
    config: CellConfig,
    *,
    mocap_frame: bool = False,
    body_frame: str = FRAME,
    chunk: int = CHUNK,
) -> Iterator[GridChunk]:
    """The inputs on the monitor's time base, ``chunk`` steps at a time (memory does not grow
    with the recording). A step in a gap longer than ``stale_limit_s`` of a trace, or outside
    it, is missing data; so is a step whose robot or body state fails the live monitor's input
    checks (:mod:`coboguider.monitor.limits`), with the live monitor's reason: STOP in both.

    Args:
        robot, bodies: the traces (every configured body part must be in ``bodies``).
        mocap_frame: body traces are in the mocap frame; apply the configured transform.
        body_frame: otherwise the frame of the body traces (``base_link`` for old recordings:
            converted to ``base``).
    """
    check_orientations(bodies, config)
    names = tuple(b.name for b in config.bodies)
    capsules = {b.name for b in config.bodies if b.shape == "capsule"}
    axes = to_base(body_frame)
    stale = config.safety.stale_limit_s
    t0, period, n = time_base(robot)
    robot_at = Resampler(robot, stale)
    body_at = {name: Resampler(bodies[name], stale, orientation=name in capsules) for name in names}
    transform = Transform.from_row_major(config.mocap.rotation, config.mocap.translation_m)
    model = config.robot.ur_model
    limits = joint_limits(model)
    for start in range(0, n, chunk):
        t = t0 + np.arange(start, min(n, start + chunk)) * period
        q, qd, robot_missing, _, _ = robot_at.at(t)
        positions: list[np.ndarray] = []
        velocities: list[np.ndarray] = []
        rotations = np.tile(np.eye(3), (len(t), len(names), 1, 1)) if capsules else None
        missing: list[Reason | None] = [None] * len(t)
        for k, name in reversed(list(enumerate(names))):
            x, v, gap, orientation, no_orientation = body_at[name].at(t)
            if mocap_frame:
                x, v = transform.point(x), transform.vector(v)
            elif body_frame != FRAME:
                x, v = x * axes, v * axes
            positions.insert(0, x)
            velocities.insert(0, v)
            if rotations is not None and name in capsules and orientation is not None:
                rotations[:, k] = in_base(
                    Rotation.from_quat(orientation).as_matrix(), transform if mocap_frame else None, axes
                )
                for i in np.flatnonzero(no_orientation):
                    missing[i] = Reason("stale", f"{name} orientation data missing (a capsule part needs one)")
            for i in np.flatnonzero(~gap & ~body_in_range(x, v)):
                missing[i] = body_range_reason(name, x[i], v[i])
            for i in np.flatnonzero(gap):
                missing[i] = Reason("stale", f"{name} data missing (gap > {stale:.3f} s or outside its trace)")
        for i in np.flatnonzero(~robot_missing & ~robot_in_range(q, qd, limits)):
            missing[i] = robot_range_reason(q[i], qd[i], model)
        for i in np.flatnonzero(robot_missing):
            missing[i] = Reason("stale", f"robot data missing (gap > {stale:.3f} s)")
        yield GridChunk(t, q, qd, np.stack(positions, axis=1), np.stack(velocities, axis=1), missing, rotations)


def in_base(rotations: np.ndarray, mocap: Transform | None, axes: np.ndarray) -> np.ndarray:
    """Orientations (rotation matrices, (..., 3, 3)) brought into the robot base frame: from the
    mocap frame (``R_base = R_mocap->base @ R``), else from the recording's frame, whose per-axis
    factors ``axes`` (:func:`~coboguider.recording.to_base`) make the rotation ``A R A``."""
    if mocap is not None:
        return mocap.rotation @ rotations
    return rotations * axes[:, None] * axes[None, :]


def open_inputs(
    robot_path: str | Path,
    body_paths: str | Path | Mapping[str, str | Path],
    *,
    retime: str = "recorded",
    rate_hz: float | None = None,
    skip_bad_rows: bool = False,
    robot_topic: str = DEFAULT_ROBOT_TOPIC,
    time: str = "header",
) -> tuple[TraceSource, dict[str, TraceSource]]:
    """Check the robot trace and the body traces (a path with a ``part`` column, or name -> path;
    for a bag, :func:`~coboguider.io.traces.is_bag`: part name -> topic, and the robot's
    ``robot_topic``, the samples timed by ``time``) and open them for chunked reading; raises
    :class:`~coboguider.io.traces.TraceError` for anything malformed, before any output is written."""
    if is_bag(robot_path):
        if not isinstance(body_paths, Mapping):
            raise UsageError(f"{robot_path}: a bag's body parts are given as NAME=TOPIC, not {body_paths}")
        robot, bodies = open_bag_traces(
            robot_path,
            {name: str(topic) for name, topic in body_paths.items()},
            JOINT_NAMES,
            robot_topic=robot_topic,
            time=time,
            retime=retime,
            rate_hz=rate_hz,
            skip_bad_rows=skip_bad_rows,
        )
    else:
        robot = open_robot_trace(robot_path, retime=retime, rate_hz=rate_hz, skip_bad_rows=skip_bad_rows)
        bodies = open_body_traces(body_paths, retime=retime, rate_hz=None, skip_bad_rows=skip_bad_rows)
    for source in (robot, *bodies.values()):
        source.verify()
    return robot, bodies


def traced_parts(config: CellConfig, bodies: Mapping[str, object], where: object) -> CellConfig:
    """``config`` with the body parts the traces hold; a configured part without a trace is left
    out with a warning (traces of one hand under a configuration that also has a forearm).

    Raises:
        UsageError: no configured part has a trace.
    """
    absent = [b.name for b in config.bodies if b.name not in bodies]
    if len(absent) == len(config.bodies):
        raise UsageError(
            f"{where}: no trace for body part(s) {', '.join(absent)} (traces: {', '.join(sorted(bodies))})"
        )
    if absent:
        logger.warning(
            "%s: no trace of body part(s) %s: not assessed (traces: %s)",
            where,
            ", ".join(absent),
            ", ".join(sorted(bodies)),
        )
        return config.with_parts([name for name in bodies])
    return config


def monitor_inputs(
    robot: TraceSource,
    bodies: Mapping[str, TraceSource],
    config: CellConfig,
    trace_check: TraceCheck | None,
    body_frame: str,
    *,
    mocap_frame: bool = False,
) -> Iterator[GridChunk]:
    """What the monitor is given in a replay: :func:`on_time_base` in the recording's body frame
    (``body_frame``, from :func:`~coboguider.recording.recording_frame`), with STOP (missing
    data) where the robot model disagrees with the recorded TCP (``trace_check``, from
    :func:`~coboguider.kinematics.model_check.check_robot_trace`)."""
    period = time_base(robot)[1]
    for c in on_time_base(robot, bodies, config, mocap_frame=mocap_frame, body_frame=body_frame):
        if trace_check is not None and len(trace_check.beyond_t_s):
            stop_where_the_model_disagrees(c, trace_check, period)
        yield c


def stop_where_the_model_disagrees(c: GridChunk, check: TraceCheck, period_s: float) -> None:
    """STOP (with the model check's reason) at the steps within one period of a recorded
    sample whose ``actual_TCP_pose`` disagrees with the model beyond the limit."""
    first = np.searchsorted(check.beyond_t_s, c.t - period_s, side="left")
    last = np.searchsorted(check.beyond_t_s, c.t + period_s, side="right")
    for i in np.flatnonzero(last > first):
        c.missing[i] = c.missing[i] or check.reason
