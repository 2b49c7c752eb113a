"""A checked trace on disk (:class:`TraceSource`): read once to check it, then streamed in blocks
(:class:`Resampler`)."""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from coboguider.errors import UsageError
from coboguider.io.traces.checks import SPOOL_ROWS, PartScan, RowsAsRead, spooled_rows, trace_error
from coboguider.io.traces.formats import BODY_ORIENTATION_COLUMNS, TIMESTAMP, BodyTrace, RobotTrace
from coboguider.io.traces.velocity import derive_velocity, interpolate, slerp

logger = logging.getLogger(__name__)

Block = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Consecutive samples of a trace: (t s (N,), positions (N, k), velocities (N, k))."""
OrientedBlock = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""A :data:`Block` and its orientations, unit quaternions (x, y, z, w), (N, 4) (NaN: a sample
without one; (N, 0) for a trace without orientations)."""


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
        has_orientation: the body trace has orientation columns (``qx,qy,qz,qw``).
        topic: the bag topic the samples are the messages of (None: ``source`` is a text file).
        as_read: columns of every data row as parsed, before any check (a robot trace's
            ``actual_TCP_pose`` for the model check), when the reader was asked for them and
            every row was plain numbers; else None.
    """

    kind: str
    name: str
    source: Path
    samples: int
    t_first_s: float
    t_last_s: float
    derived_velocity: bool
    skipped: dict[str, int]
    has_orientation: bool
    _scan: PartScan
    _n_positions: int
    _width: int
    _velocity_name: str
    _uniform: tuple[float, float] | None
    """Uniform time base ``t_first_s + (ordinal - first ordinal) * period``: (first ordinal,
    period s); None: the recorded timestamps."""
    topic: str | None = None
    as_read: RowsAsRead | None = None

    def chunks(self, rows: int = SPOOL_ROWS) -> Iterator[Block]:
        """Consecutive blocks of ``rows`` samples: (t s (N,), positions (N, k), velocities (N, k))."""
        for t, x, v, _ in self.oriented_chunks(rows):
            yield t, x, v

    def oriented_chunks(self, rows: int = SPOOL_ROWS) -> Iterator[OrientedBlock]:
        """:meth:`chunks` with each block's orientations (see :data:`OrientedBlock`)."""
        blocks = self._spooled(rows)
        if not self.derived_velocity:
            yield from blocks
            return
        previous: OrientedBlock | None = None
        current: OrientedBlock | None = next(blocks)
        while current is not None:  # each block with its neighbours: the smoothing sees across borders
            following = next(blocks, None)
            window = [b for b in (previous, current, following) if b is not None]
            t, x = np.concatenate([b[0] for b in window]), np.concatenate([b[1] for b in window])
            with np.errstate(over="ignore", invalid="ignore"):  # checked below
                v = derive_velocity(t, x)
            if not np.all(np.isfinite(v)):  # time steps so small (or spans so large) that dx/dt overflows
                raise trace_error(
                    self.source,
                    None,
                    self._velocity_name,
                    "non_finite",
                    f"{self.name} velocities derived from the timestamps are not finite: check the time column",
                )
            start = 0 if previous is None else len(previous[0])
            yield current[0], current[1], v[start : start + len(current[0])], current[3]
            previous, current = current, following

    def verify(self) -> None:
        """Raise now what only reading finds (derived velocities that overflow), so that a
        consumer streaming the chunks does not fail half-way; reads the trace once if derived."""
        if self.derived_velocity:
            for _ in self.chunks():
                pass

    def _spooled(self, rows: int) -> Iterator[OrientedBlock]:
        """The spooled samples, ``rows`` at a time: (time base, positions, velocities (an empty
        (N, 0) array when derived), orientations)."""
        k = self._n_positions
        n_velocities = 0 if self.derived_velocity else k
        for block in spooled_rows(self._scan.spool, self._width, self.samples, rows, self.source):
            yield (
                self._times(block[:, 0], block[:, 1]),
                block[:, 2 : 2 + k],
                block[:, 2 + k : 2 + k + n_velocities],
                block[:, 2 + k + n_velocities :],
            )

    def _times(self, t: np.ndarray, ordinal: np.ndarray) -> np.ndarray:
        if self._uniform is None:
            return t
        first, period = self._uniform
        return self.t_first_s + (ordinal - first) * period

    def read(self) -> RobotTrace | BodyTrace:
        """The whole trace in memory."""
        t, x, v, o = (np.concatenate(columns) for columns in zip(*self.oriented_chunks()))
        if self.kind == "robot":
            return RobotTrace(
                t=t, q=x, qd=v, source=self.source, derived_velocity=self.derived_velocity, skipped=self.skipped
            )
        return BodyTrace(
            name=self.name,
            t=t,
            position=x,
            velocity=v,
            derived_velocity=self.derived_velocity,
            skipped=dict(self.skipped),
            source=self.source,
            orientation=o if self.has_orientation else None,
        )


