"""``coboguider bench --live`` (first table): where the live loop's CPU goes in the fleet scenario
(:mod:`~coboguider.tools.bench.live_fleet`: three workers of five parts on one tracker each), piece
by piece, in CPU time of this thread (``time.thread_time``: other programs on the machine slow the
pieces down less than they delay a wall-clock latency).

Each iteration is what the live loop does when a datagram of each tracker and a robot sample wait:
three signed version 3 datagrams (echoing the newest challenge, as a bridge does) are sent to a real
:class:`~coboguider.io.mocap.MocapReceiver` socket, then timed in turn: the intake
(:meth:`~coboguider.io.mocap.MocapReceiver.receive_pending`), the parts placed on their trackers
(:class:`~coboguider.kinematics.body_parts.BodyPartPlacer`), the step (:meth:`~coboguider.monitor.Monitor.step`)
and the recording as a polling loop writes it (a :class:`~coboguider.recording.Recorder` without
a thread: the rows put, then twice as many drained, ``live.STEP_ROWS_SHARE``).
"""

from __future__ import annotations

import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.latency import LatencySummary
from coboguider.core.state import BodyState, RobotState
from coboguider.io.mocap import MocapReceiver, MocapSample, encode_datagram
from coboguider.io.mocap.challenge import parse_challenge
from coboguider.io.mocap.keys import new_key_ring
from coboguider.kinematics.body_parts import BodyPartPlacer
from coboguider.live.loop import STEP_ROWS_SHARE
from coboguider.monitor import Monitor
from coboguider.recording import Recorder
from coboguider.tools.bench.live_fleet import BYSTANDERS_M, SWING_CENTRE_M, WORKERS, fleet_config

_T = TypeVar("_T")

PIECES = ("mocap intake", "parts placed", "step", "recording")
"""The pieces of an iteration, in the loop's order."""
WARM_UP = 20
"""Iterations left out of the statistics (the first datagrams wait for their challenge)."""
Q_RAD = (0.0, -1.2, 1.5, -1.8, -1.57, 0.0)
"""The robot's joint angles, rad (it turns its base slowly from there)."""


@dataclass(frozen=True)
class LoopCost:
    """CPU per iteration of each piece (:data:`PIECES`) and in all (``"total"``), s, and what the
    iterations did."""

    pieces: dict[str, LatencySummary]
    means_s: dict[str, float]
    datagrams: int
    """Datagrams accepted by the intake."""
    rows: dict[str, int]
    """Rows the recording wrote, per file."""
    not_recorded: int


def _cpu(call: Callable[[], _T], into: list[float]) -> _T:
    """``call()``, its CPU time (s) appended to ``into``."""
    start = time.thread_time_ns()
    result = call()
    into.append((time.thread_time_ns() - start) * 1e-9)
    return result


def run_loop_cost(iterations: int = 2000, base: CellConfig | None = None) -> LoopCost:
    """Time ``iterations`` iterations (plus :data:`WARM_UP`) of the fleet scenario on ``base``
    (default: the embedded configuration) on loopback."""
    config = fleet_config(base or CellConfig())
    ring = new_key_ring()
    key = ring.signing_key()
    receiver = MocapReceiver(bind=("127.0.0.1", 0), body_names=config.trackers, keys=ring, queue_size=None)
    bridge = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bridge.bind(("127.0.0.1", 0))
    bridge.setblocking(False)
    monitor, placer = Monitor(config), BodyPartPlacer(config.bodies)
    where = [np.asarray(SWING_CENTRE_M), *(np.asarray(p) for p in BYSTANDERS_M)][:WORKERS]
    times: dict[str, list[float]] = {piece: [] for piece in PIECES}
    echo = 0
    bodies: dict[str, BodyState] = {}  # the newest sample of each part, as the loop keeps them
    try:
        with tempfile.TemporaryDirectory() as folder:
            recorder = Recorder(f"{folder}/rec", monitor.body_names, monitor.link_names, monitor.worker_names, {})
            for i in range(WARM_UP + iterations):
                while True:  # the newest challenge, as a bridge echoes it
                    try:
                        nonce = parse_challenge(bridge.recv(256), ring, receiver.cell_id)
                    except BlockingIOError:
                        break
                    echo = nonce or echo
                for k, centre in enumerate(where):
                    sample = MocapSample(
                        k, "", i, time.monotonic_ns(), centre, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), echo=echo
                    )
                    bridge.sendto(encode_datagram(sample, "binary", key), receiver.address)
                now = time.monotonic()
                robot = RobotState(now, np.asarray(Q_RAD) + (1e-4 * i, 0, 0, 0, 0, 0), np.zeros(6))
                received = _cpu(receiver.receive_pending, times["mocap intake"])
                parts = _cpu(lambda: [p for r in received for p in placer.place(r.state)], times["parts placed"])
                bodies.update((p.name, p) for p in parts)
                assessment = _cpu(lambda: monitor.step(robot, bodies, now), times["step"])

                def record() -> None:
                    recorder.put_assessment(assessment)
                    recorder.put_robot(robot)
                    for part in parts:
                        recorder.put_body(part)
                    recorder.drain(STEP_ROWS_SHARE * (len(parts) + 2))

                _cpu(record, times["recording"])
            recorder.close()
    finally:
        bridge.close()
        receiver.stop()
    kept = {piece: np.asarray(values[WARM_UP:]) for piece, values in times.items()}
    kept["total"] = sum(kept.values(), np.zeros(iterations))
    return LoopCost(
        {piece: LatencySummary.of(values) for piece, values in kept.items()},
        {piece: float(values.mean()) for piece, values in kept.items()},
        receiver.counters()["accepted"],
        dict(recorder.counts),
        recorder.dropped,
    )


def format_loop_cost(cost: LoopCost) -> str:
    """The table: each piece's CPU per iteration (median, p99, mean) and its share of the total."""
    total = cost.pieces["total"]
    lines = [
        f"live loop CPU per iteration ({WORKERS} signed datagrams, one per tracker of 5 parts, and a robot "
        f"sample; {total.n} iterations, thread CPU time): median / p99 / mean µs, share of the mean",
    ]
    for name, s in cost.pieces.items():
        mean_s = cost.means_s[name]
        lines.append(
            f"  {name:14s} {s.median_s * 1e6:8.1f} / {s.p99_s * 1e6:8.1f} / {mean_s * 1e6:8.1f}"
            f"   {100.0 * mean_s / max(cost.means_s['total'], 1e-12):5.1f} %"
        )
    lines.append(
        f"  datagrams accepted {cost.datagrams}; recorded {cost.rows}, {cost.not_recorded} rows not recorded; "
        f"at 6000 datagrams/s, one iteration per {WORKERS} datagrams is "
        f"{6000 / WORKERS * cost.means_s['total']:.2f} s of CPU a second"
    )
    return "\n".join(lines)
