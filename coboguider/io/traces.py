"""Recorded traces: read robot and body-part traces for replay, write them while live.

Formats (auto-detected from the header row; see ``docs/trace-formats.md``):

* robot, ur_rtde recorder (``RTDEReceiveInterface.startFileRecording``):
  ``timestamp,...,actual_q_0..actual_q_5,...,actual_qd_0..actual_qd_5,...``;
* robot, plain: ``timestamp,q0..q5[,qd0..qd5]``;
* robot, ROS ``/joint_states`` logger (the real UR3e trace):
  ``timestamp,q1..q6,qd1..qd6[,tau1..tau6]``;
* body: ``timestamp[,part],x,y,z[,vx,vy,vz]``.

Other columns are ignored. Units are SI: seconds, radians, rad/s, metres, m/s;
body positions are in the robot base frame. Joint order is the URDF order
(shoulder_pan ... wrist_3).

Every problem in a file raises :class:`TraceError` naming file, line and
column. With ``skip_bad_rows=True`` bad rows are dropped instead and counted per
reason in the trace's ``skipped`` dict. Unit errors (a column that looks like
degrees or millimetres) always raise: skipping would drop the whole column.
Rows repeating the previous row's values at a later time are data and are
kept; a row identical to the previous one, timestamp included, is the same
sample recorded twice and is dropped (counted as ``repeated_sample``); a row
whose timestamp equals an earlier one with other values is a
``duplicate_timestamp`` bad row.

Writers stream rows in blocks, in the ur_rtde recorder layout, with
shortest-round-trip float text (``repr``), so reading a recording back gives
the recorded float64 values bit for bit.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import BinaryIO, TypeVar

import numpy as np
from scipy.signal import savgol_filter

from coboguider.errors import UsageError
from coboguider.state import BodyState, RobotState

logger = logging.getLogger(__name__)

N_JOINTS = 6
# Unit checks, not plausibility limits: they tell a file in degrees or millimetres from one in SI
# units and are wider on purpose. A sample within them but implausible (a body 6 m away) is read,
# and the safety decision's own input checks (coboguider.limits) make it a STOP, live and in replay.
JOINT_POSITION_LIMIT_RAD = 2.0 * math.pi + 0.1
"""|q| above this cannot be radians on a UR (joint range is +-2 pi)."""
JOINT_SPEED_LIMIT_RAD_S = 2.5 * math.pi
"""|qd| above this cannot be rad/s on a UR (fastest joints: 2 pi rad/s)."""
BODY_POSITION_LIMIT_M = 10.0
"""|x| above this is outside any cell: probably millimetres."""
BODY_SPEED_LIMIT_M_S = 20.0
"""|v| above this is not a human body part: probably mm/s."""
WRONG_UNIT_FRACTION = 0.2
"""A column with at least this fraction of rows out of range has the wrong unit;
fewer such rows are single ``out_of_range`` bad rows."""
DEFAULT_VELOCITY_WINDOW_S = 0.05
"""Savitzky-Golay window used when velocities must be derived, s."""

TIMESTAMP = "timestamp"
PART = "part"
BODY_POSITION_COLUMNS = ("x", "y", "z")
BODY_VELOCITY_COLUMNS = ("vx", "vy", "vz")
ROBOT_TRACE_HEADER = (
    (TIMESTAMP,)
    + tuple(f"actual_q_{i}" for i in range(N_JOINTS))
    + tuple(f"actual_qd_{i}" for i in range(N_JOINTS))
)
TCP_POSE_COLUMNS = tuple(f"actual_TCP_pose_{i}" for i in range(6))
"""The ur_rtde recorder's ``actual_TCP_pose`` columns (x, y, z m; rotation vector rad; ``base``):
written by :class:`RobotTraceWriter`, read by the model check of a replay."""
BODY_TRACE_HEADER = (TIMESTAMP, PART) + BODY_POSITION_COLUMNS + BODY_VELOCITY_COLUMNS

_ROBOT_FORMATS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "ur_rtde": (ROBOT_TRACE_HEADER[1:7], ROBOT_TRACE_HEADER[7:]),
    "plain": (
        tuple(f"q{i}" for i in range(N_JOINTS)),
        tuple(f"qd{i}" for i in range(N_JOINTS)),
    ),
    "joint_states": (
        tuple(f"q{i + 1}" for i in range(N_JOINTS)),
        tuple(f"qd{i + 1}" for i in range(N_JOINTS)),
    ),
}
"""Robot formats: name -> (position columns, velocity columns)."""


class TraceError(UsageError):
    """A trace file cannot be used as it is.

    Attributes:
        path: the file.
        line: 1-based line in the file (1 is the header), or None.
        column: column name, or None.
        reason: short machine-readable reason (the ``skipped`` key).
    """

    def __init__(self, path: Path, line: int | None, column: str | None, reason: str, detail: str):
        self.path, self.line, self.column, self.reason = path, line, column, reason
        where = str(path) + (f":{line}" if line is not None else "")
        col = f", column '{column}'" if column is not None else ""
        super().__init__(f"{where}{col}: {detail}")


@dataclass(frozen=True)
class RobotTrace:
    """A recorded robot joint trace.

    Attributes:
        t: sample times, s, shape (N,), strictly increasing.
        q: joint positions, rad, shape (N, 6), URDF order.
        qd: joint velocities, rad/s, shape (N, 6).
        source: the file read.
        derived_velocity: True when qd was not in the file and was derived
            from q by smoothed differentiation (see :func:`derive_velocity`).
        skipped: bad rows dropped, per reason (only with ``skip_bad_rows``).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    source: Path
    derived_velocity: bool
    skipped: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class BodyTrace:
    """A recorded trace of one tracked body part.

    Attributes:
        name: body part name (``part`` column, or the file's stem / mapping key).
        t: sample times, s, shape (N,), strictly increasing.
        position: sphere centre in the robot base frame, m, shape (N, 3).
        velocity: linear velocity in the robot base frame, m/s, shape (N, 3).
        derived_velocity: True when the velocity was derived from positions.
        skipped: bad rows dropped, per reason (only with ``skip_bad_rows``).
        source: the file read.
    """

    name: str
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    derived_velocity: bool
    skipped: dict[str, int] = field(default_factory=dict)
    source: Path = Path()


