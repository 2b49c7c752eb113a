"""The checks every trace's samples go through, whatever their source (a text file, a bag's
messages): a block of numbers as a :class:`Table`, bad rows with reasons (:class:`BadRows`), the unit
and range checks, the order of the timestamps, and the spool of the kept samples (:class:`PartScan`)."""

from __future__ import annotations

import logging
import math
import os
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import BinaryIO

import numpy as np

from coboguider.io.traces.formats import TIMESTAMP, WRONG_UNIT_FRACTION, TraceError

logger = logging.getLogger(__name__)

SPOOL_ROWS = 8192
"""Rows per chunk handed out by :meth:`TraceSource.chunks`."""


@dataclass
class Table:
    """Numeric cells of one block of rows, bad rows already removed or reported.

    ``values[:, j]`` is column ``names[j]``; ``lines`` are 1-based file lines (a bag's: 1-based
    message numbers on the topic) and ``ordinals`` the 0-based position of each row among all data
    rows of the file.
    """

    path: Path
    names: tuple[str, ...]
    values: np.ndarray
    lines: np.ndarray
    ordinals: np.ndarray
    parts: list[str] | None
    bad: BadRows

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def select(self, keep: np.ndarray) -> Table:
        if keep.all():
            return self
        parts = None if self.parts is None else [p for p, k in zip(self.parts, keep) if k]
        return replace(
            self, values=self.values[keep], lines=self.lines[keep], ordinals=self.ordinals[keep], parts=parts
        )


@dataclass
class BadRows:
    """Bad rows found so far: raise on the earliest (strict) or count them (skip).

    ``notes`` counts rows dropped in both modes because they carry no new data
    (``repeated_sample``). ``topic``: the bag topic the rows are messages of (None: a text file).
    """

    path: Path
    skip: bool
    counts: dict[str, int] = field(default_factory=dict)
    notes: dict[str, int] = field(default_factory=dict)
    first: tuple[int, str | None, str, str] | None = None
    topic: str | None = None

    def add(self, line: int, column: str | None, reason: str, detail: str) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1
        if self.first is None or line < self.first[0]:
            self.first = (line, column, reason, detail)

    def note(self, reason: str) -> None:
        self.notes[reason] = self.notes.get(reason, 0) + 1

    def check(self) -> dict[str, int]:
        """Raise the earliest bad row unless skipping; return the per-reason counts."""
        if self.first is not None and not self.skip:
            line, column, reason, detail = self.first
            total = sum(self.counts.values())
            raise self.error(
                line, column, reason, f"{detail} ({total} bad row(s) in all; replay --skip-bad-rows drops them)"
            )
        if self.counts:
            logger.warning("%s: skipped bad rows %s", self.path, self.counts)
        if self.notes:
            logger.info("%s: dropped rows without new data %s", self.path, self.notes)
        return {**self.counts, **self.notes}

    def error(self, line: int | None, column: str | None, reason: str, detail: str) -> TraceError:
        """A TraceError about these rows' file (and topic)."""
        return trace_error(self.path, line, column, reason, detail, topic=self.topic)


def trace_error(
    path: Path, line: int | None, column: str | None, reason: str, detail: str, *, topic: str | None = None
) -> TraceError:
    """A TraceError (the caller raises it; whoever catches it reports it, once)."""
    return TraceError(path, line, column, reason, detail, topic=topic)


@dataclass
class RangeCheck:
    """|value| <= limit for some columns: a few rows over it are bad rows, a column with
    :data:`WRONG_UNIT_FRACTION` of its rows over it has the wrong unit (decided on the whole file)."""

    columns: tuple[str, ...]
    limit: float
    unit: str
    wrong_unit: str
    rows: int = 0
    over: dict[str, int] = field(default_factory=dict)
    first_over: dict[str, int] = field(default_factory=dict)
    largest: dict[str, float] = field(default_factory=dict)

    def apply(self, table: Table) -> Table:
        """Count this block's rows, report those over the limit as bad rows, return the others."""
        present = [c for c in self.columns if c in table.names]
        if not present or len(table.values) == 0:
            return table
        block = np.abs(np.column_stack([table.column(c) for c in present]))
        over = block > self.limit
        self.rows += len(block)
        for j, name in enumerate(present):
            if over[:, j].any():
                self.over[name] = self.over.get(name, 0) + int(over[:, j].sum())
                self.first_over.setdefault(name, int(table.lines[np.flatnonzero(over[:, j])[0]]))
            self.largest[name] = max(self.largest.get(name, 0.0), float(block[:, j].max()))
        rows = over.any(axis=1)
        for i in np.flatnonzero(rows):
            j = int(np.flatnonzero(over[i])[0])
            table.bad.add(
                int(table.lines[i]),
                present[j],
                "out_of_range",
                f"|{table.values[i, table.names.index(present[j])]:.6g}| > {self.limit:.4g} {self.unit}",
            )
        return table.select(~rows)

    def check_unit(self, path: Path) -> None:
        """Raise for the first column whose share of rows over the limit says: wrong unit."""
        for name in self.columns:
            count = self.over.get(name, 0)
            if self.rows and count / self.rows >= WRONG_UNIT_FRACTION:
                raise trace_error(
                    path,
                    self.first_over[name],
                    name,
                    "wrong_unit",
                    f"{count} of {self.rows} values exceed {self.limit:.4g} {self.unit}"
                    f" (max {self.largest[name]:.6g}): looks like {self.wrong_unit}; {self.unit} required",
                )


