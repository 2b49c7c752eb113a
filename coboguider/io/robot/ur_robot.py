"""UR10 link over ur_rtde: read joint state, watch the link, stop the robot.

``URRobot`` wraps ``RTDEReceiveInterface`` (always), ``RTDEIOInterface`` (unless the reaction
is ``"observe"``) and ``RTDEControlInterface`` (only for the script reactions) behind a small
API in the spirit of ur_rtde's own::

    robot = URRobot(URLinkConfig(host="127.0.0.1", reaction="safeguard_output"))
    if robot.connect():
        state = robot.read()          # RobotState or None (logged why)
        if not robot.is_alive():
            robot.stop()              # the configured reaction (or stop("pause")...)
        robot.release()               # undo it when the level leaves STOP
        robot.close()

Reactions: :mod:`coboguider.io.robot.link_config` says what each sends.

Deadlines. ur_rtde calls can block for minutes on a dead link, so every blocking
call (constructors, ``disconnect``, ``stopJ``, ``speedStop``, ``triggerProtectiveStop``,
``setSpeedSlider``, ``setStandardDigitalOut``, the asynchronous ``moveJ``) runs on its own
worker thread and is abandoned, with a log line, after its deadline; dashboard commands use
socket timeouts. The pybind11 constructors hold the GIL while they block (the caller's thread
cannot even run), so before them the controller is checked and probed in plain Python with
socket timeouts (:mod:`coboguider.io.robot.probes`: its model and RTDE version, the dashboard, the
script port). A peer that accepts TCP but never answers fails the probe within its deadline. Getters
(``getTimestamp``, ``getActualQ``, ``isConnected``...) only copy the last received
package and are called directly.

Times. ``RobotState.t`` is ``time.monotonic()`` (s) when this link first saw the
sample (its controller ``timestamp`` advanced, in ``read()`` or ``is_alive()``);
``read()`` refuses a sample first seen more than ``stale_limit_s`` ago. The controller's own
timestamp (s since controller start) is ``URRobot.controller_timestamp_s``.

Interfaces whose peer died before they were disconnected are never destroyed:
ur_rtde's ``RTDEIOInterface`` destructor then aborts the process (SIGABRT), so
such objects (and any object still blocked in a call) are kept alive for the
life of the process, with a warning.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from coboguider.core.state import RobotState
from coboguider.core.ur_models import MIN_SPEED_FRACTION
from coboguider.io.robot.deadline_calls import Guarded, keep_forever, run_with_deadline
from coboguider.io.robot.guard import GUARD_TRIPPED, heartbeat_value, next_count
from coboguider.io.robot.link_config import URLinkConfig
from coboguider.io.robot.probes import Expected, dashboard_command, preflight, probe_dashboard, probe_script_port
from coboguider.io.robot.status import RobotStatus
from coboguider.io.robot.ur_protocol import (
    DASHBOARD_DONE,
    PROGRAM_STATE_PAUSED,
    PROGRAM_STATE_PLAYING,
    RUNTIME_PLAYING,
    SAFETY_NORMAL,
)

log = logging.getLogger(__name__)

RECEIVE_FIELDS = (
    "timestamp",
    "actual_q",
    "actual_qd",
    "actual_TCP_pose",
    "robot_mode",
    "safety_mode",
    "safety_status_bits",
    "runtime_state",
    "speed_scaling",
    "target_speed_fraction",
    "actual_digital_output_bits",
)
"""The RTDE output fields the receive interface asks for (ur_rtde's ``variables`` list): the joint
state and TCP pose, and what a stop is confirmed on (:mod:`~coboguider.io.robot.stop_evidence`)."""
SETTLE_POLL_S = 0.004
"""How often a release polls the controller's state while it waits for it to settle, s."""


class URRobot:
    """The UR10 seen through ur_rtde, with deadlines and fail-safe reads."""

    def __init__(self, config: URLinkConfig = URLinkConfig()) -> None:
        self.config = config
        self._receive: Guarded | None = None
        self._control: Guarded | None = None
        self._io: Guarded | None = None
        self._latest_ts: float | None = None
        self._progress_t = -math.inf
        self._read_ts: float | None = None
        self._last_reason = self._last_kind = ""
        self._paused_by_us = False
        self._io_lock = threading.Lock()  # one IO call at a time: commands and heartbeats
        self._beats = 0  # the heartbeat counter last written
        self._wave = False  # the heartbeat output's level last written
        self._abandoned = False

    @property
    def controller_timestamp_s(self) -> float | None:
        """Controller timestamp of the newest sample seen, s since controller start."""
        return self._latest_ts

    @property
    def connected(self) -> bool:
        """True when the interfaces exist (says nothing about the link's health: see :meth:`is_alive`)."""
        return self._receive is not None

    @property
    def link_up(self) -> bool:
        """True while the receive interface exists and ur_rtde reports its socket open (``isConnected()``;
        a silent peer still counts as up for 2.5 s: see :meth:`is_alive` for the data's freshness)."""
        return self._receive is not None and self._receive.obj.isConnected()

    def connect(self) -> bool:
        """Check and probe the controller and construct the interfaces; False (logged) if any part
        fails or the controller is not the configured one (:func:`~coboguider.io.robot.probes.preflight`)."""
        cfg = self.config
        reason = preflight(Expected.of(cfg))
        probes = [probe_dashboard] if cfg.uses_dashboard or cfg.uses_script else []
        if cfg.uses_script and not cfg.robot.external_control_urcap:
            probes.append(probe_script_port)
        for probe in probes:
            reason = reason or probe(cfg.robot.host, cfg.connect_deadline_s)
        if reason:
            log.error("robot link to %s not opened: %s", cfg.robot.host, reason)
            return False
        import rtde_receive  # imported late: only a connecting link needs ur_rtde

        made: list[Guarded] = []
        receive = list(RECEIVE_FIELDS) + (
            [f"output_int_register_{cfg.guard_register}"] if cfg.guard_register is not None else []
        )
        parts = [
            ("receive", lambda: rtde_receive.RTDEReceiveInterface(cfg.robot.host, cfg.robot.rtde_frequency_hz, receive))
        ]
        if cfg.uses_io:
            import rtde_io

            upper = cfg.robot.upper_range_registers
            parts.append(("io", lambda: rtde_io.RTDEIOInterface(cfg.robot.host, False, upper)))
        if cfg.uses_script:
            import rtde_control

            flags = int(
                rtde_control.RTDEControlInterface.FLAG_USE_EXT_UR_CAP
                if cfg.robot.external_control_urcap
                else rtde_control.RTDEControlInterface.FLAG_UPLOAD_SCRIPT
            )
            parts.append(
                (
                    "control",
                    lambda: rtde_control.RTDEControlInterface(cfg.robot.host, cfg.robot.rtde_frequency_hz, flags),
                )
            )
        for name, make in parts:
            ok, obj, _ = run_with_deadline(make, cfg.connect_deadline_s, f"RTDE {name} interface to {cfg.robot.host}")
            if not ok or obj is None:
                self._retire(made)
                return False
            made.append(Guarded(obj, name))
        named = {g.name: g for g in made}
        self._receive, self._io, self._control = named["receive"], named.get("io"), named.get("control")
        self._latest_ts, self._read_ts, self._progress_t = None, None, time.monotonic()
        log.info("robot link to %s open (reaction %s)", cfg.robot.host, " -> ".join(cfg.modes))
        return True

    def _refuse(self, reason: str, quiet: bool = False, kind: str | None = None) -> None:
        """Log why a read gave nothing: WARNING when the kind of reason (default: the reason
        itself) changes, DEBUG when it repeats (a reason carrying live numbers passes a ``kind``)."""
        kind = reason if kind is None else kind
        level = logging.DEBUG if quiet or kind == self._last_kind else logging.WARNING
        log.log(level, "robot read: %s", reason)
        if not quiet:
            self._last_reason, self._last_kind = reason, kind

    def _observe(self, rx: Any, now: float) -> float:
        ts = rx.getTimestamp()
        if ts != self._latest_ts:
            self._latest_ts, self._progress_t = ts, now
        return ts

    def read(self) -> RobotState | None:
        """Newest joint sample, or None (logged why): no link, lost link, no new sample, bad values."""
        if self._receive is None:
            self._refuse("no link (not connected)")
            return None
        rx, now = self._receive.obj, time.monotonic()
        if not rx.isConnected():
            self._refuse("RTDE link lost (isConnected is False)")
            return None
        for _ in range(3):  # q and qd from the same package: the timestamp must not move meanwhile
            ts = self._observe(rx, now)
            q, qd = np.array(rx.getActualQ(), dtype=float), np.array(rx.getActualQd(), dtype=float)
            tcp = np.array(rx.getActualTCPPose(), dtype=float)
            if rx.getTimestamp() == ts:
                break
        else:
            self._refuse("samples kept changing during the read")
            return None
        stuck_s = now - self._progress_t
        if stuck_s > self.config.stale_limit_s:
            self._refuse(
                f"controller timestamp stuck at {ts:.3f} s for {stuck_s:.3f} s > {self.config.stale_limit_s:.3f} s",
                kind="stuck",
            )
            return None
        if self._read_ts is not None and ts <= self._read_ts:
            self._refuse("no new sample since the last read", quiet=True)
            return None
        if (
            q.shape != (6,)
            or qd.shape != (6,)
            or tcp.shape != (6,)
            or not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)))
        ):
            self._refuse(f"malformed sample q={q!r} qd={qd!r} actual_TCP_pose={tcp!r}")
            return None
        self._read_ts = ts
        guard = self.config.guard_register
        tripped = guard is not None and rx.getOutputIntRegister(guard) == GUARD_TRIPPED
        if self._last_reason:
            log.info("robot read: samples flowing again (after: %s)", self._last_reason)
            self._last_reason = self._last_kind = ""
        return RobotState(t=self._progress_t, q=q, qd=qd, tcp_pose=tcp, guard_tripped=tripped)

    def status(self) -> RobotStatus | None:
        """Controller modes from the newest package, or None (logged) without a live link."""
        if self._receive is None or not self._receive.obj.isConnected():
            log.warning("robot status: no live RTDE link")
            return None
        rx = self._receive.obj
        return RobotStatus(
            rx.getRobotMode(),
            rx.getSafetyMode(),
            rx.getRuntimeState(),
            rx.getSpeedScaling(),
            rx.getTargetSpeedFraction(),
            rx.getSafetyStatusBits(),
            rx.getActualDigitalOutputBits(),
        )

    def newest_status(self, now: float | None = None) -> RobotStatus | None:
        """:meth:`status` (the receive interface's newest package; ``now`` is not needed here)."""
        return self.status()

    def is_alive(self, now: float | None = None) -> bool:
        """True while ``isConnected()`` and the controller timestamp advanced within ``stale_limit_s``.

        ``now``: ``time.monotonic()`` seconds (default: the current time).
        """
        now = time.monotonic() if now is None else now
        if self._receive is None or not self._receive.obj.isConnected():
            return False
        self._observe(self._receive.obj, now)
        return now - self._progress_t <= self.config.stale_limit_s

    def stop(self, mode: str | None = None) -> bool:
        """Send a stop (``mode``, default the configured reaction); True if the controller
        accepted it within the deadline (that the robot is at rest is confirmed from its samples)."""
        cfg, mode = self.config, mode or self.config.robot.reaction
        if mode == "observe":
            log.warning("stop requested on an observe-only link: no command sent")
            return False
        if mode == "safeguard_output":
            return self._io_call("setStandardDigitalOut", cfg.robot.safeguard_output, False)
        if mode == "slider":
            return self._io_call("setSpeedSlider", MIN_SPEED_FRACTION)
        if mode == "pause":
            return self._pause()
        if self._control is None:
            log.error("cannot send %s: no control link", mode)
            return False
        method, args = {
            "stop_j": ("stopJ", (cfg.deceleration_rad_s2, True)),
            "speed_stop": ("speedStop", (cfg.deceleration_rad_s2,)),
            "protective_stop": ("triggerProtectiveStop", ()),
        }[mode]
        ok, result = self._control.call(method, *args, deadline_s=cfg.robot.call_deadline_s)
        if ok and result is False:
            log.error("%s refused by the controller", method)
            return False
        return ok

    def release(self, mode: str | None = None) -> bool:
        """Undo a stop of ``mode`` (default the configured reaction); True if done (or nothing to do),
        as the controller reads it back.

        ``safeguard_output``: the output goes high and must read back high (whether the program
        then continues is the cell's Safeguard Reset: automatic, or a button). ``pause``: once the
        safety mode is NORMAL, ``play``, only if CoboGuider paused the program and the dashboard
        says it is PAUSED; done when ``runtime_state`` says PLAYING. ``protective_stop``:
        ``unlock protective stop``, then as ``pause``. Others: nothing. False (logged why) leaves
        the robot stopped: the caller retries.
        """
        cfg, mode = self.config, mode or self.config.robot.reaction
        if mode == "safeguard_output":
            out = cfg.robot.safeguard_output
            return self._io_call("setStandardDigitalOut", out, True) and self._settle(
                lambda s: s.output_high(out), f"digital output {out} to read back high"
            )
        if mode == "pause":
            if not self._paused_by_us:
                log.warning("robot release: the program was not paused by CoboGuider: play not sent")
                return False
            return self._play_if_paused()
        if mode == "protective_stop":
            return self._dashboard("unlock protective stop") and self._play_if_paused()
        return True

    def _pause(self) -> bool:
        """Dashboard ``pause`` (answered once pausing is complete), then ``programState`` must say
        PAUSED. A pause answered after its deadline (the braking took longer) counts as CoboGuider's
        once the program reads back PAUSED; one refused because the program is paused already holds
        the robot too (but is not CoboGuider's unless an earlier one was)."""
        sent = self._dashboard("pause", self.config.robot.pause_deadline_s, late_ok=True)
        state = self._program_state()
        paused = state is not None and state.startswith(PROGRAM_STATE_PAUSED)
        if paused and sent:
            self._paused_by_us = True
        if not paused:
            log.error("robot pause: programState says %r, not PAUSED", state)
        return paused

    def _settle(self, holds: Callable[[RobotStatus], bool], what: str) -> bool:
        """Poll the controller's state until ``holds`` (True) or the call deadline passes (False, logged)."""
        end, status = time.monotonic() + self.config.robot.call_deadline_s, None
        while True:
            status = self.status()
            if status is not None and holds(status):
                return True
            if time.monotonic() >= end:
                log.error(
                    "robot release: waited %.3f s for %s; read back %s", self.config.robot.call_deadline_s, what, status
                )
                return False
            time.sleep(SETTLE_POLL_S)

    def _program_state(self) -> str | None:
        try:
            return dashboard_command(self.config.robot.host, "programState", self.config.robot.call_deadline_s)
        except OSError as exc:
            log.error("robot: dashboard %s did not answer programState: %s", self.config.robot.host, exc)
            return None

    def _play_if_paused(self) -> bool:
        """Once safety is NORMAL: ``play`` a PAUSED program, then wait for PLAYING."""
        if not self._settle(lambda s: s.safety_mode == SAFETY_NORMAL, "safety mode NORMAL (a Safeguard Reset?)"):
            return False
        state = self._program_state()
        if state is None:
            return False
        if state.startswith(PROGRAM_STATE_PLAYING):  # an earlier play took effect late, or the operator's
            self._paused_by_us = False
            return True
        if not state.startswith(PROGRAM_STATE_PAUSED):
            log.warning("robot release: program state %r, not PAUSED: play not sent", state)
            self._paused_by_us = False  # stopped: play would restart it from its first line
            return False
        if not self._dashboard("play"):
            return False
        if not self._settle(lambda s: s.runtime_state == RUNTIME_PLAYING, "runtime_state PLAYING after play"):
            return False
        self._paused_by_us = False
        return True

    def _dashboard(self, command: str, deadline_s: float | None = None, late_ok: bool = False) -> bool:
        """One dashboard command with its deadline (default the call deadline); True if answered that
        it was done (``late_ok``: or sent, and not answered within the deadline)."""
        try:
            answer = dashboard_command(self.config.robot.host, command, deadline_s or self.config.robot.call_deadline_s)
        except TimeoutError as exc:
            log.error("robot %s: dashboard %s did not answer in time: %s", command, self.config.robot.host, exc)
            return late_ok
        except OSError as exc:
            log.error("robot %s: dashboard %s did not answer: %s", command, self.config.robot.host, exc)
            return False
        if answer != DASHBOARD_DONE[command]:
            log.error("robot %s refused by the controller: %s", command, answer)
            return False
        return True

    def _io_call(self, method: str, *args: Any) -> bool:
        io, deadline_s = self._io, self.config.robot.call_deadline_s
        if io is None:
            log.error("cannot send %s: no IO link", method)
            return False
        if not self._io_lock.acquire(timeout=deadline_s):
            log.error("%s not sent: the IO interface stayed busy for %.3f s", method, deadline_s)
            return False
        try:
            ok, result = io.call(method, *args, deadline_s=deadline_s)
        finally:
            self._io_lock.release()
        return ok and result is not False

    def beat(self, run: bool) -> bool:
        """One heartbeat (:mod:`coboguider.io.robot.guard`): the next counter value, ``+n`` when
        the robot may run (``run``), ``-n`` for STOP, to ``heartbeat_register``, and the
        heartbeat output toggled; True if written.

        Called directly, without a worker thread: a write that blocks stops the heartbeat, which
        is what the guard and the watchdog relay watch for. Skipped (False) while a command holds
        the IO interface or an abandoned call is still blocked in it."""
        cfg, io = self.config, self._io
        if io is None or cfg.heartbeat_register is None or io.busy or not self._io_lock.acquire(blocking=False):
            return False
        try:
            self._beats = next_count(self._beats)
            ok = io.obj.setInputIntRegister(cfg.heartbeat_register, heartbeat_value(self._beats, run))
            if cfg.heartbeat_output is not None:
                self._wave = not self._wave
                ok = io.obj.setStandardDigitalOut(cfg.heartbeat_output, self._wave) and ok
            return bool(ok)
        except RuntimeError as exc:  # ur_rtde's error for a lost link
            log.warning("heartbeat not written: %s", exc)
            return False
        finally:
            self._io_lock.release()

    def outputs_low(self) -> None:
        """The monitor is gone: the safeguard output (when a reaction uses it) and the heartbeat
        output low, each with the call deadline (logged when not done)."""
        cfg = self.config
        if "safeguard_output" in cfg.modes and self._io_call(
            "setStandardDigitalOut", cfg.robot.safeguard_output, False
        ):
            log.warning(
                "safeguard output %d low: the robot stays stopped until a monitor runs", cfg.robot.safeguard_output
            )
        if cfg.heartbeat_output is not None:
            self._io_call("setStandardDigitalOut", cfg.heartbeat_output, False)

    def move_j(self, q_rad: ArrayLike, speed_rad_s: float, accel_rad_s2: float) -> bool:
        """Start an asynchronous joint move (ur_rtde ``moveJ(q, speed, acceleration, True)``).

        Returns at once (the controller runs the move; the monitor's ``stop()`` ends it early).
        ``q_rad``: 6 joint targets, rad; ``speed_rad_s`` / ``accel_rad_s2``: of the leading joint.
        True if the controller accepted the move within the call deadline; a target that is not 6
        finite numbers, or a speed or acceleration that is not positive and finite, is refused
        (logged, nothing sent).
        """
        if self.config.robot.reaction == "observe":
            log.warning("moveJ requested on an observe-only link: not sent")
            return False
        try:
            q = np.asarray(q_rad, dtype=float)
        except (TypeError, ValueError):
            q = np.full(0, np.nan)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            log.error("moveJ refused: target %r is not 6 finite joint angles (rad)", q_rad)
            return False
        for name, value in (("speed", speed_rad_s), ("acceleration", accel_rad_s2)):
            if not (math.isfinite(value) and value > 0):
                log.error("moveJ refused: %s %r is not a positive number", name, value)
                return False
        if self._control is None:
            log.error("cannot send moveJ: no control link")
            return False
        ok, result = self._control.call(
            "moveJ",
            q.tolist(),
            float(speed_rad_s),
            float(accel_rad_s2),
            True,
            deadline_s=self.config.robot.call_deadline_s,
        )
        if ok and result is False:
            log.error("moveJ refused by the controller")
            return False
        return ok

    def set_speed_fraction(self, fraction: float) -> bool:
        """Set the speed slider to ``fraction`` clamped to [0.01, 1] (never 0); True if sent in time."""
        if self.config.robot.reaction == "observe":
            log.warning("speed fraction %.3f requested on an observe-only link: not sent", fraction)
            return False
        if not math.isfinite(fraction):
            log.error("speed fraction %r is not a number: sending the minimum %.2f", fraction, MIN_SPEED_FRACTION)
            fraction = MIN_SPEED_FRACTION
        clamped = min(1.0, max(MIN_SPEED_FRACTION, fraction))
        if clamped != fraction:
            log.warning("speed fraction %.3f clamped to %.3f", fraction, clamped)
        return self._io_call("setSpeedSlider", clamped)

    def reconnect(self) -> bool:
        """Drop the current interfaces and connect afresh (ur_rtde's own reconnect ignores the frequency)."""
        self.close()
        return self.connect()

    def close(self) -> None:
        """Disconnect IO, control and receive (IO first and all in parallel, each with a deadline)."""
        parts = [p for p in (self._io, self._control, self._receive) if p is not None]
        self._receive = self._control = self._io = None
        self._retire(parts)

    @property
    def holds_abandoned(self) -> bool:
        """True once an interface had to be kept alive undisconnected (blocked in a call, or its
        ``disconnect`` overran): its TCP connection stays open for the life of the process, and
        the controller keeps the RTDE input fields it claimed (a new interface asking for them is
        refused: "already in use"). Only ending the process closes it."""
        return self._abandoned

    def _retire(self, parts: list[Guarded]) -> None:
        idle = [p for p in parts if not p.busy]
        for p in parts:
            if p.busy:
                self._abandoned = True
                keep_forever(p.obj, f"{p.name} still blocked in a call")
        runs = [(p, threading.Thread(target=self._disconnect, args=(p,), daemon=True)) for p in idle]
        for _, thread in runs:
            thread.start()
        for _, thread in runs:
            thread.join(self.config.disconnect_deadline_s + 0.5)

    def _disconnect(self, part: Guarded) -> None:
        ok, _ = part.call("disconnect", deadline_s=self.config.disconnect_deadline_s)
        if not ok:
            self._abandoned = True
            keep_forever(part.obj, f"{part.name} could not be disconnected cleanly")

    def __enter__(self) -> URRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