Trace = TypeVar("Trace", RobotTrace, BodyTrace)


# --------------------------------------------------------------------------- time and velocity


def derive_velocity(t_s: np.ndarray, x: np.ndarray, *,
                    window_s: float = DEFAULT_VELOCITY_WINDOW_S, polyorder: int = 3) -> np.ndarray:
    """Time derivative of sampled signals by Savitzky-Golay smoothing.

    Args:
        t_s: strictly increasing sample times, s, shape (N,), N >= 2.
        x: samples, shape (N, k), any unit u.
        window_s: smoothing window, s (rounded to an odd number of samples).
        polyorder: local polynomial order.

    Returns:
        dx/dt in u/s, shape (N, k). A non-uniform time base is interpolated onto
        the uniform grid of the same span and count, differentiated there, and
        interpolated back. Short traces fall back to ``np.gradient``.
    """
    n = len(t_s)
    if n < 2:
        raise ValueError("need at least 2 samples to derive a velocity")
    dt = (t_s[-1] - t_s[0]) / (n - 1)
    steps = np.diff(t_s)
    uniform = np.ptp(steps) <= 1e-6 * dt
    grid = t_s if uniform else t_s[0] + dt * np.arange(n)
    xg = x if uniform else _interp_columns(grid, t_s, x)
    window = min(int(round(min(window_s / dt, n))) | 1, n if n % 2 else n - 1)  # dt may be subnormal
    if window > polyorder:
        v = savgol_filter(xg, window, polyorder, deriv=1, delta=dt, axis=0, mode="interp")
    else:
        v = np.gradient(xg, grid, axis=0)
    return v if uniform else _interp_columns(t_s, grid, v)


def _interp_columns(t_new: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_new, t, x[:, j]) for j in range(x.shape[1])])


def _velocity_columns(path: Path, header_has: Sequence[str], vel_cols: Sequence[str]) -> list[str]:
    """Velocity columns to read: all of them or none; a partial set is an error."""
    present = [c for c in vel_cols if c in header_has]
    if present and len(present) != len(vel_cols):
        missing = [c for c in vel_cols if c not in present]
        raise _fail(path, 1, missing[0], "missing_column",
                    f"velocity columns incomplete: has {present}, lacks {missing}")
    return present


def _header(path: Path) -> tuple[str, ...]:
    try:
        with path.open("r", encoding="utf-8-sig", newline="") as f:
            first = f.readline()
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(path, None, None, "unreadable", f"cannot read file: {exc}") from exc
    if not first.strip():
        raise _fail(path, 1, None, "empty", "empty file: no header row")
    return _split_header(path, first.rstrip("\r\n"))


def _split_header(path: Path, line: str) -> tuple[str, ...]:
    header = tuple(name.strip() for name in line.split(","))
    dupes = sorted({n for n in header if header.count(n) > 1})
    if dupes:
        raise _fail(path, 1, dupes[0], "bad_header", f"header repeats column(s) {dupes}")
    return header


# --------------------------------------------------------------------------- parsing


_READ_BYTES = 1 << 20
"""Bytes read at a time: the readers' memory is bounded by this, not by the trace length."""

_SPOOL_ROWS = 8192
"""Rows per chunk handed out by :meth:`TraceSource.chunks`."""


@dataclass
class _Table:
    """Numeric cells of one block of rows, bad rows already removed or reported.

    ``values[:, j]`` is column ``names[j]``; ``lines`` are 1-based file lines and
    ``ordinals`` the 0-based position of each row among all data rows of the file.
    """

    path: Path
    names: tuple[str, ...]
    values: np.ndarray
    lines: np.ndarray
    ordinals: np.ndarray
    parts: list[str] | None
    bad: _BadRows

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def select(self, keep: np.ndarray) -> _Table:
        if keep.all():
            return self
        parts = None if self.parts is None else [p for p, k in zip(self.parts, keep) if k]
        return replace(self, values=self.values[keep], lines=self.lines[keep],
                       ordinals=self.ordinals[keep], parts=parts)


@dataclass
class _BadRows:
    """Bad rows found so far: raise on the earliest (strict) or count them (skip).

    ``notes`` counts rows dropped in both modes because they carry no new data
    (``repeated_sample``).
    """

    path: Path
    skip: bool
    counts: dict[str, int] = field(default_factory=dict)
    notes: dict[str, int] = field(default_factory=dict)
    first: tuple[int, str | None, str, str] | None = None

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
            raise _fail(self.path, line, column, reason,
                        f"{detail} ({total} bad row(s) in all; replay --skip-bad-rows drops them)")
        if self.counts:
            logger.warning("%s: skipped bad rows %s", self.path, self.counts)
        if self.notes:
            logger.info("%s: dropped rows without new data %s", self.path, self.notes)
        return {**self.counts, **self.notes}