@dataclass
class QuaternionCheck:
    """Unit quaternions in four columns (x, y, z, w): a row whose norm is further than ``tolerance``
    from 1 is a ``non_unit_quaternion`` bad row (rows without one, all four NaN, pass); when
    :data:`WRONG_UNIT_FRACTION` of the rows are, the columns are not unit quaternions at all."""

    columns: tuple[str, ...]
    tolerance: float
    rows: int = 0
    over: int = 0
    first_over: int = 0

    def apply(self, table: Table) -> Table:
        """Count this block's rows, report the non-unit ones as bad rows, return the others."""
        if not all(c in table.names for c in self.columns) or len(table.values) == 0:
            return table
        q = np.column_stack([table.column(c) for c in self.columns])
        norm = np.sqrt((q * q).sum(axis=1))
        wrong = np.abs(norm - 1.0) > self.tolerance  # NaN (no orientation) compares False
        self.rows += int(np.isfinite(norm).sum())
        if wrong.any():
            self.first_over = self.first_over or int(table.lines[np.flatnonzero(wrong)[0]])
            self.over += int(wrong.sum())
        for i in np.flatnonzero(wrong):
            table.bad.add(
                int(table.lines[i]),
                self.columns[0],
                "non_unit_quaternion",
                f"orientation norm {norm[i]:.6g} is not 1 (tolerance {self.tolerance:g})",
            )
        return table.select(~wrong)

    def check_unit(self, path: Path) -> None:
        """Raise when so many rows are not unit quaternions that the columns hold something else."""
        if self.rows and self.over / self.rows >= WRONG_UNIT_FRACTION:
            raise trace_error(
                path,
                self.first_over,
                self.columns[0],
                "wrong_unit",
                f"{self.over} of {self.rows} orientations are not unit quaternions "
                f"({', '.join(self.columns)} = x, y, z, w required)",
            )


@dataclass
class PartScan:
    """Rows kept of one part (or of a file without parts), spooled to a temporary file as
    float64 rows ``[timestamp, ordinal, columns...]``."""

    spool: BinaryIO
    rows: int = 0
    first_line: int = 0
    first: np.ndarray | None = None
    last: np.ndarray | None = None
    max_t: float = -math.inf
    previous: np.ndarray | None = None

    def order_and_keep(self, table: Table) -> None:
        """Drop (or report) rows whose timestamp is not after every earlier row's; spool the rest.

        A row equal to the previous one in every column, timestamp included, is the
        same sample recorded twice (ur_rtde's recorder thread does that): it is
        dropped in both modes and counted as ``repeated_sample``.
        """
        if len(table.values) == 0:
            return
        t, values = table.column(TIMESTAMP), table.values
        before = np.maximum.accumulate(np.concatenate(([self.max_t], t[:-1])))
        keep = t > before
        if self.previous is None:  # the file's first row of this part
            same = np.concatenate(([False], _same_rows(values[1:], values[:-1])))
        else:
            same = _same_rows(values, np.concatenate(([self.previous], values[:-1])))
        for i in np.flatnonzero(~keep):
            if same[i] and t[i] == before[i]:
                table.bad.note("repeated_sample")
            elif t[i] == before[i]:
                table.bad.add(
                    int(table.lines[i]),
                    TIMESTAMP,
                    "duplicate_timestamp",
                    f"timestamp {float(t[i])!r} s equals an earlier row's, with other values",
                )
            else:
                table.bad.add(
                    int(table.lines[i]),
                    TIMESTAMP,
                    "non_increasing_timestamp",
                    f"timestamp {float(t[i])!r} s is before an earlier row's {float(before[i])!r} s",
                )
        self.max_t = max(self.max_t, float(t.max()))
        self.previous = values[-1].copy()
        kept = np.column_stack([t[keep], table.ordinals[keep], values[keep][:, 1:]])
        if len(kept):
            self.spool.write(kept.tobytes())
            self.rows += len(kept)
            if self.first is None:
                self.first, self.first_line = kept[0], int(table.lines[keep][0])
            self.last = kept[-1]


