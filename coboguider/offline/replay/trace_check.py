"""The model check over a recorded robot trace: every row with the controller's own TCP pose
(``actual_TCP_pose``) against the monitor's forward kinematics
(:class:`~coboguider.kinematics.model_check.ModelCheck`). Units: m, rad, s.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coboguider.config import RobotConfig
from coboguider.core.reasons import Reason
from coboguider.io.traces import TCP_POSE_COLUMNS, TraceSource, delimiter_of, split_header
from coboguider.io.traces.checks import SPOOL_ROWS
from coboguider.io.traces.scan import plain_rows
from coboguider.io.traces.text import text_blocks
from coboguider.kinematics.model_check import ModelCheck
from coboguider.offline.replay.summary import ModelCheckSummary


@dataclass(frozen=True)
class TraceCheck:
    """The model check over a robot trace's recorded ``actual_TCP_pose`` columns.

    Attributes:
        samples: rows checked (rows with a non-numeric value are not).
        max_disagreement_m: the largest disagreement, m (NaN without any row checked).
        max_at_t_s: the trace time of that row, s.
        limit_m: the limit, m.
        beyond_t_s: trace times of the rows beyond the limit, s.
        reason: the STOP reason of the largest disagreement (None within the limit).
    """

    samples: int
    max_disagreement_m: float
    max_at_t_s: float
    limit_m: float
    beyond_t_s: np.ndarray
    reason: Reason | None

    def summary(self) -> ModelCheckSummary:
        """The check as it goes into ``summary.json``."""
        return {
            "samples": self.samples,
            "max_disagreement_m": self.max_disagreement_m,
            "max_at_t_s": self.max_at_t_s,
            "limit_m": self.limit_m,
            "samples_beyond_limit": len(self.beyond_t_s),
            "reason": "" if self.reason is None else self.reason.text,
        }


_POSE_VALUES = ("timestamp", *(f"actual_q_{i}" for i in range(6)), *TCP_POSE_COLUMNS)
"""The columns the model check reads: time (s), joint angles (rad), the controller's TCP pose (m, rad)."""

PoseBlock = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Rows of a robot trace with finite values: (t s (N,), q rad (N, 6), actual_TCP_pose (N, 6))."""


def recorded_tcp_poses(path: str | Path):
    """``(t s, q rad (6,), actual_TCP_pose (6,))`` of every row of a robot trace in the ur_rtde
    recorder layout (or UR's RTDE client's: any delimiter of :func:`~coboguider.io.traces.delimiter_of`)
    with finite values, streamed; None when it has no ``actual_TCP_pose`` columns."""
    blocks = recorded_pose_blocks(path)
    if blocks is None:
        return None
    return ((float(t[i]), q[i], tcp[i]) for t, q, tcp in blocks for i in range(len(t)))


def recorded_pose_blocks(path: str | Path) -> Iterator[PoseBlock] | None:
    """:func:`recorded_tcp_poses` a block of rows at a time (:data:`PoseBlock`); None without
    ``actual_TCP_pose`` columns. Blocks of plain numbers are parsed at once
    (:func:`~coboguider.io.traces.scan.plain_rows`); a file with other rows (not numbers, short,
    blank) is read row by row from where that block starts, with the same rows kept."""
    with open(path, newline="", encoding="utf-8-sig") as f:  # a byte order mark is not the header's
        first = f.readline()
    header = list(split_header(Path(path), first)) if first.strip() else []
    if not set(TCP_POSE_COLUMNS) <= set(header):
        return None
    delimiter = delimiter_of(first)
    index = [header.index(n) for n in _POSE_VALUES]

    def blocks() -> Iterator[PoseBlock]:
        kept = 0
        try:
            for values in _plain_blocks(path, index, delimiter):
                block = _finite(values)
                kept += len(block[0])
                yield block
            return
        except _NotPlain:
            pass
        rows = _rows_one_by_one(path, index, delimiter)
        for _ in range(kept):  # the rows already handed out
            next(rows)
        chunk = list(itertools.islice(rows, SPOOL_ROWS))
        while chunk:
            yield _finite(np.array(chunk))
            chunk = list(itertools.islice(rows, SPOOL_ROWS))

    return blocks()


def _pose_blocks(trace: TraceSource | str | Path) -> Iterator[PoseBlock] | None:
    """:func:`recorded_pose_blocks` of a trace: from the rows its reader kept as parsed when it
    did (the same rows and values: every one was plain numbers), else from its file."""
    if not isinstance(trace, TraceSource):
        return recorded_pose_blocks(trace)
    if trace.as_read is None or trace.as_read.names != _POSE_VALUES:
        return recorded_pose_blocks(trace.source)
    return (_finite(values) for values in trace.as_read.blocks(trace.source))


class _NotPlain(Exception):
    """A block of rows that are not all plain numbers (:func:`~coboguider.io.traces.scan.plain_rows`)."""


def _plain_blocks(path: str | Path, index: list[int], delimiter: str) -> Iterator[np.ndarray]:
    """The columns ``index`` of every data row, float64 (N, len(index)), a text block at a time
    (memory bounded by the block); raises :class:`_NotPlain` at a block with another row."""
    for line, lines, end in text_blocks(Path(path)):
        rows = lines[1:] if line == 1 else lines
        if end and rows and not rows[-1]:  # the text after the final line break
            rows = rows[:-1]
        if rows:
            plain = plain_rows(rows, index, None, delimiter)
            if plain is None:
                raise _NotPlain
            yield plain[0]


def _rows_one_by_one(path: str | Path, index: list[int], delimiter: str) -> Iterator[list[float]]:
    """The columns ``index`` of every data row that parses (others are left out), one at a time."""
    with open(path, newline="") as f:
        f.readline()
        for row in csv.reader(f, delimiter=delimiter):
            try:
                yield [float(row[i]) for i in index]
            except (ValueError, IndexError):
                continue


def _finite(values: np.ndarray) -> PoseBlock:
    """The rows of ``values`` (N, 13) whose values are all finite, as a :data:`PoseBlock`."""
    values = values[np.isfinite(values).all(axis=1)]
    return values[:, 0], values[:, 1:7], values[:, 7:]


def check_robot_trace(trace: TraceSource | str | Path, robot: RobotConfig) -> TraceCheck | None:
    """Run the model check on every row of a robot trace in the ur_rtde recorder layout that has
    ``actual_TCP_pose`` columns; None when it has none. Streams (memory stays flat) the rows as
    its reader parsed them (:attr:`~coboguider.io.traces.TraceSource.as_read`), else the file."""
    blocks = _pose_blocks(trace)
    if blocks is None:
        return None
    check = ModelCheck(robot)
    samples, worst, worst_t, beyond = 0, -1.0, math.nan, []
    for times, joints, poses in blocks:
        for t, q, tcp in zip(times.tolist(), joints, poses):
            d = check.disagreement_m(q, tcp)
            samples += 1
            if d > worst:
                worst, worst_t = d, t
            if d > check.limit_m:
                beyond.append(t)
    reason = check.message(worst) if worst > check.limit_m else None
    return TraceCheck(samples, worst if samples else math.nan, worst_t, check.limit_m, np.array(beyond), reason)
