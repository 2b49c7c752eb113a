"""The audit's tasks, run on the Dask workers: read a recording onto its time base, compute the
pair geometry of a chunk, decide over the kept geometry for some parameter sets.

Each task takes plain values and returns plain values (no task reads another's result from a
worker's memory), writes its files atomically and skips the work whose files are already there
with the current key: a task re-run after a worker was lost gives the same files and results.
Expected failures (a malformed trace, a missing body part) are returned as :class:`Failure`
values with the reader's message; anything else raises and reaches the client through Dask.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Collection
from dataclasses import asdict, dataclass, field
from pathlib import Path

from coboguider import __version__
from coboguider.config import CellConfig
from coboguider.errors import UsageError
from coboguider.io.json_files import input_sha256
from coboguider.io.traces import DEFAULT_ROBOT_TOPIC, TraceError, is_bag
from coboguider.offline.audit.store import (
    geometry_path,
    grid_path,
    key_of,
    read_geometry,
    read_grid,
    write_geometry,
    write_grid,
)
from coboguider.offline.audit.sweep import ParameterSet
from coboguider.offline.replay import (
    CHUNK,
    METHODS,
    Episode,
    InputFile,
    Method,
    MethodGeometry,
    MethodMetrics,
    MethodRun,
    check_orientations,
    monitor_inputs,
    open_inputs,
    time_base,
    traced_parts,
)
from coboguider.offline.replay.trace_check import check_robot_trace
from coboguider.recording import BODIES_FILE, FRAME, ROBOT_FILE, recording_frame

MANIFEST = "manifest.json"


@dataclass(frozen=True)
class AuditSettings:
    """How the recordings are read and assessed.

    Attributes:
        config: the cell configuration (the default parameter set).
        retime, rate_hz, skip_bad_rows, mocap_frame: as for :func:`~coboguider.offline.replay.replay`.
        chunk_blocks: samples per geometry task, in replay blocks of
            :data:`~coboguider.offline.replay.CHUNK` samples (a long recording is spread over workers).
        body_topics, robot_topic, time: for the recordings that are ROS bags, (part name, topic)
            pairs, the ``JointState`` topic and the samples' time source, as for
            :func:`~coboguider.offline.replay.replay` (a bag's poses are in the mocap frame).
    """

    config: CellConfig = field(default_factory=CellConfig)
    retime: str = "recorded"
    rate_hz: float | None = None
    skip_bad_rows: bool = False
    mocap_frame: bool = False
    chunk_blocks: int = 8
    body_topics: tuple[tuple[str, str], ...] = ()
    robot_topic: str = DEFAULT_ROBOT_TOPIC
    time: str = "header"

    def __post_init__(self) -> None:
        if self.chunk_blocks < 1:
            raise ValueError(f"chunk_blocks must be >= 1, not {self.chunk_blocks}")


@dataclass(frozen=True)
class Recording:
    """A recording folder (``robot.csv``, ``bodies.csv``) or a ROS bag (``folder``), and where its
    geometry is kept."""

    name: str
    folder: Path
    store: Path

    @property
    def bag(self) -> bool:
        """The recording is a ROS bag (:func:`~coboguider.io.traces.is_bag`)."""
        return is_bag(self.folder)

    def inputs(self, settings: AuditSettings) -> tuple[Path, Path | dict[str, str]]:
        """The robot trace and the body traces (a bag: itself and part name -> topic)."""
        if self.bag:
            return self.folder, dict(settings.body_topics)
        return self.folder / ROBOT_FILE, self.folder / BODIES_FILE


@dataclass(frozen=True)
class Failure:
    """A recording that could not be audited, and why (the reader's message)."""

    recording: str
    error: str


@dataclass(frozen=True)
class Prepared:
    """A recording on its time base, cut into geometry chunks.

    Attributes:
        recording: the recording.
        key: its geometry key (inputs' SHA-256 and the settings the geometry depends on).
        period_s: time base period, s; samples: its length.
        chunks: samples in each geometry chunk.
        names: per method, (body names, link names) of its pairs.
        inputs: per trace, the file, its SHA-256, samples, derived velocity and skipped rows.
        reused: the kept geometry was up to date; nothing was read or computed.
    """

    recording: Recording
    key: str
    period_s: float
    samples: int
    chunks: tuple[int, ...]
    names: dict[Method, tuple[tuple[str, ...], tuple[str, ...]]]
    inputs: dict[str, InputFile]
    reused: bool = False


@dataclass
class Decided:
    """One recording's metrics and episodes per method under one parameter set."""

    recording: str
    parameter_set: ParameterSet
    metrics: dict[Method, MethodMetrics]
    episodes: dict[Method, list[Episode]]


def geometry_key(recording: Recording, settings: AuditSettings) -> tuple[str, dict[str, str]]:
    """The key of a recording's geometry and its inputs' SHA-256: everything the geometry
    depends on (inputs, robot and body models, ``k_r``, ``k_h``, stale limit, reading options,
    chunking, code version), hashed."""
    robot_path, body_paths = recording.inputs(settings)
    bodies_path = robot_path if isinstance(body_paths, dict) else body_paths
    files = {"robot": input_sha256(robot_path), "bodies": input_sha256(bodies_path)}
    c, s = settings.config, settings.config.safety
    bag = [settings.robot_topic, list(settings.body_topics), settings.time] if recording.bag else None
    basis = {
        "version": __version__,
        "inputs": files,
        "bag": bag,
        "robot": asdict(c.robot),
        "bodies": [asdict(b) for b in c.bodies],
        "mocap": asdict(c.mocap) if settings.mocap_frame or recording.bag else None,
        "k_r": s.k_r,
        "k_h": s.k_h,
        "stale_limit_s": s.stale_limit_s,
        "retime": settings.retime,
        "rate_hz": settings.rate_hz,
        "skip_bad_rows": settings.skip_bad_rows,
        "chunk": [CHUNK, settings.chunk_blocks],
    }
    return hashlib.sha256(json.dumps(basis, sort_keys=True).encode()).hexdigest(), files


@functools.lru_cache(maxsize=8)
def _stage(config: CellConfig, method: str) -> MethodGeometry:
    """The geometry stage of a method, built once per worker process (loading the robot model)."""
    return MethodGeometry(config, method == "tcp_only")


def _geometry_config(settings: AuditSettings, parts: Collection[str]) -> CellConfig:
    """The configuration with the decision's parameters at their defaults, so that every
    parameter set shares one cached geometry stage, and the body ``parts`` a recording holds."""
    bodies = tuple(b for b in settings.config.bodies if b.name in parts)
    return CellConfig(
        robot=settings.config.robot,
        bodies=bodies,
        mocap=settings.config.mocap,
        safety=type(settings.config.safety)(
            k_r=settings.config.safety.k_r,
            k_h=settings.config.safety.k_h,
            stale_limit_s=settings.config.safety.stale_limit_s,
        ),
    )


def prepare(recording: Recording, settings: AuditSettings) -> Prepared | Failure:
    """Read a recording onto its time base and write its grid files (or find its geometry kept)."""
    try:
        key, files = geometry_key(recording, settings)
    except OSError as exc:
        return Failure(recording.name, f"{exc.strerror or exc}: {exc.filename or recording.folder}")
    recording.store.mkdir(parents=True, exist_ok=True)
    manifest = recording.store / MANIFEST
    if manifest.exists():
        kept = json.loads(manifest.read_text())
        if kept["key"] == key and all(
            key_of(geometry_path(recording.store, i)) == key for i in range(len(kept["chunks"]))
        ):
            return _prepared(recording, kept, reused=True)
    config = settings.config
    robot_path, body_paths = recording.inputs(settings)
    if recording.bag and not settings.body_topics:
        return Failure(recording.name, f"{recording.folder}: a bag's body parts need --body NAME=TOPIC")
    try:
        robot, bodies = open_inputs(
            robot_path,
            body_paths,
            retime=settings.retime,
            rate_hz=settings.rate_hz,
            skip_bad_rows=settings.skip_bad_rows,
            robot_topic=settings.robot_topic,
            time=settings.time,
        )
    except TraceError as exc:
        return Failure(recording.name, str(exc))
    try:  # the configured parts the recording holds; capsules need their orientations
        config = traced_parts(config, bodies, body_paths if not recording.bag else robot_path)
        check_orientations(bodies, config)
    except UsageError as exc:
        return Failure(recording.name, str(exc))
    chunks: list[int] = []  # samples per chunk
    pending = []
    blocks = monitor_inputs(
        robot,
        bodies,
        config,
        None if recording.bag else check_robot_trace(robot, config.robot),
        FRAME if recording.bag else recording_frame(recording.folder),
        mocap_frame=settings.mocap_frame or recording.bag,
    )
    for block in blocks:
        pending.append(block)
        if len(pending) == settings.chunk_blocks:
            write_grid(grid_path(recording.store, len(chunks)), pending, key)
            chunks.append(sum(len(b.t) for b in pending))
            pending = []
    if pending:
        write_grid(grid_path(recording.store, len(chunks)), pending, key)
        chunks.append(sum(len(b.t) for b in pending))
    stages = {m: _stage(_geometry_config(settings, [b.name for b in config.bodies]), m) for m in METHODS}
    kept = {
        "key": key,
        "period_s": time_base(robot)[1],
        "samples": robot.samples,
        "chunks": chunks,
        "names": {m: [list(g.body_names), list(g.link_names)] for m, g in stages.items()},
        "inputs": {
            name: {
                "file": str(source.source),
                **({} if source.topic is None else {"topic": source.topic}),
                "sha256": files["robot" if name == "robot" else "bodies"],
                "samples": source.samples,
                "derived_velocity": source.derived_velocity,
                "skipped_rows": dict(source.skipped),
            }
            for name, source in [("robot", robot), *sorted(bodies.items())]
        },
    }
    tmp = manifest.with_name(f".{MANIFEST}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(kept, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, manifest)
    for stale in sorted(recording.store.glob("geometry-*.parquet"))[len(chunks) :]:  # a longer earlier version
        stale.unlink(missing_ok=True)
    return _prepared(recording, kept, reused=False)


def _prepared(recording: Recording, kept: dict, reused: bool) -> Prepared:
    names = {m: (tuple(b), tuple(links)) for m, (b, links) in kept["names"].items()}
    return Prepared(
        recording, kept["key"], kept["period_s"], kept["samples"], tuple(kept["chunks"]), names, kept["inputs"], reused
    )


def compute_geometry(prepared: Prepared, index: int, settings: AuditSettings) -> int:
    """Compute and keep the geometry of chunk ``index`` (both methods); returns its samples."""
    store, key = prepared.recording.store, prepared.key
    target, grid = geometry_path(store, index), grid_path(store, index)
    if key_of(target) != key:
        config = _geometry_config(settings, prepared.names["whole_arm"][0])
        chunks = read_grid(grid, len(config.bodies))
        stages = {m: _stage(config, m) for m in METHODS}
        write_geometry(target, {m: [g.compute(c) for c in chunks] for m, g in stages.items()}, key)
    grid.unlink(missing_ok=True)
    return prepared.chunks[index]


def decide(prepared: Prepared, parameter_sets: list[ParameterSet], settings: AuditSettings) -> list[Decided]:
    """Every parameter set's metrics and episodes over the kept geometry, in one pass over the
    files (each block is read once and assessed for every set), in the order of a replay."""
    runs = {
        p: {
            m: MethodRun(p.apply(settings.config).with_parts(prepared.names[m][0]), *prepared.names[m]) for m in METHODS
        }
        for p in parameter_sets
    }
    t_end, dt = 0.0, prepared.period_s  # no chunk: no episode is open to close
    for index in range(len(prepared.chunks)):
        blocks = read_geometry(geometry_path(prepared.recording.store, index))
        for i in range(len(blocks[METHODS[0]])):
            for by_method in runs.values():
                for m, run in by_method.items():
                    run.assess(blocks[m][i], dt)
        t_end = float(blocks[METHODS[0]][-1].t[-1])
    out = []
    for p, by_method in runs.items():
        for run in by_method.values():
            run.close(t_end)
        out.append(
            Decided(
                prepared.recording.name,
                p,
                {m: r.metrics for m, r in by_method.items()},
                {m: r.episodes for m, r in by_method.items()},
            )
        )
    return out
