"""The robot link in a child process: ur_rtde's blocking, GIL-holding calls freeze only the child.

ur_rtde's pybind11 constructors hold the GIL while they block (``RTDEControlInterface``
uploads its ~42 kB script and waits: about a second), so ``URRobot.connect()`` or
``reconnect()`` inside the monitor's process freezes every thread of it: the monitor loop,
the mocap receiver, the bracelet writer, the recorder. :class:`RobotLinkProcess` runs the
:class:`~coboguider.io.robot.URRobot` in a child process (multiprocessing, spawn context) and
gives the parent the same small API::

    link = RobotLinkProcess(URLinkConfig(host="127.0.0.1", reaction="safeguard_output"))
    if link.connect():              # child started and reported its first connection result
        state = link.wait(0.1)      # next new RobotState, or None after 0.1 s
        if not link.is_alive():
            link.stop()             # forwarded to the child; returns within its deadline
    link.close()

Child. It owns the URRobot, polls ``read()`` every ``poll_s`` and sends each new sample to the
parent (one 161-byte message on a pipe). It reconnects the link itself when ``isConnected()``
is False or no new sample came for ``reconnect_after_s`` (retrying with a backoff of 0.25 s
doubling to 1 s); a shorter staleness is the monitor's business (it STOPs). Commands from the
parent run on a thread of the child, one at a time, each with URRobot's own deadlines; a
command that starts later than :data:`START_MARGIN_S` after the parent sent it is dropped with
a log line, never executed late (a late ``release`` or speed slider 1.0 would not be safe). Its
log records go to the parent's loggers of the same names, prefixed ``robot link child <pid>:``
(at the parent's root level when the child started, never below INFO). It ignores SIGINT (the
parent decides when it ends); ``close()``, SIGTERM or the parent's end of the pipe closing (the
parent died) make it disconnect IO, control and receive (IO first) and exit.

Parent. One thread (``robot-link-rx``) takes the child's messages and watches the child: an exit
(crash, SIGKILL) shows at once through the process sentinel; a child that sends nothing, not
even its 10 Hz heartbeat, for ``hang_limit_s`` (frozen, e.g. inside a constructor whose peer
never answers) is killed. Either way the newest sample is dropped (``read()`` gives None,
``is_alive()`` is False), an ERROR line says why, pending commands fail at once, and a new child
is started after a backoff (0.2 s doubling to 5 s, back to 0.2 s once a child has connected).

Times. ``RobotState.t`` is the child's ``time.monotonic()`` (s) when it first saw the sample.
On Linux ``CLOCK_MONOTONIC`` is one system-wide clock (time since boot, the same for every
process), so this is the parent's ``time.monotonic()`` clock too. Each child checks it when it
starts: its first message carries its monotonic time, which must lie between the parent's
spawn time and that message's receipt; if not, the link is refused for good (logged).

Spawn context: the child imports the parent's main module again, so that module must start
the link only under ``if __name__ == "__main__":`` (a child that fails to start is respawned
with the backoff above). Call :meth:`RobotLinkProcess.close` before exiting: at interpreter
exit multiprocessing only SIGTERMs the child (it then closes cleanly too).
"""

from __future__ import annotations

import itertools
import logging
import math
import multiprocessing
import os
import pickle
import signal
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait as wait_ready
from queue import SimpleQueue
from typing import Any

import numpy as np

from coboguider.io.robot import RobotStatus, URLinkConfig, URRobot
from coboguider.state import RobotState

log = logging.getLogger(__name__)

SAMPLE = struct.Struct("<c20d")
"""Sample message: tag ``b"S"``, t (s, monotonic), controller timestamp (s), q (6, rad), qd (6, rad/s),
actual_TCP_pose (6: m, rad)."""
HEARTBEAT, EVENT = b"H", b"E"
"""Heartbeat message; event message tag (a pickled tuple follows)."""