def _fail(path: Path, line: int | None, column: str | None, reason: str, detail: str) -> TraceError:
    """A TraceError (the caller raises it; whoever catches it reports it, once)."""
    return TraceError(path, line, column, reason, detail)


def _text_blocks(path: Path) -> Iterator[tuple[int, list[str], bool]]:
    """The file's lines, a block at a time: (1-based number of the block's first line, lines
    without line ends, last block?). The last line of the last block is the text after the
    final line break ("" when the file ends with one)."""
    try:
        f = path.open("rb")
    except OSError as exc:
        raise _fail(path, None, None, "unreadable", f"cannot read file: {exc}") from exc
    with f:
        line, rest, encoding = 1, b"", "utf-8-sig"
        while True:
            try:
                data = f.read(_READ_BYTES)
            except OSError as exc:
                raise _fail(path, None, None, "unreadable", f"cannot read file: {exc}") from exc
            end = not data
            data = rest + data
            cut = len(data) if end else data.rfind(b"\n") + 1
            if cut == 0 and not end:  # no line end in this block yet
                rest = data
                continue
            block, rest = data[:cut], data[cut:]
            try:
                text = block.decode(encoding)
            except UnicodeDecodeError as exc:
                bad = next(i for i, raw in enumerate(block.split(b"\n")) if not _decodes(raw))
                raise _fail(path, None, None, "unreadable", f"not UTF-8 text (line {line + bad}): {exc}") from exc
            encoding = "utf-8"
            lines = (text.replace("\r\n", "\n") if "\r" in text else text).split("\n")
            if not end:
                lines.pop()  # the block ends with a line break
            yield line, lines, end
            line += len(lines)
            if end:
                return


def _decodes(raw: bytes) -> bool:
    try:
        raw.decode("utf-8")
        return True
    except UnicodeDecodeError:
        return False


def _parse_numbers(rows: list[str], use: list[int], names: Sequence[str],
                   lines: np.ndarray, bad: _BadRows) -> tuple[np.ndarray, np.ndarray]:
    """Parse the used columns: np.loadtxt when all cells are numbers, else row by row.

    Returns the values and a mask of rows that parsed; the others are reported
    to ``bad`` as ``non_numeric``.
    """
    parsed = np.ones(len(rows), dtype=bool)
    if not rows:
        return np.empty((0, len(use))), parsed
    try:
        return np.loadtxt(rows, delimiter=",", usecols=use, comments=None,
                          dtype=np.float64, ndmin=2), parsed
    except ValueError:
        pass
    out = np.zeros((len(rows), len(use)))
    for i, row in enumerate(rows):
        cells = row.split(",")
        for j, idx in enumerate(use):
            cell = cells[idx].strip()
            try:
                if "_" in cell:
                    raise ValueError(cell)
                out[i, j] = float(cell)
            except ValueError:
                bad.add(int(lines[i]), names[j], "non_numeric", f"not a number: {cell!r}")
                parsed[i] = False
                break
    return out, parsed


@dataclass
class _RangeCheck:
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

    def apply(self, table: _Table) -> _Table:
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
            table.bad.add(int(table.lines[i]), present[j], "out_of_range",
                          f"|{table.values[i, table.names.index(present[j])]:.6g}| > {self.limit:.4g} {self.unit}")
        return table.select(~rows)

    def check_unit(self, path: Path) -> None:
        """Raise for the first column whose share of rows over the limit says: wrong unit."""
        for name in self.columns:
            count = self.over.get(name, 0)
            if self.rows and count / self.rows >= WRONG_UNIT_FRACTION:
                raise _fail(path, self.first_over[name], name, "wrong_unit",
                            f"{count} of {self.rows} values exceed {self.limit:.4g} {self.unit}"
                            f" (max {self.largest[name]:.6g}): looks like {self.wrong_unit}; {self.unit} required")


@dataclass
class _PartScan:
    """Rows kept of one part (or of a file without parts), spooled to a temporary file as
    float64 rows ``[timestamp, ordinal, columns...]``."""

    spool: BinaryIO
    rows: int = 0
    first_line: int = 0
    first: np.ndarray | None = None
    last: np.ndarray | None = None
    max_t: float = -math.inf
    previous: np.ndarray | None = None

    def order_and_keep(self, table: _Table) -> None:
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
            same = np.concatenate(([False], np.all(values[1:] == values[:-1], axis=1)))
        else:
            same = np.all(values == np.concatenate(([self.previous], values[:-1])), axis=1)
        for i in np.flatnonzero(~keep):
            if same[i] and t[i] == before[i]:
                table.bad.note("repeated_sample")
            elif t[i] == before[i]:
                table.bad.add(int(table.lines[i]), TIMESTAMP, "duplicate_timestamp",
                              f"timestamp {float(t[i])!r} s equals an earlier row's, with other values")
            else:
                table.bad.add(int(table.lines[i]), TIMESTAMP, "non_increasing_timestamp",
                              f"timestamp {float(t[i])!r} s is before an earlier row's {float(before[i])!r} s")
        self.max_t = max(self.max_t, float(t.max()))
        self.previous = values[-1].copy()
        kept = np.column_stack([t[keep], table.ordinals[keep], values[keep][:, 1:]])
        if len(kept):
            self.spool.write(kept.tobytes())
            self.rows += len(kept)
            if self.first is None:
                self.first, self.first_line = kept[0], int(table.lines[keep][0])
            self.last = kept[-1]


