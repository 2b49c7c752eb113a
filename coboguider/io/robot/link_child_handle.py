"""The parent's handle on one link child process: start it, send it commands, watch it, reap it.

Used by the receiver thread of :class:`~coboguider.io.robot.link_process.RobotLinkProcess` (the
only user of the child's ``Process`` object) and, for :meth:`LinkChildHandle.send`, by the
threads that send commands. Times are ``time.monotonic()`` seconds.
"""

from __future__ import annotations

import logging
import math
import select
import signal
import threading
import time
from multiprocessing.connection import Connection
from multiprocessing.context import SpawnContext
from multiprocessing.process import BaseProcess

from coboguider.io.robot.link_child import child_main
from coboguider.io.robot.link_config import URLinkConfig
from coboguider.io.robot.link_messages import Close, Command

log = logging.getLogger(__name__)

START_UP_S = 20.0
"""Longest a new child may take to send its first message before it counts as frozen, s: a
fresh interpreter importing numpy and ur_rtde takes about a second on an idle machine and
several on a busy one; until then the link is down (the monitor STOPs), so waiting is safe."""
CLOSE_GRACE_S = 2.0
"""Time a closing child has beyond its disconnect deadline to exit before it is killed, s."""


class LinkChildHandle:
    """One child process and the parent's ends of its pipes.

    Attributes:
        proc: the child process.
        commands: the parent's end of the command pipe (parent to child).
        events: the parent's end of the event pipe (child to parent).
        spawned_t: when the child was started, s.
        last_message_t: when the child's newest message arrived (``spawned_t`` before the first), s.
        heard: True once the child sent its first message (it has started).
        unanswered: commands sent to this child and not answered yet.
        close_deadline_t: when a closing child must have exited, s; None until it is asked to close.
    """

    def __init__(self, proc: BaseProcess, commands: Connection, events: Connection, spawned_t: float) -> None:
        self.proc, self.commands, self.events = proc, commands, events
        self.spawned_t = self.last_message_t = spawned_t
        self.heard = False
        self.unanswered = 0
        self.close_deadline_t: float | None = None
        self._send_lock = threading.Lock()

    @classmethod
    def start(cls, ctx: SpawnContext, config: URLinkConfig, reconnect_after_s: float, poll_s: float) -> LinkChildHandle:
        """Start a child (:func:`~coboguider.io.robot.link_child.child_main`) for ``config``; its log
        records come at the parent's root level, never below INFO."""
        cmd_rx, cmd_tx = ctx.Pipe(duplex=False)
        evt_rx, evt_tx = ctx.Pipe(duplex=False)
        level = max(logging.INFO, logging.getLogger().getEffectiveLevel())
        proc = ctx.Process(
            target=child_main,
            name="robot-link",
            args=(config, reconnect_after_s, poll_s, cmd_rx, evt_tx, level),
            daemon=True,
        )
        spawned_t = time.monotonic()
        proc.start()
        cmd_rx.close()  # the child holds these now: its exit closes the pipe
        evt_tx.close()
        log.info("robot link child started (pid %d, host %s)", proc.pid, config.robot.host)
        return cls(proc, cmd_tx, evt_rx, spawned_t)

    @property
    def pid(self) -> int | None:
        """The child's process id (None only before ``proc.start()``)."""
        return self.proc.pid

    def send(self, msg: Command, timeout_s: float) -> bool:
        """Send one command; False if another send held the pipe for ``timeout_s`` or the child is gone."""
        if not self._send_lock.acquire(timeout=max(timeout_s, 0.0)):
            return False
        try:
            self.commands.send(msg)
            return True
        except (OSError, ValueError):  # the child is gone
            return False
        finally:
            self._send_lock.release()

    def send_now(self, msg: Command) -> bool:
        """Send one small command only if that cannot block: no other send holds the pipe and the
        pipe has room; False otherwise, or if the child is gone."""
        if not self._send_lock.acquire(blocking=False):
            return False
        try:
            if not select.select([], [self.commands], [], 0.0)[1]:
                return False
            self.commands.send(msg)
            return True
        except (OSError, ValueError):  # the child is gone
            return False
        finally:
            self._send_lock.release()

    def check(self, now: float, closing: bool, hang_limit_s: float, config: URLinkConfig) -> None:
        """Periodic: ask a closing child to close; kill one that overran its close deadline, or that
        sent nothing for ``hang_limit_s`` (:data:`START_UP_S` before its first message: frozen)."""
        if closing and self.close_deadline_t is None:
            self.close_deadline_t = now + config.disconnect_deadline_s + CLOSE_GRACE_S
            self.send(Close(), config.robot.call_deadline_s)
        if self.close_deadline_t is not None and now > self.close_deadline_t:
            log.error("robot link child (pid %s) did not exit in time after close: killing it", self.pid)
            self.proc.kill()
            self.close_deadline_t = math.inf
        elif (
            now - self.last_message_t > (limit_s := hang_limit_s if self.heard else START_UP_S)
            and self.close_deadline_t is None
        ):
            log.error(
                "robot link child (pid %s) sent nothing for %.1f s > %.1f s (frozen): killing it",
                self.pid,
                now - self.last_message_t,
                limit_s,
            )
            self.proc.kill()
            self.last_message_t = math.inf

    def kill(self) -> None:
        """SIGKILL the child."""
        self.proc.kill()

    def reap(self) -> str:
        """Wait for the child's exit (kill it if its pipe closed but it lingers), close the pipes;
        why it ended."""
        self.proc.join(1.0)
        if self.proc.exitcode is None:
            self.proc.kill()
            self.proc.join()
        code = self.proc.exitcode
        self.commands.close()
        self.events.close()
        if code is not None and code < 0:  # not None: joined without a timeout
            return f"killed by {signal.Signals(-code).name}"
        return f"exit code {code}"
