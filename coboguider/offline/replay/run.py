"""Offline replay of recorded traces through the monitor: per-sample log, events and metrics.

``replay(robot.csv, {"hand": hand.csv}, config, out_dir)`` runs the whole-arm monitor and the
paper's TCP-only baseline over the same recording and writes

- ``assessment.csv``: one row per monitor sample (the primary method, whole-arm unless
  ``tcp_only``): time, level, reason, nearest pair, distance, ``d_ps``, ``d_ha``, ``V_a``,
  intensity, direction, the distance, ``d_ha`` and ``d_ps`` of every (body, link) pair, and each
  worker's own level;
- ``events.csv``: episodes of WARN, STOP, PSD breach and missing data, with times;
- ``summary.json``: every parameter used, the inputs (with SHA-256), and for both methods
  side by side: minimum distance overall / per link / per body, time inside the PDD, time in
  WARN and STOP, PSD breaches, missing-data time.

The inputs come on the monitor's time base (:mod:`coboguider.offline.replay.inputs`); each method
takes the live monitor's decision over them (:mod:`coboguider.offline.replay.method`). Output is
streamed chunk by chunk (memory does not grow with the recording) and is byte-identical
from run to run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import IO

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.reasons import LABELS, count_reasons, format_stop_onsets, split_stops
from coboguider.core.state import LEVEL_NAMES
from coboguider.io.csv_tables import write_table
from coboguider.io.json_files import input_sha256, write_json
from coboguider.io.traces import DEFAULT_ROBOT_TOPIC, TraceSource
from coboguider.kinematics.compiled import core_path_line
from coboguider.offline.replay.inputs import check_orientations, monitor_inputs, open_inputs, time_base, traced_parts
from coboguider.offline.replay.method import AssessedBlock, MethodGeometry, MethodRun
from coboguider.offline.replay.summary import METHODS, InputFile, Method, ReplaySummary, StopCounts
from coboguider.offline.replay.trace_check import check_robot_trace
from coboguider.recording import (
    ASSESSMENT_FILE,
    FRAME,
    REASON_KIND_COLUMN,
    CodedCells,
    assessment_header,
    assessment_rows,
    recording_frame,
)


def replay(
    robot_path: str | Path,
    body_paths: str | Path | Mapping[str, str | Path],
    config: CellConfig,
    out_dir: str | Path,
    *,
    skip_bad_rows: bool = False,
    retime: str = "recorded",
    rate_hz: float | None = None,
    mocap_frame: bool = False,
    progress: bool = False,
    baseline: bool = True,
    plot: bool = False,
    robot_topic: str = DEFAULT_ROBOT_TOPIC,
    time: str = "header",
) -> ReplaySummary:
    """Replay a recording through both methods and write the outputs; returns the summary
    (``summary.json``, :class:`~coboguider.offline.replay.summary.ReplaySummary`).

    Args:
        robot_path: robot trace CSV (ur_rtde recorder, plain or joint_states layout), or a ROS bag
            (:func:`~coboguider.io.traces.is_bag`; its poses are in the mocap frame: the configured
            transform applies, as with ``mocap_frame``).
        body_paths: body trace CSV with a ``part`` column, or body name -> CSV; for a bag, body
            name -> topic.
        config: cell configuration (its body parts without a trace are left out, with a warning;
            none with a trace is an error);
            ``config.robot.tcp_only``: the TCP-only baseline goes to ``assessment.csv``
            instead of the whole arm.
        out_dir: output folder (created; existing outputs are replaced).
        skip_bad_rows: skip and count malformed rows instead of failing.
        retime: ``"recorded"`` or ``"uniform"`` time base of the input traces.
        rate_hz: sample rate for ``retime="uniform"``.
        mocap_frame: body traces are in the mocap frame; apply the configured transform.
        progress: show a progress bar.
        baseline: also run the other method (TCP-only beside whole-arm) for the summary.
        plot: also write ``distance.png`` (the primary method; long runs in at most 4000
            buckets, each showing its closest distance, highest level and largest speeds).
        robot_topic, time: a bag's ``JointState`` topic, and where its samples' times come from
            (``"header"``: the stamps; ``"receive"``: the bag's receive times).

    Raises:
        TraceError: malformed input files (message names file, line and column).
        UsageError: no configured body part has a trace, or a capsule part's has no orientation.
    """
    robot, bodies = open_inputs(
        robot_path,
        body_paths,
        retime=retime,
        rate_hz=rate_hz,
        skip_bad_rows=skip_bad_rows,
        robot_topic=robot_topic,
        time=time,
    )
    bag = robot.topic is not None
    mocap_frame = mocap_frame or bag
    config = traced_parts(config, bodies, robot_path)
    names = tuple(b.name for b in config.bodies)
    check_orientations(bodies, config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0, dt, n = time_base(robot)
    tcp_only = config.robot.tcp_only
    primary_name: Method = "tcp_only" if tcp_only else "whole_arm"
    methods = METHODS if baseline else (primary_name,)
    stages = {method: MethodGeometry(config, method == "tcp_only") for method in methods}
    runs = {method: MethodRun(config, g.body_names, g.link_names) for method, g in stages.items()}
    primary = runs[primary_name]
    header = assessment_header(primary.body_names, primary.link_names, primary.worker_names)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="samples", desc="replay")
    envelope = None
    if plot:
        from coboguider.offline.report.plots import SeriesEnvelope, fail_safe_stops

        envelope = SeriesEnvelope(t0, dt, n, names)
    t_end = t0
    body_frame = FRAME if bag else recording_frame(next(iter(bodies.values())).source.parent)
    trace_check = None if bag else check_robot_trace(robot, config.robot)
    with open(out / ASSESSMENT_FILE, "w", newline="") as f:
        f.write(",".join(header) + "\n")
        for c in monitor_inputs(robot, bodies, config, trace_check, body_frame, mocap_frame=mocap_frame):
            results = {k: r.process(stages[k].compute(c), dt) for k, r in runs.items()}
            _write_rows(f, c.t, results[primary_name], primary)
            if envelope is not None:
                r = results[primary_name]
                other = results.get("tcp_only") if primary_name == "whole_arm" else None
                envelope.add(
                    np.where(r.valid, r.distances.min(axis=1), np.nan),
                    r.level,
                    np.linalg.norm(c.v_body, axis=2),
                    d_ha_m=np.where(r.valid, r.decision.d_ha, np.nan),
                    fail_safe=fail_safe_stops(r.level, r.reason),
                    tcp_nearest_m=None if other is None else np.where(other.valid, other.distances.min(axis=1), np.nan),
                )
            t_end = float(c.t[-1])
            if bar is not None:
                bar.update(len(c.t))
    if bar is not None:
        bar.close()
    for run in runs.values():
        run.close(t_end)
    _write_events(out / "events.csv", runs)
    if envelope is not None:
        from coboguider.offline.report.plots import plot_series

        plot_series(envelope.series(), out / "distance.png", psd_m=config.safety.psd_m, pdd_m=config.safety.pdd_m)
    summary = _summary(config, robot, bodies, runs, tcp_only, retime, rate_hz, skip_bad_rows, mocap_frame, (t0, dt, n))
    if bag:
        summary["options"]["time"] = time
    summary["compute_path"] = core_path_line()
    summary["frame"] = frame_note("mocap (configured transform applied)" if mocap_frame else body_frame)
    summary["model_check"] = (
        {
            "samples": 0,
            "reason": "the robot trace has no actual_TCP_pose columns"
            if not bag
            else "a bag's JointState has no TCP pose",
        }
        if trace_check is None
        else trace_check.summary()
    )
    write_json(out / "summary.json", summary)
    return summary


def _write_rows(f: IO[str], t: np.ndarray, r: AssessedBlock, run: MethodRun) -> None:
    """Rows of ``assessment.csv`` (``run``: the method they are of); the values of missing-data
    samples are empty. The samples used are the traces interpolated at the step time, so their
    times are the step's."""
    d = r.decision
    d_ps_all = np.broadcast_to(d.d_ps_all, d.d_ha_all.shape)
    numbers = np.column_stack(
        [d.distance, d.d_ps, d.d_ha, d.v_approach, r.intensity, r.direction, r.distances, d.d_ha_all, d_ps_all]
    )
    valid = r.valid
    numbers[~valid] = np.nan
    numbers[~valid, 4] = 1.0
    n_bodies, n_links = len(run.body_names), len(run.link_names)
    levels = CodedCells(r.level, LEVEL_NAMES)
    bodies = CodedCells(np.where(valid, d.pair // n_links, n_bodies), (*run.body_names, ""))
    links = CodedCells(np.where(valid, d.pair % n_links, n_links), (*run.link_names, ""))
    sample_times = np.repeat(t[:, None], 1 + n_bodies, axis=1)
    f.write(assessment_rows(t, levels, r.reason, bodies, links, numbers, sample_times, r.worker_level))


EVENT_COLUMNS = (
    "method",
    "kind",
    "t_start_s",
    "t_end_s",
    "duration_s",
    "body",
    "link",
    "min_distance_m",
    "reason",
    REASON_KIND_COLUMN,
)
"""Columns of ``events.csv`` (times in s, the episode's smallest distance in m: empty when none;
the reason's text and kind, :data:`~coboguider.core.reasons.ReasonKind`)."""


def _write_events(path: Path, runs: dict[Method, MethodRun]) -> None:
    write_table(
        path,
        EVENT_COLUMNS,
        (
            {
                "method": method,
                "kind": e.kind,
                "t_start_s": e.t_start_s,
                "t_end_s": e.t_end_s,
                "duration_s": e.t_end_s - e.t_start_s,
                "body": e.body,
                "link": e.link,
                "min_distance_m": e.min_distance_m,
                "reason": e.reason.text,
                REASON_KIND_COLUMN: e.reason.kind,
            }
            for method, run in runs.items()
            for e in run.episodes
        ),
    )


def _summary(
    config: CellConfig,
    robot: TraceSource,
    bodies: Mapping[str, TraceSource],
    runs: dict[Method, MethodRun],
    tcp_only: bool,
    retime: str,
    rate_hz: float | None,
    skip_bad_rows: bool,
    mocap_frame: bool,
    grid: tuple[float, float, int],
) -> ReplaySummary:
    t0, period, n = grid
    return {
        "parameters": dataclasses.asdict(config),
        "options": {
            "primary": "tcp_only" if tcp_only else "whole_arm",
            "retime": retime,
            "rate_hz": rate_hz,
            "skip_bad_rows": skip_bad_rows,
            "mocap_frame": mocap_frame,
        },
        "inputs": {
            "robot": input_summary(robot),
            "bodies": {name: input_summary(b) for name, b in sorted(bodies.items())},
        },
        "time_base": {"t_start_s": t0, "t_end_s": t0 + (n - 1) * period, "samples": n, "period_s": period},
        "metrics": {name: dataclasses.asdict(run.metrics) for name, run in runs.items()},
        "stops": {name: _stops_by_reason(run) for name, run in runs.items()},
        "reaction_times": config.reaction_times(),
    }


def input_summary(source: TraceSource) -> InputFile:
    """What ``summary.json`` says about one input: its file (a bag: and topic), SHA-256, samples,
    derived velocity and skipped rows."""
    about: InputFile = {
        "file": source.source.name,
        "sha256": input_sha256(source.source),
        "samples": source.samples,
        "derived_velocity": source.derived_velocity,
        "skipped_rows": source.skipped,
    }
    if source.topic is not None:
        about["topic"] = source.topic
    return about


def _stops_by_reason(run: MethodRun) -> StopCounts:
    """A method's STOP episodes: how many for proximity, how many fail-safe (missing data,
    start-up, model check...) by the kind of their reasons, per reason (``"<kind label>: <reason>"``),
    and as one line."""
    counts = count_reasons(e.reason for e in run.episodes if e.kind == "STOP")
    proximity, fail_safe, _ = split_stops(counts)  # (a replay's reasons are its own: none unrecorded)
    return {
        "proximity": sum(proximity.values()),
        "fail_safe": sum(fail_safe.values()),
        "by_reason": {
            f"{LABELS[kind]}: {text}": n for (kind, text), n in sorted(counts.items(), key=lambda kv: -kv[1])
        },
        "text": format_stop_onsets(counts),
    }


def frame_note(frame: str) -> str:
    """What the outputs say about the frame of the body positions they were given."""
    if frame == FRAME or frame.startswith("mocap"):
        return frame
    return f"{frame} (an old recording made before frames were stated): converted to {FRAME}"
