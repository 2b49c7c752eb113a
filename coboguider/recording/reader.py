"""Reading a recording: the one reader every other module uses (viewer, plots, study,
reaction time, demo, as-recorded replay).

``robot.csv`` and ``bodies.csv`` are the trace layouts of :mod:`coboguider.io.traces`
(ur_rtde recorder: ``timestamp,actual_q_0..5,actual_qd_0..5``; bodies:
``timestamp,part,x,y,z,vx,vy,vz[,qx,qy,qz,qw]``). ``assessment.csv`` holds one
:class:`~coboguider.core.state.Assessment` a row::

    t_s, level, reason, reason_kind, body, link, distance_m, d_ps_m, d_ha_m, v_approach_m_s, intensity,
    dir_x, dir_y, dir_z, robot_t_s, t_<body>_s..., then per pair d_<body>_<link>_m and d_ha_<body>_<link>_m,
    per pair d_ps_<body>_<link>_m, and per worker level_<worker>

(:mod:`coboguider.recording.layout`). Recordings made before the per-pair ``d_ps`` and the
per-worker levels were written have neither: they read with ``d_ps_all`` None and no workers. Its (body, link) pairs are those ``session.json`` beside
it lists (:class:`~coboguider.recording.session.Session` ``pairs``); a folder whose
``session.json`` lists none (made before the pairs were written, or a replay's output) has
them recovered from the column names (:func:`legacy_pairs`). All three share the monitor's
clock (s). Units SI, robot base frame.

Reading is forgiving where a viewer must be: a row with an unknown level is shown as STOP,
an unparsable number as NaN, an unknown reason kind as ``"unrecorded"`` (a warning is logged
for each, with the line number); a missing column or an empty file is a
:class:`~coboguider.errors.UsageError` naming the file and column.

A file written before the reason's kind was recorded has no ``reason_kind`` column: every
reason reads back with the kind ``"unrecorded"`` (never guessed from its wording), and the
summaries that split proximity from fail-safe STOPs count those STOPs apart
(:func:`~coboguider.core.reasons.format_stop_onsets`). A replay recomputes the reasons, with
their kinds, from the traces.
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coboguider.config import TOOL_LINK, UR10_LINKS
from coboguider.core.reasons import REASON_KINDS, UNRECORDED, Reason, ReasonKind
from coboguider.core.state import Assessment, Level, WorkerLevel
from coboguider.errors import UsageError
from coboguider.io.traces import BodyTrace, RobotTrace, read_body_traces, read_robot_trace
from coboguider.recording.layout import (
    ASSESSMENT_FILE,
    BODIES_FILE,
    PSD_PREFIX,
    REASON_KIND_COLUMN,
    ROBOT_FILE,
    SCALAR_COLUMNS,
    SESSION_FILE,
    WORKER_PREFIX,
    Pair,
    pair_axes,
    pair_columns,
    psd_columns,
)
from coboguider.recording.session import read_session

log = logging.getLogger(__name__)

KNOWN_LINKS = UR10_LINKS + (TOOL_LINK, "tcp")
"""Link names that old recordings' per-pair columns can end with (see :func:`legacy_pairs`)."""


@dataclass(frozen=True)
class AssessmentTable:
    """The rows of ``assessment.csv`` as arrays (N rows).

    Attributes:
        t: assessment times, s, (N,).
        level: levels, (N,) ints (:class:`Level` values).
        reason: each row's reason, its text and kind (``"unrecorded"`` throughout a file made
            before the kind was recorded), N.
        body, link: text columns, N strings each.
        distance, d_ps, d_ha, v_approach, intensity: scalars of the threatening pair, (N,);
            m, m, m, m/s, 1.
        direction: unit vector link witness -> body, (N, 3).
        distances, d_ha_all: per pair, m, (N, n_bodies, n_links).
        body_names, link_names: labels of the pair axes.
        d_ps_all: per pair, m, (N, n_bodies, n_links); None for a recording made before they
            were written (no ``d_ps_<body>_<link>_m`` columns).
        worker_names: the workers with a ``level_<worker>`` column (none in older recordings).
        worker_level: each worker's own level, (N, n_workers) ints (:class:`Level` values).
    """

    t: np.ndarray
    level: np.ndarray
    reason: tuple[Reason, ...]
    body: tuple[str, ...]
    link: tuple[str, ...]
    distance: np.ndarray
    d_ps: np.ndarray
    d_ha: np.ndarray
    v_approach: np.ndarray
    intensity: np.ndarray
    direction: np.ndarray
    distances: np.ndarray
    d_ha_all: np.ndarray
    body_names: tuple[str, ...]
    link_names: tuple[str, ...]
    d_ps_all: np.ndarray | None
    worker_names: tuple[str, ...]
    worker_level: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def assessment(self, i: int) -> Assessment:
        """Row ``i`` as an :class:`Assessment` (``inputs_ok`` is False when its distance is NaN;
        a worker's intensity, direction and pair, which are not recorded, are NaN and empty)."""
        shape = self.distances.shape[1:]
        workers = tuple(
            WorkerLevel(name, Level(int(level)), math.nan, np.full(3, np.nan), "", "")
            for name, level in zip(self.worker_names, self.worker_level[i])
        )
        return Assessment(
            t=float(self.t[i]),
            level=Level(int(self.level[i])),
            reason=self.reason[i],
            body=self.body[i],
            link=self.link[i],
            distance=float(self.distance[i]),
            d_ps=float(self.d_ps[i]),
            d_ha=float(self.d_ha[i]),
            v_approach=float(self.v_approach[i]),
            direction=self.direction[i],
            intensity=float(self.intensity[i]),
            distances=self.distances[i],
            d_ha_all=self.d_ha_all[i],
            v_approach_all=np.full(shape, np.nan),
            body_names=self.body_names,
            link_names=self.link_names,
            inputs_ok=math.isfinite(float(self.distance[i])),
            workers=workers,
            d_ps_all=None if self.d_ps_all is None else self.d_ps_all[i],
        )


