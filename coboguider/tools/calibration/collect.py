"""Collect calibration pairs on the cell: TCP from RTDE, tracker from mocap, taken while both are still.

The operator fixes the tracker at the TCP and moves the robot (freedrive) from pose to pose. At
each pose, once the TCP and the tracker have both stayed within :attr:`PoseCollector.still_m` of
their means for :attr:`PoseCollector.hold_s`, the two means are one pair (samples taken while
either moves are never used). A new pose must be :attr:`PoseCollector.min_separation_m` away from
every earlier one. :func:`collect` runs that on the live cell until it has ``poses`` pairs, then
:func:`coboguider.tools.calibration.fit.calibrate` solves the transform.

``coboguider calibrate --emulated`` runs the same collector against the emulators: the UR
controller emulator plays a program that visits poses and holds each, and a mocap sender streams
the TCP it reads from RTDE through a hidden transform with noise, as a tracker fixed at the TCP
would. The solved transform is compared with the hidden one.

Units: m, s. Positions: TCP in the controller's ``base``, tracker in the mocap frame.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coboguider.config import CellConfig
from coboguider.errors import DeviceError
from coboguider.io.robot.link_config import URLinkConfig
from coboguider.tools.calibration.fit import CalibrationError

log = logging.getLogger(__name__)


@dataclass
class PoseCollector:
    """Turns two streams of positions into pairs taken at still poses.

    Attributes:
        hold_s: how long both must stay still, s.
        still_m: largest distance of a sample from its window's mean while still, m (above the
            tracker's noise).
        min_separation_m: a pose closer than this to an earlier one is not taken again, m.
        pairs: the pairs so far, ``(tcp (3,), tracker (3,))``.
    """

    hold_s: float = 1.0
    still_m: float = 0.004
    min_separation_m: float = 0.1
    pairs: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    _tcp: deque = field(default_factory=deque)
    _tracker: deque = field(default_factory=deque)

    def add_tcp(self, t_s: float, tcp_m) -> tuple[np.ndarray, np.ndarray] | None:
        """A TCP sample; returns the new pair when this sample completes one."""
        return self._add(self._tcp, t_s, tcp_m)

    def add_tracker(self, t_s: float, tracker_m) -> tuple[np.ndarray, np.ndarray] | None:
        """A tracker sample; returns the new pair when this sample completes one."""
        return self._add(self._tracker, t_s, tracker_m)

    def _add(self, window: deque, t_s: float, p) -> tuple[np.ndarray, np.ndarray] | None:
        window.append((t_s, np.asarray(p, dtype=float)))
        while window and window[0][0] < t_s - 2 * self.hold_s:
            window.popleft()
        tcp, tracker = self._still(self._tcp, t_s), self._still(self._tracker, t_s)
        if tcp is None or tracker is None:
            return None
        if any(np.linalg.norm(tcp - old) < self.min_separation_m for old, _ in self.pairs):
            return None
        self.pairs.append((tcp, tracker))
        return tcp, tracker

    def _still(self, window: deque, now_s: float) -> np.ndarray | None:
        """The window's mean over the last ``hold_s`` when it spans that long and every sample is still."""
        if not window or window[0][0] > now_s - self.hold_s:
            return None
        points = np.array([p for t, p in window if t >= now_s - self.hold_s])
        mean = points.mean(axis=0)
        if len(points) < 3 or np.max(np.linalg.norm(points - mean, axis=1)) > self.still_m:
            return None
        return mean


def raw_receiver(config):
    """A mocap receiver of the cell of ``config`` that reports positions in the mocap frame (the
    configured transform not applied), served by the caller (``receive_pending``)."""
    from coboguider.io.mocap import MocapReceiver

    raw = dataclasses.replace(
        config.mocap, rotation=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), translation_m=(0.0, 0.0, 0.0)
    )
    return MocapReceiver.from_config(dataclasses.replace(config, mocap=raw), queue_size=None)


