"""The robot link in a child process: ur_rtde's blocking, GIL-holding calls freeze only the child.

ur_rtde's pybind11 constructors hold the GIL while they block (``RTDEControlInterface``
uploads its ~42 kB script and waits: about a second), so ``URRobot.connect()`` or
``reconnect()`` inside the monitor's process freezes every thread of it: the monitor loop,
the mocap receiver, the bracelet writer, the recorder. :class:`RobotLinkProcess` runs the
:class:`~coboguider.io.robot.ur_robot.URRobot` in a child process (multiprocessing, spawn context) and
gives the parent the same small API::

    link = RobotLinkProcess(URLinkConfig(host="127.0.0.1", reaction="safeguard_output"))
    if link.connect():              # child started and reported its first connection result
        state = link.wait(0.1)      # next new RobotState, or None after 0.1 s
        if not link.is_alive():
            link.stop()             # forwarded to the child; returns within its deadline
    link.close()

Child (:mod:`coboguider.io.robot.link_child`). It owns the URRobot, sends each new sample to
the parent, reconnects a dead link itself, and runs the parent's commands, each with URRobot's
own deadlines; a command that has not started :data:`START_MARGIN_S` after the parent sent it is
dropped, never executed late. Its log records go to the parent's loggers of the same names,
prefixed ``robot link child <pid>:`` (at the parent's root level when the child started, never
below INFO).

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
import multiprocessing
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import wait as wait_ready

import numpy as np
from numpy.typing import ArrayLike

from coboguider.core.state import RobotState
from coboguider.io.robot.link_child_handle import START_UP_S, LinkChildHandle
from coboguider.io.robot.link_config import URLinkConfig
from coboguider.io.robot.link_messages import (
    HEARTBEAT,
    SAMPLE_TAG,
    Beat,
    Call,
    Connected,
    Hello,
    LinkChange,
    LogLine,
    Reply,
    unpack_event,
    unpack_sample,
)
from coboguider.io.robot.link_samples import SampleStore
from coboguider.io.robot.status import RobotStatus

log = logging.getLogger(__name__)

START_MARGIN_S = 0.1
"""A command must start in the child within this time after the parent sent it, s."""
REPLY_MARGIN_S = 0.05
"""Time allowed for a command's answer to travel back to the parent, s."""
STATUS_ALLOWANCE_S = 0.05
"""Time allowed for ``status()`` in the child (it only copies the newest package), s."""
RELEASE_CALLS = {"safeguard_output": 2, "pause": 5, "protective_stop": 6, "slider": 1, "stop_j": 1, "speed_stop": 1}
"""Call deadlines a release may take in the child: the command, then each wait for the controller
to read back (output high; safety NORMAL, programState, play, PLAYING; the unlock first)."""
MAX_UNANSWERED = 16
"""Commands sent but not answered (a frozen child) beyond which new ones are refused."""
RESPAWN_BACKOFF_S = (0.2, 5.0)
"""Parent's respawn backoff: first, longest, s."""
WATCH_PERIOD_S = 0.02
"""Longest the parent's receiver thread sleeps between checks of the child, s."""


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
        overflowed: samples dropped because nobody called ``wait_all`` for
            :data:`~coboguider.io.robot.link_samples.UNREAD_SAMPLES`.
    """

    samples: int = 0
    reconnects: int = 0
    respawns: int = 0
    child_pid: int | None = None
    latencies_s: list[float] = field(default_factory=list)
    unread: int = 0
    overflowed: int = 0


class _Reply:
    """The answer to one command, filled by the receiver thread."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.ok = False
        self.result: object = None


