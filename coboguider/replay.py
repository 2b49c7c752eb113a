"""Offline replay of recorded traces through the monitor: per-sample log, events and metrics.

``replay(robot.csv, {"hand": hand.csv}, config, out_dir)`` runs the whole-arm monitor and the
paper's TCP-only baseline over the same recording and writes

- ``assessment.csv``: one row per monitor sample (the primary method, whole-arm unless
  ``tcp_only``): time, level, reason, nearest pair, distance, ``d_ps``, ``d_ha``, ``V_a``,
  intensity, direction, and the distance and ``d_ha`` of every (body, link) pair;
- ``events.csv``: episodes of WARN, STOP, PSD breach and missing data, with times;
- ``summary.json``: every parameter used, the inputs (with SHA-256), and for both methods
  side by side: minimum distance overall / per link / per body, time inside the PDD, time in
  WARN and STOP, PSD breaches, missing-data time.

The monitor's time base is a uniform grid at the robot trace's mean rate over its span.
Robot and body samples are interpolated onto it; a sample falling in a gap longer than
``stale_limit_s`` (or outside a trace) is missing data: STOP there, reported as an event.
The math is the live monitor's (:func:`~coboguider.monitor.pair_approach`,
:func:`~coboguider.monitor.pair_limits`, :class:`~coboguider.monitor.LevelFilter`), vectorised
over chunks of samples, in two stages: :class:`MethodGeometry` (pair distances and approach
speeds, which depend on no safety parameter but ``k_r``, ``k_h``) and :class:`MethodRun` (the
decision over that geometry: levels, episodes, metrics); ``coboguider audit`` keeps the first
and runs the second for many parameter sets. Output is
streamed chunk by chunk (memory does not grow with the recording) and is byte-identical
from run to run.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coboguider.config import CellConfig
from coboguider.errors import UsageError
from coboguider.io.json_files import file_sha256, write_json
from coboguider.io.mocap import Transform
from coboguider.io.recording import (
    ASSESSMENT_FILE,
    BODIES_FILE,
    FRAME,
    ROBOT_FILE,
    assessment_block,
    assessment_header,
    assessment_rows,
    recording_frame,
    to_base,
)
from coboguider.io.traces import (
    Resampler,
    TraceSource,
    open_body_traces,
    open_robot_trace,
    read_body_traces,
    read_robot_trace,
)
from coboguider.kinematics.distances import distance_query
from coboguider.kinematics.model_check import TraceCheck, check_robot_trace, recorded_tcp_poses
from coboguider.limits import body_in_range, body_range_reason, joint_limits, robot_in_range, robot_range_reason
from coboguider.monitor import LevelFilter, Monitor, PairApproach, pair_approach, pair_limits
from coboguider.reasons import count_reasons, format_stop_onsets, split_stops
from coboguider.state import BodyState, Level, RobotState

CHUNK = 2048
"""Samples processed per vectorised chunk."""

EVENT_KINDS = ("WARN", "STOP", "PSD_BREACH", "MISSING_DATA")


@dataclass
class Episode:
    """A contiguous interval where some condition held (one row of ``events.csv``)."""

    kind: str
    t_start_s: float
    t_end_s: float
    body: str = ""
    link: str = ""
    min_distance_m: float = math.nan
    reason: str = ""


@dataclass
class MethodMetrics:
    """Recording metrics of one method (whole-arm or TCP-only). Times in s, distances in m."""

    samples: int = 0
    valid_samples: int = 0
    time_in_pdd_s: float = 0.0
    time_warn_s: float = 0.0
    time_stop_s: float = 0.0
    missing_data_s: float = 0.0
    psd_breaches: int = 0
    warn_onsets: int = 0
    stop_onsets: int = 0
    min_distance_m: float = math.inf
    min_distance_per_link_m: dict[str, float] = field(default_factory=dict)
    min_distance_per_body_m: dict[str, float] = field(default_factory=dict)


@dataclass
class BlockGeometry:
    """The geometry stage's result for one method over a block of samples: what its decision
    needs, computed once and independent of the safety parameters except ``k_r`` and ``k_h``
    (which weight ``V_a``). Pairs are flattened body-major, as in
    :class:`~coboguider.kinematics.distances.PairGeometry`.

    Attributes:
        t: step times, s, (T,).
        missing: per step, None or why its data is missing (the monitor STOPs there).
        distance: signed distance of every pair, m, (T, n_pairs).
        approach: ``V_a`` and the speeds towards each other (ISO inputs) of every pair, m/s.
        direction: unit vector link witness point -> body of every pair, base frame, (T, n_pairs, 3);
            None when not kept (only the per-sample log uses it).
    """

    t: np.ndarray
    missing: list[str | None]
    distance: np.ndarray
    approach: PairApproach
    direction: np.ndarray | None = None


class MethodGeometry:
    """The geometry stage of one method (whole-arm or TCP-only): its distance query over the
    monitor's time base, with no safety parameter but ``k_r``, ``k_h``."""

    def __init__(self, config: CellConfig, tcp_only: bool):
        radii = tuple(b.radius_m for b in config.bodies)
        self.query = distance_query(dataclasses.replace(config.robot, tcp_only=tcp_only), radii)
        self.safety = config.safety
        self.body_names = tuple(b.name for b in config.bodies)
        self.link_names = tuple(self.query.link_names)

    def compute(self, c: GridChunk) -> BlockGeometry:
        """The pair geometry of a chunk of the time base."""
        geo = self.query.compute_batch(c.q, c.qd, c.centres)
        v_pair = np.repeat(c.v_body, len(self.link_names), axis=1)
        approach = pair_approach(geo, v_pair, self.safety, iso_speeds=True)
        return BlockGeometry(c.t, c.missing, geo.distance, approach, geo.direction)