def _classify_lines(lines: list[str], first_line: int, end: bool, n_fields: int,
                    bad: _BadRows) -> tuple[np.ndarray, np.ndarray]:
    """Which lines of a block are data rows (not blank) and which of those can be parsed.

    Returns:
        (positions of the rows in ``lines``, mask of the rows with the header's field count;
        the others are reported to ``bad``: ``wrong_field_count``, or ``unterminated_row``
        for a last row without a line end).
    """
    commas = np.fromiter(map(str.count, lines, itertools.repeat(",")), dtype=np.int64, count=len(lines))
    odd = np.flatnonzero(commas != n_fields - 1).tolist()
    torn = len(lines) - 1 if end and lines and lines[-1].strip() else None
    if torn is not None and torn not in odd:
        odd.append(torn)
    blank = {i for i in odd if not lines[i].strip()}
    rows_at = np.arange(len(lines)) if not blank else np.array([i for i in range(len(lines)) if i not in blank],
                                                              dtype=np.int64)
    ok = np.ones(len(rows_at), dtype=bool)
    for i in sorted(set(odd) - blank):
        ok[np.searchsorted(rows_at, i)] = False
        if i == torn:
            bad.add(first_line + i, None, "unterminated_row",
                    "last row has no line end (torn write of a killed recorder?)")
        else:
            bad.add(first_line + i, None, "wrong_field_count", f"{commas[i] + 1} fields, header has {n_fields}")
    return rows_at, ok


def _scan(path: Path, wanted: Sequence[str], optional: Sequence[str], checks: Sequence[_RangeCheck],
          skip_bad_rows: bool, default_name: str, by_part: bool) -> tuple[tuple[str, ...], dict[str, _PartScan], dict[str, int]]:
    """Pass over a CSV a block at a time: validate every row, spool the kept ones per part.

    Args:
        wanted, optional: numeric columns that must be / may be there (``wanted[0]`` is the timestamp).
        checks: range checks, applied in order.
        default_name: the part name of the rows of a file without a ``part`` column.
        by_part: rows belong to the part named in their ``part`` column, if there is one.

    Returns:
        (column names spooled after timestamp and ordinal, part name -> scan, skipped counts).
    """
    blocks = _text_blocks(path)
    line, lines, end = next(blocks)
    if not lines[0].strip():
        raise _fail(path, 1, None, "empty", "empty file: no header row")
    header = _split_header(path, lines[0])
    missing = [n for n in wanted if n not in header]
    if missing:
        raise _fail(path, 1, missing[0], "missing_column",
                    f"header lacks column(s) {missing}; found {list(header)}")
    names = tuple(wanted) + tuple(n for n in optional if n in header)
    use = [header.index(n) for n in names]
    part_index = header.index(PART) if by_part and PART in header else None
    bad = _BadRows(path, skip_bad_rows)
    parts: dict[str, _PartScan] = {}
    if part_index is None:
        parts[default_name] = _PartScan(tempfile.TemporaryFile())
    ordinal = 0
    first = [(line + 1, lines[1:], end)]
    for line, lines, end in itertools.chain(first, blocks):
        rows_at, ok = _classify_lines(lines, line, end, len(header), bad)
        numbers = line + rows_at
        ordinals = ordinal + np.flatnonzero(ok)
        ordinal += len(rows_at)
        good = lines if len(rows_at) == len(lines) and ok.all() else [lines[i] for i in rows_at[ok].tolist()]
        good_lines = numbers[ok]
        values, parsed = _parse_numbers(good, use, names, good_lines, bad)
        cells = None if part_index is None else [r.split(",", part_index + 1)[part_index].strip() for r in good]
        table = _Table(path, names, values, good_lines, ordinals, cells, bad).select(parsed)
        finite = np.isfinite(table.values)
        for i in np.flatnonzero(~finite.all(axis=1)):
            j = int(np.flatnonzero(~finite[i])[0])
            bad.add(int(table.lines[i]), names[j], "non_finite", f"value {float(table.values[i, j])!r}")
        table = table.select(finite.all(axis=1))
        for check in checks:
            table = check.apply(table)
        if table.parts is None:
            parts[default_name].order_and_keep(table)
            continue
        labels = np.array(table.parts, dtype=object)
        for i in np.flatnonzero(labels == ""):
            bad.add(int(table.lines[i]), PART, "missing_part", "empty part name")
        for name in dict.fromkeys(table.parts):
            if name:
                if name not in parts:
                    parts[name] = _PartScan(tempfile.TemporaryFile())
                parts[name].order_and_keep(table.select(labels == name))
    if ordinal == 0:
        raise _fail(path, 2, None, "empty", "no data rows after the header")
    for check in checks:
        check.check_unit(path)
    skipped = bad.check()
    if not parts:
        raise _fail(path, None, PART, "empty", f"no rows with a part name (skipped {skipped})")
    for scan in parts.values():
        scan.spool.flush()  # chunks() reads it with os.pread
        if scan.rows == 0:
            raise _fail(path, None, None, "empty", f"no usable rows left (skipped {skipped})")
    return names[1:], parts, skipped


