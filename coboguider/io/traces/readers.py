"""Open or read robot and body traces (the public readers)."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path

from coboguider.core.quaternions import QUATERNION_NORM_TOLERANCE
from coboguider.io.traces.checks import QuaternionCheck, RangeCheck, trace_error
from coboguider.io.traces.formats import (
    BODY_ORIENTATION_COLUMNS,
    BODY_POSITION_COLUMNS,
    BODY_POSITION_LIMIT_M,
    BODY_SPEED_LIMIT_M_S,
    BODY_VELOCITY_COLUMNS,
    JOINT_POSITION_LIMIT_RAD,
    JOINT_SPEED_LIMIT_RAD_S,
    N_JOINTS,
    PART,
    ROBOT_FORMATS,
    TCP_POSE_COLUMNS,
    TIMESTAMP,
    BodyTrace,
    RobotTrace,
    detect_robot_format,
)
from coboguider.io.traces.scan import column_group, scan_trace
from coboguider.io.traces.source import TraceSource, check_time_options, make_source
from coboguider.io.traces.text import found_columns, read_header

logger = logging.getLogger(__name__)


def open_robot_trace(
    path: str | os.PathLike, *, retime: str = "recorded", rate_hz: float | None = None, skip_bad_rows: bool = False
) -> TraceSource:
    """Check a robot joint trace (ur_rtde recorder, plain or joint_states CSV) for chunked reading.

    Args:
        path: the CSV file.
        retime: ``"recorded"`` keeps the file's timestamps (s); ``"uniform"``
            uses ``t_0 + k / rate_hz`` (k = data row index), for traces whose
            timestamps are callback times arriving in bursts. A dropped row leaves a
            one-period hole instead of shifting the rest.
        rate_hz: sample rate for ``"uniform"``, Hz; None estimates it as
            (rows - 1) / duration.
        skip_bad_rows: drop and count bad rows instead of raising.

    The ur_rtde layout's ``actual_TCP_pose`` columns, when there, are kept beside the time and the
    joints of every data row as parsed (:attr:`TraceSource.as_read`: the model check's input, so
    that it need not read the file again), when every row is plain numbers.

    Raises:
        TraceError: naming file, line and column, for any malformed content.
    """
    check_time_options(retime, rate_hz)
    path = Path(path)
    header = read_header(path)
    fmt = detect_robot_format(header)
    if fmt is None:
        best = max(ROBOT_FORMATS.items(), key=lambda kv: sum(c in header for c in kv[1][0]))
        wanted = (TIMESTAMP,) + best[1][0]
        missing = [c for c in wanted if c not in header]
        raise trace_error(
            path,
            1,
            missing[0],
            "missing_column",
            f"not a robot trace: its header row has {found_columns(header)}, without {missing}; known layouts "
            + "; ".join(f"{k}: {TIMESTAMP},{v[0][0]}..{v[0][-1]}" for k, v in ROBOT_FORMATS.items())
            + " (fields separated by commas, tabs or single spaces)",
        )
    pos_cols, vel_cols = ROBOT_FORMATS[fmt]
    vel = column_group(path, header, vel_cols, "velocity")
    logger.debug("%s: robot trace format %s", path, fmt)
    checks = (
        RangeCheck(pos_cols, JOINT_POSITION_LIMIT_RAD, "rad", "degrees"),
        RangeCheck(tuple(vel), JOINT_SPEED_LIMIT_RAD_S, "rad/s", "deg/s"),
    )
    pose = TCP_POSE_COLUMNS if fmt == "ur_rtde" and set(TCP_POSE_COLUMNS) <= set(header) else ()
    spooled, parts, skipped, as_read = scan_trace(
        path, (TIMESTAMP,) + pos_cols, vel, checks, skip_bad_rows, "robot", False, as_read=pose
    )
    return make_source(
        "robot", "robot", path, parts["robot"], spooled, N_JOINTS, vel_cols, skipped, retime, rate_hz, as_read=as_read
    )


def read_robot_trace(
    path: str | os.PathLike, *, retime: str = "recorded", rate_hz: float | None = None, skip_bad_rows: bool = False
) -> RobotTrace:
    """The whole robot trace in memory; see :func:`open_robot_trace` (for long traces, prefer it)."""
    trace = open_robot_trace(path, retime=retime, rate_hz=rate_hz, skip_bad_rows=skip_bad_rows).read()
    assert isinstance(trace, RobotTrace)  # narrows the type: a robot source reads a RobotTrace
    return trace


def open_body_traces(
    path_or_mapping: str | os.PathLike | Mapping[str, str | os.PathLike],
    *,
    retime: str = "recorded",
    rate_hz: float | None = None,
    skip_bad_rows: bool = False,
) -> dict[str, TraceSource]:
    """Check body-part traces for chunked reading: one file with a ``part`` column, one file
    per part, or a mapping.

    Args:
        path_or_mapping: a CSV path (parts from its ``part`` column, or a single
            part named after the file stem), or a mapping part name -> CSV path (a file
            without a ``part`` column, or one whose rows of that part are taken).
        retime, rate_hz, skip_bad_rows: as in :func:`open_robot_trace`, per part.

    Returns:
        part name -> source; positions in m, velocities in m/s and orientations (when the file
        has ``qx,qy,qz,qw``: unit quaternions, empty or NaN for a sample without one; a norm
        further than :data:`~coboguider.core.quaternions.QUATERNION_NORM_TOLERANCE` from 1 is a
        ``non_unit_quaternion`` bad row), robot base frame.

    Raises:
        TraceError: naming file, line and column, for any malformed content.
    """
    check_time_options(retime, rate_hz)
    if isinstance(path_or_mapping, Mapping):
        out: dict[str, TraceSource] = {}
        for name, p in path_or_mapping.items():
            p = Path(p)
            if PART in read_header(p):  # a recording's bodies.csv: take that part from it
                parts = _open_body_file(p, name, retime, rate_hz, skip_bad_rows)
                if name not in parts:
                    raise trace_error(
                        p,
                        None,
                        PART,
                        "missing_part",
                        f"no rows of part {name!r} (parts: {', '.join(sorted(parts)) or 'none'})",
                    )
                out[name] = parts[name]
            else:
                out.update(_open_body_file(p, name, retime, rate_hz, skip_bad_rows))
        return out
    p = Path(path_or_mapping)
    return _open_body_file(p, p.stem, retime, rate_hz, skip_bad_rows)


def read_body_traces(
    path_or_mapping: str | os.PathLike | Mapping[str, str | os.PathLike],
    *,
    retime: str = "recorded",
    rate_hz: float | None = None,
    skip_bad_rows: bool = False,
) -> dict[str, BodyTrace]:
    """The whole body-part traces in memory; see :func:`open_body_traces`."""
    sources = open_body_traces(path_or_mapping, retime=retime, rate_hz=rate_hz, skip_bad_rows=skip_bad_rows)
    bodies: dict[str, BodyTrace] = {}
    for name, source in sources.items():
        trace = source.read()
        assert isinstance(trace, BodyTrace)  # narrows the type: a body source reads a BodyTrace
        bodies[name] = trace
    return bodies


def _open_body_file(
    path: Path, default_name: str, retime: str, rate_hz: float | None, skip_bad_rows: bool
) -> dict[str, TraceSource]:
    header = read_header(path)
    vel = column_group(path, header, BODY_VELOCITY_COLUMNS, "velocity")
    orientation = column_group(path, header, BODY_ORIENTATION_COLUMNS, "orientation")
    checks = (
        RangeCheck(BODY_POSITION_COLUMNS, BODY_POSITION_LIMIT_M, "m", "millimetres"),
        RangeCheck(tuple(vel), BODY_SPEED_LIMIT_M_S, "m/s", "mm/s"),
        QuaternionCheck(BODY_ORIENTATION_COLUMNS, QUATERNION_NORM_TOLERANCE),
    )
    spooled, parts, skipped, _ = scan_trace(
        path,
        (TIMESTAMP,) + BODY_POSITION_COLUMNS,
        vel + orientation,
        checks,
        skip_bad_rows,
        default_name,
        True,
        nullable=orientation,
    )
    return {
        name: make_source("body", name, path, scan, spooled, 3, BODY_VELOCITY_COLUMNS, skipped, retime, rate_hz)
        for name, scan in parts.items()
    }