def _same_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rows of ``a`` equal to those of ``b`` in every column (NaN equal to NaN: an absent orientation)."""
    return np.all((a == b) | (np.isnan(a) & np.isnan(b)), axis=1)


def check_numbers(
    table: Table, nullable_columns: Sequence[int], checks: Sequence[RangeCheck | QuaternionCheck]
) -> Table:
    """A block's rows whose values are finite (a ``nullable`` group may be all NaN together: an
    absent orientation) and pass the ``checks``; the others are reported to ``table.bad``."""
    finite = np.isfinite(table.values)
    if nullable_columns:
        group = list(nullable_columns)
        finite[:, group] |= np.isnan(table.values[:, group]).all(axis=1)[:, None]
    for i in np.flatnonzero(~finite.all(axis=1)):
        j = int(np.flatnonzero(~finite[i])[0])
        table.bad.add(int(table.lines[i]), table.names[j], "non_finite", f"value {float(table.values[i, j])!r}")
    table = table.select(finite.all(axis=1))
    for check in checks:
        table = check.apply(table)
    return table


def finish_scan(
    path: Path, checks: Sequence[RangeCheck | QuaternionCheck], bad: BadRows, parts: dict[str, PartScan]
) -> dict[str, int]:
    """The whole-file decisions once every row was seen: wrong units, the earliest bad row (unless
    skipping), a part left without rows; returns the skipped counts."""
    for check in checks:
        check.check_unit(path)
    skipped = bad.check()
    for scan in parts.values():
        scan.spool.flush()  # chunks() reads it with os.pread
        if scan.rows == 0:
            raise bad.error(None, None, "empty", f"no usable rows left (skipped {skipped})")
    return skipped


def new_part() -> PartScan:
    """An empty part, spooled to an anonymous temporary file."""
    return PartScan(tempfile.TemporaryFile())


def spooled_rows(spool: BinaryIO, width: int, samples: int, rows: int, what: Path) -> Iterator[np.ndarray]:
    """Float64 rows of ``width`` values written to ``spool`` (``samples`` of them), ``rows`` at a
    time (each block (rows, width), the last one shorter); ``what``: the file they were read from."""
    fd, row_bytes = spool.fileno(), width * 8
    for start in range(0, samples, rows):
        size = min(rows, samples - start) * row_bytes
        data = os.pread(fd, size, start * row_bytes)
        while len(data) < size:  # a short read: go on where it stopped
            more = os.pread(fd, size - len(data), start * row_bytes + len(data))
            if not more:
                raise OSError(f"the temporary copy of {what} ended early")
            data += more
        yield np.frombuffer(data, dtype=np.float64).reshape(-1, width)


@dataclass
class RowsAsRead:
    """Columns of every data row of a file as parsed, before any check or reordering (the
    model check's ``actual_TCP_pose`` beside the joints it was measured at), spooled to a
    temporary file as float64 rows; only kept when every row of the file parsed as plain numbers.

    Attributes:
        names: the columns, in the order of a row's values.
        complete: every data row is there (False: some row was not plain numbers, and the
            spool was abandoned: read the file itself).
    """

    names: tuple[str, ...]
    spool: BinaryIO = field(default_factory=tempfile.TemporaryFile)
    rows: int = 0
    complete: bool = True

    def keep(self, values: np.ndarray) -> None:
        """Add a block of rows, (N, len(names))."""
        if self.complete and len(values):
            self.spool.write(np.ascontiguousarray(values, dtype=np.float64).tobytes())
            self.rows += len(values)

    def abandon(self) -> None:
        """Some row was not plain numbers: nothing is kept."""
        self.complete, self.rows = False, 0
        self.spool.close()

    def blocks(self, path: Path, rows: int = SPOOL_ROWS) -> Iterator[np.ndarray]:
        """The rows, ``rows`` at a time, (N, len(names)) each."""
        self.spool.flush()
        return spooled_rows(self.spool, len(self.names), self.rows, rows, path)