class RobotLinkProcess:
    """A :class:`~coboguider.io.robot.ur_robot.URRobot` in a child process, with the same small API.

    Args:
        config: the robot link settings (``stale_limit_s`` also bounds :meth:`is_alive`).
        reconnect_after_s: the child reconnects when no new sample came for this long, s.
        poll_s: the child's pause between two ``read()`` calls, s.
        connect_budget_s: longest :meth:`connect` waits for the child's first connection result,
            and deadline of :meth:`reconnect`, s (default: ``START_UP_S`` to start Python + 6
            connect deadlines: three probes and three constructors; a controller that refuses
            answers long before).
        hang_limit_s: a child silent (no sample, no heartbeat) for this long once it has
            started is killed, s (default: 3 connect deadlines + 1 s; a constructor holds the
            child's GIL ~1 s). Before its first message a child has
            :data:`~coboguider.io.robot.link_child_handle.START_UP_S`.
        keep_latencies: how many of the newest per-sample latencies :meth:`stats` returns.
    """

    def __init__(
        self,
        config: URLinkConfig = URLinkConfig(),
        *,
        reconnect_after_s: float = 2.0,
        poll_s: float = 0.0002,
        connect_budget_s: float | None = None,
        hang_limit_s: float | None = None,
        keep_latencies: int = 10_000,
    ) -> None:
        self.config, self.reconnect_after_s, self.poll_s = config, reconnect_after_s, poll_s
        self.connect_budget_s = (
            START_UP_S + 6 * config.connect_deadline_s if connect_budget_s is None else connect_budget_s
        )
        self.hang_limit_s = 3 * config.connect_deadline_s + 1.0 if hang_limit_s is None else hang_limit_s
        self._ctx = multiprocessing.get_context("spawn")
        self._cond = threading.Condition()
        self._child: LinkChildHandle | None = None
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()
        self._refused = ""
        self._samples = SampleStore(config.stale_limit_s, keep_latencies)
        self._results = 0
        self._link_up = False
        self._ids = itertools.count(1)
        self._pending: dict[int, _Reply] = {}
        self._stats = LinkStats()

    # -- life cycle
    def start(self) -> bool:
        """Start the child; True once it reports a connected link, False (logged) if it reports a
        failure or nothing within ``connect_budget_s``. The child keeps retrying either way."""
        with self._cond:
            if self._thread is None:
                self._child = child = self._spawn()
                self._thread = threading.Thread(target=self._watch, args=(child,), name="robot-link-rx", daemon=True)
                self._thread.start()
            ok = self._cond.wait_for(
                lambda: self._results > 0 or self._refused or self._closing.is_set(), self.connect_budget_s
            )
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
        self._samples.close()

    def __enter__(self) -> RobotLinkProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _spawn(self) -> LinkChildHandle:
        child = LinkChildHandle.start(self._ctx, self.config, self.reconnect_after_s, self.poll_s)
        self._stats.child_pid = child.pid
        return child

    # -- receiver thread: the only user of the child's Process object
    def _watch(self, child: LinkChildHandle) -> None:
        backoff_s, next_check = RESPAWN_BACKOFF_S[0], 0.0
        while True:
            ready = wait_ready([child.events, child.proc.sentinel], WATCH_PERIOD_S)
            now = time.monotonic()
            if now >= next_check:
                child.check(now, self._closing.is_set(), self.hang_limit_s, self.config)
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
            why = child.reap()
            self._stats.child_pid = None
            if self._closing.is_set():
                log.info("robot link child (pid %s) closed: %s", child.pid, why)
                return
            self._lost(child, why)
            if self._refused or self._closing.wait(backoff_s):
                return
            log.warning("robot link: starting a new child (after %.1f s)", backoff_s)
            backoff_s = min(2 * backoff_s, RESPAWN_BACKOFF_S[1])
            child = self._child = self._spawn()
            self._stats.respawns += 1

    def _lost(self, child: LinkChildHandle, why: str) -> None:
        log.error("robot link child (pid %s) died (%s): no robot samples until a new child connects", child.pid, why)
        self._samples.drop_newest()
        with self._cond:
            self._link_up = False
            for reply in self._pending.values():
                reply.done.set()
            self._cond.notify_all()

    def _handle(self, child: LinkChildHandle, data: bytes, now: float) -> bool:
        """One message from the child; True when it says the link is (back) up."""
        tag = data[:1]
        if tag == SAMPLE_TAG:
            state, controller_ts, status = unpack_sample(data)
            self._samples.put(state, controller_ts, now, status)
            return False
        if tag == HEARTBEAT:
            return False
        event = unpack_event(data)
        if isinstance(event, LogLine):
            logger = logging.getLogger(event.logger)
            if logger.isEnabledFor(event.level):
                logger.log(event.level, "robot link child %s: %s", child.pid, event.message)
        elif isinstance(event, Reply):
            with self._cond:
                child.unanswered -= 1
                reply = self._pending.get(event.call_id)
                if reply is not None:
                    reply.ok, reply.result = event.done, event.result
                    reply.done.set()
        elif isinstance(event, Hello):
            child_t = event.monotonic_s
            if not child.spawned_t <= child_t <= now:
                self._refuse(
                    f"the child's monotonic clock ({child_t:.6f} s) is not the parent's "
                    f"(spawned {child.spawned_t:.6f} s, heard {now:.6f} s): sample times would be wrong"
                )
                child.kill()
        elif isinstance(event, (Connected, LinkChange)):
            up = event.ok if isinstance(event, Connected) else event.up
            with self._cond:
                if isinstance(event, Connected):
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

    # -- samples (see :class:`~coboguider.io.robot.link_samples.SampleStore`)
    @property
    def controller_timestamp_s(self) -> float | None:
        """Controller timestamp of the newest sample returned, s since controller start."""
        return self._samples.controller_timestamp_s

    def read(self) -> RobotState | None:
        """The newest sample not returned before, or None: none new, stale, or no child."""
        return self._samples.read()

    def wait(self, timeout_s: float) -> RobotState | None:
        """Block until a sample not returned before arrives (returned) or ``timeout_s`` passes (None)."""
        return self._samples.wait(timeout_s)

    def wait_all(self, timeout_s: float) -> list[RobotState]:
        """Every sample received since the last call, oldest first (for the recorder: none is
        skipped when the caller is late); blocks until there is one or ``timeout_s`` passes.

        Unlike :meth:`read` it also returns stale samples: their times tell the monitor.
        At most ``UNREAD_SAMPLES`` are kept for a caller that does not come back."""
        return self._samples.wait_all(timeout_s)

    def fileno(self) -> int:
        """A file descriptor that is readable while samples wait for :meth:`take_all`: a loop
        can ``select()`` on it beside its other inputs, with no thread hand-over."""
        return self._samples.fileno()

    def take_all(self) -> list[RobotState]:
        """Every sample received since the last call, oldest first, without blocking (as
        :meth:`wait_all` with no wait); empty when none waits."""
        return self._samples.take_all()

    def is_alive(self, now: float | None = None) -> bool:
        """True while a child runs and its newest sample is at most ``stale_limit_s`` old.

        ``now``: ``time.monotonic()`` seconds (default: the current time).
        """
        now = time.monotonic() if now is None else now
        state = self._samples.newest
        return self._stats.child_pid is not None and state is not None and now - state.t <= self.config.stale_limit_s

    def stats(self) -> LinkStats:
        """Counters and the newest per-sample latencies."""
        counts = self._samples.counts()
        with self._cond:
            s = self._stats
            return LinkStats(
                counts.samples,
                s.reconnects,
                s.respawns,
                s.child_pid,
                counts.latencies_s,
                counts.unread,
                counts.overflowed,
            )

    # -- commands
    def stop(self, mode: str | None = None) -> bool:
        """Send a stop (in the child; see ``URRobot.stop``); True if the controller accepted it in time."""
        mode, cfg = mode or self.config.robot.reaction, self.config
        allowance_s = (
            cfg.robot.pause_deadline_s + cfg.robot.call_deadline_s if mode == "pause" else cfg.robot.call_deadline_s
        )
        return bool(self._call("stop", mode, allowance_s=allowance_s))

    def release(self, mode: str | None = None) -> bool:
        """Undo a stop (in the child; see ``URRobot.release``); True if done in time."""
        mode = mode or self.config.robot.reaction
        return bool(
            self._call("release", mode, allowance_s=RELEASE_CALLS.get(mode, 1) * self.config.robot.call_deadline_s)
        )

    def set_speed_fraction(self, fraction: float) -> bool:
        """Set the speed slider (clamped to [0.01, 1] by the child's URRobot); True if sent in time."""
        return bool(self._call("set_speed_fraction", float(fraction), allowance_s=self.config.robot.call_deadline_s))

    def move_j(self, q_rad: ArrayLike, speed_rad_s: float, accel_rad_s2: float) -> bool:
        """Start an asynchronous joint move in the child (see ``URRobot.move_j``); True if accepted."""
        try:
            args = ([float(x) for x in np.asarray(q_rad, dtype=float).ravel()], float(speed_rad_s), float(accel_rad_s2))
        except (TypeError, ValueError):
            log.error(
                "robot move_j not sent: target %r, speed %r, acceleration %r are not numbers",
                q_rad,
                speed_rad_s,
                accel_rad_s2,
            )
            return False
        return bool(self._call("move_j", *args, allowance_s=self.config.robot.call_deadline_s))

    def beat(self, run: bool) -> bool:
        """Hand one heartbeat of the monitor's loop to the child (``URRobot.beat``: ``run`` False
        while the monitor says STOP); returns at once, False when no child takes it now (none
        runs, or its pipe is full: a frozen child). Nothing is answered: the guard in the cell's
        program is what checks that heartbeats arrive."""
        child = self._child
        if child is None or self._closing.is_set() or self._stats.child_pid is None:
            return False
        return child.send_now(Beat(run))

    def status(self) -> RobotStatus | None:
        """Controller modes from the newest package, asked of the child (a round trip), or None
        (logged) without a live link."""
        status = self._call("status", allowance_s=STATUS_ALLOWANCE_S)
        return status if isinstance(status, RobotStatus) else None

    def newest_status(self, now: float | None = None) -> RobotStatus | None:
        """Controller modes that came with the newest sample (no round trip), or None when that
        sample is older than ``stale_limit_s`` or no child runs. ``now``: ``time.monotonic()``, s."""
        now = time.monotonic() if now is None else now
        return self._samples.newest_status(now) if self._stats.child_pid is not None else None

    def reconnect(self) -> bool:
        """Make the child drop its link and connect afresh (its GIL freeze stays in the child)."""
        return bool(self._call("reconnect", allowance_s=self.connect_budget_s))

    def _call(self, method: str, *args: object, allowance_s: float) -> object:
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
            if not child.send(Call(call_id, method, args, sent_t + START_MARGIN_S), START_MARGIN_S):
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