@dataclass
class TraceSource:
    """A checked trace, read a chunk at a time: memory does not grow with the trace's length.

    The reader (:func:`open_robot_trace`, :func:`open_body_traces`) has gone through the whole
    file once and raised for anything malformed; the samples kept wait in a temporary file.

    Attributes:
        kind: ``"robot"`` (positions = joint angles, rad; velocities rad/s) or ``"body"``
            (sphere centre, m, and velocity, m/s, robot base frame unless said otherwise).
        name: the body part's name, or ``"robot"``.
        source: the file read.
        samples: number of samples.
        t_first_s, t_last_s: time of the first and last sample, s (recorded or uniform time base).
        derived_velocity: True when the velocities were not in the file and are derived from
            the positions by smoothed differentiation (see :func:`derive_velocity`).
        skipped: bad rows dropped, per reason (only with ``skip_bad_rows``).
    """

    kind: str
    name: str
    source: Path
    samples: int
    t_first_s: float
    t_last_s: float
    derived_velocity: bool
    skipped: dict[str, int]
    _scan: _PartScan
    _n_positions: int
    _width: int
    _velocity_name: str
    _uniform: tuple[float, float] | None
    """Uniform time base ``t_first_s + (ordinal - first ordinal) * period``: (first ordinal,
    period s); None: the recorded timestamps."""

    def chunks(self, rows: int = _SPOOL_ROWS) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Consecutive blocks of ``rows`` samples: (t s (N,), positions (N, k), velocities (N, k))."""
        blocks = self._spooled(rows)
        if not self.derived_velocity:
            yield from blocks
            return
        previous, current = None, next(blocks)
        while current is not None:  # each block with its neighbours: the smoothing sees across borders
            following = next(blocks, None)
            window = [b for b in (previous, current, following) if b is not None]
            t, x = np.concatenate([b[0] for b in window]), np.concatenate([b[1] for b in window])
            with np.errstate(over="ignore", invalid="ignore"):  # checked below
                v = derive_velocity(t, x)
            if not np.all(np.isfinite(v)):  # time steps so small (or spans so large) that dx/dt overflows
                raise _fail(self.source, None, self._velocity_name, "non_finite",
                            f"{self.name} velocities derived from the timestamps are not finite: "
                            "check the time column")
            start = 0 if previous is None else len(previous[0])
            yield current[0], current[1], v[start:start + len(current[0])]
            previous, current = current, following

    def verify(self) -> None:
        """Raise now what only reading finds (derived velocities that overflow), so that a
        consumer streaming the chunks does not fail half-way; reads the trace once if derived."""
        if self.derived_velocity:
            for _ in self.chunks():
                pass

    def _spooled(self, rows: int) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
        """The spooled samples, ``rows`` at a time: (time base, positions, velocities or None)."""
        fd, row_bytes, k = self._scan.spool.fileno(), self._width * 8, self._n_positions
        for start in range(0, self.samples, rows):
            size = min(rows, self.samples - start) * row_bytes
            data = os.pread(fd, size, start * row_bytes)
            while len(data) < size:  # a short read: go on where it stopped
                more = os.pread(fd, size - len(data), start * row_bytes + len(data))
                if not more:
                    raise OSError(f"the temporary copy of {self.source} ended early")
                data += more
            block = np.frombuffer(data, dtype=np.float64).reshape(-1, self._width)
            yield self._times(block[:, 0], block[:, 1]), block[:, 2:2 + k], (
                None if self.derived_velocity else block[:, 2 + k:])

    def _times(self, t: np.ndarray, ordinal: np.ndarray) -> np.ndarray:
        if self._uniform is None:
            return t
        first, period = self._uniform
        return self.t_first_s + (ordinal - first) * period

    def read(self) -> RobotTrace | BodyTrace:
        """The whole trace in memory."""
        t, x, v = (np.concatenate(columns) for columns in zip(*self.chunks()))
        if self.kind == "robot":
            return RobotTrace(t=t, q=x, qd=v, source=self.source, derived_velocity=self.derived_velocity,
                              skipped=self.skipped)
        return BodyTrace(name=self.name, t=t, position=x, velocity=v, derived_velocity=self.derived_velocity,
                         skipped=dict(self.skipped), source=self.source)


def _source(kind: str, name: str, path: Path, scan: _PartScan, spooled: Sequence[str], n_positions: int,
            velocity_columns: Sequence[str], skipped: dict[str, int], retime: str,
            rate_hz: float | None) -> TraceSource:
    """The :class:`TraceSource` of a scanned part, with its time base and velocity checks."""
    has_velocity = len(spooled) > n_positions
    if not has_velocity and scan.rows < 2:
        raise _fail(path, scan.first_line, velocity_columns[0], "too_short",
                    f"no {'joint' if kind == 'robot' else repr(name)} velocity columns and fewer than 2 rows "
                    "to derive them")
    if not has_velocity:
        logger.info("%s: no %s velocity columns: derived from positions", path, name)
    t_first, t_last = float(scan.first[0]), float(scan.last[0])
    uniform = None
    if retime == "uniform" and (rate_hz is not None or scan.rows >= 2):
        k_last = float(scan.last[1] - scan.first[1])
        period = 1.0 / rate_hz if rate_hz is not None else (t_last - t_first) / k_last  # may be inf: checked below
        uniform, t_last = (float(scan.first[1]), period), t_first + k_last * period
        if not math.isfinite(t_last):  # the recorded span overflows a float
            raise _fail(path, None, TIMESTAMP, "non_finite",
                        f"uniform time base from {t_first!r} s is not finite")
    return TraceSource(kind=kind, name=name, source=path, samples=scan.rows, t_first_s=t_first, t_last_s=t_last,
                       derived_velocity=not has_velocity, skipped=skipped, _scan=scan, _n_positions=n_positions,
                       _width=2 + len(spooled), _velocity_name=velocity_columns[0], _uniform=uniform)


def _check_time_options(retime: str, rate_hz: float | None) -> None:
    if retime not in ("recorded", "uniform"):
        raise UsageError(f"retime must be 'recorded' or 'uniform', not {retime!r}")
    if rate_hz is not None and not rate_hz > 0:
        raise UsageError(f"rate_hz must be > 0, not {rate_hz!r}")


# --------------------------------------------------------------------------- public readers


def detect_robot_format(header: Sequence[str]) -> str | None:
    """Name of the robot format whose position columns are all in ``header``, else None."""
    for name, (pos, _) in _ROBOT_FORMATS.items():
        if TIMESTAMP in header and all(c in header for c in pos):
            return name
    return None


def open_robot_trace(path: str | os.PathLike, *, retime: str = "recorded",
                     rate_hz: float | None = None, skip_bad_rows: bool = False) -> TraceSource:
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

    Raises:
        TraceError: naming file, line and column, for any malformed content.
    """
    _check_time_options(retime, rate_hz)
    path = Path(path)
    header = _header(path)
    fmt = detect_robot_format(header)
    if fmt is None:
        best = max(_ROBOT_FORMATS.items(), key=lambda kv: sum(c in header for c in kv[1][0]))
        wanted = (TIMESTAMP,) + best[1][0]
        missing = [c for c in wanted if c not in header]
        raise _fail(path, 1, missing[0], "missing_column",
                    f"not a robot trace: lacks {missing}; known layouts "
                    + "; ".join(f"{k}: {TIMESTAMP},{v[0][0]}..{v[0][-1]}" for k, v in _ROBOT_FORMATS.items()))
    pos_cols, vel_cols = _ROBOT_FORMATS[fmt]
    vel = _velocity_columns(path, header, vel_cols)
    logger.debug("%s: robot trace format %s", path, fmt)
    checks = (_RangeCheck(pos_cols, JOINT_POSITION_LIMIT_RAD, "rad", "degrees"),
              _RangeCheck(tuple(vel), JOINT_SPEED_LIMIT_RAD_S, "rad/s", "deg/s"))
    spooled, parts, skipped = _scan(path, (TIMESTAMP,) + pos_cols, vel, checks, skip_bad_rows, "robot", False)
    return _source("robot", "robot", path, parts["robot"], spooled, N_JOINTS, vel_cols, skipped, retime, rate_hz)


