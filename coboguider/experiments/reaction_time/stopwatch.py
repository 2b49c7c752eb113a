"""The protocol's stopwatch: a sink of the monitor loop that times each trial from the HAD entry
to the first fast hand sample."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from coboguider.core.state import Assessment, BodyState, Level, RobotState


@dataclass
class TrialEvents:
    """What the stopwatch saw during one trial (monotonic s, m, m/s)."""

    armed_t: float
    onset_t: float | None = None
    onset_level: str = ""
    onset_distance_m: float = math.nan
    onset_link: str = ""
    d_ha_m: float = math.nan
    d_ps_m: float = math.nan
    onset_hand_speed_m_s: float = math.nan
    onset_robot: RobotState | None = None
    reaction_t: float | None = None
    reaction_speed_m_s: float = math.nan
    stop_t: float | None = None
    min_distance_m: float = math.inf
    fault: str = ""
    moving_at_onset: bool = False


class Stopwatch:
    """A sink of the monitor loop (:meth:`~coboguider.live.LiveLoop.add_sink`, beside the cell's
    recorder): times the armed trial from the samples and assessments (see the module
    docstring). Runs in the loop's thread, so it only compares and stores."""

    def __init__(self, hand: str, threshold_m_s: float, still_window_s: float = 1.0):
        self.hand, self.threshold_m_s = hand, threshold_m_s
        self.done = threading.Event()
        self.level: Level | None = None
        self.unclear_t = math.inf  # time of the newest assessment that was not CLEAR (inf: none yet)
        self.robot: RobotState | None = None
        self.hand_samples: deque[tuple[float, np.ndarray, float]] = deque()
        self._window_s = still_window_s
        self._trial: TrialEvents | None = None
        self._hand_speed = math.nan

    def arm(self) -> TrialEvents:
        """Start timing a new trial; its events fill in as they happen."""
        self.done.clear()
        self._trial = TrialEvents(time.monotonic())
        return self._trial

    def disarm(self) -> None:
        self._trial = None

    def put_robot(self, state: RobotState) -> None:
        self.robot = state

    def put_body(self, state: BodyState) -> None:
        if state.name != self.hand:
            return
        speed = float(np.linalg.norm(state.velocity))
        self._hand_speed = speed
        samples = self.hand_samples
        samples.append((state.t, state.position, speed))
        while samples and samples[0][0] < state.t - self._window_s:
            samples.popleft()
        tr = self._trial
        if tr is None or tr.onset_t is None or tr.reaction_t is not None or tr.moving_at_onset:
            return
        if speed > self.threshold_m_s:
            if state.t >= tr.onset_t:
                tr.reaction_t, tr.reaction_speed_m_s = state.t, speed
            else:
                tr.moving_at_onset = True  # a sample from before the onset, already fast
            self.done.set()

    def put_assessment(self, a: Assessment) -> None:
        previous, self.level = self.level, a.level
        if a.level != Level.CLEAR or self.unclear_t == math.inf:
            self.unclear_t = a.t
        tr = self._trial
        if tr is None:
            return
        if a.inputs_ok:
            tr.min_distance_m = min(tr.min_distance_m, a.distance)
        if tr.onset_t is None:
            if a.level == Level.CLEAR:
                return
            if not a.inputs_ok or previous != Level.CLEAR:  # a cue that is not the HAD entry
                tr.fault = a.reason.text if not a.inputs_ok else f"{a.level.name} before any HAD entry: {a.reason.text}"
                self.done.set()
                return
            tr.onset_t, tr.onset_level, tr.onset_distance_m, tr.onset_link = a.t, a.level.name, a.distance, a.link
            tr.d_ha_m, tr.d_ps_m, tr.onset_hand_speed_m_s, tr.onset_robot = a.d_ha, a.d_ps, self._hand_speed, self.robot
            if self._hand_speed > self.threshold_m_s:
                tr.moving_at_onset = True
                self.done.set()
        elif a.level == Level.STOP and tr.stop_t is None:
            tr.stop_t = a.t
            if not a.inputs_ok:
                tr.fault = a.reason.text