HEARTBEAT_S = 0.1
"""Period of the child's heartbeat, s."""
START_MARGIN_S = 0.1
"""A command must start in the child within this time after the parent sent it, s."""
REPLY_MARGIN_S = 0.05
"""Time allowed for a command's answer to travel back to the parent, s."""
STATUS_ALLOWANCE_S = 0.05
"""Time allowed for ``status()`` in the child (it only copies the newest package), s."""
MAX_UNANSWERED = 16
"""Commands sent but not answered (a frozen child) beyond which new ones are refused."""
RECONNECT_RETRY_S = (0.25, 1.0)
"""Child's reconnect backoff: first retry after, longest wait between retries, s."""
RESPAWN_BACKOFF_S = (0.2, 5.0)
"""Parent's respawn backoff: first, longest, s."""
START_UP_S = 20.0
"""Longest a new child may take to send its first message before it counts as frozen, s: a
fresh interpreter importing numpy and ur_rtde takes about a second on an idle machine and
several on a busy one; until then the link is down (the monitor STOPs), so waiting is safe."""
EARLY_S = 0.001
"""The child's poll starts this long before the next sample is due, s."""
MAX_PERIOD_S = 0.01
"""Longest sample period the child's poll waits for without polling (CB3: 8 ms), s."""
WATCH_PERIOD_S = 0.02
"""Longest the parent's receiver thread sleeps between checks of the child, s."""


# --- child side ---------------------------------------------------------------------------


class _PipeLogHandler(logging.Handler):
    """Child side: every log record as an event ``("log", logger name, level, message)``."""

    def __init__(self, child: "_ChildLink") -> None:
        super().__init__()
        self.child = child

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
            if record.exc_info:
                msg += "\n" + logging.Formatter().formatException(record.exc_info)
            self.child.event("log", record.name, record.levelno, msg)
        except Exception:  # a log record that cannot be formatted must not end the child
            self.handleError(record)


class _ChildLink:
    """The child process: a URRobot, its poll loop, the command threads, the pipe to the parent."""

    def __init__(self, config: URLinkConfig, reconnect_after_s: float, poll_s: float,
                 commands: Connection, events: Connection) -> None:
        self.config, self.reconnect_after_s, self.poll_s = config, reconnect_after_s, poll_s
        self.commands, self.events = commands, events
        self.robot = URRobot(config)
        self.stop = threading.Event()
        self._send_lock = threading.Lock()
        self._work: SimpleQueue = SimpleQueue()
        self._reconnect_requests: SimpleQueue = SimpleQueue()

    def send(self, data: bytes) -> None:
        with self._send_lock:
            try:
                self.events.send_bytes(data)
            except (OSError, ValueError):  # the parent is gone
                self.stop.set()

    def event(self, *fields: Any) -> None:
        self.send(EVENT + pickle.dumps(fields))

    def _heartbeat(self) -> None:
        while not self.stop.wait(HEARTBEAT_S):
            self.send(HEARTBEAT)

    def _receive_commands(self) -> None:
        while not self.stop.is_set():
            try:
                msg = self.commands.recv()
            except (EOFError, OSError):
                log.warning("robot link child: the parent's end of the pipe closed: closing")
                break
            if msg[0] == "close":
                break
            (self._reconnect_requests if msg[2] == "reconnect" else self._work).put(msg)
        self.stop.set()
        self._work.put(None)

    def _execute_commands(self) -> None:
        while (msg := self._work.get()) is not None:
            self._execute(msg)

    def _execute(self, msg: tuple) -> None:
        _, call_id, method, args, start_by_t = msg
        late_s = time.monotonic() - start_by_t
        if late_s > 0:
            log.error("robot %s reached the link child %.3f s after its start deadline: not executed",
                      method, late_s)
            self.event("reply", call_id, False, None)
            return
        try:
            result = getattr(self.robot, method)(*args)
        except Exception as exc:  # URRobot does not raise; a bug here must not end the link
            log.exception("robot %s failed in the link child: %s", method, exc)
            self.event("reply", call_id, False, None)
            return
        self.event("reply", call_id, True, result)

    def _reconnect(self, why: str) -> bool:
        log.warning("robot link to %s dead (%s): reconnecting", self.config.host, why)
        self.event("link", False, why)
        ok = self.robot.reconnect()
        self.event("link", ok, "reconnected" if ok else "reconnect failed")
        return ok

    def run(self) -> None:
        for target in (self._heartbeat, self._receive_commands, self._execute_commands):
            threading.Thread(target=target, name=target.__name__.strip("_"), daemon=True).start()
        try:
            self.event("connected", self.robot.connect())
            self._poll()
        finally:
            self.robot.close()
            self.event("closed")

    def _poll(self) -> None:
        """Read, send each new sample, reconnect a dead link. After a sample the loop sleeps until
        :data:`EARLY_S` before the next one is due (a wake-up costs ~50 µs of CPU on a VM), then polls
        every ``poll_s``."""
        robot, send, pack = self.robot, self.send, SAMPLE.pack
        last_new = time.monotonic()
        retry_s, next_try = RECONNECT_RETRY_S[0], last_new + RECONNECT_RETRY_S[0]
        period_s, last_ts = math.inf, None  # smallest controller timestamp step seen on this link
        while not self.stop.is_set():
            pause_s = self.poll_s
            if self._serve_reconnect_requests():
                period_s, last_ts = math.inf, None
            state = robot.read()
            if state is not None:
                ts = robot.controller_timestamp_s
                send(pack(b"S", state.t, ts, *state.q, *state.qd, *state.tcp_pose))
                if last_ts is not None and ts > last_ts:
                    period_s = min(period_s, ts - last_ts)
                last_new, last_ts = time.monotonic(), ts
                pause_s = max(pause_s, min(period_s, MAX_PERIOD_S) - EARLY_S)
            else:
                now = time.monotonic()
                why = ("isConnected() is False" if not robot.link_up else
                       f"no new sample for {now - last_new:.3f} s" if now - last_new > self.reconnect_after_s
                       else "")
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
        _, call_id, _, _, _ = self._reconnect_requests.get()
        self.event("reply", call_id, True, self._reconnect("reconnect requested by the parent"))
        return True