def read_robot_trace(path: str | os.PathLike, *, retime: str = "recorded",
                     rate_hz: float | None = None, skip_bad_rows: bool = False) -> RobotTrace:
    """The whole robot trace in memory; see :func:`open_robot_trace` (for long traces, prefer it)."""
    return open_robot_trace(path, retime=retime, rate_hz=rate_hz, skip_bad_rows=skip_bad_rows).read()


def open_body_traces(path_or_mapping: str | os.PathLike | Mapping[str, str | os.PathLike], *,
                     retime: str = "recorded", rate_hz: float | None = None,
                     skip_bad_rows: bool = False) -> dict[str, TraceSource]:
    """Check body-part traces for chunked reading: one file with a ``part`` column, one file
    per part, or a mapping.

    Args:
        path_or_mapping: a CSV path (parts from its ``part`` column, or a single
            part named after the file stem), or a mapping part name -> CSV path (a file
            without a ``part`` column, or one whose rows of that part are taken).
        retime, rate_hz, skip_bad_rows: as in :func:`open_robot_trace`, per part.

    Returns:
        part name -> source; positions in m and velocities in m/s, robot base frame.

    Raises:
        TraceError: naming file, line and column, for any malformed content.
    """
    _check_time_options(retime, rate_hz)
    if isinstance(path_or_mapping, Mapping):
        out: dict[str, TraceSource] = {}
        for name, p in path_or_mapping.items():
            p = Path(p)
            if PART in _header(p):  # a recording's bodies.csv: take that part from it
                parts = _open_body_file(p, name, retime, rate_hz, skip_bad_rows)
                if name not in parts:
                    raise _fail(p, None, PART, "missing_part",
                                f"no rows of part {name!r} (parts: {', '.join(sorted(parts)) or 'none'})")
                out[name] = parts[name]
            else:
                out.update(_open_body_file(p, name, retime, rate_hz, skip_bad_rows))
        return out
    p = Path(path_or_mapping)
    return _open_body_file(p, p.stem, retime, rate_hz, skip_bad_rows)


def read_body_traces(path_or_mapping: str | os.PathLike | Mapping[str, str | os.PathLike], *,
                     retime: str = "recorded", rate_hz: float | None = None,
                     skip_bad_rows: bool = False) -> dict[str, BodyTrace]:
    """The whole body-part traces in memory; see :func:`open_body_traces`."""
    sources = open_body_traces(path_or_mapping, retime=retime, rate_hz=rate_hz, skip_bad_rows=skip_bad_rows)
    return {name: source.read() for name, source in sources.items()}