def collect(
    config, poses: int, timeout_s: float, collector: PoseCollector | None = None, body: str | None = None, receiver=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs from the live cell of ``config`` (robot read only: nothing is sent to it): the TCP
    from RTDE ``actual_TCP_pose`` and the tracker named ``body`` (default the tracker of the first
    body part) in the mocap frame, from ``receiver`` (default :func:`raw_receiver`; stopped at the
    end). At each pose also the model check's disagreement
    (:class:`~coboguider.kinematics.model_check.ModelCheck`: the controller's TCP against the
    monitor's forward kinematics of the same ``q``). Returns ``(tcp, tracker, disagreement_m)``,
    (n, 3), (n, 3) and (n,).

    Raises:
        RuntimeError: no robot link, or fewer than ``poses`` pairs within ``timeout_s``.
    """
    from coboguider.io.robot.ur_robot import URRobot
    from coboguider.kinematics.model_check import ModelCheck

    check = ModelCheck(config.robot)
    disagreements: list[float] = []
    latest = None
    collector = collector or PoseCollector()
    receiver = receiver or raw_receiver(config)
    name = body or config.bodies[0].tracker_name
    robot = URRobot(observer_link(config))
    if not robot.connect():
        receiver.stop()
        raise DeviceError(f"no robot link to {config.robot.host} (see the log)")
    print(
        f"move the robot (freedrive) with the tracker at the TCP through {poses} poses at least "
        f"{collector.min_separation_m:.2f} m apart; hold each still for {collector.hold_s:.1f} s"
    )
    end = time.monotonic() + timeout_s
    try:
        while len(collector.pairs) < poses and time.monotonic() < end:
            state = robot.read()
            taken = []
            if state is not None and state.tcp_pose is not None:
                latest = state
                taken.append(collector.add_tcp(state.t, state.tcp_pose[:3]))
            for r in receiver.receive_pending():
                if r.state.name == name:
                    taken.append(collector.add_tracker(r.state.t, r.state.position))
            for pair in (p for p in taken if p is not None):
                if latest is not None and latest.tcp_pose is not None:  # a pair needs a TCP sample
                    disagreements.append(check.disagreement_m(latest.q, latest.tcp_pose))
                _report(pair, len(collector.pairs), poses, disagreements[-1] if disagreements else math.nan)
            time.sleep(0.002)
    finally:
        robot.close()
        receiver.stop()
    if len(collector.pairs) < poses:
        raise CalibrationError(
            f"{len(collector.pairs)} of {poses} poses within {timeout_s:.0f} s: hold each pose "
            f"still (TCP and tracker within {collector.still_m * 1e3:.0f} mm) for "
            f"{collector.hold_s:.1f} s, {collector.min_separation_m:.2f} m from the others"
        )
    tcp, tracker = (np.array(column) for column in zip(*collector.pairs))
    return tcp, tracker, np.array(disagreements)


def _report(pair, n: int, poses: int, disagreement_m: float) -> None:
    tcp, tracker = pair
    print(
        f"  pose {n}/{poses}: TCP {np.round(tcp, 4).tolist()} m, tracker {np.round(tracker, 4).tolist()} m, "
        f"model {disagreement_m * 1e3:.1f} mm from the controller's TCP"
    )


# --------------------------------------------------------------------------- the emulated cell

EMULATED_POSES_Q = (
    (-1.60, -1.50, 1.60, -1.70, -1.57, 0.0),
    (-0.90, -1.20, 1.30, -1.70, -1.57, 0.0),
    (-2.30, -1.10, 1.70, -2.10, -1.57, 0.0),
    (-1.60, -0.80, 0.90, -1.70, -1.57, 0.5),
    (-1.20, -1.80, 2.00, -1.50, -1.20, 0.0),
    (-2.00, -1.60, 1.20, -1.00, -1.90, 0.3),
)
"""Joint poses the emulated robot visits, rad (spread over the workspace in front of the base)."""


def hidden_transform(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The random mocap -> ``base`` transform the emulated tracker hides, ``base = R @ mocap + t``:
    ``(R, t m)`` (the tracker reports ``R.T @ (tcp - t)``)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    return Rotation.random(random_state=seed).as_matrix(), rng.uniform(-2.0, 2.0, 3)


def emulated_program(path: Path, hold_s: float = 2.5, move_s: float = 2.0) -> Path:
    """A trajectory CSV (``t,q0..q5``) through :data:`EMULATED_POSES_Q`, holding each ``hold_s``."""
    rows, t = [], 0.0
    for q in EMULATED_POSES_Q:
        rows += [[t, *q], [t + hold_s, *q]]
        t += hold_s + move_s
    np.savetxt(path, np.array(rows), delimiter=",", header="t,q0,q1,q2,q3,q4,q5", comments="")
    return path


def observer_link(config: CellConfig) -> URLinkConfig:
    """The link settings of a reader of the cell's robot: its configuration with the reaction
    ``observe`` and no escalation (an observing link sends nothing: no reaction, no heartbeat, no
    speed slider, so it claims none of the controller's RTDE inputs)."""
    observer = dataclasses.replace(config.robot, reaction="observe", escalation=())
    return dataclasses.replace(URLinkConfig.of(dataclasses.replace(config, robot=observer)), speed_slider=False)


def run_emulated(
    folder: Path, noise_m: float = 0.001, seed: int = 0, host: str = "127.0.0.1", timeout_s: float = 120.0
):
    """:func:`collect` against the emulators with a hidden transform and tracker noise; returns
    ``(calibration, hidden rotation, hidden translation m, the cell configuration used, the model
    check's disagreement at each pose m)`` (the hidden transform as :func:`hidden_transform` gives
    it: what the calibration should recover)."""
    from coboguider.emulators.mocap_sender import MocapSender, in_mocap_frame
    from coboguider.io.robot import URRobot
    from coboguider.tools.calibration.fit import calibrate
    from coboguider.tools.demo import demo_config, start_robot_emulator, with_mocap_key

    folder.mkdir(parents=True, exist_ok=True)
    config, key = with_mocap_key(demo_config(host), folder / "mocap.key")
    rotation, translation = hidden_transform(seed)
    emulator = start_robot_emulator(
        emulated_program(folder / "poses.csv"),
        host,
        folder / "robot-emulator.log",
        extra=["--model", config.robot.model],
    )
    reader = URRobot(observer_link(config))
    sender = None
    try:
        if not reader.connect():
            raise DeviceError("the emulated tracker could not read the emulated robot")
        last = {"tcp": np.full(3, math.nan)}  # NaN until the first sample: the receiver rejects it

        def tcp_now(_t: float):
            state = reader.read()
            if state is not None and state.tcp_pose is not None:
                last["tcp"] = state.tcp_pose[:3]
            return last["tcp"], None

        tracker = in_mocap_frame(tcp_now, rotation, translation, noise_m, seed + 1)
        receiver = raw_receiver(config)
        sender = MocapSender(
            receiver.address, motion=tracker, rate_hz=100.0, source=(host, 0), key=key, send_velocity=False
        ).start()
        tcp, tracked, disagreement_m = collect(config, len(EMULATED_POSES_Q), timeout_s, receiver=receiver)
    finally:
        if sender is not None:
            sender.stop()
        reader.close()
        emulator.terminate()
        emulator.wait(10.0)
    return calibrate(tcp, tracked), rotation, translation, config, disagreement_m