def _child_main(config: URLinkConfig, reconnect_after_s: float, poll_s: float,
                commands: Connection, events: Connection, log_level: int) -> None:
    """Entry point of the child process (spawn context)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    child = _ChildLink(config, reconnect_after_s, poll_s, commands, events)
    child.event("hello", time.monotonic())
    signal.signal(signal.SIGTERM, lambda *_: child.stop.set())
    root = logging.getLogger()
    root.handlers[:] = [_PipeLogHandler(child)]
    root.setLevel(log_level)
    code = 0
    try:
        child.run()
    except BaseException as exc:  # noqa: BLE001 - logged to the parent, then the child ends
        log.exception("robot link child failed: %s", exc)
        code = 1
    os._exit(code)  # skip finalisers: ur_rtde objects kept alive on purpose must not be destroyed


# --- parent side --------------------------------------------------------------------------


UNREAD_SAMPLES = 10_000
"""Samples kept for :meth:`RobotLinkProcess.wait_all` (20 s at 500 Hz)."""


@dataclass
class LinkStats:
    """What the process link did.

    Attributes:
        samples: samples received from the child.
        reconnects: links the child re-established.
        respawns: children started after one died or froze.
        child_pid: pid of the current child, None while none runs.
        latencies_s: for the newest samples, parent receipt - ``RobotState.t`` (the child's first
            sight of the sample), s.
        unread: samples waiting for :meth:`RobotLinkProcess.wait_all`.
        overflowed: samples dropped because nobody called ``wait_all`` for ``UNREAD_SAMPLES``.
    """

    samples: int = 0
    reconnects: int = 0
    respawns: int = 0
    child_pid: int | None = None
    latencies_s: list[float] = field(default_factory=list)
    unread: int = 0
    overflowed: int = 0


class _Reply:
    def __init__(self) -> None:
        self.done = threading.Event()
        self.ok, self.result = False, None


class _Child:
    """One child process and the parent's ends of its pipes."""

    def __init__(self, proc: multiprocessing.process.BaseProcess, commands: Connection, events: Connection,
                 spawned_t: float) -> None:
        self.proc, self.commands, self.events = proc, commands, events
        self.spawned_t = self.last_message_t = spawned_t
        self.heard = False
        """True once the child sent its first message (it has started)."""
        self.unanswered = 0
        self.close_deadline_t: float | None = None