@dataclass(frozen=True)
class Recording:
    """A whole recording directory, read."""

    path: Path
    robot: RobotTrace
    bodies: dict[str, BodyTrace]
    assessments: AssessmentTable


def legacy_pairs(header: Sequence[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Body and link names recovered from the per-pair ``d_<body>_<link>_m`` columns, in header
    order, for an ``assessment.csv`` whose ``session.json`` lists no pairs (older recordings,
    replay outputs): a link is one of :data:`KNOWN_LINKS` that ends the column's name."""
    bodies: list[str] = []
    links: list[str] = []
    for name in header:
        if not name.startswith("d_") or name.startswith("d_ha_") or not name.endswith("_m"):
            continue
        if name in SCALAR_COLUMNS or name.startswith(PSD_PREFIX):
            continue
        middle = name[2:-2]
        link = next((lk for lk in KNOWN_LINKS if middle.endswith("_" + lk)), None)
        if link is None:
            continue
        body = middle[: -len(link) - 1]
        if body not in bodies:
            bodies.append(body)
        if link not in links:
            links.append(link)
    return tuple(bodies), tuple(links)


def _number(text: str, path: Path, line: int, column: str) -> float:
    try:
        return float(text) if text != "" else math.nan
    except ValueError:
        log.warning("%s:%d, column %r: %r is not a number, shown as NaN", path, line, column, text)
        return math.nan


def _level(text: str, path: Path, line: int) -> int:
    try:
        return int(Level[text])
    except KeyError:
        log.warning("%s:%d: unknown level %r, shown as STOP", path, line, text)
        return int(Level.STOP)


_KIND_OF: dict[str, ReasonKind] = {kind: kind for kind in REASON_KINDS}


def _kind(text: str, path: Path, line: int) -> ReasonKind:
    kind = _KIND_OF.get(text)
    if kind is None:
        log.warning("%s:%d: unknown reason kind %r, read as %r", path, line, text, UNRECORDED)
        return UNRECORDED
    return kind


def recorded_pairs(folder: str | Path) -> tuple[Pair, ...] | None:
    """The (body, link) pairs the ``session.json`` in ``folder`` lists, or None (no session
    file, one that lists none, or one that cannot be read: logged)."""
    if not (Path(folder) / SESSION_FILE).is_file():
        return None
    try:
        return read_session(folder).pairs
    except UsageError as exc:  # the traces and assessments are still readable
        log.warning("%s; pairs taken from the column names", exc)
        return None


def assessment_axes(
    path: Path, header: Sequence[str], pairs: Sequence[Pair] | None
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Body and link names of an ``assessment.csv``: from ``pairs`` when given and its columns
    are the header's, else recovered from the header (:func:`legacy_pairs`, with a warning
    when ``pairs`` do not fit, e.g. a replay written over a live recording's assessment)."""
    if pairs is not None:
        body_names, link_names = pair_axes(pairs)
        per_pair = (
            c for c in header if c.startswith("d_") and c not in SCALAR_COLUMNS and not c.startswith(PSD_PREFIX)
        )
        if tuple(per_pair) == pair_columns(body_names, link_names):
            return body_names, link_names
        log.warning(
            "%s: its columns are not those of the pairs in %s; pairs taken from the column names", path, SESSION_FILE
        )
    return legacy_pairs(header)


def read_assessments(path: str | Path, pairs: Sequence[Pair] | None = None) -> AssessmentTable:
    """Read ``assessment.csv`` (see the module docstring for the layout and error handling).

    Args:
        path: the file.
        pairs: its (body, link) pairs; None: those of the ``session.json`` beside it
            (:func:`recorded_pairs`), or, when it lists none, recovered from the header.
    """
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = tuple(next(reader, ()))
        rows = [r for r in reader if r]
    missing = [c for c in SCALAR_COLUMNS if c not in header and c != REASON_KIND_COLUMN]
    if missing:
        raise UsageError(f"{path}: not an assessment file, missing column {missing[0]!r}")
    body_names, link_names = assessment_axes(path, header, recorded_pairs(path.parent) if pairs is None else pairs)
    wanted = pair_columns(body_names, link_names)
    absent = [c for c in wanted if c not in header]
    if absent:
        raise UsageError(f"{path}: missing per-pair column {absent[0]!r}")
    if not rows:
        raise UsageError(f"{path}: no assessment rows")
    psd = psd_columns(body_names, link_names)
    if not all(c in header for c in psd):  # recorded before the per-pair d_ps were
        psd = ()
    workers = tuple(c for c in header if c.startswith(WORKER_PREFIX))
    col = {name: i for i, name in enumerate(header)}
    numeric = (
        (
            "t_s",
            "distance_m",
            "d_ps_m",
            "d_ha_m",
            "v_approach_m_s",
            "intensity",
            "dir_x",
            "dir_y",
            "dir_z",
        )
        + wanted
        + psd
    )
    values = np.full((len(rows), len(numeric)), np.nan)
    texts: dict[str, list[str]] = {name: [] for name in ("reason", "body", "link")}
    levels = np.empty(len(rows), dtype=int)
    worker_level = np.empty((len(rows), len(workers)), dtype=int)
    kind_column = col.get(REASON_KIND_COLUMN)
    kinds: list[ReasonKind] = []
    for k, row in enumerate(rows):
        line = k + 2
        if len(row) != len(header):
            log.warning("%s:%d: %d cells, expected %d; shown as STOP", path, line, len(row), len(header))
            row = (row + [""] * len(header))[: len(header)]
            row[col["level"]] = "STOP"
            for name in workers:
                row[col[name]] = "STOP"
        for j, name in enumerate(numeric):
            values[k, j] = _number(row[col[name]], path, line, name)
        levels[k] = _level(row[col["level"]], path, line)
        worker_level[k] = [_level(row[col[name]], path, line) for name in workers]
        for name in texts:
            texts[name].append(row[col[name]])
        kinds.append(UNRECORDED if kind_column is None else _kind(row[kind_column], path, line))
    shape = (len(rows), len(body_names), len(link_names))
    n_pairs = len(body_names) * len(link_names)
    return AssessmentTable(
        t=values[:, 0],
        level=levels,
        reason=tuple(Reason(kind, text) for kind, text in zip(kinds, texts["reason"])),
        body=tuple(texts["body"]),
        link=tuple(texts["link"]),
        distance=values[:, 1],
        d_ps=values[:, 2],
        d_ha=values[:, 3],
        v_approach=values[:, 4],
        intensity=values[:, 5],
        direction=values[:, 6:9],
        distances=values[:, 9 : 9 + n_pairs].reshape(shape),
        d_ha_all=values[:, 9 + n_pairs : 9 + 2 * n_pairs].reshape(shape),
        body_names=body_names,
        link_names=link_names,
        d_ps_all=values[:, 9 + 2 * n_pairs :].reshape(shape) if psd else None,
        worker_names=tuple(name[len(WORKER_PREFIX) :] for name in workers),
        worker_level=worker_level,
    )


def traces_folder(directory: str | Path) -> Path:
    """Where a recording's ``robot.csv`` / ``bodies.csv`` are: the folder itself, or, for a replay's
    output written inside a recording (``REC/replay``, as the demo does), its parent."""
    directory = Path(directory)
    for candidate in (directory, directory.parent):
        if (candidate / ROBOT_FILE).exists() and (candidate / BODIES_FILE).exists():
            return candidate
    raise UsageError(
        f"{directory}: no {ROBOT_FILE} and {BODIES_FILE} beside its {ASSESSMENT_FILE} (nor in its parent folder)"
    )


def read_bodies(folder: str | Path) -> dict[str, BodyTrace]:
    """The body traces of a recording folder (its ``bodies.csv``), by part name."""
    return read_body_traces(Path(folder) / BODIES_FILE)


def read_recording(directory: str | Path) -> Recording:
    """Read a recording: ``assessment.csv`` from ``directory``, the traces from
    :func:`traces_folder` (the same folder, or its parent for a replay written inside it)."""
    directory = Path(directory)
    traces = traces_folder(directory)
    return Recording(
        path=directory,
        robot=read_robot_trace(traces / ROBOT_FILE),
        bodies=read_bodies(traces),
        assessments=read_assessments(directory / ASSESSMENT_FILE),
    )
