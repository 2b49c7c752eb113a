"""The link child: the process that owns the :class:`~coboguider.io.robot.ur_robot.URRobot`.

Started by :class:`~coboguider.io.robot.link_process.RobotLinkProcess` (spawn context,
:func:`child_main`). It polls ``read()`` every ``poll_s`` and sends each new sample, with the
controller's modes (``status()``), to the parent (one 202-byte message on a pipe:
:mod:`coboguider.io.robot.link_messages`). It reconnects
the link itself when ``isConnected()`` is False or no new sample came for ``reconnect_after_s``
(retrying with a backoff of 0.25 s doubling to 1 s); a shorter staleness is the monitor's
business (it STOPs). Commands from the parent run on a thread of the child, one at a time, each
with URRobot's own deadlines; a command that starts after the start-by time the parent gave it is
dropped with a log line, never executed late (a late ``release`` or speed slider 1.0 would not be
safe). Its log records go to the parent's loggers of the same names (:class:`PipeLogHandler`). It
ignores SIGINT (the parent decides when it ends); a ``Close`` command, SIGTERM or the parent's end of
the pipe closing (the parent died) make it disconnect IO, control and receive (IO first) and exit;
when the parent died it first drives the safeguard and heartbeat outputs low. The monitor's
heartbeats (:class:`~coboguider.io.robot.link_messages.Beat`) are written on a thread of their own
(``URRobot.beat``), never queued behind a command; they stop when the child stops. A heartbeat
of its own every :data:`HEARTBEAT_S` tells the parent it is alive while no sample comes.
the pipe closing (the parent died) make it disconnect IO, control and receive (IO first) and exit.
A heartbeat every :data:`HEARTBEAT_S` tells the parent it is alive while no sample comes.
A reconnect that fails while an abandoned interface (blocked on a dead link) still holds its
connection ends the child: the controller releases that connection's RTDE input fields only when
it closes, and only the process's end closes it; the parent then starts a new child.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from multiprocessing.connection import Connection
from queue import SimpleQueue

from coboguider.io.robot.link_config import URLinkConfig
from coboguider.io.robot.link_messages import (
    HEARTBEAT,
    Beat,
    Call,
    Close,
    Closed,
    Connected,
    Event,
    Hello,
    LinkChange,
    LogLine,
    Reply,
    pack_event,
    pack_sample,
)
from coboguider.io.robot.ur_robot import URRobot

log = logging.getLogger(__name__)

HEARTBEAT_S = 0.1
"""Period of the child's heartbeat, s."""
RECONNECT_RETRY_S = (0.25, 1.0)
"""Child's reconnect backoff: first retry after, longest wait between retries, s."""
EARLY_S = 0.001
"""The child's poll starts this long before the next sample is due, s."""
MAX_PERIOD_S = 0.01
"""Longest sample period the child's poll waits for without polling (CB3: 8 ms), s."""


class PipeLogHandler(logging.Handler):
    """Child side: every log record as a :class:`~coboguider.io.robot.link_messages.LogLine` event."""

    def __init__(self, child: ChildLink) -> None:
        super().__init__()
        self.child = child

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
            if record.exc_info:
                msg += "\n" + logging.Formatter().formatException(record.exc_info)
            self.child.event(LogLine(record.name, record.levelno, msg))
        except Exception:  # a log record that cannot be formatted must not end the child
            self.handleError(record)


