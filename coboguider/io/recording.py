"""Recordings: a folder of CSV traces that ``coboguider replay`` and ``coboguider view`` read.

Layout of a recording folder:

- ``robot.csv``: robot samples in the ur_rtde recorder layout (``timestamp``, ``actual_q_0..5``,
  ``actual_qd_0..5``; s, rad, rad/s);
- ``bodies.csv``: body-part samples (``timestamp, part, x, y, z, vx, vy, vz``; s, m, m/s, robot
  base frame);
- ``assessment.csv``: one row per monitor step (see :func:`assessment_header`);
- ``session.json``: what was recorded and with which configuration.

Times are seconds on the monitor's clock (``time.monotonic()`` in a live run). Trace values
and all times are written with ``repr`` (the shortest text that parses back to the same
bits), so a recording's inputs replay exactly; assessment values have 6 decimals.
:class:`Recorder` is the live sink: it writes on its own thread so the monitor never waits
for the disk, in blocks (a crash loses at most the last unflushed block, see
:mod:`coboguider.io.traces`).
"""

from __future__ import annotations

import json
import logging
import queue
import threading
from collections.abc import Sequence
from pathlib import Path

from coboguider.io.traces import BodyTraceWriter, LineWriter, RobotTraceWriter
from coboguider.state import Assessment, BodyState, RobotState

log = logging.getLogger(__name__)

ROBOT_FILE, BODIES_FILE, ASSESSMENT_FILE, SESSION_FILE = "robot.csv", "bodies.csv", "assessment.csv", "session.json"


def assessment_header(body_names: Sequence[str], link_names: Sequence[str]) -> list[str]:
    """Columns of ``assessment.csv`` (units in the names): the step's time, level and reason,
    the most threatening pair and its numbers, the times of the samples it used
    (``robot_t_s``, ``t_<body>_s``), then every pair's distance and ``d_ha``."""
    pairs = [f"{b}_{link}" for b in body_names for link in link_names]
    return (
        ["t_s", "level", "reason", "body", "link", "distance_m", "d_ps_m", "d_ha_m", "v_approach_m_s"]
        + ["intensity", "dir_x", "dir_y", "dir_z", "robot_t_s"]
        + [f"t_{b}_s" for b in body_names]
        + [f"d_{p}_m" for p in pairs]
        + [f"d_ha_{p}_m" for p in pairs]
    )


VALUE_FORMAT = "%.6f"
"""Numbers in ``assessment.csv``: fixed 6 decimals (µm, µm/s); times keep ``repr`` (exact)."""


def assessment_row(t_s: float, level: str, reason: str, body: str, link: str, numbers: Sequence[float],
                   sample_times: Sequence[float], finite: bool = False) -> str:
    """One line of ``assessment.csv``: values with :data:`VALUE_FORMAT`, NaN as an empty cell,
    text quoted if needed; times (``t_s``, ``sample_times``) exact. ``numbers`` are the pair's
    8 values then the per-pair columns; ``finite=True`` promises there is no NaN among them."""
    head, pairs = numbers[:8], numbers[8:]
    if finite:
        cells = _row_format(len(head)) % tuple(head), _row_format(len(pairs)) % tuple(pairs)
    else:
        cells = (",".join("" if v != v else VALUE_FORMAT % v for v in part) for part in (head, pairs))
    times = ",".join("" if v != v else repr(float(v)) for v in sample_times)
    first, second = cells
    return f"{float(t_s)!r},{level},{_csv_text(reason)},{body},{link},{first},{times},{second}\n"


_ROW_FORMATS: dict[int, str] = {}


def _row_format(n: int) -> str:
    if n not in _ROW_FORMATS:
        _ROW_FORMATS[n] = ",".join([VALUE_FORMAT] * n)
    return _ROW_FORMATS[n]


def assessment_numbers(a: Assessment) -> list[float]:
    """The numeric cells of an :class:`Assessment`, in :func:`assessment_header` order."""
    return (
        [a.distance, a.d_ps, a.d_ha, a.v_approach, a.intensity]
        + [float(x) for x in a.direction]
        + a.distances.ravel().tolist()
        + a.d_ha_all.ravel().tolist()
    )


def _csv_text(text: str) -> str:
    """Quote a free-text cell when it needs it (commas, quotes, line breaks)."""
    if any(c in text for c in ',"\n\r'):
        return '"' + text.replace('"', '""') + '"'
    return text


class Recorder:
    """Live sink writing robot, body and assessment rows to a recording folder.

    ``put_*`` never block: rows go through a queue to the writer thread. A full queue (the
    disk stalled) drops the row and counts it in :attr:`dropped`, with a log line; so are
    rows that could not be written (disk full: the writers' lost blocks).

    Args:
        folder: new recording folder (created; must not hold a recording already).
        body_names, link_names: labels of the assessment's per-pair columns.
        session: metadata written to ``session.json`` (configuration, start time...).
    """

    def __init__(self, folder: str | Path, body_names: Sequence[str], link_names: Sequence[str], session: dict):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / SESSION_FILE).write_text(json.dumps(session, indent=2, sort_keys=True, default=str) + "\n")
        self._robot = RobotTraceWriter(self.folder / ROBOT_FILE)
        self._bodies = BodyTraceWriter(self.folder / BODIES_FILE)
        self._assessment = LineWriter(self.folder / ASSESSMENT_FILE, assessment_header(body_names, link_names))
        self._queue: queue.Queue = queue.Queue(maxsize=200_000)
        self.counts = {"robot": 0, "body": 0, "assessment": 0}
        """Rows handed to the writers, per file (those of lost blocks included)."""
        self._dropped = 0
        self.error = ""
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    @property
    def dropped(self) -> int:
        """Rows not recorded: queue full, bad values, and rows of blocks the disk refused."""
        return self._dropped + sum(w.lost_rows for w in (self._robot, self._bodies, self._assessment))

    def put_robot(self, state: RobotState) -> None:
        self._put(("robot", state))

    def put_body(self, state: BodyState) -> None:
        self._put(("body", state))

    def put_assessment(self, a: Assessment) -> None:
        self._put(("assessment", a))

    def _put(self, item) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self._dropped += 1
            if self._dropped == 1 or self._dropped % 1000 == 0:
                log.error("recorder queue full (disk too slow?): %d rows dropped", self._dropped)

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                break
            kind, value = item
            try:
                if kind == "robot":
                    self._robot.write_state(value)
                elif kind == "body":
                    self._bodies.write_state(value)
                else:
                    self._assessment.write_line(
                        assessment_row(value.t, value.level.name, value.reason, value.body, value.link,
                                       assessment_numbers(value), value.sample_times)
                    )
                self.counts[kind] += 1
            except Exception as exc:  # the recorder never dies: count, log once, go on
                if isinstance(exc, OSError):  # the row went into a block the disk refused (counted there)
                    self.counts[kind] += 1
                else:  # a bad value (or a bug) never reached a block
                    self._dropped += 1
                if not self.error:
                    log.error("recording to %s failed: %s; the monitor goes on", self.folder, exc)
                self.error = str(exc)

    def close(self) -> None:
        """Write what is queued, flush and close the files."""
        self._queue.put(None)
        self._thread.join(timeout=30.0)
        for writer in (self._robot, self._bodies, self._assessment):
            try:
                writer.close()
            except OSError as exc:
                log.error("closing %s: %s", self.folder, exc)
        if self.dropped:
            log.warning("recording %s: %d rows were not recorded (%s)", self.folder, self.dropped, self.error or "queue full")