class RobotLinkProcess:
    """A :class:`~coboguider.io.robot.URRobot` in a child process, with the same small API.

    Args:
        config: the robot link settings (``stale_limit_s`` also bounds :meth:`is_alive`).
        reconnect_after_s: the child reconnects when no new sample came for this long, s.
        poll_s: the child's pause between two ``read()`` calls, s.
        connect_budget_s: longest :meth:`connect` waits for the child's first connection result,
            and deadline of :meth:`reconnect`, s (default: :data:`START_UP_S` to start Python + 6
            connect deadlines: three probes and three constructors; a controller that refuses
            answers long before).
        hang_limit_s: a child silent (no sample, no heartbeat) for this long once it has
            started is killed, s (default: 3 connect deadlines + 1 s; a constructor holds the
            child's GIL ~1 s). Before its first message a child has :data:`START_UP_S`.
        keep_latencies: how many of the newest per-sample latencies :meth:`stats` returns.
    """

    def __init__(self, config: URLinkConfig = URLinkConfig(), *, reconnect_after_s: float = 2.0,
                 poll_s: float = 0.0002, connect_budget_s: float | None = None,
                 hang_limit_s: float | None = None, keep_latencies: int = 10_000) -> None:
        self.config, self.reconnect_after_s, self.poll_s = config, reconnect_after_s, poll_s
        self.connect_budget_s = START_UP_S + 6 * config.connect_deadline_s if connect_budget_s is None else connect_budget_s
        self.hang_limit_s = 3 * config.connect_deadline_s + 1.0 if hang_limit_s is None else hang_limit_s
        self._ctx = multiprocessing.get_context("spawn")
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._child: _Child | None = None
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()
        self._refused = ""
        self._newest: RobotState | None = None
        self._newest_ts: float | None = None
        self._fresh = False
        self._unread: deque[tuple[RobotState, float]] = deque(maxlen=UNREAD_SAMPLES)
        self._ready_r, self._ready_w = os.pipe()  # readable while unread samples wait (for select)
        os.set_blocking(self._ready_r, False)
        os.set_blocking(self._ready_w, False)
        self._overflowed = 0
        self._stale_logged = False
        self._controller_ts: float | None = None
        self._results = 0
        self._link_up = False
        self._ids = itertools.count(1)
        self._pending: dict[int, _Reply] = {}
        self._latencies: deque[float] = deque(maxlen=keep_latencies)
        self._stats = LinkStats()

    # -- life cycle
    def start(self) -> bool:
        """Start the child; True once it reports a connected link, False (logged) if it reports a
        failure or nothing within ``connect_budget_s``. The child keeps retrying either way."""
        with self._cond:
            if self._thread is None:
                self._child = self._spawn()
                self._thread = threading.Thread(target=self._watch, name="robot-link-rx", daemon=True)
                self._thread.start()
            ok = self._cond.wait_for(lambda: self._results > 0 or self._refused or self._closing.is_set(),
                                     self.connect_budget_s)
            if not ok:
                log.error("robot link child gave no connection result within %.1f s", self.connect_budget_s)
            return self._link_up

    connect = start

    def close(self) -> None:
        """Ask the child to disconnect (IO first) and exit; kill it if it has not exited in time."""
        self._closing.set()
        with self._cond:
            self._cond.notify_all()  # a start() still waiting for the first result gives up
        thread = self._thread
        if thread is not None:
            thread.join(self.config.disconnect_deadline_s + 5.0)
            if thread.is_alive():
                log.error("robot link receiver thread did not end")
                return  # it may still signal on the pipe
        for fd in (self._ready_r, self._ready_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._ready_r = self._ready_w = -1

    def __enter__(self) -> "RobotLinkProcess":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _spawn(self) -> _Child:
        cmd_rx, cmd_tx = self._ctx.Pipe(duplex=False)
        evt_rx, evt_tx = self._ctx.Pipe(duplex=False)
        level = max(logging.INFO, logging.getLogger().getEffectiveLevel())
        proc = self._ctx.Process(target=_child_main, name="robot-link",
                                 args=(self.config, self.reconnect_after_s, self.poll_s, cmd_rx, evt_tx, level),
                                 daemon=True)
        spawned_t = time.monotonic()
        proc.start()
        cmd_rx.close()  # the child holds these now: its exit closes the pipe
        evt_tx.close()
        self._stats.child_pid = proc.pid
        log.info("robot link child started (pid %d, host %s)", proc.pid, self.config.host)
        return _Child(proc, cmd_tx, evt_rx, spawned_t)

    # -- receiver thread: the only user of the child's Process object
    def _watch(self) -> None:
        backoff_s = RESPAWN_BACKOFF_S[0]
        child, next_check = self._child, 0.0
        while True:
            ready = wait_ready([child.events, child.proc.sentinel], WATCH_PERIOD_S)
            now = time.monotonic()
            if now >= next_check:
                self._check(child, now)
                next_check = now + WATCH_PERIOD_S
            if child.events in ready:
                try:
                    data = child.events.recv_bytes()
                except (EOFError, OSError):
                    data = None
                if data is not None:
                    child.last_message_t, child.heard = now, True
                    if self._handle(child, data, now):
                        backoff_s = RESPAWN_BACKOFF_S[0]
                    continue
            elif child.proc.sentinel not in ready:
                continue
            why = self._reap(child)
            if self._closing.is_set():
                log.info("robot link child (pid %d) closed: %s", child.proc.pid, why)
                return
            self._lost(child, why)
            if self._refused or self._closing.wait(backoff_s):
                return
            log.warning("robot link: starting a new child (after %.1f s)", backoff_s)
            backoff_s = min(2 * backoff_s, RESPAWN_BACKOFF_S[1])
            child = self._child = self._spawn()
            self._stats.respawns += 1

    def _check(self, child: _Child, now: float) -> None:
        """Periodic: start closing, kill a child that overran its close deadline or froze."""
        if self._closing.is_set() and child.close_deadline_t is None:
            child.close_deadline_t = now + self.config.disconnect_deadline_s + 2.0
            self._send(child, ("close",), self.config.call_deadline_s)
        if child.close_deadline_t is not None and now > child.close_deadline_t:
            log.error("robot link child (pid %d) did not exit in time after close: killing it", child.proc.pid)
            child.proc.kill()
            child.close_deadline_t = math.inf
        elif now - child.last_message_t > (limit_s := self.hang_limit_s if child.heard else START_UP_S) \
                and child.close_deadline_t is None:
            log.error("robot link child (pid %d) sent nothing for %.1f s > %.1f s (frozen): killing it",
                      child.proc.pid, now - child.last_message_t, limit_s)
            child.proc.kill()
            child.last_message_t = math.inf

    def _reap(self, child: _Child) -> str:
        """Wait for the child's exit (kill it if its pipe closed but it lingers); why it ended."""
        child.proc.join(1.0)
        if child.proc.exitcode is None:
            child.proc.kill()
            child.proc.join()
        code = child.proc.exitcode
        child.commands.close()
        child.events.close()
        self._stats.child_pid = None
        if code < 0:
            return f"killed by {signal.Signals(-code).name}"
        return f"exit code {code}"

    def _lost(self, child: _Child, why: str) -> None:
        log.error("robot link child (pid %d) died (%s): no robot samples until a new child connects",
                  child.proc.pid, why)
        with self._cond:
            self._newest, self._fresh, self._link_up = None, False, False
            for reply in self._pending.values():
                reply.done.set()
            self._cond.notify_all()

    def _handle(self, child: _Child, data: bytes, now: float) -> bool:
        """One message from the child; True when it says the link is (back) up."""
        tag = data[:1]
        if tag == b"S":
            t, ts = SAMPLE.unpack_from(data)[1:3]
            values = np.frombuffer(data, dtype="<f8", count=18, offset=17)
            state = RobotState(t=t, q=values[:6].copy(), qd=values[6:12].copy(), tcp_pose=values[12:].copy())
            with self._cond:
                self._newest, self._newest_ts, self._fresh = state, ts, True
                if len(self._unread) == self._unread.maxlen:
                    self._overflowed += 1
                elif not self._unread:
                    os.write(self._ready_w, b"s")  # one byte per batch: the taker drains it with the batch
                self._unread.append((state, ts))
                self._stats.samples += 1
                self._latencies.append(now - t)
                self._cond.notify_all()
            return False
        if tag == HEARTBEAT:
            return False
        kind, *fields = pickle.loads(data[1:])
        if kind == "log":
            name, level, msg = fields
            logger = logging.getLogger(name)
            if logger.isEnabledFor(level):
                logger.log(level, "robot link child %d: %s", child.proc.pid, msg)
        elif kind == "reply":
            call_id, ok, result = fields
            with self._cond:
                child.unanswered -= 1
                reply = self._pending.get(call_id)
                if reply is not None:
                    reply.ok, reply.result = ok, result
                    reply.done.set()
        elif kind == "hello":
            (child_t,) = fields
            if not child.spawned_t <= child_t <= now:
                self._refuse(f"the child's monotonic clock ({child_t:.6f} s) is not the parent's "
                             f"(spawned {child.spawned_t:.6f} s, heard {now:.6f} s): sample times would be wrong")
                child.proc.kill()
        elif kind in ("connected", "link"):
            up = fields[0]
            with self._cond:
                if kind == "connected":
                    self._results += 1
                elif up:
                    self._stats.reconnects += 1
                self._link_up = up
                self._cond.notify_all()
            return up
        return False

    def _refuse(self, why: str) -> None:
        log.error("robot link refused for good: %s", why)
        with self._cond:
            self._refused = why
            self._cond.notify_all()

    # -- samples
    @property
    def controller_timestamp_s(self) -> float | None:
        """Controller timestamp of the newest sample returned, s since controller start."""
        return self._controller_ts

    def _take(self, now: float) -> RobotState | None:
        """Under the lock: the newest sample not yet returned, unless stale (logged once)."""
        state = self._newest
        if state is None or not self._fresh:
            return None
        age_s = now - state.t
        if age_s > self.config.stale_limit_s:
            if not self._stale_logged:
                log.warning("robot read: newest sample %.3f s old > %.3f s", age_s, self.config.stale_limit_s)
                self._stale_logged = True
            return None
        if self._stale_logged:
            log.info("robot read: samples flowing again")
            self._stale_logged = False
        self._fresh = False
        self._controller_ts = self._newest_ts
        return state

    def read(self) -> RobotState | None:
        """The newest sample not returned before, or None: none new, stale, or no child."""
        with self._cond:
            return self._take(time.monotonic())

    def wait(self, timeout_s: float) -> RobotState | None:
        """Block until a sample not returned before arrives (returned) or ``timeout_s`` passes (None)."""
        end = time.monotonic() + timeout_s
        with self._cond:
            while True:
                now = time.monotonic()
                state = self._take(now)
                if state is not None or now >= end:
                    return state
                self._cond.wait(end - now)

    def wait_all(self, timeout_s: float) -> list[RobotState]:
        """Every sample received since the last call, oldest first (for the recorder: none is
        skipped when the caller is late); blocks until there is one or ``timeout_s`` passes.

        Unlike :meth:`read` it also returns stale samples: their times tell the monitor.
        At most ``UNREAD_SAMPLES`` are kept for a caller that does not come back."""
        end = time.monotonic() + timeout_s
        with self._cond:
            while not self._unread:
                now = time.monotonic()
                if now >= end:
                    return []
                self._cond.wait(end - now)
            return self._take_unread()

    def fileno(self) -> int:
        """A file descriptor that is readable while samples wait for :meth:`take_all`: a loop
        can ``select()`` on it beside its other inputs, with no thread hand-over."""
        return self._ready_r

    def take_all(self) -> list[RobotState]:
        """Every sample received since the last call, oldest first, without blocking (as
        :meth:`wait_all` with no wait); empty when none waits."""
        with self._cond:
            return self._take_unread() if self._unread else []

    def _take_unread(self) -> list[RobotState]:
        """Under the lock, samples waiting: take them all and clear the ready signal."""
        try:
            os.read(self._ready_r, 4096)
        except BlockingIOError:
            pass
        samples = list(self._unread)
        self._unread.clear()
        self._fresh = False
        self._controller_ts = samples[-1][1]
        return [state for state, _ in samples]

    def is_alive(self, now: float | None = None) -> bool:
        """True while a child runs and its newest sample is at most ``stale_limit_s`` old.

        ``now``: ``time.monotonic()`` seconds (default: the current time).
        """
        now = time.monotonic() if now is None else now
        state = self._newest
        return self._stats.child_pid is not None and state is not None and now - state.t <= self.config.stale_limit_s

    def stats(self) -> LinkStats:
        """Counters and the newest per-sample latencies."""
        with self._cond:
            s = self._stats
            return LinkStats(s.samples, s.reconnects, s.respawns, s.child_pid, list(self._latencies),
                             len(self._unread), self._overflowed)

    # -- commands
    def stop(self, mode: str | None = None) -> bool:
        """Send a stop (in the child; see ``URRobot.stop``); True if the controller accepted it in time."""
        return bool(self._call("stop", mode, allowance_s=self._allowance(mode)))

    def release(self, mode: str | None = None) -> bool:
        """Undo a stop (in the child; see ``URRobot.release``); True if done in time."""
        return bool(self._call("release", mode, allowance_s=self._allowance(mode)))

    def _allowance(self, mode: str | None) -> float:
        """Time a stop or release may take in the child, s: dashboard releases ask twice."""
        return (3 if (mode or self.config.reaction) in ("pause", "protective_stop") else 1) * self.config.call_deadline_s

    def set_speed_fraction(self, fraction: float) -> bool:
        """Set the speed slider (clamped to [0.01, 1] by the child's URRobot); True if sent in time."""
        return bool(self._call("set_speed_fraction", float(fraction), allowance_s=self.config.call_deadline_s))

    def move_j(self, q_rad, speed_rad_s: float, accel_rad_s2: float) -> bool:
        """Start an asynchronous joint move in the child (see ``URRobot.move_j``); True if accepted."""
        try:
            args = ([float(x) for x in np.asarray(q_rad, dtype=float).ravel()], float(speed_rad_s), float(accel_rad_s2))
        except (TypeError, ValueError):
            log.error("robot move_j not sent: target %r, speed %r, acceleration %r are not numbers",
                      q_rad, speed_rad_s, accel_rad_s2)
            return False
        return bool(self._call("move_j", *args, allowance_s=self.config.call_deadline_s))

    def status(self) -> RobotStatus | None:
        """Controller modes from the newest package, or None (logged) without a live link."""
        return self._call("status", allowance_s=STATUS_ALLOWANCE_S)

    def reconnect(self) -> bool:
        """Make the child drop its link and connect afresh (its GIL freeze stays in the child)."""
        return bool(self._call("reconnect", allowance_s=self.connect_budget_s))

    def _send(self, child: _Child, msg: tuple, timeout_s: float) -> bool:
        if not self._send_lock.acquire(timeout=max(timeout_s, 0.0)):
            return False
        try:
            child.commands.send(msg)
            return True
        except (OSError, ValueError):  # the child is gone
            return False
        finally:
            self._send_lock.release()

    def _call(self, method: str, *args: Any, allowance_s: float) -> Any:
        """Run ``URRobot.method(*args)`` in the child; its result, or None (logged) if there was
        none within START_MARGIN_S + ``allowance_s`` + REPLY_MARGIN_S."""
        sent_t = time.monotonic()
        deadline_t = sent_t + START_MARGIN_S + allowance_s + REPLY_MARGIN_S
        reply = _Reply()
        with self._cond:
            child = self._child
            if child is None or self._closing.is_set() or self._stats.child_pid is None:
                log.error("robot %s not sent: no robot link child running", method)
                return None
            if child.unanswered >= MAX_UNANSWERED:
                log.error("robot %s not sent: %d earlier commands unanswered (child frozen?)", method, child.unanswered)
                return None
            call_id = next(self._ids)
            self._pending[call_id] = reply
            child.unanswered += 1
        try:
            if not self._send(child, ("call", call_id, method, args, sent_t + START_MARGIN_S), START_MARGIN_S):
                log.error("robot %s could not be sent to the link child", method)
                with self._cond:
                    child.unanswered -= 1
                return None
            if not reply.done.wait(max(0.0, deadline_t - time.monotonic())):
                log.error("robot %s: no answer from the link child within %.3f s", method, deadline_t - sent_t)
                return None
        finally:
            with self._cond:
                self._pending.pop(call_id, None)
        if not reply.ok:
            log.error("robot %s: not done by the link child (see its log)", method)
            return None
        return reply.result