class ChildLink:
    """The child process: a URRobot, its poll loop, the command threads, the pipe to the parent."""

    def __init__(
        self, config: URLinkConfig, reconnect_after_s: float, poll_s: float, commands: Connection, events: Connection
    ) -> None:
        self.config, self.reconnect_after_s, self.poll_s = config, reconnect_after_s, poll_s
        self.commands, self.events = commands, events
        self.robot = URRobot(config)
        self.stop = threading.Event()
        self._send_lock = threading.Lock()
        self._work: SimpleQueue[Call | None] = SimpleQueue()
        self._reconnect_requests: SimpleQueue[Call] = SimpleQueue()
        self._beat: Beat | None = None  # the newest heartbeat not written yet
        self._beat_due = threading.Event()
        self.parent_gone = False

    def send(self, data: bytes) -> None:
        with self._send_lock:
            try:
                self.events.send_bytes(data)
            except (OSError, ValueError):  # the parent is gone
                self.stop.set()

    def event(self, event: Event) -> None:
        self.send(pack_event(event))

    def _heartbeat(self) -> None:
        while not self.stop.wait(HEARTBEAT_S):
            self.send(HEARTBEAT)

    def _receive_commands(self) -> None:
        while not self.stop.is_set():
            try:
                msg = self.commands.recv()
            except (EOFError, OSError):
                log.warning("robot link child: the parent's end of the pipe closed: heartbeat stopped, closing")
                self.parent_gone = True
                break
            if isinstance(msg, Beat):
                self._beat = msg
                self._beat_due.set()
                continue
            if not isinstance(msg, Call):  # Close, or (never sent) anything else
                if not isinstance(msg, Close):
                    log.error("robot link child: unknown command %r: closing", msg)
                break
            (self._reconnect_requests if msg.method == "reconnect" else self._work).put(msg)
        self.stop.set()
        self._beat_due.set()
        self._work.put(None)

    def _write_beats(self) -> None:
        """Write each heartbeat the parent sends (the newest, when several came meanwhile); none
        once the child is stopping: the guard and the watchdog relay then see the heartbeat stop."""
        while True:
            self._beat_due.wait()
            self._beat_due.clear()
            beat, self._beat = self._beat, None
            if self.stop.is_set():
                return
            if beat is not None:
                self.robot.beat(beat.run)

    def _execute_commands(self) -> None:
        while (msg := self._work.get()) is not None:
            self._execute(msg)

    def _execute(self, call: Call) -> None:
        call_id, method = call.call_id, call.method
        late_s = time.monotonic() - call.start_by_t
        if late_s > 0:
            log.error("robot %s reached the link child %.3f s after its start deadline: not executed", method, late_s)
            self.event(Reply(call_id, False, None))
            return
        try:
            result = getattr(self.robot, method)(*call.args)
        except Exception as exc:  # URRobot does not raise; a bug here must not end the link
            log.exception("robot %s failed in the link child: %s", method, exc)
            self.event(Reply(call_id, False, None))
            return
        self.event(Reply(call_id, True, result))

    def _reconnect(self, why: str) -> bool:
        log.warning("robot link to %s dead (%s): reconnecting", self.config.robot.host, why)
        self.event(LinkChange(False, why))
        ok = self.robot.reconnect()
        self.event(LinkChange(ok, "reconnected" if ok else "reconnect failed"))
        if not ok and self.robot.holds_abandoned:
            log.error(
                "robot link child: an abandoned ur_rtde interface keeps its connection to %s open (and the "
                "controller keeps its RTDE input fields): ending this child so that its connections close; "
                "the parent starts a new one",
                self.config.robot.host,
            )
            self.stop.set()
        return ok

    def run(self) -> None:
        for target in (self._heartbeat, self._receive_commands, self._execute_commands, self._write_beats):
            threading.Thread(target=target, name=target.__name__.strip("_"), daemon=True).start()
        try:
            self.event(Connected(self.robot.connect()))
            self._poll()
        finally:
            if self.parent_gone:  # the monitor died: nobody watches
                self.robot.outputs_low()
            self.robot.close()
            self.event(Closed())

    def _poll(self) -> None:
        """Read, send each new sample, reconnect a dead link. After a sample the loop sleeps until
        :data:`EARLY_S` before the next one is due (a wake-up costs ~50 µs of CPU on a VM), then polls
        every ``poll_s``."""
        robot, send = self.robot, self.send
        last_new = time.monotonic()
        retry_s, next_try = RECONNECT_RETRY_S[0], last_new + RECONNECT_RETRY_S[0]
        period_s = math.inf  # smallest controller timestamp step seen on this link, s
        last_ts: float | None = None
        while not self.stop.is_set():
            pause_s = self.poll_s
            if self._serve_reconnect_requests():
                period_s, last_ts = math.inf, None
            state, ts = robot.read(), robot.controller_timestamp_s
            if state is not None and ts is not None:  # a sample read always has its controller timestamp
                send(pack_sample(state, ts, robot.status()))
                if last_ts is not None and ts > last_ts:
                    period_s = min(period_s, ts - last_ts)
                last_new, last_ts = time.monotonic(), ts
                pause_s = max(pause_s, min(period_s, MAX_PERIOD_S) - EARLY_S)
            else:
                now = time.monotonic()
                why = (
                    "isConnected() is False"
                    if not robot.link_up
                    else f"no new sample for {now - last_new:.3f} s"
                    if now - last_new > self.reconnect_after_s
                    else ""
                )
                if why and now >= next_try:
                    if self._reconnect(why):
                        retry_s = RECONNECT_RETRY_S[0]
                    else:
                        retry_s = min(2 * retry_s, RECONNECT_RETRY_S[1])
                    period_s, last_ts = math.inf, None
                    last_new = time.monotonic()
                    next_try = last_new + retry_s
            time.sleep(pause_s)

    def _serve_reconnect_requests(self) -> bool:
        """Reconnect if the parent asked (answering it); True if it did."""
        if self._reconnect_requests.empty():
            return False
        call = self._reconnect_requests.get()
        self.event(Reply(call.call_id, True, self._reconnect("reconnect requested by the parent")))
        return True


def child_main(
    config: URLinkConfig,
    reconnect_after_s: float,
    poll_s: float,
    commands: Connection,
    events: Connection,
    log_level: int,
) -> None:
    """Entry point of the child process (spawn context)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    child = ChildLink(config, reconnect_after_s, poll_s, commands, events)
    child.event(Hello(time.monotonic()))
    signal.signal(signal.SIGTERM, lambda *_: child.stop.set())
    root = logging.getLogger()
    root.handlers[:] = [PipeLogHandler(child)]
    root.setLevel(log_level)
    code = 0
    try:
        child.run()
    except BaseException as exc:  # noqa: BLE001 - logged to the parent, then the child ends
        log.exception("robot link child failed: %s", exc)
        code = 1
    os._exit(code)  # skip finalisers: ur_rtde objects kept alive on purpose must not be destroyed
