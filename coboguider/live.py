"""The live monitor on a cell: sources -> monitor -> sinks.

The monitor loop waits in one ``select()`` on its sources and serves them on its own thread
(no thread hand-over between a sample and its assessment):

- the robot link (:class:`~coboguider.io.robot_process.RobotLinkProcess`: ur_rtde in a child
  process, which reconnects a lost link): every sample since the last step (``take_all``);
- the mocap socket (:class:`~coboguider.io.mocap.MocapReceiver`): every datagram waiting;
- a queue for anything else (:meth:`LiveLoop.put`, thread safe).

It assesses with the newest robot sample and the newest sample of each body part, and hands
the assessment to the sinks:

- the haptic bracelet (:class:`~coboguider.io.haptic.RecyGlide`: a due cue is written to the
  port from this thread, non-blocking);
- the robot reactions (:class:`~coboguider.reactions.RobotReactions`, on their own thread: the
  configured stop on a PSD breach, confirmed and escalated, speed slider by level, slow or
  stop while the bracelet is unreachable);
- the recorder (:class:`~coboguider.io.recording.Recorder`, every robot and body sample and
  every assessment, in the formats ``coboguider replay`` reads);
- an optional viewer (newest state only).

When several samples wait, all are recorded but only the newest state is assessed (newest
wins); those skipped are counted. Samples and the assessment go to the recorder after the
cue is written, so its writer thread wakes outside the latency path. Without any sample for
``tick_s`` the loop still steps, so silent sources turn into STOP within the stale limit.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import logging.handlers
import os
import queue
import select
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import NamedTuple, Protocol

import numpy as np

from coboguider.config import CellConfig
from coboguider.errors import DeviceError
from coboguider.haptics import HapticCue, cue_for
from coboguider.monitor import Monitor
from coboguider.processes import realtime
from coboguider.reactions import RobotReactions
from coboguider.reasons import reason_key
from coboguider.state import Assessment, BodyState, Level, RobotState

log = logging.getLogger(__name__)

IDLE_ROWS = 8
"""Recording rows a polling loop writes per idle poll (a sample arriving meanwhile waits ~0.1 ms)."""

SWITCH_INTERVAL_S = 0.0002
"""GIL switch interval of the live process, s (Python's default is 0.005)."""


@contextlib.contextmanager
def logging_off_the_loop() -> Iterator[None]:
    """Inside the block, log records go through a queue to a thread that writes them: a log
    line (a level change, a robot command) then costs the monitor loop a few µs instead of a
    write to a terminal or journal at the very moment its cue is due. Flushed on exit."""
    root = logging.getLogger()
    handlers = list(root.handlers)
    if not handlers:
        yield
        return
    records: queue.SimpleQueue = queue.SimpleQueue()
    listener = logging.handlers.QueueListener(records, *handlers, respect_handler_level=True)
    enqueue = logging.handlers.QueueHandler(records)
    for handler in handlers:
        root.removeHandler(handler)
    root.addHandler(enqueue)
    listener.start()
    try:
        yield
    finally:
        root.removeHandler(enqueue)
        listener.stop()
        for handler in handlers:
            root.addHandler(handler)


@contextlib.contextmanager
def on_cpus(cpus: tuple[int, ...]) -> Iterator[None]:
    """Run every thread of this process on ``cpus`` (none: leave them) inside the block, and
    put them back where they were after it. Where that is not possible (CPUs absent, not
    permitted) a log line says so and the monitor runs where it is."""
    if not cpus:
        yield
        return
    threads = [int(t) for t in os.listdir(f"/proc/{os.getpid()}/task")]
    before = {}
    try:
        for tid in threads:
            before[tid] = os.sched_getaffinity(tid)
            os.sched_setaffinity(tid, set(cpus))
        log.info("monitor threads on CPU %s", ",".join(map(str, cpus)))
    except OSError as exc:
        log.warning("cannot run the monitor on CPU %s (%s): it runs on any CPU", list(cpus), exc)
    try:
        yield
    finally:
        for tid, mask in before.items():
            try:
                os.sched_setaffinity(tid, mask)
            except OSError:  # that thread has ended
                pass


CHANGES_KEPT = 10_000
"""Level and reason changes :class:`LoopStats` keeps (the newest)."""


class LevelChange(NamedTuple):
    """The step where the level or the reason (its text before any ``:``) changed."""

    t: float
    """Time of the step, s (``time.monotonic``)."""
    level: Level
    reason: str


@dataclass
class LoopStats:
    """What the live loop did. Latencies in s (arrival of the sample that triggered the step
    -> haptic cue handed to the driver)."""

    steps: int = 0
    robot_samples: int = 0
    body_samples: int = 0
    skipped_newest_wins: int = 0
    levels: dict[str, int] = field(default_factory=lambda: {level.name: 0 for level in Level})
    latencies_s: list[float] = field(default_factory=list)
    sent_latencies_s: list[float] = field(default_factory=list)
    written_latencies_s: dict[str, list[float]] = field(default_factory=lambda: {"body": [], "robot": []})
    """Arrival of the sample that triggered the step -> its cue written to the serial port by
    the step itself, s, by the kind of that sample: ``"body"`` (a mocap datagram, kernel
    arrival time) or ``"robot"`` (first sight of the sample in the robot link's child)."""
    """Mocap sender timestamp -> step done, s: meaningful only for a sender on this host
    (its timestamps are then on the same monotonic clock), as in the emulated cell."""
    min_distance_m: float = float("inf")
    min_distance_per_link_m: dict[str, float] = field(default_factory=dict)
    """Per link, over every body part; filled in when the loop ends."""
    changes: deque[LevelChange] = field(default_factory=lambda: deque(maxlen=CHANGES_KEPT))
    """The newest changes of level or of reason (numbers left out), oldest first, at most
    :data:`CHANGES_KEPT`. A STOP shorter than a poll of :attr:`LiveLoop.last` is here too."""


class HapticSink(Protocol):
    """The bracelet as the loop sees it (:class:`~coboguider.io.haptic.RecyGlide`)."""

    @property
    def healthy(self) -> bool:
        """Whether the bracelet confirms the cues it gets."""
        ...

    def send(self, cue: HapticCue, origin_s: float | None = None) -> bool:
        """Render ``cue`` (``origin_s``: when the sample that caused it arrived, monotonic s);
        whether it was written now. Never blocks the loop."""
        ...


class ViewerSink(Protocol):
    """A view of the cell (:class:`~coboguider.viewer.live.LiveViewer`): newest wins, never blocks."""

    def publish(self, q: np.ndarray, body_positions: Mapping[str, np.ndarray], assessment: Assessment) -> None: ...


class SampleSink(Protocol):
    """What the loop tells a sink: every robot and body sample it takes, and every assessment.
    Called on the loop's thread after the cue is written: a sink stores or hands over, never waits."""

    def put_robot(self, state: RobotState) -> None: ...

    def put_body(self, state: BodyState) -> None: ...

    def put_assessment(self, assessment: Assessment) -> None: ...


class LiveLoop:
    """The monitor loop: one queue of samples in, assessments out to the sinks.

    Args:
        config: cell configuration.
        haptic: bracelet driver (``send(cue)``, ``healthy``) or None.
        reactions: robot reactions sink or None (observe only, no robot commands).
        sinks: where every sample taken and every assessment go (:class:`SampleSink`: the
            cell's recorder, a tool's own observer such as the reaction-time stopwatch), in
            order, after the cue is written; more can be added with :meth:`add_sink`.
        viewer: object with ``publish(q, bodies, assessment)`` or None.
        tick_s: longest wait for a sample before stepping anyway, s.
        busy_poll: poll the inputs without sleeping in between (``config.live.busy_poll``;
            for a loop with a core of its own).
        on_idle: called in the idle polls of a polling loop: work that would otherwise need a
            thread competing with the loop for the interpreter (the cell writes its recording).
        mocap: a :class:`~coboguider.io.mocap.MocapReceiver` (not started) whose socket this
            loop services on its own thread: a datagram is handled and assessed without a
            thread hand-over (the GIL hand-overs of a receiver thread at 2 kHz cost the loop
            more than the monitor step itself). Without it, body samples come through :meth:`put`.
        robot: a robot link with ``fileno()`` (readable while samples wait) and ``take_all()``
            (:class:`~coboguider.io.robot_process.RobotLinkProcess`), served the same way.
            Without it, robot samples come through :meth:`put`.
    """

    def __init__(self, config: CellConfig, *, haptic: HapticSink | None = None,
                 reactions: RobotReactions | None = None, sinks: Sequence[SampleSink] = (),
                 viewer: ViewerSink | None = None, tick_s: float = 0.005, busy_poll: bool = False,
                 on_idle: Callable[[], None] | None = None, keep_latencies: int = 200_000, mocap=None, robot=None):
        self.config = config
        self.monitor = Monitor(config)
        self.haptic, self.reactions, self.viewer = haptic, reactions, viewer
        self.sinks: list[SampleSink] = list(sinks)
        self.tick_s = tick_s
        self.busy_poll = busy_poll
        self.on_idle = on_idle
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.mocap, self.robot_link = mocap, robot
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._warn_floor = config.haptic.warn_floor
        self.stats = LoopStats(min_distance_per_link_m={link: float("inf") for link in self.monitor.link_names})
        self._link_min = np.full(len(self.monitor.link_names), np.inf)
        self._keep_latencies = keep_latencies
        self._robot: RobotState | None = None
        self._bodies: dict[str, BodyState] = {}
        self._orientation = None
        self._hand = config.bodies[0].name
        self._stop = threading.Event()
        self.last: Assessment | None = None
        self._last_change: tuple[Level, str] | None = None

    def add_sink(self, sink: SampleSink) -> None:
        """Send every later sample and assessment to ``sink`` too (before :meth:`run`)."""
        self.sinks.append(sink)

    @property
    def robot(self) -> RobotState | None:
        """The newest robot sample the loop has taken (None before the first)."""
        return self._robot

    @property
    def bodies(self) -> Mapping[str, BodyState]:
        """The newest sample per body name the loop has taken (a read-only view)."""
        return MappingProxyType(self._bodies)

    def put(self, item: tuple) -> None:
        """Source side: ``("robot", RobotState)`` or ``("body", BodyState)``; thread safe."""
        self.queue.put(item)
        try:
            os.write(self._wake_w, b"x")
        except BlockingIOError:  # the loop is behind and will drain everything anyway
            pass
        except OSError:  # the loop is closed: nobody will assess this sample
            pass

    def stop(self) -> None:
        self._stop.set()

    def run(self, duration_s: float | None = None) -> LoopStats:
        """Run until :meth:`stop` or ``duration_s``; returns the statistics."""
        end = None if duration_s is None else time.monotonic() + duration_s
        stats = self.stats
        watched = [self._wake_r] + [source.fileno() for source in (self.mocap, self.robot_link) if source is not None]
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            self._iterate(watched)
        stats.min_distance_per_link_m = dict(zip(self.monitor.link_names, self._link_min.tolist()))
        return stats

    def close(self) -> None:
        """Release the wake-up pipe (after the sources have stopped)."""
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def _iterate(self, watched: list[int]) -> None:
        """Wait for samples (at most ``tick_s``), take all of them, assess the newest."""
        stats = self.stats
        ready = self._wait(watched)
        if self._wake_r in ready:
            try:
                os.read(self._wake_r, 65536)
            except BlockingIOError:
                pass
        items = []
        while True:  # drain: record everything, assess the newest
            try:
                items.append(self.queue.get_nowait())
            except queue.Empty:
                break
        if self.robot_link is not None:  # readable or not at the select: the newest sample is assessed
            items += [("robot", state) for state in self.robot_link.take_all()]
        sent = None
        if self.mocap is not None:
            received = self.mocap.receive_pending()
            items += [("body", r.state) for r in received]
            if received:
                sent = max(r.sample.sender_time_ns for r in received) * 1e-9
        arrival, trigger = None, None
        for kind, state in items:
            if kind == "robot":
                self._robot = state
                stats.robot_samples += 1
            else:
                self._bodies[state.name] = state
                stats.body_samples += 1
                if state.name == self._hand and state.orientation is not None:
                    self._orientation = state.orientation
            if arrival is None or state.t > arrival:
                arrival, trigger = state.t, kind
        if len(items) > 1:
            stats.skipped_newest_wins += len(items) - 1
        self._step(arrival, trigger)
        for sink in self.sinks:  # after the cue: the recorder's thread wakes off the latency path
            for kind, state in items:
                if kind == "robot":
                    sink.put_robot(state)
                else:
                    sink.put_body(state)
        if sent is not None and len(stats.sent_latencies_s) < self._keep_latencies:
            stats.sent_latencies_s.append(time.monotonic() - sent)

    def _wait(self, watched: list[int]) -> list[int]:
        """The inputs ready within ``tick_s``: one sleeping ``select``, or polling ones."""
        if not self.busy_poll:
            return select.select(watched, [], [], self.tick_s)[0]
        end = time.monotonic() + self.tick_s
        while True:
            ready = select.select(watched, [], [], 0.0)[0]
            if ready or time.monotonic() >= end:
                return ready
            if self.on_idle is not None:
                self.on_idle()

    def _step(self, arrival: float | None, trigger: str | None) -> None:
        """Assess, cue, react, record; ``arrival`` (s) and ``trigger`` (``"body"``/``"robot"``)
        of the newest sample taken, None when stepping on the tick."""
        now = time.monotonic()
        a = self.monitor.step(self._robot, self._bodies, now)
        bracelet_ok, written = True, False
        if self.haptic is not None:
            written = self.haptic.send(cue_for(a, self._orientation, self._warn_floor), origin_s=arrival)
            bracelet_ok = self.haptic.healthy
        stats = self.stats
        if arrival is not None and len(stats.latencies_s) < self._keep_latencies:
            done = time.monotonic()
            stats.latencies_s.append(done - arrival)
            if written and trigger is not None:
                stats.written_latencies_s[trigger].append(done - arrival)
        if self.reactions is not None:
            self.reactions.update(a.level, bracelet_ok, self._robot, a.t)
        for sink in self.sinks:
            sink.put_assessment(a)
        if self.viewer is not None and self._robot is not None:
            self.viewer.publish(self._robot.q, {n: b.position for n, b in self._bodies.items()}, a)
        stats.steps += 1
        stats.levels[a.level.name] += 1
        if a.inputs_ok:
            stats.min_distance_m = min(stats.min_distance_m, a.distance)
            np.minimum(self._link_min, a.distances.min(axis=0), out=self._link_min)
        self.last = a
        change = (a.level, reason_key(a.reason))
        if change != self._last_change:
            self._last_change = change
            stats.changes.append(LevelChange(a.t, a.level, a.reason))


def latency_summary(latencies_s: list[float]) -> dict[str, float]:
    """Median and p99 of the latencies, µs."""
    if not latencies_s:
        return {"n": 0, "median_us": float("nan"), "p99_us": float("nan")}
    x = np.asarray(latencies_s) * 1e6
    return {"n": len(x), "median_us": float(np.median(x)), "p99_us": float(np.percentile(x, 99))}


def link_config(config: CellConfig, drives_robot: bool = False):
    """The ur_rtde link settings of a cell configuration (``drives_robot``: CoboGuider moves the
    robot itself, as in the reaction-time protocol).

    Raises:
        ValueError: a script reaction on a cell whose program does not embed the URCap (one line).
    """
    from coboguider.io.robot import URLinkConfig

    r = config.robot
    return URLinkConfig(host=r.host, frequency_hz=r.rtde_frequency_hz, reaction=r.reaction, escalation=r.escalation,
                        safeguard_output=r.safeguard_output, external_control_urcap=r.external_control_urcap,
                        drives_robot=drives_robot, model=r.model, stale_limit_s=config.safety.stale_limit_s,
                        call_deadline_s=r.call_deadline_s)


class RobotRefused(DeviceError):
    """The cell's controller or configuration must not be used: one line says why (nothing was sent)."""


def check_robot(config: CellConfig, drives_robot: bool = False):
    """The link settings, once the configuration and the controller are fit to use; asks the
    controller questions only (model, software version) and sends it nothing.

    Raises:
        RobotRefused: why not, in one line.
    """
    from coboguider.io.ur_probes import Expected, preflight

    try:
        link = link_config(config, drives_robot)
    except ValueError as exc:
        raise RobotRefused(str(exc)) from None
    why = preflight(Expected(link.host, link.frequency_hz, link.model, link.connect_deadline_s))
    if why:
        raise RobotRefused(why)
    return link


class Cell:
    """The live stack of one cell, as a context manager: robot link, bracelet, mocap receiver,
    recorder, robot reactions and the monitor loop, torn down in the right order on exit.

    Args:
        config: cell configuration (robot host, serial port, UDP address...).
        folder: recording folder (new).
        robot: a robot link to use instead of connecting one from ``config`` (it is closed on exit).
        auto_resume: continue a program CoboGuider paused (or unlock its protective stop) when
            the level leaves STOP.
        drives_robot: CoboGuider moves the robot itself (the reaction-time protocol): the script
            reactions are allowed without the External Control URCap.
        viewer: optional viewer sink.
        session: extra metadata for ``session.json``.
    """

    def __init__(self, config: CellConfig, folder, *, robot=None, auto_resume: bool = False,
                 drives_robot: bool = False, viewer: ViewerSink | None = None, session: dict | None = None):
        self.config, self.folder, self.robot, self.drives_robot = config, folder, robot, drives_robot
        self.auto_resume, self.viewer = auto_resume, viewer
        self.session = dict(session or {})
        self._cleanup: list[Callable[[], None]] = []

    def __enter__(self) -> Cell:
        import dataclasses

        from coboguider.io.haptic import RecyGlide
        from coboguider.io.mocap import MocapReceiver
        from coboguider.io.recording import Recorder
        from coboguider.io.robot_process import RobotLinkProcess

        config = self.config
        # Hand the GIL over every 0.2 ms instead of Python's 5 ms, so the monitor loop never
        # waits long behind the recorder or the drivers' threads (measured: p99 latency halves).
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._cleanup.append(lambda: sys.setswitchinterval(self._switch_interval))
        # Real-time scheduling before any thread or child starts, so that they inherit it.
        scheduling = contextlib.ExitStack()
        scheduling.enter_context(realtime(config.live.rt_priority))
        self._cleanup.append(scheduling.close)
        try:
            if self.robot is None:
                self.robot = RobotLinkProcess(check_robot(config, self.drives_robot))
                if not self.robot.connect():
                    raise DeviceError(f"could not connect to the robot controller at {config.robot.host}")
            self._cleanup.insert(0, self.robot.close)  # disconnect before anything else goes
            self.haptic = RecyGlide(config.haptic.port, config.haptic.baudrate)
            self._cleanup.insert(0, self.haptic.close)
            self.reactions = RobotReactions(self.robot, config, auto_resume=self.auto_resume, folder=self.folder)
            self._cleanup.insert(0, self.reactions.close)
            self.receiver = MocapReceiver.from_config(config, queue_size=None)  # served by the loop's thread
            self._cleanup.insert(0, self.receiver.stop)
            session = {"config": dataclasses.asdict(config), "tcp_only": config.robot.tcp_only,
                       "mocap_authentication": self.receiver.authentication,
                       "started_unix_s": time.time(), **self.session}
            polling = config.live.busy_poll  # a polling loop writes the recording in its idle polls
            self.recorder = Recorder(self.folder, [b.name for b in config.bodies],
                                     list(config.robot.monitored_links), session, thread=not polling)
            self._cleanup.insert(0, self.recorder.close)
            self.loop = LiveLoop(config, haptic=self.haptic, reactions=self.reactions, sinks=[self.recorder],
                                 viewer=self.viewer, mocap=self.receiver, robot=self.robot,
                                 busy_poll=polling,
                                 on_idle=functools.partial(self.recorder.drain, IDLE_ROWS) if polling else None)
            self._cleanup.insert(0, self.loop.close)
        except BaseException:
            self.__exit__()
            raise
        return self

    def run(self, duration_s: float | None = None) -> LoopStats:
        """Run the monitor loop in this thread until ``duration_s`` or :meth:`stop`; the
        process's threads on ``config.live.cpus`` meanwhile (child processes started before,
        like the robot link's, stay where they were), log lines written by a thread of their own."""
        with on_cpus(self.config.live.cpus), logging_off_the_loop():
            return self.loop.run(duration_s)

    def stop(self) -> None:
        self.loop.stop()

    def add_cleanup(self, step: Callable[[], None]) -> None:
        """Run ``step`` first at teardown (for things started on top of the cell)."""
        self._cleanup.insert(0, step)

    def __exit__(self, *exc) -> None:
        for step in self._cleanup:
            try:
                step()
            except Exception as error:  # teardown must go on whatever one part does
                log.error("cell teardown: %s", error)
        self._cleanup.clear()