class MethodRun:
    """The decision stage of one method over the recording, block by block: levels, metrics
    and episodes from the kept :class:`BlockGeometry` and the safety parameters."""

    def __init__(self, config: CellConfig, body_names: tuple[str, ...], link_names: tuple[str, ...]):
        self.config = config
        self.body_names = body_names
        self.link_names = link_names
        self.levels = LevelFilter(config.safety, announce=False)
        self.metrics = MethodMetrics(
            min_distance_per_link_m={link: math.inf for link in self.link_names},
            min_distance_per_body_m={b: math.inf for b in self.body_names},
        )
        self.episodes: list[Episode] = []
        self._open: dict[str, Episode] = {}

    def process(self, g: BlockGeometry, dt: float) -> dict:
        """Assess a block sample by sample (with the reasons); returns per-sample columns for
        ``assessment.csv``."""
        d = _Decision(g, self.config.safety)
        n_links = len(self.link_names)
        levels, reasons = [], []
        update, force_stop, state = self.levels.update, self.levels.force_stop, self.levels
        bodies = [self.body_names[k] for k in (d.pair // n_links).tolist()]
        links = [self.link_names[k] for k in (d.pair % n_links).tolist()]
        for now, stop, warn, b, link, why in zip(g.t.tolist(), d.stop_margin.tolist(), d.warn_margin.tolist(),
                                                 bodies, links, g.missing):
            if why is None:
                levels.append(update(now, stop, warn, b, link))
            else:
                force_stop(why)
                levels.append(Level.STOP)
            reasons.append(state.reason)
        levels = np.array(levels, dtype=np.int8)
        valid = np.array([m is None for m in g.missing])
        self._accumulate(g.t, levels, valid, g.distance, d.nearest, d.near_pair, d.stop_margin, g.missing, reasons, dt)
        distance, d_ps, d_ha, rows, pair = g.distance, d.d_ps, d.d_ha, d.rows, d.pair
        intensity = np.clip((d_ha[rows, pair] - distance[rows, pair]) / np.maximum(d_ha[rows, pair] - d_ps[rows, pair], 1e-9), 0.0, 1.0)
        intensity[levels == Level.STOP] = 1.0
        return {
            "level": levels,
            "reason": reasons,
            "body": bodies,
            "link": links,
            "valid": valid,
            "distance": distance[rows, pair],
            "d_ps": d_ps[rows, pair],
            "d_ha": d_ha[rows, pair],
            "v_approach": g.approach.v_approach[rows, pair],
            "intensity": intensity,
            "direction": g.direction[rows, pair],
            "distances": distance,
            "d_ha_all": d_ha,
        }

    def assess(self, g: BlockGeometry, dt: float) -> None:
        """Assess a block for the metrics and episodes only: the same levels as :meth:`process`,
        from :meth:`LevelFilter.update_block`, vectorised over samples. The reasons are those of
        the samples where an episode may start (a level changes, a PSD breach begins), which
        depend on that sample alone."""
        d = _Decision(g, self.config.safety)
        n_links = len(self.link_names)

        def pair_of(i: int) -> tuple[str, str]:
            k = int(d.pair[i])
            return self.body_names[k // n_links], self.link_names[k % n_links]

        valid = np.array([m is None for m in g.missing])
        breach = valid & (d.stop_margin < 0.0)
        starts = breach & ~np.concatenate(([False], breach[:-1]))
        starts[:1] = True  # an episode open from the previous block, or a new one
        levels, reasons = self.levels.update_block(g.t, d.stop_margin, d.warn_margin, g.missing, pair_of, starts)
        self._accumulate(g.t, levels, valid, g.distance, d.nearest, d.near_pair, d.stop_margin, g.missing, reasons, dt)

    def _accumulate(self, t, levels, valid, distance, nearest, near_pair, stop_margin, missing, reasons, dt):
        m, s, n_links = self.metrics, self.config.safety, len(self.link_names)
        m.samples += len(t)
        m.valid_samples += int(valid.sum())
        m.time_warn_s += dt * int((levels == Level.WARN).sum())
        m.time_stop_s += dt * int((levels == Level.STOP).sum())
        m.missing_data_s += dt * int((~valid).sum())
        m.time_in_pdd_s += dt * int((valid & (nearest < s.pdd_m)).sum())
        if valid.any():
            d = distance[valid]
            m.min_distance_m = min(m.min_distance_m, float(d.min()))
            per_pair = d.min(axis=0)
            for k, value in enumerate(per_pair):
                link, body = self.link_names[k % n_links], self.body_names[k // n_links]
                m.min_distance_per_link_m[link] = min(m.min_distance_per_link_m[link], float(value))
                m.min_distance_per_body_m[body] = min(m.min_distance_per_body_m[body], float(value))
        conditions = {
            "WARN": levels == Level.WARN,
            "STOP": levels == Level.STOP,
            "PSD_BREACH": valid & (stop_margin < 0.0),
            "MISSING_DATA": ~valid,
        }
        nearest = np.where(valid, nearest, np.inf)
        for kind, active in conditions.items():
            self._track(kind, t, active, nearest, near_pair, missing, reasons)

    def _track(self, kind, t, active, nearest, near_pair, missing, reasons):
        """Open, extend and close the episodes of ``kind`` over a chunk; an episode's reason is
        the missing data's, else the level's reason at its start."""
        if kind in self._open and not active[0]:
            self.episodes.append(self._open.pop(kind))
        edges = np.flatnonzero(np.diff(np.concatenate(([0], active.astype(np.int8), [0]))))
        n_links = len(self.link_names)
        for a, b in zip(edges[::2], edges[1::2]):
            episode = self._open.pop(kind, None) if a == 0 else None
            if episode is None:
                episode = Episode(kind, float(t[a]), float(t[a]), reason=missing[a] or reasons[a])
                if kind == "WARN":
                    self.metrics.warn_onsets += 1
                elif kind == "STOP":
                    self.metrics.stop_onsets += 1
                elif kind == "PSD_BREACH":
                    self.metrics.psd_breaches += 1
            episode.t_end_s = float(t[b - 1])
            k = a + int(np.argmin(nearest[a:b]))
            if math.isfinite(nearest[k]) and not nearest[k] >= episode.min_distance_m:
                pair = int(near_pair[k])
                episode.min_distance_m = float(nearest[k])
                episode.body, episode.link = self.body_names[pair // n_links], self.link_names[pair % n_links]
            if b == len(t):
                self._open[kind] = episode
            else:
                self.episodes.append(episode)

    def close(self, t_end: float) -> None:
        """Close the episodes still open at the end of the recording."""
        for episode in self._open.values():
            episode.t_end_s = t_end
            self.episodes.append(episode)
        self._open.clear()
        self.episodes.sort(key=lambda e: (e.t_start_s, EVENT_KINDS.index(e.kind)))


class _Decision:
    """The margins of a block: per sample, the smallest margins to the PSD and HPF boundaries
    (m, < 0 inside), the pair they point at, and the nearest pair."""

    def __init__(self, g: BlockGeometry, safety):
        distance = g.distance
        d_ps, d_ha = pair_limits(g.approach, safety)
        self.d_ps, self.d_ha = np.broadcast_to(d_ps, distance.shape), d_ha
        self.rows = rows = np.arange(len(g.t))
        stop_margins, warn_margins = distance - self.d_ps, distance - d_ha
        stop_pair, warn_pair = stop_margins.argmin(axis=1), warn_margins.argmin(axis=1)
        self.stop_margin, self.warn_margin = stop_margins[rows, stop_pair], warn_margins[rows, warn_pair]
        self.pair = np.where(self.stop_margin < 0.0, stop_pair, warn_pair)
        self.near_pair = distance.argmin(axis=1)
        self.nearest = distance[rows, self.near_pair]


@dataclass
class GridChunk:
    """Robot and body samples interpolated onto a chunk of the monitor's time base.

    Attributes:
        t: step times, s, (T,).
        q, qd: joint positions (rad) and velocities (rad/s), (T, 6).
        centres, v_body: body sphere centres (m) and velocities (m/s), robot base frame, (T, n_bodies, 3).
        missing: per step, None or why its data is missing (the monitor STOPs there).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    centres: np.ndarray
    v_body: np.ndarray
    missing: list[str | None]


def time_base(robot: TraceSource) -> tuple[float, float, int]:
    """The monitor's time base: a uniform grid over the robot trace's span at its mean rate,
    as (first time s, period s, samples); the period is 0 for a single sample."""
    n = robot.samples
    return robot.t_first_s, (robot.t_last_s - robot.t_first_s) / (n - 1) if n > 1 else 0.0, n


def on_time_base(robot: TraceSource, bodies: Mapping[str, TraceSource], config: CellConfig, *,
                 mocap_frame: bool = False, body_frame: str = FRAME, chunk: int = CHUNK) -> Iterator[GridChunk]:
    """The inputs on the monitor's time base, ``chunk`` steps at a time (memory does not grow
    with the recording). A step in a gap longer than ``stale_limit_s`` of a trace, or outside
    it, is missing data; so is a step whose robot or body state fails the live monitor's input
    checks (:mod:`coboguider.limits`), with the live monitor's reason: STOP in both.

    Args:
        robot, bodies: the traces (every configured body part must be in ``bodies``).
        mocap_frame: body traces are in the mocap frame; apply the configured transform.
        body_frame: otherwise the frame of the body traces (``base_link`` for old recordings:
            converted to ``base``).
    """
    names = tuple(b.name for b in config.bodies)
    axes = to_base(body_frame)
    stale = config.safety.stale_limit_s
    t0, period, n = time_base(robot)
    robot_at = Resampler(robot, stale)
    body_at = {name: Resampler(bodies[name], stale) for name in names}
    transform = Transform.from_row_major(config.mocap.rotation, config.mocap.translation_m)
    model = config.robot.ur_model
    limits = joint_limits(model)
    for start in range(0, n, chunk):
        t = t0 + np.arange(start, min(n, start + chunk)) * period
        q, qd, robot_missing = robot_at.at(t)
        positions, velocities, missing = [], [], [None] * len(t)
        for name in reversed(names):
            x, v, gap = body_at[name].at(t)
            if mocap_frame:
                x, v = transform.point(x), transform.vector(v)
            elif body_frame != FRAME:
                x, v = x * axes, v * axes
            positions.insert(0, x)
            velocities.insert(0, v)
            for i in np.flatnonzero(~gap & ~body_in_range(x, v)):
                missing[i] = body_range_reason(name, x[i], v[i])
            for i in np.flatnonzero(gap):
                missing[i] = f"{name} data missing (gap > {stale:.3f} s or outside its trace)"
        for i in np.flatnonzero(~robot_missing & ~robot_in_range(q, qd, limits)):
            missing[i] = robot_range_reason(q[i], qd[i], model)
        for i in np.flatnonzero(robot_missing):
            missing[i] = f"robot data missing (gap > {stale:.3f} s)"
        yield GridChunk(t, q, qd, np.stack(positions, axis=1), np.stack(velocities, axis=1), missing)


def open_inputs(robot_path, body_paths, *, retime: str = "recorded", rate_hz: float | None = None,
                skip_bad_rows: bool = False) -> tuple[TraceSource, dict[str, TraceSource]]:
    """Check the robot trace and the body traces (a path with a ``part`` column, or name -> path)
    and open them for chunked reading; raises :class:`~coboguider.io.traces.TraceError` for
    anything malformed, before any output is written."""
    robot = open_robot_trace(robot_path, retime=retime, rate_hz=rate_hz, skip_bad_rows=skip_bad_rows)
    bodies = open_body_traces(body_paths, retime=retime, rate_hz=None, skip_bad_rows=skip_bad_rows)
    for source in (robot, *bodies.values()):
        source.verify()
    return robot, bodies


def monitor_inputs(robot: TraceSource, bodies: Mapping[str, TraceSource], config: CellConfig,
                   trace_check: TraceCheck | None, body_frame: str, *,
                   mocap_frame: bool = False) -> Iterator[GridChunk]:
    """What the monitor is given in a replay: :func:`on_time_base` in the recording's body frame
    (``body_frame``, from :func:`~coboguider.io.recording.recording_frame`), with STOP (missing
    data) where the robot model disagrees with the recorded TCP (``trace_check``, from
    :func:`~coboguider.kinematics.model_check.check_robot_trace`)."""
    period = time_base(robot)[1]
    for c in on_time_base(robot, bodies, config, mocap_frame=mocap_frame, body_frame=body_frame):
        if trace_check is not None and len(trace_check.beyond_t_s):
            _stop_where_the_model_disagrees(c, trace_check, period)
        yield c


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
) -> dict:
    """Replay a recording through both methods and write the outputs; returns the summary.

    Args:
        robot_path: robot trace CSV (ur_rtde recorder, plain or joint_states layout).
        body_paths: body trace CSV with a ``part`` column, or body name -> CSV.
        config: cell configuration (its body parts must all be in the body traces);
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

    Raises:
        TraceError: malformed input files (message names file, line and column).
        ValueError: a configured body part has no trace.
    """
    robot, bodies = open_inputs(robot_path, body_paths, retime=retime, rate_hz=rate_hz, skip_bad_rows=skip_bad_rows)
    names = tuple(b.name for b in config.bodies)
    absent = [n for n in names if n not in bodies]
    if absent:
        raise UsageError(f"no trace for body part(s) {', '.join(absent)} (traces: {', '.join(sorted(bodies))})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0, dt, n = time_base(robot)
    tcp_only = config.robot.tcp_only
    primary_name = "tcp_only" if tcp_only else "whole_arm"
    methods = ("whole_arm", "tcp_only") if baseline else (primary_name,)
    stages = {method: MethodGeometry(config, method == "tcp_only") for method in methods}
    runs = {method: MethodRun(config, g.body_names, g.link_names) for method, g in stages.items()}
    primary = runs[primary_name]
    header = assessment_header(primary.body_names, primary.link_names)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="samples", desc="replay")
    envelope = None
    if plot:
        from coboguider.plots import SeriesEnvelope, fail_safe_stops

        envelope = SeriesEnvelope(t0, dt, n, names)
    t_end = t0
    body_frame = recording_frame(next(iter(bodies.values())).source.parent)
    trace_check = check_robot_trace(robot.source, config.robot)
    with open(out / ASSESSMENT_FILE, "w", newline="") as f:
        f.write(",".join(header) + "\n")
        for c in monitor_inputs(robot, bodies, config, trace_check, body_frame, mocap_frame=mocap_frame):
            results = {k: r.process(stages[k].compute(c), dt) for k, r in runs.items()}
            _write_rows(f, c.t, results[primary_name], len(names))
            if envelope is not None:
                r = results[primary_name]
                other = results.get("tcp_only") if primary_name == "whole_arm" else None
                envelope.add(np.where(r["valid"], r["distances"].min(axis=1), np.nan), r["level"],
                             np.linalg.norm(c.v_body, axis=2), d_ha_m=np.where(r["valid"], r["d_ha"], np.nan),
                             fail_safe=fail_safe_stops(r["level"], r["reason"]),
                             tcp_nearest_m=None if other is None else
                             np.where(other["valid"], other["distances"].min(axis=1), np.nan))
            t_end = float(c.t[-1])
            if bar is not None:
                bar.update(len(c.t))
    if bar is not None:
        bar.close()
    for r in runs.values():
        r.close(t_end)
    _write_events(out / "events.csv", runs)
    if envelope is not None:
        from coboguider.plots import plot_series

        plot_series(envelope.series(), out / "distance.png", psd_m=config.safety.psd_m, pdd_m=config.safety.pdd_m)
    summary = _summary(config, robot, bodies, runs, tcp_only, retime, rate_hz, skip_bad_rows, mocap_frame,
                       (t0, dt, n))
    summary["frame"] = _frame_note("mocap (configured transform applied)" if mocap_frame else body_frame)
    summary["model_check"] = ({"samples": 0, "reason": "the robot trace has no actual_TCP_pose columns"}
                              if trace_check is None else trace_check.summary())
    write_json(out / "summary.json", summary)
    return summary


def _write_rows(f, t, r, n_bodies: int) -> None:
    """Rows of ``assessment.csv``; the values of missing-data samples are empty. The samples
    used are the traces interpolated at the step time, so their times are the step's."""
    numbers = np.column_stack(
        [r["distance"], r["d_ps"], r["d_ha"], r["v_approach"], r["intensity"], r["direction"], r["distances"], r["d_ha_all"]]
    )
    valid = r["valid"]
    numbers[~valid] = np.nan
    numbers[~valid, 4] = 1.0
    names = {int(level): level.name for level in Level}
    levels = [names[level] for level in r["level"].tolist()]
    bodies = [b if ok else "" for b, ok in zip(r["body"], valid.tolist())]
    links = [link if ok else "" for link, ok in zip(r["link"], valid.tolist())]
    sample_times = np.repeat(t[:, None], 1 + n_bodies, axis=1)
    f.write(assessment_rows(t, levels, r["reason"], bodies, links, numbers, sample_times))


def _write_events(path: Path, runs: dict[str, MethodRun]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["method", "kind", "t_start_s", "t_end_s", "duration_s", "body", "link", "min_distance_m", "reason"])
        for method, run in runs.items():
            for e in run.episodes:
                writer.writerow(
                    [method, e.kind, repr(e.t_start_s), repr(e.t_end_s), repr(e.t_end_s - e.t_start_s), e.body, e.link,
                     "" if math.isnan(e.min_distance_m) else repr(e.min_distance_m), e.reason]
                )


def _summary(config, robot, bodies, runs, tcp_only, retime, rate_hz, skip_bad_rows, mocap_frame, grid) -> dict:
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
            "robot": {
                "file": robot.source.name,
                "sha256": file_sha256(robot.source),
                "samples": robot.samples,
                "derived_velocity": robot.derived_velocity,
                "skipped_rows": robot.skipped,
            },
            "bodies": {
                name: {
                    "file": b.source.name,
                    "sha256": file_sha256(b.source),
                    "samples": b.samples,
                    "derived_velocity": b.derived_velocity,
                    "skipped_rows": b.skipped,
                }
                for name, b in sorted(bodies.items())
            },
        },
        "time_base": {"t_start_s": t0, "t_end_s": t0 + (n - 1) * period, "samples": n, "period_s": period},
        "metrics": {name: dataclasses.asdict(run.metrics) for name, run in runs.items()},
        "stops": {name: _stops_by_reason(run) for name, run in runs.items()},
    }


def _stops_by_reason(run: MethodRun) -> dict:
    """A method's STOP episodes: how many for proximity, how many fail-safe (missing data,
    start-up, model check...), per reason (``"<category>: <reason>"``), and as one line."""
    counts = count_reasons(e.reason for e in run.episodes if e.kind == "STOP")
    proximity, fail_safe = split_stops(counts)
    return {"proximity": sum(proximity.values()), "fail_safe": sum(fail_safe.values()),
            "by_reason": {f"{kind.value}: {text}": n for (kind, text), n in sorted(counts.items(), key=lambda kv: -kv[1])},
            "text": format_stop_onsets(counts)}


def _stop_where_the_model_disagrees(c: GridChunk, check: TraceCheck, period_s: float) -> None:
    """STOP (with the model check's reason) at the steps within one period of a recorded
    sample whose ``actual_TCP_pose`` disagrees with the model beyond the limit."""
    first = np.searchsorted(check.beyond_t_s, c.t - period_s, side="left")
    last = np.searchsorted(check.beyond_t_s, c.t + period_s, side="right")
    for i in np.flatnonzero(last > first):
        c.missing[i] = c.missing[i] or check.reason


def _frame_note(frame: str) -> str:
    """What the outputs say about the frame of the body positions they were given."""
    if frame == FRAME or frame.startswith("mocap"):
        return frame
    return f"{frame} (an old recording made before frames were stated): converted to {FRAME}"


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
    """

    recording, out = Path(recording), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = read_robot_trace(recording / ROBOT_FILE)
    poses = recorded_tcp_poses(recording / ROBOT_FILE)  # the live model check's input, when recorded
    tcp_at = {} if poses is None else {t: tcp for t, _, tcp in poses}
    bodies = read_body_traces(recording / BODIES_FILE)
    frame = recording_frame(recording)
    axes = to_base(frame)
    names = tuple(b.name for b in config.bodies)
    robot_at = {t: i for i, t in enumerate(robot.t.tolist())}
    body_at = {n: {t: i for i, t in enumerate(bodies[n].t.tolist())} for n in names if n in bodies}
    with open(recording / ASSESSMENT_FILE) as f:
        rows = list(csv.DictReader(f))
    if rows and "robot_t_s" not in rows[0]:
        raise UsageError(f"{recording / ASSESSMENT_FILE}: no robot_t_s column (recorded before sample times "
                         "were kept): replay it with `coboguider replay` on its traces instead")
    monitor = Monitor(config)
    mismatches, worst, missing, block = [], 0.0, 0, []
    with open(out / ASSESSMENT_FILE, "w") as f:
        f.write(",".join(assessment_header(monitor.body_names, monitor.link_names)) + "\n")
        for row in rows:
            now = float(row["t_s"])
            i = robot_at.get(float(row["robot_t_s"])) if row["robot_t_s"] else None
            state = None if i is None else RobotState(robot.t[i], robot.q[i], robot.qd[i], tcp_at.get(robot.t[i]))
            used = {}
            for n in names:
                cell = row.get(f"t_{n}_s", "")
                j = body_at.get(n, {}).get(float(cell)) if cell else None
                if j is not None:
                    b = bodies[n]
                    used[n] = BodyState(n, b.t[j], b.position[j] * axes, b.velocity[j] * axes)
            missing += (row["robot_t_s"] != "" and state is None) + sum(
                1 for n in names if row.get(f"t_{n}_s") and n not in used)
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
        "frame": _frame_note(frame),
        "parameters": dataclasses.asdict(config),
    }
    write_json(out / "comparison.json", comparison)
    return comparison
