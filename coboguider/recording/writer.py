"""Writing a recording: :class:`Recorder`, the live sink, and the rows of ``assessment.csv``.

Trace values and all times are written with ``repr`` (the shortest text that parses back to
the same bits), so a recording's inputs replay exactly; assessment values have
:data:`~coboguider.recording.layout.VALUE_DECIMALS` decimals. :class:`Recorder` queues the rows and writes them
when its owner drains it (the monitor loop, after each step), in blocks (a crash loses at most the
last unflushed block, see :mod:`coboguider.io.traces`, and the assessments held for their block, at
most :data:`DRAIN_INTERVAL_S`). The layout is :mod:`coboguider.recording.layout`.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import time
from collections.abc import Callable, Hashable, Mapping, Sequence
from pathlib import Path
from typing import TypeVar, cast

import numpy as np

from coboguider.core.reasons import Reason
from coboguider.core.state import LEVEL_NAMES, Assessment, BodyState, LevelName, RobotState
from coboguider.errors import UsageError
from coboguider.io.csv_text import fixed_point_text, quoted, text_lines, text_matrix
from coboguider.io.traces import BodyTraceWriter, LineWriter, RobotTraceWriter
from coboguider.recording.layout import (
    ASSESSMENT_FILE,
    BODIES_FILE,
    FRAME,
    ROBOT_FILE,
    SESSION_FILE,
    VALUE_DECIMALS,
    assessment_header,
    pairs_of,
)
from coboguider.recording.session import Session, session_from_json, write_session

log = logging.getLogger(__name__)

_Cell = TypeVar("_Cell", bound=Hashable)

RECORDING_FILES = (SESSION_FILE, ROBOT_FILE, BODIES_FILE, ASSESSMENT_FILE)
"""The files of a recording: a folder holding any of them is not a new recording folder."""
ASSESSMENT_BLOCK_ROWS = 16
"""Assessments formatted in one block at most. At 15 parts x 7 links (347 columns; this VM, busy)
one row alone costs ~240 µs, a block of 16 ~40 µs a row (0.6 ms at once), one of 64 ~30 µs a row
but ~2 ms at once (a pause of a polling loop): the drains of a polling loop, a few rows each,
hold the assessments until a block is full or :data:`DRAIN_INTERVAL_S` old."""

DRAIN_INTERVAL_S = 0.02
"""The longest an assessment is held for its block, s (measured from when a drain took it)."""

QUEUE_ROWS = 200_000
"""Rows the recorder holds at most (~80 s at 2.5 kHz) before it drops new ones (disk stalled)."""


@dataclasses.dataclass(frozen=True)
class CodedCells:
    """A column of text cells given as codes: cell ``i`` is ``cells[codes[i]]`` (a block's levels
    as their int values into :data:`~coboguider.core.state.LEVEL_NAMES`, its deciding pairs'
    bodies as indices into the names), so that no Python object is made per row."""

    codes: np.ndarray
    cells: Sequence[Hashable]


def assessment_rows(
    t_s: np.ndarray,
    levels: Sequence[LevelName] | CodedCells,
    reasons: Sequence[Reason],
    bodies: Sequence[str] | CodedCells,
    links: Sequence[str] | CodedCells,
    numbers: np.ndarray,
    sample_times: np.ndarray,
    worker_levels: np.ndarray,
) -> str:
    """Lines of ``assessment.csv`` for a block of steps, in :func:`assessment_header` order.

    Args:
        t_s: step times, s, shape (n,).
        levels, bodies, links: text cells, n each (quoted if needed), or their codes.
        reasons: the levels' reasons, n: their text (quoted if needed) and kind.
        numbers: the pair's 8 values then the per-pair columns (distances, ``d_ha``, ``d_ps``),
            shape (n, 8 + 3 * pairs); :data:`VALUE_DECIMALS` decimals, NaN as an empty cell.
        sample_times: times of the samples each step used (robot, then each body), s,
            shape (n, 1 + bodies); exact (``repr``), NaN as an empty cell.
        worker_levels: each worker's own level (:class:`~coboguider.core.state.Level` values),
            shape (n, workers).
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    if len(t_s) == 0:
        return ""
    times = text_matrix(_exact_cells(t_s))
    sample_times = np.asarray(sample_times, dtype=np.float64)
    # Columns of the same values share one text: the parts one tracker carries (the same sample
    # time), and a sample used at the step's own time (the step time's text).
    texts = {t_s.tobytes(): times}
    used = []
    for column in sample_times.T:
        key = column.tobytes()
        if key not in texts:
            texts[key] = text_matrix(_exact_cells(column))
        used.append(texts[key])
    worker_levels = np.asarray(worker_levels, dtype=np.int64).reshape(len(t_s), -1)
    n_workers, base = worker_levels.shape[1], len(LEVEL_NAMES)
    # each row's levels as one number, and its code among the block's distinct numbers
    keys, worker_key = np.unique(worker_levels @ (base ** np.arange(n_workers)), return_inverse=True)

    def worker_cells(key: int) -> str:
        return "".join("," + LEVEL_NAMES[key // base**w % base] for w in range(n_workers))

    return text_lines(
        [
            times,
            ",",
            _coded(levels, str),
            ",",
            _coded(reasons, lambda reason: f"{quoted(reason.text)},{reason.kind}"),
            ",",
            _coded(bodies, str),
            ",",
            _coded(links, str),
            ",",
            fixed_point_text(numbers[:, :8], VALUE_DECIMALS),
            ",",
            *[part for k, cells in enumerate(used) for part in ((",", cells) if k else (cells,))],
            ",",
            fixed_point_text(numbers[:, 8:], VALUE_DECIMALS),
            _coded(CodedCells(worker_key, keys.tolist()), worker_cells),
        ]
    )


def _coded(cells: Sequence[_Cell] | CodedCells, text: Callable[[_Cell], str]) -> np.ndarray:
    """A column of cells that repeat (levels, reasons, names) as a text matrix: each distinct
    cell's ``text`` once, taken by every row that holds it."""
    if isinstance(cells, CodedCells):
        return text_matrix([text(cast(_Cell, cell)) for cell in cells.cells])[cells.codes]
    distinct = dict.fromkeys(cells)
    index = {cell: i for i, cell in enumerate(distinct)}
    codes = np.fromiter(map(index.__getitem__, cells), dtype=np.intp, count=len(cells))
    return text_matrix([text(cell) for cell in distinct])[codes]


def _exact_cells(values: np.ndarray) -> list[str]:
    """Shortest round-trip text of each value (``repr``), NaN as empty."""
    return ["" if v != v else repr(v) for v in values.tolist()]


def assessment_numbers(a: Assessment) -> list[float]:
    """The numeric cells of an :class:`Assessment`, in :func:`assessment_header` order (an
    unknown ``d_ps_all``: empty cells)."""
    return assessment_numbers_block([a])[0].tolist()


def assessment_numbers_block(assessments: Sequence[Assessment]) -> np.ndarray:
    """:func:`assessment_numbers` of a block of assessments of the same pairs, shape (n, 8 + 3 *
    pairs): filled row by row from their arrays (no Python float per cell)."""
    pairs = assessments[0].distances.size if assessments else 0
    out = np.empty((len(assessments), 8 + 3 * pairs))
    for row, a in zip(out, assessments):
        row[:5] = (a.distance, a.d_ps, a.d_ha, a.v_approach, a.intensity)
        row[5:8] = a.direction
        row[8 : 8 + pairs] = a.distances.ravel()
        row[8 + pairs : 8 + 2 * pairs] = a.d_ha_all.ravel()
        row[8 + 2 * pairs :] = np.nan if a.d_ps_all is None else np.ravel(a.d_ps_all)
    return out


def assessment_block(assessments: Sequence[Assessment]) -> str:
    """The ``assessment.csv`` lines of a block of :class:`Assessment` objects (each worker's level
    from its ``workers``, which a header's ``worker_names`` must name in the same order)."""
    if not assessments:
        return ""
    return assessment_rows(
        np.array([a.t for a in assessments]),
        [LEVEL_NAMES[a.level] for a in assessments],
        [a.reason for a in assessments],
        [a.body for a in assessments],
        [a.link for a in assessments],
        assessment_numbers_block(assessments),
        np.array([a.sample_times for a in assessments], dtype=np.float64),
        np.array([[int(w.level) for w in a.workers] for a in assessments], dtype=int).reshape(len(assessments), -1),
    )


class Recorder:
    """Live sink writing robot, body and assessment rows to a recording folder.

    ``put_*`` never block and never wake anything: rows are appended to a queue that the
    owner writes with :meth:`drain` (the live loop, after each step: twice the rows the step
    queued, so the recording keeps pace with the samples, and in a polling loop's idle polls).
    There is no writer thread: at the monitor's real-time priority one would either hold the
    loop up for a whole drain (at its priority: neither preempts the other) or, below it, be
    starved by a loop that steps as often as it can (measured: 206 783 rows dropped in 20 s);
    see docs/latency.md. A full queue drops the row and counts it in :attr:`dropped`, with a
    log line; so are rows that could not be written (disk full: the writers' lost blocks).

    Args:
        folder: new recording folder (created; refused when it holds a recording already:
            any of :data:`RECORDING_FILES`).
        body_names, link_names: labels of the assessment's per-pair columns.
        worker_names: the workers whose own levels it records (the monitor's, in its order).
        session: what ``session.json`` says (a :class:`Session`, or its JSON object: configuration,
            start time...); the recorder adds the frame and the (body, link) pairs.
    """

    def __init__(
        self,
        folder: str | Path,
        body_names: Sequence[str],
        link_names: Sequence[str],
        worker_names: Sequence[str],
        session: Session | Mapping[str, object],
    ):
        self.folder = Path(folder)
        held = [name for name in RECORDING_FILES if (self.folder / name).exists()]
        if held:
            raise UsageError(
                f"recording folder {self.folder} already holds a recording ({', '.join(held)}): "
                "name a new folder (nothing was overwritten)"
            )
        self.folder.mkdir(parents=True, exist_ok=True)
        if not isinstance(session, Session):
            session = session_from_json(dict(session), self.folder / SESSION_FILE)
        write_session(self.folder, dataclasses.replace(session, frame=FRAME, pairs=pairs_of(body_names, link_names)))
        self._robot = RobotTraceWriter(self.folder / ROBOT_FILE)
        self._bodies = BodyTraceWriter(self.folder / BODIES_FILE)
        self._assessment = LineWriter(
            self.folder / ASSESSMENT_FILE, assessment_header(body_names, link_names, worker_names)
        )
        self._queue: collections.deque[tuple[str, RobotState | BodyState | Assessment]] = collections.deque()
        self.counts = {"robot": 0, "body": 0, "assessment": 0}
        """Rows handed to the writers, per file (those of lost blocks included)."""
        self._dropped = 0
        self._held: list[Assessment] = []  # assessments taken off the queue, waiting for their block
        self._held_since = 0.0  # when the first of them was taken, s (time.monotonic)
        self.error = ""

    @property
    def dropped(self) -> int:
        """Rows not recorded: queue full, bad values, and rows of blocks the disk refused."""
        lost = sum(w.lost_rows for w in (self._robot, self._bodies, self._assessment))
        return self._dropped + self._bodies.refused_rows + lost

    def put_robot(self, state: RobotState) -> None:
        self._put(("robot", state))

    def put_body(self, state: BodyState) -> None:
        self._put(("body", state))

    def put_assessment(self, a: Assessment) -> None:
        self._put(("assessment", a))

    def _put(self, item: tuple[str, RobotState | BodyState | Assessment]) -> None:
        if len(self._queue) < QUEUE_ROWS:
            self._queue.append(item)  # atomic, wakes nobody
            return
        self._dropped += 1
        if self._dropped == 1 or self._dropped % 1000 == 0:
            log.error("recorder queue full (disk too slow?): %d rows dropped", self._dropped)

    @property
    def queued(self) -> int:
        """Rows waiting to be written (assessments held for their block included)."""
        return len(self._queue) + len(self._held)

    def drain(self, max_rows: int | None = None) -> None:
        """Write up to ``max_rows`` queued rows now (None: all, held assessments included): body
        rows in one block per call, assessments in blocks of :data:`ASSESSMENT_BLOCK_ROWS` (held
        across calls until full or :data:`DRAIN_INTERVAL_S` old: formatting a block costs a
        fraction per row)."""
        left = len(self._queue) if max_rows is None else min(max_rows, len(self._queue))
        bodies: list[BodyState] = []
        for _ in range(left):
            kind, value = self._queue.popleft()
            if isinstance(value, BodyState):
                bodies.append(value)
            elif isinstance(value, Assessment):
                if not self._held:
                    self._held_since = time.monotonic()
                self._held.append(value)
                if len(self._held) >= ASSESSMENT_BLOCK_ROWS:
                    self._write_held()
            else:
                self._write(kind, value)
        if bodies:
            self._write("body", bodies)
        if self._held and (max_rows is None or time.monotonic() - self._held_since >= DRAIN_INTERVAL_S):
            self._write_held()

    def _write_held(self) -> None:
        held, self._held = self._held, []
        self._write("assessment", held)

    def _write(self, kind: str, value: RobotState | list[BodyState] | list[Assessment]) -> None:
        """Write one robot sample, or a list of body samples or of assessments; never raises."""
        rows = len(value) if isinstance(value, list) else 1
        refused = self._bodies.refused_rows
        try:
            if isinstance(value, RobotState):
                self._robot.write_state(value)
            elif kind == "assessment":
                self._assessment.write_lines(assessment_block(cast(list[Assessment], value)), rows)
            else:
                self._bodies.write_states(cast(list[BodyState], value))
            self.counts[kind] += rows - (self._bodies.refused_rows - refused)
        except Exception as exc:  # the recorder never dies: count, log once, go on
            if isinstance(exc, OSError):  # the rows went into a block the disk refused (counted there)
                self.counts[kind] += rows - (self._bodies.refused_rows - refused)
            else:  # a bad value (or a bug) never reached a block
                self._dropped += rows
            self._failed(str(exc))
        if self._bodies.refused_rows != refused:  # bad body rows left out of their block (counted there)
            self._failed(self._bodies.refusal)

    def _failed(self, why: str) -> None:
        """Log the recording's first failure (the monitor goes on); keep the newest."""
        if not self.error:
            log.error("recording to %s failed: %s; the monitor goes on", self.folder, why)
        self.error = why

    def close(self) -> None:
        """Write what is queued, flush and close the files."""
        self.drain()
        for writer in (self._robot, self._bodies, self._assessment):
            try:
                writer.close()
            except OSError as exc:
                log.error("closing %s: %s", self.folder, exc)
        if self.dropped:
            log.warning(
                "recording %s: %d rows were not recorded (%s)", self.folder, self.dropped, self.error or "queue full"
            )
