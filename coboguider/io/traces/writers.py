"""Stream robot and body traces to CSV in blocks (ur_rtde recorder layout, round-trip float text)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coboguider.core.state import BodyState, RobotState
from coboguider.io.traces.formats import BODY_TRACE_HEADER, N_JOINTS, ROBOT_TRACE_HEADER, TCP_POSE_COLUMNS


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

    def __init__(
        self, path: str | os.PathLike, header: Sequence[str], *, block_rows: int = 256, flush_interval_s: float = 0.5
    ):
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
            view = view[self._file.write(view) :]

    def _append(self, cells: Sequence[str]) -> None:
        self._append_lines(",".join(cells) + "\n", 1)

    def _append_lines(self, text: str, rows: int) -> None:
        """Queue ``rows`` complete lines (``text`` ends with a line break)."""
        if self._file.closed:
            raise ValueError(f"{self.path}: writer is closed")
        self._pending.append(text)
        self._pending_rows += rows
        if self._pending_rows >= self._block_rows or time.monotonic() - self._last_flush >= self._interval_s:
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
    if type(values) is np.ndarray and values.dtype == np.float64 and values.shape == (n,):
        return list(map(repr, values.tolist()))  # the samples' own arrays: no conversion
    flat = np.asarray(values, dtype=np.float64).ravel()
    if flat.size != n:
        raise ValueError(f"{what} must have {n} values, got {flat.size}")
    return list(map(repr, flat.tolist()))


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

    def __init__(self, path: str | os.PathLike, *, block_rows: int = 256, flush_interval_s: float = 0.5):
        super().__init__(
            path, ROBOT_TRACE_HEADER + TCP_POSE_COLUMNS, block_rows=block_rows, flush_interval_s=flush_interval_s
        )

    def write(
        self,
        t_s: float,
        q_rad: Sequence[float] | np.ndarray,
        qd_rad_s: Sequence[float] | np.ndarray,
        tcp_pose: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Append one sample: time (s), joint positions (rad), joint velocities (rad/s) and the
        controller's TCP pose (m, rad; NaN when None)."""
        self._append(
            [repr(float(t_s))]
            + _floats(q_rad, N_JOINTS, "q")
            + _floats(qd_rad_s, N_JOINTS, "qd")
            + _floats(_NO_POSE if tcp_pose is None else tcp_pose, 6, "tcp_pose")
        )

    def write_state(self, state: RobotState) -> None:
        """Append one :class:`RobotState`."""
        self.write(state.t, state.q, state.qd, state.tcp_pose)


_NO_ORIENTATION = (math.nan,) * 4
_Vec = Sequence[float] | np.ndarray


class BodyTraceWriter(_BlockWriter):
    """Stream body-part samples of all parts to one CSV with a ``part`` column.

    Header ``timestamp,part,x,y,z,vx,vy,vz,qx,qy,qz,qw`` (s, name, m, m/s, unit quaternion
    x, y, z, w; robot base frame); a sample without an orientation has NaN there. Values are
    written as received (validation is the reader's job). See :class:`_BlockWriter` for crash
    safety.
    """

    def __init__(self, path: str | os.PathLike, *, block_rows: int = 256, flush_interval_s: float = 0.5):
        super().__init__(path, BODY_TRACE_HEADER, block_rows=block_rows, flush_interval_s=flush_interval_s)
        self._names: set[str] = set()  # part names already found fit for the part column
        self.refused_rows = 0
        """Rows :meth:`write_states` left out for a bad value (a name or a shape :meth:`write` refuses)."""
        self.refusal = ""
        """Why the first of them was left out."""

    def write(
        self,
        part: str,
        t_s: float,
        position_m: Sequence[float] | np.ndarray,
        velocity_m_s: Sequence[float] | np.ndarray,
        orientation_xyzw: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Append one sample of body part ``part``: time (s), centre (m), velocity (m/s) and
        orientation (unit quaternion x, y, z, w; NaN when None)."""
        self._append_lines(self._line(part, t_s, position_m, velocity_m_s, orientation_xyzw), 1)

    def write_state(self, state: BodyState) -> None:
        """Append one :class:`BodyState`."""
        self.write(state.name, state.t, state.position, state.velocity, state.orientation)

    def write_states(self, states: Sequence[BodyState]) -> int:
        """Append a block of :class:`BodyState` rows at once (the live recorder's ~30 000 rows/s:
        one call per block, not per row); a row with a bad value is left out and counted in
        :attr:`refused_rows`, the others are written. Returns the rows appended."""
        lines = []
        for state in states:
            try:
                lines.append(self._line(state.name, state.t, state.position, state.velocity, state.orientation))
            except (ValueError, TypeError) as exc:
                self.refused_rows += 1
                self.refusal = self.refusal or f"body part {state.name!r}: {exc}"
        if lines:
            self._append_lines("".join(lines), len(lines))
        return len(lines)

    def _line(self, part: str, t_s: float, position_m: _Vec, velocity_m_s: _Vec, orientation_xyzw: _Vec | None) -> str:
        """One row's text, line end included (units as for :meth:`write`); raises ValueError on
        a bad name or shape."""
        if part not in self._names:
            if not part or part != part.strip() or any(c in part for c in ",\r\n"):
                raise ValueError(
                    f"part name {part!r} must be non-empty, without commas, line breaks or surrounding spaces"
                )
            self._names.add(part)
        cells = [repr(float(t_s)), part]
        cells += _floats(position_m, 3, "position")
        cells += _floats(velocity_m_s, 3, "velocity")
        cells += _floats(_NO_ORIENTATION if orientation_xyzw is None else orientation_xyzw, 4, "orientation")
        return ",".join(cells) + "\n"
