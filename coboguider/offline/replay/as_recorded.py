"""Re-run a live recording's monitor steps exactly as they happened."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.state import BodyState, RobotState
from coboguider.errors import UsageError
from coboguider.io.json_files import write_json
from coboguider.io.traces import BodyTrace, read_body_traces, read_robot_trace
from coboguider.monitor import Monitor
from coboguider.offline.replay.inputs import CHUNK, check_orientations
from coboguider.offline.replay.run import frame_note
from coboguider.offline.replay.trace_check import recorded_tcp_poses
from coboguider.recording import (
    ASSESSMENT_FILE,
    BODIES_FILE,
    ROBOT_FILE,
    assessment_block,
    assessment_header,
    recording_frame,
    to_base,
)


def replay_as_recorded(recording: str | Path, config: CellConfig, out_dir: str | Path) -> dict:
    """Re-run a live recording's monitor steps exactly as they happened.

    Each row of the recording's ``assessment.csv`` names the time of the step and the times of
    the robot and body samples it used (``robot_t_s``, ``t_<body>_s``). This steps a fresh
    :class:`~coboguider.monitor.Monitor` at the same times with those same samples (read
    bit-exact from ``robot.csv`` and ``bodies.csv``) and compares. Use it to check a
    recording, or to try other settings (``config``) on exactly what the live monitor saw.

    Writes ``out_dir/assessment.csv`` and ``out_dir/comparison.json`` (level mismatches, the
    largest distance difference); returns the comparison.

    The recorded ``actual_TCP_pose`` (when ``robot.csv`` has it) goes with each robot sample, so
    the model check runs again as it did live (with ``config``'s model, TCP and limit). The
    tracker's optical/IMU-only flag is not in ``bodies.csv``: samples count as optical.

    Raises:
        UsageError: a capsule part's trace has no orientation (recorded before orientations were).
    """

    recording, out = Path(recording), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = read_robot_trace(recording / ROBOT_FILE)
    poses = recorded_tcp_poses(recording / ROBOT_FILE)  # the live model check's input, when recorded
    tcp_at = {} if poses is None else {t: tcp for t, _, tcp in poses}
    bodies = read_body_traces(recording / BODIES_FILE)
    check_orientations(bodies, config)
    frame = recording_frame(recording)
    axes = to_base(frame)
    names = tuple(b.name for b in config.bodies)
    robot_at = {t: i for i, t in enumerate(robot.t.tolist())}
    body_at = {n: {t: i for i, t in enumerate(bodies[n].t.tolist())} for n in names if n in bodies}
    with open(recording / ASSESSMENT_FILE) as f:
        rows = list(csv.DictReader(f))
    if rows and "robot_t_s" not in rows[0]:
        raise UsageError(
            f"{recording / ASSESSMENT_FILE}: no robot_t_s column (recorded before sample times "
            "were kept): replay it with `coboguider replay` on its traces instead"
        )
    monitor = Monitor(config)
    mismatches, worst, missing, block = [], 0.0, 0, []
    with open(out / ASSESSMENT_FILE, "w") as f:
        f.write(",".join(assessment_header(monitor.body_names, monitor.link_names, monitor.worker_names)) + "\n")
        for row in rows:
            now = float(row["t_s"])
            i = robot_at.get(float(row["robot_t_s"])) if row["robot_t_s"] else None
            state = None if i is None else RobotState(robot.t[i], robot.q[i], robot.qd[i], tcp_at.get(robot.t[i]))
            used = {}
            for n in names:
                cell = row.get(f"t_{n}_s", "")
                j = body_at.get(n, {}).get(float(cell)) if cell else None
                if j is not None:
                    used[n] = body_state(bodies[n], j, axes)
            missing += (row["robot_t_s"] != "" and state is None) + sum(
                1 for n in names if row.get(f"t_{n}_s") and n not in used
            )
            a = monitor.step(state, used, now)
            block.append(a)
            if len(block) == CHUNK:
                f.write(assessment_block(block))
                block.clear()
            if a.level.name != row["level"]:
                mismatches.append({"t_s": now, "recorded": row["level"], "replayed": a.level.name})
            elif a.inputs_ok and row["distance_m"]:
                worst = max(worst, abs(a.distance - float(row["distance_m"])))
        f.write(assessment_block(block))
    comparison = {
        "steps": len(rows),
        "level_mismatches": len(mismatches),
        "first_mismatches": mismatches[:20],
        "max_distance_difference_m": worst,
        "samples_not_found": missing,
        "frame": frame_note(frame),
        "parameters": dataclasses.asdict(config),
    }
    write_json(out / "comparison.json", comparison)
    return comparison


def body_state(trace: BodyTrace, i: int, axes: np.ndarray) -> BodyState:
    """Sample ``i`` of a part's trace as the live monitor had it, in the robot base frame
    (``axes``: :func:`~coboguider.recording.to_base` of the recording's frame, a proper rotation,
    so a quaternion's vector part turns as a vector does); no orientation where none was recorded."""
    q = None if trace.orientation is None or np.isnan(trace.orientation[i]).any() else trace.orientation[i]
    return BodyState(
        trace.name,
        trace.t[i],
        trace.position[i] * axes,
        trace.velocity[i] * axes,
        None if q is None else np.r_[q[:3] * axes, q[3]],
    )
