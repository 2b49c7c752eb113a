"""The live monitor on a cell: sources -> monitor -> sinks.

The monitor loop waits in one ``select()`` on its sources and serves them on its own thread
(no thread hand-over between a sample and its assessment):

- the robot link (:class:`~coboguider.io.robot.link_process.RobotLinkProcess`: ur_rtde in a child
  process, which reconnects a lost link): every sample since the last step (``take_all``);
- the mocap socket (:class:`~coboguider.io.mocap.MocapReceiver`): every datagram waiting;
- a queue for anything else (:meth:`LiveLoop.put`, thread safe).

It assesses with the newest robot sample and the newest sample of each body part, and hands
the assessment to the sinks:

- the haptic bracelet (:class:`~coboguider.io.haptic.RecyGlide`: a due cue is written to the
  port from this thread, non-blocking);
- the robot reactions (:class:`~coboguider.live.reactions.RobotReactions`, on their own thread: the
  configured stop on a PSD breach, confirmed and escalated, speed slider by level, slow or
  stop while the bracelet is unreachable);
- the recorder (:class:`~coboguider.recording.Recorder`, every robot and body sample and
  every assessment, in the formats ``coboguider replay`` reads);
- an optional viewer (newest state only).

When several samples wait, all are recorded but only the newest state is assessed (newest
wins); those skipped are counted. Samples and the assessment go to the recorder after the
cue is written, and the loop writes them itself then (``drain``), outside the latency path of
the samples it just assessed and with no thread to compete with it. Without any sample for
``tick_s`` the loop still steps, so silent sources turn into STOP within the stale limit.
"""

from __future__ import annotations

import logging
import os
import queue
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.reasons import Reason
from coboguider.core.state import LEVEL_NAMES, Assessment, BodyState, Level, LevelName, RobotState
from coboguider.kinematics.body_parts import BodyPartPlacer
from coboguider.live.sinks import HapticSink, ReactionSink, SampleSink, ViewerSink
from coboguider.live.sources import MocapSource, RobotSource
from coboguider.monitor import Monitor
from coboguider.monitor.cues import cue_for

log = logging.getLogger(__name__)


IDLE_ROWS = 8
"""Recording rows a polling loop writes per idle poll (a sample arriving meanwhile waits ~0.1 ms)."""

STEP_ROWS_SHARE = 2
"""Rows a loop with ``drain`` writes after each step, per row that step queued: the recording
keeps pace with the samples even when they never leave the loop an idle poll (6000 datagrams/s),
and a backlog shrinks."""


SWITCH_INTERVAL_S = 0.0002
"""GIL switch interval of the live process, s (Python's default is 0.005)."""


CHANGES_KEPT = 10_000
"""Level and reason changes :class:`LoopStats` keeps (the newest)."""


class LevelChange(NamedTuple):
    """The step where the level or the reason (its text before any ``:``) changed."""

    t: float
    """Time of the step, s (``time.monotonic``)."""
    level: Level
    reason: Reason


@dataclass
class LoopStats:
    """What the live loop did. Latencies in s (arrival of the sample that triggered the step
    -> haptic cue handed to the driver)."""

    steps: int = 0
    robot_samples: int = 0
    body_samples: int = 0
    """Tracker samples taken."""
    part_samples: int = 0
    """Body-part samples those placed (a tracker carries one or more parts; recorded in bodies.csv)."""
    skipped_newest_wins: int = 0
    """Samples taken in a step with others (the step assesses the newest of each stream)."""
    superseded: int = 0
    """Of those, samples a newer one of the same stream (the robot, one tracker) replaced in the
    same step: never assessed on their own (recorded all the same)."""
    levels: dict[LevelName, int] = field(default_factory=lambda: dict.fromkeys(LEVEL_NAMES, 0))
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


