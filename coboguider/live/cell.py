"""A cell: the robot link, the mocap receiver, the bracelet, the recorder and the monitor loop, started and stopped together."""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from coboguider.config import CellConfig
from coboguider.core.processes import realtime
from coboguider.errors import DeviceError
from coboguider.kinematics.compiled import core_path_line
from coboguider.live.loop import SWITCH_INTERVAL_S, LiveLoop, LoopStats
from coboguider.live.reactions import RobotReactions
from coboguider.live.scheduling import (
    helpers_first,
    logging_off_the_loop,
    on_cpus,
    startup_heap_frozen,
    threads_since,
)
from coboguider.live.sinks import ViewerSink

if TYPE_CHECKING:
    from coboguider.io.haptic import RecyGlide

log = logging.getLogger(__name__)


class RobotRefused(DeviceError):
    """The cell's controller or configuration must not be used: one line says why (nothing was sent)."""


def check_robot(config: CellConfig, drives_robot: bool = False):
    """The link settings, once the configuration and the controller are fit to use; asks the
    controller questions only (model, software version) and sends it nothing.

    Raises:
        RobotRefused: why not, in one line.
    """
    from coboguider.io.robot.link_config import URLinkConfig
    from coboguider.io.robot.probes import Expected, preflight

    try:
        link = URLinkConfig.of(config, drives_robot)
    except ValueError as exc:
        raise RobotRefused(str(exc)) from None
    why = preflight(Expected.of(link))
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

    def __init__(
        self,
        config: CellConfig,
        folder,
        *,
        robot=None,
        auto_resume: bool = False,
        drives_robot: bool = False,
        viewer: ViewerSink | None = None,
        session: dict | None = None,
    ):
        self.config, self.folder, self.robot, self.drives_robot = config, folder, robot, drives_robot
        self.auto_resume, self.viewer = auto_resume, viewer
        self.session = dict(session or {})
        self.bracelets: dict[str, RecyGlide] = {}  # by worker name, the workers with a bracelet_port
        self.threads: list[threading.Thread] = []
        """The threads the cell started while it opened (the robot link's receiver, the bracelets'
        port threads, the robot reactions): the loop's helpers, run ahead of it at real-time
        priority (:func:`~coboguider.live.scheduling.helpers_first`)."""
        self._cleanup: list[Callable[[], None]] = []

    @property
    def haptic(self) -> RecyGlide:
        """The first worker's bracelet (a cell of one worker has only this one)."""
        return next(iter(self.bracelets.values()))

    def __enter__(self) -> Cell:
        import dataclasses

        from coboguider.io.haptic import RecyGlide
        from coboguider.io.mocap import MocapReceiver
        from coboguider.io.robot.link_process import RobotLinkProcess
        from coboguider.recording import Recorder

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
        before = threading.enumerate()
        try:
            # Every check that needs no robot first (configuration, key file, ports, the recording
            # folder): a failure here has sent the robot nothing.
            link = check_robot(config, self.drives_robot) if self.robot is None else None
            for worker in config.workers:
                if worker.bracelet_port:
                    self.bracelets[worker.name] = bracelet = RecyGlide(worker.bracelet_port, config.haptic.baudrate)
                    self._cleanup.insert(0, bracelet.close)
            self.receiver = MocapReceiver.from_config(config, queue_size=None)  # served by the loop's thread
            self._cleanup.insert(0, self.receiver.stop)
            session = {
                "config": dataclasses.asdict(config),
                "tcp_only": config.robot.tcp_only,
                "mocap_authentication": self.receiver.authentication,
                "compute_path": core_path_line(),
                "reaction_times": config.reaction_times(),
                "started_unix_s": time.time(),
                **self.session,
            }
            self.recorder = Recorder(  # written by the loop after each step (and in a polling loop's idle polls)
                self.folder,
                [b.name for b in config.bodies],
                list(config.robot.monitored_links),
                [w.name for w in config.workers],
                session,
            )
            self._cleanup.insert(0, self.recorder.close)
            if link is not None:
                self.robot = RobotLinkProcess(link)
                self._cleanup.insert(0, self.robot.close)  # disconnect before anything else goes
                if not self.robot.connect():
                    raise DeviceError(f"could not connect to the robot controller at {config.robot.host}")
            else:
                self._cleanup.insert(0, self.robot.close)
            self.reactions = RobotReactions(self.robot, config, auto_resume=self.auto_resume, folder=self.folder)
            self._cleanup.insert(0, self.reactions.close)
            self.loop = LiveLoop(
                config,
                bracelets=self.bracelets,
                reactions=self.reactions,
                sinks=[self.recorder],
                viewer=self.viewer,
                mocap=self.receiver,
                robot=self.robot,
                busy_poll=config.live.busy_poll,
                drain=self.recorder.drain,
            )
            self._cleanup.insert(0, self.loop.close)
            self.threads = threads_since(before)
            # Last, once everything is loaded and before the sources' samples are taken (the
            # emulated cell starts its bridge after this): what the cell holds now is left out of
            # the garbage collector's passes until it closes.
            heap = contextlib.ExitStack()
            heap.enter_context(startup_heap_frozen())
            self._cleanup.append(heap.close)
        except BaseException:
            self.__exit__()
            raise
        return self

    def run(self, duration_s: float | None = None) -> LoopStats:
        """Run the monitor loop in this thread until ``duration_s`` or :meth:`stop`; the
        process's threads on ``config.live.cpus`` meanwhile (child processes started before,
        like the robot link's, stay where they were), log lines written by a thread of their own,
        and at real-time priority the cell's own threads (:attr:`threads` and the log writer) one
        priority above the loop (:func:`~coboguider.live.scheduling.helpers_first`)."""
        with on_cpus(self.config.live.cpus):
            before = threading.enumerate()
            with logging_off_the_loop(), helpers_first([*self.threads, *threads_since(before)]):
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