def _open_body_file(path: Path, default_name: str, retime: str, rate_hz: float | None,
                    skip_bad_rows: bool) -> dict[str, TraceSource]:
    header = _header(path)
    vel = _velocity_columns(path, header, BODY_VELOCITY_COLUMNS)
    checks = (_RangeCheck(BODY_POSITION_COLUMNS, BODY_POSITION_LIMIT_M, "m", "millimetres"),
              _RangeCheck(tuple(vel), BODY_SPEED_LIMIT_M_S, "m/s", "mm/s"))
    spooled, parts, skipped = _scan(path, (TIMESTAMP,) + BODY_POSITION_COLUMNS, vel, checks, skip_bad_rows,
                                    default_name, True)
    return {name: _source("body", name, path, scan, spooled, 3, BODY_VELOCITY_COLUMNS, skipped, retime, rate_hz)
            for name, scan in parts.items()}


def resample(trace: Trace, t_new: np.ndarray, *,
             stale_limit_s: float | None = None) -> tuple[Trace, np.ndarray]:
    """Linearly interpolate a trace onto new times.

    Args:
        trace: a :class:`RobotTrace` or :class:`BodyTrace`.
        t_new: times, s, shape (M,), same clock as ``trace.t``.
        stale_limit_s: gaps between consecutive samples longer than this, s,
            count as lost data (None: no gap check).

    Returns:
        (resampled trace with ``t = t_new``, ``stale`` mask of shape (M,)).
        ``stale`` is True before ``t[0]``, after ``t[-1] + stale_limit_s`` and
        strictly inside a gap longer than ``stale_limit_s``; the monitor must STOP there. Values there
        are the interpolated (or edge-held) ones and must not be trusted.
    """
    robot = isinstance(trace, RobotTrace)
    x, v = (trace.q, trace.qd) if robot else (trace.position, trace.velocity)
    x, v, stale = _interpolate(trace.t, x, v, np.asarray(t_new, dtype=np.float64), stale_limit_s)
    new = replace(trace, t=t_new, q=x, qd=v) if robot else replace(trace, t=t_new, position=x, velocity=v)
    return new, stale