def make_source(
    kind: str,
    name: str,
    path: Path,
    scan: PartScan,
    spooled: Sequence[str],
    n_positions: int,
    velocity_columns: Sequence[str],
    skipped: dict[str, int],
    retime: str,
    rate_hz: float | None,
    topic: str | None = None,
    as_read: RowsAsRead | None = None,
) -> TraceSource:
    """The :class:`TraceSource` of a scanned part, with its time base and velocity checks
    (``as_read``: the file's rows as parsed, kept when complete)."""
    has_velocity = velocity_columns[0] in spooled
    if not has_velocity and scan.rows < 2:
        raise trace_error(
            path,
            scan.first_line,
            velocity_columns[0],
            "too_short",
            f"no {'joint' if kind == 'robot' else repr(name)} velocity columns and fewer than 2 rows to derive them",
            topic=topic,
        )
    if not has_velocity:
        logger.info("%s: no %s velocity columns: derived from positions", path, name)
    assert scan.first is not None and scan.last is not None  # narrows the type: scan_trace raises on no rows
    t_first, t_last = float(scan.first[0]), float(scan.last[0])
    uniform = None
    if retime == "uniform" and (rate_hz is not None or scan.rows >= 2):
        k_last = float(scan.last[1] - scan.first[1])
        period = 1.0 / rate_hz if rate_hz is not None else (t_last - t_first) / k_last  # may be inf: checked below
        uniform, t_last = (float(scan.first[1]), period), t_first + k_last * period
        if not math.isfinite(t_last):  # the recorded span overflows a float
            raise trace_error(
                path, None, TIMESTAMP, "non_finite", f"uniform time base from {t_first!r} s is not finite"
            )
    return TraceSource(
        kind=kind,
        name=name,
        source=path,
        samples=scan.rows,
        t_first_s=t_first,
        t_last_s=t_last,
        derived_velocity=not has_velocity,
        skipped=skipped,
        has_orientation=BODY_ORIENTATION_COLUMNS[0] in spooled,
        _scan=scan,
        _n_positions=n_positions,
        _width=2 + len(spooled),
        _velocity_name=velocity_columns[0],
        _uniform=uniform,
        topic=topic,
        as_read=as_read if as_read is not None and as_read.complete else None,
    )


def check_time_options(retime: str, rate_hz: float | None) -> None:
    if retime not in ("recorded", "uniform"):
        raise UsageError(f"retime must be 'recorded' or 'uniform', not {retime!r}")
    if rate_hz is not None and not rate_hz > 0:
        raise UsageError(f"rate_hz must be > 0, not {rate_hz!r}")


class Resampled(NamedTuple):
    """A trace at new times (:meth:`Resampler.at`).

    Attributes:
        position, velocity: interpolated, (M, k) each (see :func:`resample`).
        stale: True where the trace has no data (see :func:`resample`), (M,).
        orientation: unit quaternions (x, y, z, w), spherically interpolated between the
            samples around each time (:func:`slerp`), (M, 4); None for a trace without orientations
            (or when not asked for).
        orientation_missing: True where a sample around the time has no orientation, (M,).
    """

    position: np.ndarray
    velocity: np.ndarray
    stale: np.ndarray
    orientation: np.ndarray | None
    orientation_missing: np.ndarray


class Resampler:
    """:func:`resample` of a :class:`TraceSource` onto increasing times, a chunk at a time,
    holding only the samples around them (the same values and stale mask as on the whole trace).

    Args:
        source: the trace.
        stale_limit_s: as in :func:`resample`.
        rows: samples read from the source at a time.
        orientation: also interpolate the orientations (when the trace has them).
    """

    def __init__(
        self, source: TraceSource, stale_limit_s: float | None, rows: int = SPOOL_ROWS, *, orientation: bool = True
    ):
        self._chunks = source.oriented_chunks(rows)
        self._stale_limit_s = stale_limit_s
        self._oriented = source.has_orientation and orientation
        k = source._n_positions
        self._t, self._x, self._v = np.empty(0), np.empty((0, k)), np.empty((0, k))
        self._o = np.empty((0, 4 if source.has_orientation else 0))
        self._exhausted = False

    def at(self, t_new: np.ndarray) -> Resampled:
        """The trace at ``t_new`` (s, increasing, not before the first time of the previous call)."""
        t_new = np.asarray(t_new, dtype=np.float64)
        while not self._exhausted and (len(self._t) == 0 or self._t[-1] < t_new[-1]):
            chunk = next(self._chunks, None)
            if chunk is None:
                self._exhausted = True
                break
            self._t, self._x, self._v, self._o = (
                np.concatenate((old, new)) for old, new in zip((self._t, self._x, self._v, self._o), chunk)
            )
        # Keep the last sample at or before t_new[0]: the buffer's edges are then the trace's
        # edges wherever the edges matter, so the result is the whole trace's.
        first = max(int(np.searchsorted(self._t, t_new[0], side="right")) - 1, 0)
        self._t, self._x, self._v, self._o = self._t[first:], self._x[first:], self._v[first:], self._o[first:]
        x, v, stale = interpolate(self._t, self._x, self._v, t_new, self._stale_limit_s)
        if not self._oriented:
            return Resampled(x, v, stale, None, np.zeros(len(t_new), dtype=bool))
        return Resampled(x, v, stale, *slerp(self._t, self._o, t_new))