class LiveLoop:
    """The monitor loop: one queue of samples in, assessments out to the sinks.

    Args:
        config: cell configuration.
        bracelets: each worker's bracelet driver (``send(cue)``, ``healthy``), by worker name;
            a worker without one gets no cue (its parts still raise the level).
        reactions: robot reactions sink or None (observe only, no robot commands).
        sinks: where every sample taken and every assessment go (:class:`SampleSink`: the
            cell's recorder, a tool's own observer such as the reaction-time stopwatch), in
            order, after the cue is written; more can be added with :meth:`add_sink`.
        viewer: object with ``publish(q, bodies, assessment)`` or None.
        tick_s: longest wait for a sample before stepping anyway, s.
        busy_poll: poll the inputs without sleeping in between (``config.live.busy_poll``;
            for a loop with a core of its own).
        drain: writes up to the given number of queued recording rows (the cell's recorder,
            which has no thread of its own): called with :data:`IDLE_ROWS` in the idle polls of a
            polling loop, and after each step with the rows that step queued (times
            :data:`STEP_ROWS_SHARE`), so that no thread competes with the loop for the
            interpreter and the recording keeps pace with the samples.
        mocap: a :class:`~coboguider.io.mocap.MocapReceiver` (not started) whose socket this
            loop services on its own thread: a datagram is handled and assessed without a
            thread hand-over (the GIL hand-overs of a receiver thread at 2 kHz cost the loop
            more than the monitor step itself). Without it, body samples come through :meth:`put`.
        robot: a robot link with ``fileno()`` (readable while samples wait) and ``take_all()``
            (:class:`~coboguider.io.robot.link_process.RobotLinkProcess`), served the same way.
            Without it, robot samples come through :meth:`put`.
    """

    def __init__(
        self,
        config: CellConfig,
        *,
        bracelets: Mapping[str, HapticSink] | None = None,
        reactions: ReactionSink | None = None,
        sinks: Sequence[SampleSink] = (),
        viewer: ViewerSink | None = None,
        tick_s: float = 0.005,
        busy_poll: bool = False,
        drain: Callable[[int], object] | None = None,
        keep_latencies: int = 200_000,
        mocap: MocapSource | None = None,
        robot: RobotSource | None = None,
    ):
        self.config = config
        self.monitor = Monitor(config)
        self.bracelets = dict(bracelets or {})
        self.reactions, self.viewer = reactions, viewer
        self.placer = BodyPartPlacer(config.bodies)
        self.sinks: list[SampleSink] = list(sinks)
        self.tick_s = tick_s
        self.busy_poll = busy_poll
        self.drain = drain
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
        self._orientations: dict[str, np.ndarray] = {}  # newest orientation of each tracker
        self._bracelet_trackers = {w.name: config.bracelet_tracker(w) for w in config.workers}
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
        """Source side: ``("robot", RobotState)`` or ``("body", BodyState)`` (a tracker's sample,
        named by the tracker: the loop places the parts it carries); thread safe."""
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
        items = []  # (kind, state, arrival s): a mocap sample's t is when it was taken, not its arrival
        while True:  # drain: record everything, assess the newest
            try:
                kind, state = self.queue.get_nowait()
            except queue.Empty:
                break
            items.append((kind, state, state.t))
        if self.robot_link is not None:  # readable or not at the select: the newest sample is assessed
            items += [("robot", state, state.t) for state in self.robot_link.take_all()]
        sent = None
        if self.mocap is not None:
            received = self.mocap.receive_pending()
            items += [("body", r.state, r.arrival_s) for r in received]
            if received:
                sent = max(r.sample.sender_time_ns for r in received) * 1e-9
        arrival, trigger = None, None
        parts: list[BodyState] = []  # the samples of the parts the tracker samples place
        for kind, state, arrived in items:
            if kind == "robot":
                self._robot = state
                stats.robot_samples += 1
            else:
                for part in self.placer.place(state):
                    self._bodies[part.name] = part
                    parts.append(part)
                    stats.part_samples += 1
                stats.body_samples += 1
                if state.orientation is not None:
                    self._orientations[state.name] = state.orientation
            if arrival is None or arrived > arrival:
                arrival, trigger = arrived, kind
        if len(items) > 1:
            stats.skipped_newest_wins += len(items) - 1
            stats.superseded += len(items) - len(
                {(kind, state.name if kind == "body" else "") for kind, state, _ in items}
            )
        self._step(arrival, trigger)
        for sink in self.sinks:  # after the cue: off the latency path
            for kind, state, _ in items:
                if kind == "robot":
                    sink.put_robot(state)
            for part in parts:
                sink.put_body(part)
        if sent is not None and len(stats.sent_latencies_s) < self._keep_latencies:
            stats.sent_latencies_s.append(time.monotonic() - sent)
        if self.drain is not None:  # the rows this step queued: samples, placed parts, the assessment
            robots = sum(kind == "robot" for kind, _, _ in items)
            self.drain(STEP_ROWS_SHARE * (robots + len(parts) + 1))

    def _wait(self, watched: list[int]) -> list[int]:
        """The inputs ready within ``tick_s``: one sleeping ``select``, or polling ones."""
        if not self.busy_poll:
            return select.select(watched, [], [], self.tick_s)[0]
        end = time.monotonic() + self.tick_s
        while True:
            ready = select.select(watched, [], [], 0.0)[0]
            if ready or time.monotonic() >= end:
                return ready
            if self.drain is not None:
                self.drain(IDLE_ROWS)

    def _step(self, arrival: float | None, trigger: str | None) -> None:
        """Assess, cue, react, record; ``arrival`` (s) and ``trigger`` (``"body"``/``"robot"``)
        of the newest sample taken, None when stepping on the tick."""
        now = time.monotonic()
        a = self.monitor.step(self._robot, self._bodies, now)
        bracelet_ok, written = True, False
        for worker in a.workers:  # each bracelet says its own worker's level
            bracelet = self.bracelets.get(worker.name)
            if bracelet is not None:
                orientation = self._orientations.get(self._bracelet_trackers[worker.name])
                written = bracelet.send(cue_for(worker, orientation, self._warn_floor), origin_s=arrival) or written
                bracelet_ok = bracelet.healthy and bracelet_ok
        stats = self.stats
        if arrival is not None and len(stats.latencies_s) < self._keep_latencies:
            done = time.monotonic()
            stats.latencies_s.append(done - arrival)
            if written and trigger is not None:
                stats.written_latencies_s[trigger].append(done - arrival)
        if self.reactions is not None:
            self.reactions.update(a.level, bracelet_ok, self._robot, a.t, a.speed_ratio, a.slider_ratio)
        for sink in self.sinks:
            sink.put_assessment(a)
        if self.viewer is not None and self._robot is not None:
            self.viewer.publish(self._robot.q, dict(self._bodies), a)  # the parts' samples: capsules need orientations
        stats.steps += 1
        stats.levels[LEVEL_NAMES[a.level]] += 1
        if a.inputs_ok:
            stats.min_distance_m = min(stats.min_distance_m, a.distance)
            np.minimum(self._link_min, a.distances.min(axis=0), out=self._link_min)
        self.last = a
        change = (a.level, a.reason.key)
        if change != self._last_change:
            self._last_change = change
            stats.changes.append(LevelChange(a.t, a.level, a.reason))