def _interpolate(t: np.ndarray, x: np.ndarray, v: np.ndarray, t_new: np.ndarray,
                 stale_limit_s: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions and velocities at ``t_new`` and the stale mask (see :func:`resample`)."""
    # Before the first sample there is no data; after the last one the last sample holds
    # until it is older than the stale limit, as it would live.
    stale = (t_new < t[0]) | (t_new > t[-1] + (stale_limit_s or 0.0))
    if stale_limit_s is not None and len(t) > 1:
        k = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, len(t) - 2)
        in_gap = (t[k + 1] - t[k] > stale_limit_s) & (t_new > t[k]) & (t_new < t[k + 1])
        stale |= in_gap
    return _interp_columns(t_new, t, x), _interp_columns(t_new, t, v), stale


class Resampler:
    """:func:`resample` of a :class:`TraceSource` onto increasing times, a chunk at a time,
    holding only the samples around them (the same values and stale mask as on the whole trace).

    Args:
        source: the trace.
        stale_limit_s: as in :func:`resample`.
        rows: samples read from the source at a time.
    """

    def __init__(self, source: TraceSource, stale_limit_s: float | None, rows: int = _SPOOL_ROWS):
        self._chunks = source.chunks(rows)
        self._stale_limit_s = stale_limit_s
        k = source._n_positions
        self._t, self._x, self._v = np.empty(0), np.empty((0, k)), np.empty((0, k))
        self._exhausted = False

    def at(self, t_new: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions, velocities, stale mask) at ``t_new`` (s, increasing, not before the
        first time of the previous call)."""
        t_new = np.asarray(t_new, dtype=np.float64)
        while not self._exhausted and (len(self._t) == 0 or self._t[-1] < t_new[-1]):
            chunk = next(self._chunks, None)
            if chunk is None:
                self._exhausted = True
                break
            self._t, self._x, self._v = (np.concatenate((old, new)) for old, new in
                                         zip((self._t, self._x, self._v), chunk))
        # Keep the last sample at or before t_new[0]: the buffer's edges are then the trace's
        # edges wherever the edges matter, so the result is the whole trace's.
        first = max(int(np.searchsorted(self._t, t_new[0], side="right")) - 1, 0)
        self._t, self._x, self._v = self._t[first:], self._x[first:], self._v[first:]
        return _interpolate(self._t, self._x, self._v, t_new, self._stale_limit_s)


# --------------------------------------------------------------------------- writers


class _BlockWriter:
    """Append CSV rows to a new file in blocks, each block one ``write`` system call.

    Crash safety: rows reach the OS at every :meth:`flush` (every ``block_rows``
    rows or ``flush_interval_s``, whichever first); a killed process loses at
    most the unflushed block, and a kill in the middle of the system call leaves
    at most one torn last line, which the readers report as ``unterminated_row``.
    :meth:`close` also fsyncs (survives a power loss). The file must not exist:
    a recording never overwrites another.

    Write errors (disk full, file too large): the failing block is dropped, its rows
    that did not reach the file are counted in :attr:`lost_rows`, and the error is
    raised; pending rows never pile up. A block cut short leaves a torn line, which is
    ended before the next block so that it stays one bad row.
    """

    def __init__(self, path: str | os.PathLike, header: Sequence[str], *,
                 block_rows: int = 256, flush_interval_s: float = 0.5):
        self.path = Path(path)
        self._file = open(self.path, "xb", buffering=0)
        self._block_rows = block_rows
        self._interval_s = flush_interval_s
        self._pending: list[str] = []
        self._pending_rows = 0
        self._last_flush = time.monotonic()
        self._torn = False
        self.lost_rows = 0
        """Rows dropped because their block could not be written."""
        self._write_all((",".join(header) + "\n").encode())

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[self._file.write(view):]

    def _append(self, cells: Sequence[str]) -> None:
        self._append_lines(",".join(cells) + "\n", 1)

    def _append_lines(self, text: str, rows: int) -> None:
        """Queue ``rows`` complete lines (``text`` ends with a line break)."""
        if self._file.closed:
            raise ValueError(f"{self.path}: writer is closed")
        self._pending.append(text)
        self._pending_rows += rows
        if (self._pending_rows >= self._block_rows
                or time.monotonic() - self._last_flush >= self._interval_s):
            self.flush()

    def flush(self) -> None:
        """Hand all pending rows to the OS in one write (see the class doc for errors)."""
        self._last_flush = time.monotonic()
        if not self._pending:
            return
        rows, self._pending = self._pending, []
        n_rows, self._pending_rows = self._pending_rows, 0
        lead = b"\n" if self._torn else b""
        data = lead + "".join(rows).encode()
        written = 0
        try:
            view = memoryview(data)
            while view:
                n = self._file.write(view)
                view, written = view[n:], written + n
            self._torn = False
        except OSError:
            self.lost_rows += n_rows - max(0, data[:written].count(b"\n") - len(lead))
            self._torn = self._torn or written > 0
            raise

    def close(self) -> None:
        """Flush, fsync and close; calling it again does nothing."""
        if self._file.closed:
            return
        try:
            self.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _floats(values: Sequence[float] | np.ndarray, n: int, what: str) -> list[str]:
    """repr() text of exactly n floats (shortest text that parses back bit-exact)."""
    flat = np.asarray(values, dtype=np.float64).ravel()
    if flat.size != n:
        raise ValueError(f"{what} must have {n} values, got {flat.size}")
    return [repr(v) for v in flat.tolist()]


class LineWriter(_BlockWriter):
    """Stream pre-formatted CSV lines (e.g. assessment rows) under a header, with the
    block flushing and crash safety of :class:`_BlockWriter`."""

    def write_lines(self, text: str, rows: int) -> None:
        """Append ``rows`` complete lines (``text`` ends with a line break, or is empty)."""
        if rows:
            self._append_lines(text, rows)


_NO_POSE = (math.nan,) * 6


class RobotTraceWriter(_BlockWriter):
    """Stream robot samples to a CSV in the ur_rtde recorder layout.

    Header ``timestamp,actual_q_0..5,actual_qd_0..5,actual_TCP_pose_0..5``; values
    written as received (even NaN: validation is the reader's job, the record stays
    faithful; a sample without a TCP pose has NaN there). See :class:`_BlockWriter`
    for crash safety.
    """

    def __init__(self, path: str | os.PathLike, *, block_rows: int = 256,
                 flush_interval_s: float = 0.5):
        super().__init__(path, ROBOT_TRACE_HEADER + TCP_POSE_COLUMNS, block_rows=block_rows,
                         flush_interval_s=flush_interval_s)

    def write(self, t_s: float, q_rad: Sequence[float], qd_rad_s: Sequence[float],
              tcp_pose: Sequence[float] | None = None) -> None:
        """Append one sample: time (s), joint positions (rad), joint velocities (rad/s) and the
        controller's TCP pose (m, rad; NaN when None)."""
        self._append([repr(float(t_s))] + _floats(q_rad, N_JOINTS, "q")
                     + _floats(qd_rad_s, N_JOINTS, "qd")
                     + _floats(_NO_POSE if tcp_pose is None else tcp_pose, 6, "tcp_pose"))

    def write_state(self, state: RobotState) -> None:
        """Append one :class:`RobotState`."""
        self.write(state.t, state.q, state.qd, state.tcp_pose)


class BodyTraceWriter(_BlockWriter):
    """Stream body-part samples of all parts to one CSV with a ``part`` column.

    Header ``timestamp,part,x,y,z,vx,vy,vz`` (s, name, m, m/s; robot base
    frame). See :class:`_BlockWriter` for crash safety.
    """

    def __init__(self, path: str | os.PathLike, *, block_rows: int = 256,
                 flush_interval_s: float = 0.5):
        super().__init__(path, BODY_TRACE_HEADER, block_rows=block_rows,
                         flush_interval_s=flush_interval_s)

    def write(self, part: str, t_s: float, position_m: Sequence[float],
              velocity_m_s: Sequence[float]) -> None:
        """Append one sample of body part ``part``."""
        if not part or part != part.strip() or any(c in part for c in ",\r\n"):
            raise ValueError(f"part name {part!r} must be non-empty, without commas, "
                             "line breaks or surrounding spaces")
        self._append([repr(float(t_s)), part] + _floats(position_m, 3, "position")
                     + _floats(velocity_m_s, 3, "velocity"))

    def write_state(self, state: BodyState) -> None:
        """Append one :class:`BodyState`."""
        self.write(state.name, state.t, state.position, state.velocity)
