"""What the tests of the mocap link as a safety channel share (tests/test_mocap_safety_channel.py):
the emulated cell's live monitor with every step observed, the sender emulator in a process of
its own, and a delaying relay, all over real UDP sockets.

The relay does what a congested network, a buffering switch or a host in the path does to a
bridge's own datagrams (nothing forged, nothing dropped, every datagram signed and in order):
the bridge sends to its front socket; it forwards each datagram to the receiver from its back
socket after ``delay_s(t)`` (s; ``t``: s since it received the first one), and the receiver's
challenges back to the bridge at once (only the bridge -> receiver direction is late, as in the
issue's attack). With ``capture``, it also keeps every datagram it forwarded (a recorded stream to
play back later)."""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from support import ONE_HAND

from coboguider.tools.demo import EmulatedCell, demo_config

REPO = Path(__file__).resolve().parent.parent
Q_STILL = np.array([-0.019, -1.351, 1.867, -2.087, -1.571, -1.589])  # drop_up: TCP ~ (-0.75, -0.15, 0.35)
FAR = (-1.2, 1.0, 1.2)
"""A hand far from the robot (CLEAR), m, base frame = mocap frame (identity calibration)."""
NEAR = (-0.75, -0.15, 0.35)
"""A hand at the robot's tool (inside the PSD: STOP), m."""


class Steps:
    """Every accepted hand sample and every assessment, in the loop thread's order: each
    assessment was made on the newest sample before it. ``events``: per assessment (time s,
    level, reason, true age of the sample assessed s, its time on the way s, the receiver's
    bound of that s, its arrival s). The sender runs on this machine, so its timestamps are on
    the monitor's own monotonic clock: the true ages are exact."""

    def __init__(self) -> None:
        self.events: list[tuple] = []
        self.sample = None

    def on_sample(self, received) -> None:
        self.sample = received

    def put_robot(self, state) -> None:
        pass

    def put_body(self, state) -> None:
        pass

    def put_assessment(self, a) -> None:
        s = self.sample
        if s is None:
            self.events.append((a.t, a.level, a.reason.text, np.inf, np.inf, np.inf, -np.inf))
        else:
            sent_s = s.sample.sender_time_ns * 1e-9
            self.events.append(
                (a.t, a.level, a.reason.text, a.t - sent_s, s.arrival_s - sent_s, s.delay_s, s.arrival_s)
            )


@contextlib.contextmanager
def monitored(tmp_path, host: str, **mocap):
    """The emulated cell (robot still at Q_STILL, one hand sphere on its tracker, no mocap sender
    of its own; ``mocap``: [mocap] settings changed), its loop running on a thread, every step
    observed: (emulated, steps)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    trajectory = tmp_path / "still.csv"
    np.savetxt(trajectory, np.array([np.r_[0.0, Q_STILL], np.r_[1.0, Q_STILL]]), delimiter=",", header="t,q")
    config = dataclasses.replace(demo_config(host), bodies=ONE_HAND)
    config = dataclasses.replace(config, mocap=dataclasses.replace(config.mocap, **mocap))
    with EmulatedCell(tmp_path / "rec", config, trajectory=trajectory) as emulated:
        steps = Steps()
        emulated.cell.receiver.on_sample = steps.on_sample
        emulated.loop.add_sink(steps)
        thread = threading.Thread(target=emulated.cell.run, daemon=True)
        thread.start()
        try:
            yield emulated, steps
        finally:
            emulated.cell.stop()
            thread.join(timeout=10.0)


def sender(to: tuple[str, int], host: str, key_file: str, duration_s: float, *options: str, at=FAR) -> subprocess.Popen:
    """The sender emulator in a process of its own: a hand standing at ``at`` at 2 kHz, signed
    with ``key_file``, from ``host``, with more ``options`` (faults)."""
    return subprocess.Popen(
        [sys.executable, "-m", "coboguider.emulators.mocap_sender", "--to", "{}:{}".format(*to), "--from", host]
        + ["--key-file", key_file, "--rate", "2000", "--duration", str(duration_s), "--line", *map(str, at)]
        + ["0", "0", "0", *options],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finished(proc: subprocess.Popen) -> str:
    """Wait for a sender process; its summary line."""
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    return out


class DelayingRelay:
    """A relay between a bridge and the receiver that holds the bridge's datagrams back.

    Args:
    to: the receiver (host, port).
    host: local address of both sockets (the receiver must allow it as a source).
    delay_s: the hold of a datagram received ``t`` s after the first one, s.
    capture: keep every datagram received (:attr:`captured`).
    """

    def __init__(
        self, to: tuple[str, int], host: str, delay_s: Callable[[float], float] = lambda t: 0.0, capture: bool = False
    ) -> None:
        self.to, self.delay_s = to, delay_s
        self.captured: list[bytes] | None = [] if capture else None
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind((host, 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind((host, 0))
        self.first_s: float | None = None
        self.held: list[tuple[float, float]] = []
        """(receipt, hold) of every datagram, s (time.monotonic)."""
        self.challenges = 0
        self._bridge: tuple[str, int] | None = None
        self._queue: collections.deque[tuple[float, bytes]] = collections.deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mocap-relay", daemon=True)

    @property
    def address(self) -> tuple[str, int]:
        """Where the bridge sends to."""
        return self.front.getsockname()

    @property
    def idle(self) -> bool:
        """Something was received and everything received was forwarded."""
        return bool(self.held) and not self._queue

    def start(self) -> DelayingRelay:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.front.close()
        self.back.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = 0.005 if not self._queue else min(max(self._queue[0][0] - now, 0.0), 0.005)
            ready = select.select([self.front, self.back], [], [], timeout)[0]
            now = time.monotonic()
            if self.front in ready:
                data, self._bridge = self.front.recvfrom(2048)
                if self.first_s is None:
                    self.first_s = now
                hold = self.delay_s(now - self.first_s)
                self.held.append((now, hold))
                if self.captured is not None:
                    self.captured.append(data)
                self._queue.append((now + hold, data))
            if self.back in ready:
                data = self.back.recv(2048)
                if self._bridge is not None:
                    self.front.sendto(data, self._bridge)
                    self.challenges += 1
            while self._queue and self._queue[0][0] <= time.monotonic():
                self.back.sendto(self._queue.popleft()[1], self.to)
