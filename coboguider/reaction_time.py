"""``coboguider reaction-time``: the paper's reaction-time protocol (sec. IV) on a live cell.

Per trial (paper sec. IV-A):

1. the hand's current position is recorded (mocap, robot base frame) once it has been still
   (speed below ``hand_speed_threshold_m_s``) and the level CLEAR for :attr:`Protocol.still_s`;
2. the robot moves slowly towards it: a joint target is found by inverse kinematics
   (:class:`ArmKinematics`, a damped least-squares CLIK on Pinocchio: the TCP ``standoff_m``
   above the recorded position, tool pointing down) and reached by an asynchronous ``moveJ``
   whose leading-joint speed keeps the TCP at or below ``speed_m_s`` along the whole path;
3. the live monitor runs as in ``coboguider run`` with a constant HAD (``fixed_d_ha_m``) and
   PSD (``psd_m``): at HAD entry its WARN sends the stimulus to the bracelet and the stopwatch
   starts (the onset assessment's time); at PSD its STOP stops the robot (``stopJ``);
4. the stopwatch stops at the first mocap sample (its receive time) whose hand speed exceeds
   ``hand_speed_threshold_m_s`` (intentional movement, not tremor); the protocol then stops
   the robot if the monitor has not, and returns it to its start pose.

A trial without a reaction within :attr:`Protocol.reaction_timeout_s` is ``no_reaction``; other
outcomes that carry no number: ``no_stimulus`` (the robot reached its target without HAD
entry), ``moving_at_onset`` (the hand was already moving at the onset), ``input_fault`` (a
bad-input STOP before the onset), ``ik_failed``, ``robot_refused``, ``not_ready`` (the hand
was never still). Each trial is one line of ``DIR/trials.csv``, appended, flushed and fsynced
when the trial ends; the raw recording is the cell's (``robot.csv``, ``bodies.csv``,
``assessment.csv``, ``session.json`` in DIR).

The measured time includes the system's delays (onset -> bracelet, mocap transport), as the
paper's does. ``--demo`` runs the same protocol against the emulated cell
(:class:`~coboguider.demo.EmulatedCell`) with a simulated hand (:class:`DemoHand`) whose
reaction delay is drawn from :data:`coboguider.sim.HAPTIC`, and measures those system delays
separately (``DIR/simulated.csv``, ``DIR/summary.json``).

Stimulus: the monitor grades the WARN intensity from 0 at the HAD boundary; during the
protocol every WARN cue is raised to at least :attr:`Protocol.stimulus_intensity` (default 1:
a constant stimulus, as in the paper; the cell's ``[haptic] warn_floor``, :func:`protocol_config`),
so the stimulus is felt at HAD entry, not once the robot is deep in the field.

Units: SI (m, s, rad, m/s); times are ``time.monotonic()`` seconds, positions robot base frame.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import logging
import math
import os
import re
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from coboguider.config import MODELS_DIR, CellConfig, ConfigError, RobotConfig, load_config
from coboguider.errors import DeviceError, UsageError
from coboguider.io.durable_csv import DurableCsv
from coboguider.kinematics.robot_models import add_tcp_frame, load_robot
from coboguider.sim import HAPTIC, Feedback, quintic
from coboguider.state import Assessment, BodyState, Level, RobotState
from coboguider.style import level_css, line_style, use_matplotlib_style

log = logging.getLogger(__name__)

DEFAULT_CONFIG = MODELS_DIR / "ur10_reaction_time.toml"
TRIALS_FILE, SIMULATED_FILE, SUMMARY_FILE = "trials.csv", "simulated.csv", "summary.json"
PAPER = {"mean_s": 0.3243, "sd_s": 0.0715, "fastest_s": 0.1815, "slowest_s": 0.5592}
"""The paper's result (sec. IV-B), for the report."""
TOOL_DOWN = (0.0, 0.0, -1.0)
"""Tool z axis pointing down, base frame."""
_PARTICIPANT_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")


# --------------------------------------------------------------------------- kinematics


@dataclass(frozen=True)
class IKResult:
    """Outcome of :meth:`ArmKinematics.solve`.

    Attributes:
        q: joint positions reached, rad (6,).
        success: both errors below their tolerances.
        iterations: CLIK iterations used.
        position_error_m: TCP position error, m.
        axis_error_rad: angle between the tool z axis and the wanted axis, rad.
    """

    q: np.ndarray
    success: bool
    iterations: int
    position_error_m: float
    axis_error_rad: float


class ArmKinematics:
    """Forward and inverse kinematics of the TCP (``tcp_xyz_m`` in ``tool0``), Pinocchio, in ``base``.

    Args:
        tcp_xyz_m: tool centre point in the flange frame ``tool0``, m.
        model: the robot model (``[robot] model``).
    """

    def __init__(self, tcp_xyz_m: Sequence[float] = (0.0, 0.0, 0.0), model: str = RobotConfig.model):
        model, _, _ = load_robot(model)
        self.frame_id = add_tcp_frame(model, tcp_xyz_m)
        self.model, self.data = model, model.createData()

    def tcp(self, q: np.ndarray) -> pin.SE3:
        """TCP placement in the base frame at ``q`` (rad)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return pin.SE3(self.data.oMf[self.frame_id])

    def tcp_velocity(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """TCP linear velocity, base frame, m/s."""
        return self._jacobian(q)[:3] @ np.asarray(qd, dtype=float)

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        return pin.computeFrameJacobian(self.model, self.data, np.asarray(q, dtype=float), self.frame_id,
                                        pin.LOCAL_WORLD_ALIGNED)

    def solve(self, position_m: Sequence[float], q_init: np.ndarray, axis: Sequence[float] = TOOL_DOWN,
              tol_m: float = 1e-4, tol_rad: float = 1e-3, max_iterations: int = 500,
              damping: float = 1e-6) -> IKResult:
        """TCP at ``position_m`` (base frame, m) with the tool z axis along ``axis``, rotation about
        it free: damped least-squares CLIK from ``q_init`` (like Pinocchio's IK example, 5 task
        dimensions: position and the tool axis' two tilt angles)."""
        p_des = np.asarray(position_m, dtype=float)
        a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
        q = np.asarray(q_init, dtype=float).copy()
        for i in range(max_iterations + 1):
            oMt = self.tcp(q)
            e_p = p_des - oMt.translation
            z = oMt.rotation[:, 2]
            cross = np.cross(z, a)
            angle = math.atan2(float(np.linalg.norm(cross)), float(z @ a))
            e_o = cross / np.linalg.norm(cross) * angle if np.linalg.norm(cross) > 1e-12 else np.zeros(3)
            if angle > 1e-6 and not e_o.any():  # exactly opposite: tilt about any axis normal to z
                e_o = np.cross(z, np.eye(3)[int(np.argmin(np.abs(z)))]) * angle
            if np.linalg.norm(e_p) < tol_m and angle < tol_rad:
                return IKResult(q, True, i, float(np.linalg.norm(e_p)), angle)
            if i == max_iterations:
                break
            J = self._jacobian(q)
            P = np.eye(3) - np.outer(z, z)  # rotation about the tool axis is free
            A = np.vstack([J[:3], P @ J[3:]])
            e = np.concatenate([e_p, e_o])
            dq = A.T @ np.linalg.solve(A @ A.T + damping * np.eye(6), e)
            q = pin.integrate(self.model, q, dq)
        return IKResult(q, False, max_iterations, float(np.linalg.norm(e_p)), angle)

    def joint_speed_for(self, q_from: np.ndarray, q_to: np.ndarray, tcp_speed_m_s: float,
                        samples: int = 41) -> float:
        """Leading-joint speed (rad/s) of a ``moveJ`` from ``q_from`` to ``q_to`` (joint-linear path)
        at which the TCP moves at most ``tcp_speed_m_s`` anywhere on the path; inf for a null move."""
        dq = np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float)
        lead = float(np.max(np.abs(dq)))
        if lead < 1e-9:
            return math.inf
        u = dq / lead  # rad per rad of the leading joint
        peak = max(float(np.linalg.norm(self._jacobian(q_from + s * dq)[:3] @ u)) for s in np.linspace(0, 1, samples))
        return tcp_speed_m_s / max(peak, 1e-9)


# --------------------------------------------------------------------------- live sinks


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
                tr.fault = a.reason if not a.inputs_ok else f"{a.level.name} before any HAD entry: {a.reason}"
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
                tr.fault = a.reason


# --------------------------------------------------------------------------- trial records

TRIAL_COLUMNS = (
    "participant", "trial", "outcome", "reaction_time_s", "onset_t_s", "reaction_t_s", "onset_level",
    "onset_link", "onset_distance_m", "d_ha_m", "d_ps_m", "min_distance_m", "tcp_speed_at_onset_m_s",
    "hand_speed_at_reaction_m_s", "robot_stopped_by", "hand_x_m", "hand_y_m", "hand_z_m", "note",
)
"""Columns of ``trials.csv``; an empty cell is "no number" (e.g. ``reaction_time_s`` of a no-reaction trial)."""


@dataclass(frozen=True)
class TrialResult:
    """One trial as written to ``trials.csv`` (SI; times monotonic s; None: no number)."""

    participant: str
    trial: int
    outcome: str
    reaction_time_s: float | None = None
    onset_t_s: float | None = None
    reaction_t_s: float | None = None
    onset_level: str = ""
    onset_link: str = ""
    onset_distance_m: float | None = None
    d_ha_m: float | None = None
    d_ps_m: float | None = None
    min_distance_m: float | None = None
    tcp_speed_at_onset_m_s: float | None = None
    hand_speed_at_reaction_m_s: float | None = None
    robot_stopped_by: str = ""
    hand_x_m: float | None = None
    hand_y_m: float | None = None
    hand_z_m: float | None = None
    note: str = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # a non-finite number is no number (an empty cell)
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                object.__setattr__(self, f.name, None)


def read_trials(path: str | Path) -> list[TrialResult]:
    """Read a ``trials.csv`` (or a folder holding one).

    Raises:
        ValueError: naming file and line, for a missing column or a malformed number.
    """
    path = Path(path)
    if path.is_dir():
        path = path / TRIALS_FILE
    kinds = {f.name: f.type for f in dataclasses.fields(TrialResult)}
    out = []
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in ("participant", "trial", "outcome", "reaction_time_s") if c not in (reader.fieldnames or ())]
        if missing:
            raise UsageError(f"{path}: missing column(s) {', '.join(missing)}")
        for line, row in enumerate(reader, start=2):
            values = {}
            for name, text in row.items():
                if name not in kinds or text is None:
                    continue
                kind = kinds[name]
                try:
                    if kind == "int":
                        values[name] = int(text)
                    elif "float" in kind:
                        values[name] = None if text == "" else float(text)
                    else:
                        values[name] = text
                except ValueError:
                    raise UsageError(f"{path}:{line}: column {name}: not a number: {text!r}") from None
            rt = values.get("reaction_time_s")
            if rt is not None and not (math.isfinite(rt) and rt >= 0):
                raise UsageError(f"{path}:{line}: reaction_time_s must be a non-negative number, got {rt!r}")
            out.append(TrialResult(**values))
    return out


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class Summary:
    """Reaction-time statistics of a group of trials (s).

    Attributes:
        label: participant ID or ``"all"``.
        trials: trials recorded; measured: those with a reaction time.
        outcomes: count per outcome.
        mean_s, sd_s: mean and sample standard deviation (ddof 1; NaN below 2 values).
        fastest_s, slowest_s: extreme reaction times, with the (participant, trial) they came from.
    """

    label: str
    trials: int
    measured: int
    outcomes: dict[str, int]
    mean_s: float
    sd_s: float
    fastest_s: float
    fastest: tuple[str, int] | None
    slowest_s: float
    slowest: tuple[str, int] | None


def summarize(trials: Iterable[TrialResult], label: str = "all") -> Summary:
    """Mean ± SD, fastest and slowest of the trials that have a reaction time."""
    trials = list(trials)
    timed = [t for t in trials if t.reaction_time_s is not None]
    x = np.array([t.reaction_time_s for t in timed], dtype=float)
    outcomes: dict[str, int] = {}
    for t in trials:
        outcomes[t.outcome] = outcomes.get(t.outcome, 0) + 1
    if not len(x):
        return Summary(label, len(trials), 0, outcomes, math.nan, math.nan, math.nan, None, math.nan, None)
    lo, hi = int(np.argmin(x)), int(np.argmax(x))
    return Summary(label, len(trials), len(x), outcomes, float(x.mean()),
                   float(x.std(ddof=1)) if len(x) > 1 else math.nan,
                   float(x[lo]), (timed[lo].participant, timed[lo].trial),
                   float(x[hi]), (timed[hi].participant, timed[hi].trial))


def summaries(trials: Iterable[TrialResult]) -> tuple[list[Summary], Summary]:
    """Per participant (in order of first appearance) and overall (all trials pooled)."""
    trials = list(trials)
    names = list(dict.fromkeys(t.participant for t in trials))
    return [summarize([t for t in trials if t.participant == n], n) for n in names], summarize(trials)


def format_report(per: Sequence[Summary], overall: Summary) -> str:
    """A readable table: per participant and overall, with the paper's numbers."""
    def ms(v: float) -> str:
        return "   -  " if not math.isfinite(v) else f"{v:.4f}"

    lines = [f"{'participant':14s} {'n':>3s} {'mean s':>7s} {'SD s':>7s} {'fastest':>7s} {'slowest':>7s}  other outcomes"]
    for s in [*per, overall] if len(per) != 1 else per:
        other = ", ".join(f"{k} {v}" for k, v in sorted(s.outcomes.items()) if k != "reacted") or "-"
        lines.append(f"{s.label:14s} {s.measured:3d} {ms(s.mean_s):>7s} {ms(s.sd_s):>7s} "
                     f"{ms(s.fastest_s):>7s} {ms(s.slowest_s):>7s}  {other}")
    if overall.fastest is not None:
        lines.append(f"fastest: {overall.fastest[0]} trial {overall.fastest[1]}; "
                     f"slowest: {overall.slowest[0]} trial {overall.slowest[1]}")
    lines.append(f"paper (sec. IV): {PAPER['mean_s']:.4f} ± {PAPER['sd_s']:.4f} s, fastest "
                 f"{PAPER['fastest_s']:.4f} s, slowest {PAPER['slowest_s']:.4f} s (system delays included)")
    return "\n".join(lines)


def _summary_dict(s: Summary) -> dict:
    d = dataclasses.asdict(s)
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


# --------------------------------------------------------------------------- config output


def write_config(source: str | Path, out: str | Path, reaction_time_s: float) -> Path:
    """Copy the cell configuration ``source`` to ``out`` with ``safety.reaction_time_s`` replaced
    (every other line, comments included, kept); validated by loading it back.

    Raises:
        ValueError: ``reaction_time_s`` not a positive number, or ``out`` exists.
        ConfigError: the source is not a valid configuration, or the result does not load back.
    """
    if not (math.isfinite(reaction_time_s) and reaction_time_s > 0):
        raise UsageError(f"reaction time must be a positive number, got {reaction_time_s!r}")
    source, out = Path(source), Path(out)
    load_config(source)
    if out.exists():
        raise UsageError(f"{out} exists: not overwritten")
    lines = source.read_text(encoding="utf-8").splitlines(keepends=True)
    value = f"{reaction_time_s:.4f}"
    table, header_at, done = "", None, False
    key = re.compile(r"^(\s*reaction_time_s\s*=\s*)([^#\r\n]*?)(\s*(#.*)?)(\r?\n)?$")
    for i, line in enumerate(lines):
        head = re.match(r"^\s*\[+\s*([^\]]+?)\s*\]+", line)
        if head:
            table = head.group(1)
            if table == "safety":
                header_at = i
            continue
        m = key.match(line)
        if table == "safety" and m:
            old_value, tail, comment, newline = m.group(2), m.group(3), m.group(4), m.group(5) or ""
            if comment:  # keep the comment in its column when the new value fits
                width = len(old_value) + len(tail) - len(tail.lstrip())
                comment = " " * max(1, width - len(value)) + comment
            lines[i] = m.group(1) + value + (comment or "") + newline
            done = True
    if not done:
        if header_at is None:
            raise ConfigError(f"{source}: no [safety] table")
        lines.insert(header_at + 1, f"reaction_time_s = {value}\n")
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text("".join(lines), encoding="utf-8")
    try:
        loaded = load_config(tmp)
    except ConfigError:
        tmp.unlink()
        raise
    if loaded.safety.reaction_time_s != float(value):
        tmp.unlink()
        raise ConfigError(f"{out}: reaction_time_s reads back as {loaded.safety.reaction_time_s}, not {value}")
    os.replace(tmp, out)
    return out


# --------------------------------------------------------------------------- plots


def plot_participants(per: Sequence[Summary], path: str | Path) -> Path:
    """Write :func:`participants_figure` to ``path`` (PNG)."""
    return _save(participants_figure(per), path)


def plot_trial(recording: str | Path, trial: TrialResult, path: str | Path, threshold_m_s: float = 0.1,
               before_s: float = 1.0, after_s: float = 1.0) -> Path:
    """Write :func:`trial_figure` to ``path`` (PNG)."""
    return _save(trial_figure(recording, trial, threshold_m_s, before_s, after_s), path)


def _save(fig, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def participants_figure(per: Sequence[Summary]):
    """Bar chart of each participant's mean reaction time ± SD, s (like the paper's fig. 4), with
    the paper's mean as a reference line; shared style, the legend outside the bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    use_matplotlib_style()
    fig, ax = plt.subplots(figsize=(max(6.0, 0.8 * len(per) + 3.5), 4.0))
    labels = [s.label for s in per]
    means = [s.mean_s if math.isfinite(s.mean_s) else 0.0 for s in per]
    sds = [s.sd_s if math.isfinite(s.sd_s) else 0.0 for s in per]
    ax.bar(labels, means, yerr=sds, capsize=4, color="#4c72b0", label="mean ± SD")
    ax.axhline(PAPER["mean_s"], **line_style("reference", f"paper mean {PAPER['mean_s']} s"))
    ax.set_ylim(0.0, max([m + sd for m, sd in zip(means, sds)] + [PAPER["mean_s"]]) * 1.15)
    ax.set_ylabel("reaction time, s")
    ax.set_xlabel("participant")
    ax.set_title("Reaction time to the haptic stimulus\n(mean ± SD per participant)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return fig


def trial_figure(recording: str | Path, trial: TrialResult, threshold_m_s: float = 0.1,
                 before_s: float = 1.0, after_s: float = 1.0):
    """Distance hand <-> robot (m, top) and hand speed (m/s, bottom) around one trial's onset,
    over the time from the onset (s), from the cell's recording (like the paper's figs. 5-6),
    with the HAD (``d_ha``), PSD and threshold lines in the shared style and the stopwatch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from coboguider.io.recording import ASSESSMENT_FILE, BODIES_FILE
    from coboguider.io.traces import read_body_traces
    from coboguider.viewer.recording import read_assessments

    if trial.onset_t_s is None:
        raise ValueError(f"trial {trial.trial} has no stimulus onset to plot")
    use_matplotlib_style()
    recording = Path(recording)
    a = read_assessments(recording / ASSESSMENT_FILE)
    hands = read_body_traces(recording / BODIES_FILE)
    body = next(iter(hands.values())) if len(hands) == 1 else hands["hand"]
    t0 = trial.onset_t_s
    end = (trial.reaction_t_s or t0) + after_s
    sel_a = (a.t >= t0 - before_s) & (a.t <= end)
    sel_b = (body.t >= t0 - before_s) & (body.t <= end)
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(9.0, 5.5))
    top.plot(a.t[sel_a] - t0, a.distance[sel_a], **line_style("distance", "distance hand - robot"))
    if trial.d_ha_m is not None:
        top.axhline(trial.d_ha_m, **line_style("d_ha", f"HAD (d_ha) {trial.d_ha_m:.2f} m"))
    if trial.d_ps_m is not None:
        top.axhline(trial.d_ps_m, **line_style("psd", f"PSD {trial.d_ps_m:.2f} m"))
    top.set_ylabel("distance, m")
    bottom.plot(body.t[sel_b] - t0, np.linalg.norm(body.velocity[sel_b], axis=1), color="#ff7f0e", label="hand speed")
    bottom.axhline(threshold_m_s, **line_style("reference", f"threshold {threshold_m_s:g} m/s"))
    bottom.set_ylabel("hand speed, m/s")
    bottom.set_xlabel("time from stimulus onset, s")
    for ax in (top, bottom):
        ax.axvline(0.0, color=level_css(Level.CLEAR), linewidth=1, label="stimulus onset")
        if trial.reaction_time_s is not None:
            ax.axvline(trial.reaction_time_s, color=level_css(Level.STOP), linewidth=1, label="reaction")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    rt = "no reaction" if trial.reaction_time_s is None else f"t_r = {trial.reaction_time_s:.4f} s"
    top.set_title(f"participant {trial.participant}, trial {trial.trial}: {rt}")
    return fig


# --------------------------------------------------------------------------- the protocol


@dataclass(frozen=True)
class Protocol:
    """Settings of the reaction-time protocol (SI units).

    Attributes:
        trials: completed trials per participant (paper: 10); a trial spoilt by the cell
            (outcome in :data:`RETRIED`) is recorded and done again, up to ``retries`` times in all.
        retries: most spoilt trials done again per run.
        speed_m_s: TCP approach speed, m/s (an upper bound along the whole joint path).
        return_speed_m_s: TCP speed of the return to the start pose, m/s.
        standoff_m: the approach target: TCP this far above the recorded hand position, m
            (inside the PSD, so a hand that stays put always gets the robot stopped by the monitor).
        reaction_timeout_s: no reaction this long after the onset: ``no_reaction``, s.
        still_s: the hand must be still this long before a trial, s ...
        settle_s: ... and the level CLEAR this long (a reaction to an earlier cue, e.g. the
            bracelet's STOP while the cell starts, shows within it), s.
        ready_timeout_s: longest wait for a still hand (``not_ready`` after it), s.
        stimulus_intensity: lowest bracelet intensity while WARN, in [0, 1] (1: constant stimulus).
        ramp_s: acceleration time of each joint move, s.
        home_tolerance_rad: the robot is at its start pose within this, per joint, rad.
        move_timeout_s: longest wait for the robot to come back to its start pose, s.
    """

    trials: int = 10
    retries: int = 10
    speed_m_s: float = 0.05
    return_speed_m_s: float = 0.2
    standoff_m: float = 0.10
    reaction_timeout_s: float = 3.0
    still_s: float = 0.5
    settle_s: float = 1.0
    ready_timeout_s: float = 30.0
    stimulus_intensity: float = 1.0
    ramp_s: float = 0.2
    home_tolerance_rad: float = 2e-3
    move_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        for name in ("speed_m_s", "return_speed_m_s", "reaction_timeout_s", "still_s", "settle_s", "ready_timeout_s",
                     "ramp_s", "home_tolerance_rad", "move_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise UsageError(f"{name} must be a positive number, got {value!r}")
        if self.trials < 1 or self.retries < 0:
            raise UsageError(f"trials must be at least 1 and retries at least 0, got {self.trials}, {self.retries}")
        if not (math.isfinite(self.standoff_m) and self.standoff_m >= 0):
            raise UsageError(f"standoff_m must be a non-negative number, got {self.standoff_m!r}")
        if not 0.0 <= self.stimulus_intensity <= 1.0:
            raise UsageError(f"stimulus_intensity must be in [0, 1], got {self.stimulus_intensity!r}")


RETRIED = frozenset({"input_fault", "not_ready", "robot_refused"})
"""Outcomes that say nothing about the participant (the cell failed): the trial is done again."""


class Observer:
    """What happens around the trials, for whoever needs to know (the demo's simulated participant)."""

    def trial_started(self, trial: int) -> None:
        """The robot starts its approach of ``trial``."""

    def trial_ended(self, result: TrialResult) -> None:
        """``result`` has been written to ``trials.csv``."""

    def robot_home(self) -> None:
        """The robot is back at its start pose."""


def _wait(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.01) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def _snapshot(samples: deque) -> tuple:
    while True:
        try:
            return tuple(samples)
        except RuntimeError:  # appended to meanwhile
            continue


class TrialRunner:
    """The protocol on an entered :class:`~coboguider.live.Cell` (the monitor loop must not run
    yet: :meth:`run` starts it on a thread and stops it at the end).

    Args:
        cell: the live cell (robot link, bracelet, mocap, recorder, loop).
        protocol: the protocol settings.
        participant: participant ID (letters, digits, ``_.-``).
        observer: told about trial starts and ends.
    """

    def __init__(self, cell, protocol: Protocol, participant: str, observer: Observer | None = None):
        if not _PARTICIPANT_RE.fullmatch(participant or ""):
            raise UsageError(f"participant ID {participant!r}: use 1-64 letters, digits, '_', '.', '-'")
        self.cell, self.protocol, self.participant = cell, protocol, participant
        self.observer = observer or Observer()
        config: CellConfig = cell.config
        self.safety = config.safety
        self.kinematics = ArmKinematics(config.robot.tcp_xyz_m, config.robot.model)
        if config.haptic.warn_floor != protocol.stimulus_intensity:
            raise UsageError(f"the cell's haptic.warn_floor {config.haptic.warn_floor} is not the protocol's "
                             f"stimulus_intensity {protocol.stimulus_intensity}: build the cell from "
                             f"protocol_config(config, protocol)")
        self.watch = Stopwatch(config.bodies[0].name, config.safety.hand_speed_threshold_m_s)
        cell.loop.add_sink(self.watch)
        self.robot = cell.robot
        self.q_start: np.ndarray | None = None
        self.results: list[TrialResult] = []
        self._ready_after = -math.inf  # the still window must start after this (robot back home), s

    def run(self) -> list[TrialResult]:
        """Run every trial, appending each to ``trials.csv`` in the cell's folder; the results.

        Raises:
            RuntimeError: no valid input within ``ready_timeout_s`` at the start, or the robot
                could not be brought back to its start pose (the trials so far are saved).
        """
        thread = threading.Thread(target=self.cell.run, name="monitor-loop", daemon=True)
        thread.start()
        out = DurableCsv(Path(self.cell.folder) / TRIALS_FILE, TRIAL_COLUMNS)
        try:
            w = self.watch
            if not _wait(lambda: w.level == Level.CLEAR and w.robot is not None, self.protocol.ready_timeout_s):
                last = self.cell.loop.last
                raise DeviceError(f"the monitor never reported CLEAR within {self.protocol.ready_timeout_s:.0f} s "
                                   f"(last: {'nothing' if last is None else last.reason})")
            self.q_start = w.robot.q.copy()
            log.info("start pose %s rad; TCP at %s m", np.round(self.q_start, 4),
                     np.round(self.kinematics.tcp(self.q_start).translation, 3))
            done, i = 0, 0
            while done < self.protocol.trials and i < self.protocol.trials + self.protocol.retries:
                i += 1
                result = self._trial(i)
                done += result.outcome not in RETRIED
                out.append(dataclasses.asdict(result))
                self.results.append(result)
                log.info("trial %d: %s%s", i, result.outcome,
                         "" if result.reaction_time_s is None else f" {result.reaction_time_s:.4f} s")
                self.observer.trial_ended(result)
                if not self._return_home():
                    raise DeviceError("the robot did not return to its start pose: protocol ended")
                self._ready_after = time.monotonic()
                self.observer.robot_home()
        finally:
            out.close()
            self.cell.stop()
            thread.join(timeout=10.0)
        return self.results

    # -- steps
    def _hand_still(self) -> np.ndarray | None:
        """Mean hand position over the last ``still_s`` (all after the robot came home) if it was
        still and the level CLEAR for ``settle_s``, else None."""
        now, still_s = time.monotonic(), self.protocol.still_s
        samples = _snapshot(self.watch.hand_samples)
        if self.watch.level != Level.CLEAR or now - self.watch.unclear_t < self.protocol.settle_s:
            return None
        if not samples or now - samples[-1][0] > self.safety.stale_limit_s:
            return None
        recent = [s for s in samples if s[0] >= now - still_s]
        if samples[0][0] > now - still_s or now - still_s < self._ready_after or not recent:
            return None
        if max(s[2] for s in recent) > self.safety.hand_speed_threshold_m_s:
            return None
        return np.mean([s[1] for s in recent], axis=0)

    def _trial(self, i: int) -> TrialResult:
        p = self.protocol
        base = {"participant": self.participant, "trial": i}
        hand = None
        end = time.monotonic() + p.ready_timeout_s
        while hand is None and time.monotonic() < end:
            hand = self._hand_still()
            if hand is None:
                time.sleep(0.01)
        if hand is None:
            return TrialResult(**base, outcome="not_ready",
                               note=f"hand not still and level CLEAR within {p.ready_timeout_s:.0f} s")
        base.update(hand_x_m=float(hand[0]), hand_y_m=float(hand[1]), hand_z_m=float(hand[2]))
        target = hand + np.array([0.0, 0.0, p.standoff_m])
        ik = self.kinematics.solve(target, self.q_start)
        if not ik.success:
            return TrialResult(**base, outcome="ik_failed",
                               note=f"TCP {np.round(target, 3).tolist()} m: error {ik.position_error_m:.4f} m, "
                                    f"{ik.axis_error_rad:.4f} rad")
        speed = self.kinematics.joint_speed_for(self.q_start, ik.q, p.speed_m_s)
        if not math.isfinite(speed):
            return TrialResult(**base, outcome="no_stimulus", note="the target is the start pose")
        events = self.watch.arm()
        self.observer.trial_started(i)
        if not self.robot.move_j(ik.q, speed, speed / p.ramp_s):
            self.watch.disarm()
            return TrialResult(**base, outcome="robot_refused", note="moveJ not accepted (see the log)")
        travel_s = float(np.max(np.abs(ik.q - self.q_start))) / speed + 2 * p.ramp_s + 1.0
        approach_end = time.monotonic() + travel_s
        while not self.watch.done.is_set():
            now = time.monotonic()
            if events.onset_t is not None:
                if now > events.onset_t + p.reaction_timeout_s:
                    break
            elif now > approach_end:
                break
            self.watch.done.wait(0.01)
        by_monitor = events.stop_t is not None and (events.reaction_t is None or events.stop_t <= events.reaction_t)
        if not by_monitor:
            self.robot.stop()  # end the approach (a later STOP of the monitor is harmless)
        self.watch.disarm()
        stopped_by = "monitor" if by_monitor else "protocol"
        return self._result(base, events, stopped_by)

    def _result(self, base: dict, ev: TrialEvents, stopped_by: str) -> TrialResult:
        if ev.onset_t is None:
            outcome = "input_fault" if ev.fault else "no_stimulus"
            return TrialResult(**base, outcome=outcome, min_distance_m=ev.min_distance_m, robot_stopped_by=stopped_by,
                               note=ev.fault or "the robot reached its target without HAD entry")
        if ev.moving_at_onset:
            outcome, rt, note = "moving_at_onset", None, f"hand speed {ev.onset_hand_speed_m_s:.3f} m/s at the onset"
        elif ev.reaction_t is not None:
            outcome, rt, note = "reacted", ev.reaction_t - ev.onset_t, ""
        else:
            outcome, rt, note = "no_reaction", None, f"no hand speed above the threshold within {self.protocol.reaction_timeout_s} s"
        if ev.fault:
            note = (note + "; " if note else "") + f"input fault after the onset: {ev.fault}"
        tcp_speed = None
        if ev.onset_robot is not None:
            tcp_speed = float(np.linalg.norm(self.kinematics.tcp_velocity(ev.onset_robot.q, ev.onset_robot.qd)))
        return TrialResult(**base, outcome=outcome, reaction_time_s=rt, onset_t_s=ev.onset_t,
                           reaction_t_s=ev.reaction_t, onset_level=ev.onset_level, onset_link=ev.onset_link,
                           onset_distance_m=ev.onset_distance_m, d_ha_m=ev.d_ha_m, d_ps_m=ev.d_ps_m,
                           min_distance_m=ev.min_distance_m, tcp_speed_at_onset_m_s=tcp_speed,
                           hand_speed_at_reaction_m_s=None if ev.reaction_t is None else ev.reaction_speed_m_s,
                           robot_stopped_by=stopped_by, note=note)

    def _at_rest(self) -> bool:
        r = self.watch.robot
        return r is not None and time.monotonic() - r.t < 0.1 and float(np.max(np.abs(r.qd))) < 1e-3

    def _at_home(self) -> bool:
        r = self.watch.robot
        return self._at_rest() and float(np.max(np.abs(r.q - self.q_start))) < self.protocol.home_tolerance_rad

    def _return_home(self) -> bool:
        """Back to the start pose at ``return_speed_m_s``; a move stopped by the monitor is sent
        again once the level has left STOP (or retreats from a hand that stays inside the PSD)."""
        p = self.protocol
        end = time.monotonic() + p.move_timeout_s
        _wait(self._at_rest, 2.0)
        while time.monotonic() < end:
            if self._at_home():
                return True
            if self.watch.level == Level.STOP:
                log.info("retreating to the start pose while STOP (%s)", self.cell.loop.last.reason
                         if self.cell.loop.last is not None else "")
            q = self.watch.robot.q
            speed = self.kinematics.joint_speed_for(q, self.q_start, p.return_speed_m_s)
            if math.isfinite(speed) and not self.robot.move_j(self.q_start, speed, speed / p.ramp_s):
                time.sleep(0.1)
                continue
            lead = float(np.max(np.abs(q - self.q_start)))
            moving_s = (lead / speed if math.isfinite(speed) else 0.0) + 2 * p.ramp_s + 0.5
            _wait(lambda: self._at_home(), min(moving_s, max(0.0, end - time.monotonic())))
            _wait(self._at_rest, 1.0)
        return self._at_home()


# --------------------------------------------------------------------------- demo participant


@dataclass
class DemoStimulus:
    """One cue the simulated hand felt (times monotonic s).

    Attributes:
        t_render_s: when the bracelet emulator rendered the cue (its receive time of the command).
        delay_s: reaction delay drawn, s: cue rendered -> hand speed above the threshold
            (None: missed, or a reaction already pending).
        outcome: ``"withdrew"``, ``"missed"``, ``"already_reacting"`` or ``"already_away"`` (the
            hand has withdrawn and not come back yet: it stays where it is).
        t_cross_s: when the hand's speed crosses the threshold (``t_render_s + delay_s``).
        t_sample_s: when the first mocap sample above the threshold was generated.
    """

    t_render_s: float
    delay_s: float | None
    outcome: str
    t_cross_s: float | None = None
    t_sample_s: float | None = None


def threshold_time(distance_m: float, duration_s: float, speed_m_s: float) -> float:
    """Time into a minimum-jerk move (rest to rest, ``distance_m`` in ``duration_s``) at which its
    speed first reaches ``speed_m_s``, s."""
    peak = 1.875 * distance_m / duration_s
    if speed_m_s >= peak:
        raise UsageError(f"the move's peak speed {peak:.3f} m/s never exceeds {speed_m_s} m/s")
    lo, hi = 0.0, 0.5
    for _ in range(60):
        s = (lo + hi) / 2
        lo, hi = (s, hi) if 30 * s * s * (1 - s) ** 2 * distance_m / duration_s < speed_m_s else (lo, s)
    return hi * duration_s


class DemoHand:
    """The simulated participant's hand for ``--demo``: a mocap motion (elapsed s -> position m,
    velocity m/s, robot base frame = mocap frame in the demo).

    It rests at a point (with a small tremor well below the speed threshold); when told a cue was
    rendered (:meth:`stimulate`) it draws a delay from ``feedback`` (``max(min_reaction_s,
    N(mean, sd))``, or a miss with ``miss_rate``; seeded) and withdraws ``withdraw_m`` along
    ``direction`` in a minimum-jerk move timed so that its speed crosses ``threshold_m_s``
    exactly ``delay_s`` after the rendering (at most once until it comes back: withdrawals do not
    add up). :meth:`come_back` returns it to a new rest point (``rest_m`` jittered by up to
    ``jitter_m`` in x and y).
    """

    def __init__(self, rest_m: Sequence[float], feedback: Feedback = HAPTIC, seed: int = 0,
                 threshold_m_s: float = 0.1, tremor_m: float = 0.002, tremor_hz: float = 3.0,
                 jitter_m: float = 0.03, withdraw_m: float = 0.3, withdraw_s: float = 0.35,
                 direction: Sequence[float] = (-1.0, 0.0, 0.0), come_back_s: float = 1.0):
        self.rest_m = np.asarray(rest_m, dtype=float)
        self.feedback, self.threshold_m_s = feedback, threshold_m_s
        self._rng = np.random.default_rng(seed)
        self._tremor_phase = self._rng.uniform(0, 2 * math.pi, 3)
        self._tremor_m, self._w = tremor_m, 2 * math.pi * tremor_hz
        self.jitter_m, self.withdraw_m, self.withdraw_s, self.come_back_s = jitter_m, withdraw_m, withdraw_s, come_back_s
        self.direction = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
        self._lead_s = threshold_time(withdraw_m, withdraw_s, threshold_m_s)
        self._offset_s = math.inf  # time.monotonic() - motion time
        self._plan: tuple = (None, self.rest_m.copy())  # (moving segment or None, resting point after it)
        self._pending: DemoStimulus | None = None
        self._away = False
        self.stimuli: list[DemoStimulus] = []
        self._lock = threading.Lock()

    def motion_time(self, t_mono_s: float) -> float:
        """Motion time (s) of a ``time.monotonic()`` instant."""
        return t_mono_s - self._offset_s

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        now = time.monotonic()
        self._offset_s = min(self._offset_s, now - t_s)
        segment, rest = self._plan
        if segment is not None and t_s >= segment.t0_s:
            p, v, _ = segment.at(t_s)
            if t_s > segment.t1_s:
                p, v = rest, np.zeros(3)
        else:
            start = rest if segment is None else segment.at(segment.t0_s)[0]
            arg = self._w * t_s + self._tremor_phase
            p, v = start + self._tremor_m * np.sin(arg), self._tremor_m * self._w * np.cos(arg)
        pending = self._pending
        if pending is not None and pending.t_sample_s is None and float(np.linalg.norm(v)) > self.threshold_m_s:
            pending.t_sample_s = now
        return p, v

    def stimulate(self, t_render_s: float) -> DemoStimulus:
        """A cue rendered at ``t_render_s`` (monotonic s): maybe withdraw after a drawn delay."""
        fb = self.feedback
        with self._lock:
            if self._pending is not None and self._pending.t_sample_s is None:
                stim = DemoStimulus(t_render_s, None, "already_reacting")
            elif self._away:
                stim = DemoStimulus(t_render_s, None, "already_away")
            elif fb.name == "none" or (fb.miss_rate > 0 and self._rng.random() < fb.miss_rate):
                stim = DemoStimulus(t_render_s, None, "missed")
            else:
                delay = max(fb.min_reaction_s, float(self._rng.normal(fb.reaction_mean_s, fb.reaction_sd_s)))
                t_cross = t_render_s + delay
                start = self.motion_time(t_cross) - self._lead_s
                _, rest = self._plan
                end = rest + self.withdraw_m * self.direction
                self._plan = (quintic(start, self.withdraw_s, (rest, np.zeros(3), np.zeros(3)),
                                      (end, np.zeros(3), np.zeros(3))), end)
                stim = DemoStimulus(t_render_s, delay, "withdrew", t_cross)
                self._pending, self._away = stim, True
            self.stimuli.append(stim)
            return stim

    def come_back(self) -> np.ndarray:
        """Move (minimum jerk, ``come_back_s``) to a new rest point near ``rest_m``; returns it."""
        with self._lock:
            segment, here = self._plan
            target = self.rest_m + np.r_[self._rng.uniform(-self.jitter_m, self.jitter_m, 2), 0.0]
            t0 = self.motion_time(time.monotonic())
            if segment is not None and t0 < segment.t1_s:  # still moving: come back from where it goes
                t0 = segment.t1_s
            self._plan = (quintic(t0, self.come_back_s, (here, np.zeros(3), np.zeros(3)),
                                  (target, np.zeros(3), np.zeros(3))), target)
            self._pending, self._away = None, False
            return target


def rendered(state) -> bool:
    """True when the bracelet emulator's state is a felt cue (any output on, or STOP)."""
    return state.mode == "STOP" or (state.mode != "OFF" and max(state.left, state.right, state.force) > 0)


class DemoParticipant(Observer):
    """Feels the bracelet emulator for the :class:`DemoHand` (a thread polling its rendered state
    every ``period_s``; the render time is the emulator's receive time of the command that turned
    the cue on, so the poll's lateness, far below the shortest reaction drawn, costs no accuracy;
    a faster poll only takes CPU time from the monitor sharing this process) during trials only, from the start of the approach to the trial's end (cues while
    the cell starts or the robot returns are not the protocol's stimulus), and writes
    ``simulated.csv`` (the truth behind each trial, and the system delays)."""

    COLUMNS = ("trial", "simulated_outcome", "simulated_delay_s", "measured_s", "system_delay_s",
               "bracelet_delay_s", "sampling_delay_s", "mocap_delay_s", "render_t_s", "cross_t_s", "sample_t_s")

    def __init__(self, hand: DemoHand, bracelet, folder: str | Path, period_s: float = 0.005):
        self.hand, self.bracelet, self.period_s = hand, bracelet, period_s
        self.out = DurableCsv(Path(folder) / SIMULATED_FILE, self.COLUMNS)
        self.rows: list[dict] = []
        self._mark = 0
        self._in_trial = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="demo-participant", daemon=True)

    def start(self) -> DemoParticipant:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.out.close()

    def _run(self) -> None:
        felt = False
        while not self._stop.wait(self.period_s):
            on = rendered(self.bracelet.state)
            if on and not felt and self._in_trial.is_set():
                self.hand.stimulate(self._render_time())
            felt = on

    def _render_time(self) -> float:
        received = self.bracelet.received
        t = received[-1].t if received else time.monotonic()
        for entry in reversed(received):
            if not rendered(entry.state):
                break
            t = entry.t
        return t

    def trial_started(self, trial: int) -> None:
        self._mark = len(self.hand.stimuli)
        self._in_trial.set()

    def trial_ended(self, result: TrialResult) -> None:
        self._in_trial.clear()
        felt = self.hand.stimuli[self._mark:]
        stim = felt[0] if felt else None
        row = {"trial": result.trial, "simulated_outcome": "no_cue" if stim is None else stim.outcome,
               "measured_s": result.reaction_time_s}
        if stim is not None:
            row.update(simulated_delay_s=stim.delay_s, render_t_s=stim.t_render_s, cross_t_s=stim.t_cross_s,
                       sample_t_s=stim.t_sample_s)
            if result.onset_t_s is not None:
                row["bracelet_delay_s"] = stim.t_render_s - result.onset_t_s
            if stim.t_sample_s is not None and stim.t_cross_s is not None:
                row["sampling_delay_s"] = stim.t_sample_s - stim.t_cross_s
                if result.reaction_t_s is not None:
                    row["mocap_delay_s"] = result.reaction_t_s - stim.t_sample_s
            if stim.delay_s is not None and result.reaction_time_s is not None:
                row["system_delay_s"] = result.reaction_time_s - stim.delay_s
        self.out.append(row)
        self.rows.append(row)
        self._mark = len(self.hand.stimuli)

    def robot_home(self) -> None:
        self.hand.come_back()


# --------------------------------------------------------------------------- runs


@dataclass
class RunResult:
    """What one participant's run did.

    Attributes:
        folder: the run folder (``trials.csv``, the cell's recording, plots, ``summary.json``).
        trials: the trials, in order.
        summary: their statistics.
        delays: system delays and latencies (s; the demo adds the simulated truth).
        simulated: the demo's per-trial truth rows (``simulated.csv``), else empty.
    """

    folder: Path
    trials: list[TrialResult]
    summary: Summary
    delays: dict = field(default_factory=dict)
    simulated: list[dict] = field(default_factory=list)


def _stats(values: Sequence[float]) -> dict:
    x = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if not len(x):
        return {"n": 0}
    return {"n": int(len(x)), "mean_s": float(x.mean()), "median_s": float(np.median(x)),
            "min_s": float(x.min()), "max_s": float(x.max()), "p99_s": float(np.percentile(x, 99))}


def cell_delays(cell) -> dict:
    """Latencies of the live stack (s): monitor loop (sample arrival -> cue handed to the driver),
    robot link (child first sight -> parent), bracelet (sample arrival -> mode change written)."""
    haptic = cell.haptic.stats().onset_latency
    return {"loop_arrival_to_cue": _stats(cell.loop.stats.latencies_s),
            "robot_link": _stats(cell.robot.stats().latencies_s),
            "bracelet_onset_write": dataclasses.asdict(haptic) if dataclasses.is_dataclass(haptic) else str(haptic)}


def protocol_config(config: CellConfig, protocol: Protocol) -> CellConfig:
    """``config`` with the protocol's stimulus: every WARN cue at least ``stimulus_intensity``
    (``[haptic] warn_floor``), a constant stimulus from the HAD entry on."""
    return config.with_haptic(warn_floor=protocol.stimulus_intensity)


def on_emulators(config: CellConfig, host: str) -> CellConfig:
    """``config`` with the robot, mocap and allow-list on the emulators' loopback ``host``."""
    if config.robot.reaction == "observe":
        raise UsageError("robot.reaction = observe: the protocol needs to move and stop the robot")
    robot = dataclasses.replace(config.robot, host=host)
    mocap = dataclasses.replace(config.mocap, bind_host=host, bind_port=0, allowed_sources=(host,),
                                rotation=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), translation_m=(0.0, 0.0, 0.0))
    return dataclasses.replace(config, robot=robot, mocap=mocap)


DEMO_HAND_M = (-0.70, -0.10, 0.10)
"""Where the simulated hand rests, base frame, m (in front of the robot, above the bench)."""
DEMO_START_ABOVE_M = 0.62
"""The demo robot's start pose: TCP this far above the resting hand, tool down, m."""
DEMO_SEED_Q = (-0.019, -1.351, 1.867, -2.087, -1.571, -1.589)
"""IK seed of the demo start pose (the simulated cell's drop_up waypoint, tool down), rad."""


def run_demo(config: CellConfig, protocol: Protocol, participant: str, folder: str | Path, *, seed: int = 0,
             host: str = "127.0.0.1", feedback: Feedback = HAPTIC, plots: bool = True) -> RunResult:
    """The protocol on the emulated cell with a :class:`DemoHand` (see the module docstring)."""
    from coboguider.demo import EmulatedCell

    folder = Path(folder)
    config = protocol_config(on_emulators(config, host), protocol)
    kin = ArmKinematics(config.robot.tcp_xyz_m, config.robot.model)
    start = kin.solve(np.asarray(DEMO_HAND_M) + [0.0, 0.0, DEMO_START_ABOVE_M], np.asarray(DEMO_SEED_Q))
    if not start.success:
        raise UsageError(f"no IK solution for the demo start pose (error {start.position_error_m:.4f} m)")
    hand = DemoHand(DEMO_HAND_M, feedback, seed, config.safety.hand_speed_threshold_m_s)
    trajectory_dir = folder.with_name(f".{folder.name}.trajectory")
    trajectory_dir.mkdir(parents=True, exist_ok=True)
    trajectory = trajectory_dir / "start.csv"
    np.savetxt(trajectory, np.array([np.r_[0.0, start.q], np.r_[1.0, start.q]]), delimiter=",",
               header="t,q0,q1,q2,q3,q4,q5", comments="")
    session = {"kind": "reaction-time demo", "participant": participant, "seed": seed,
               "protocol": dataclasses.asdict(protocol), "feedback": dataclasses.asdict(feedback)}
    try:
        with EmulatedCell(folder, config, trajectory=trajectory, motion=hand,
                          auto_resume=False, drives_robot=True, session=session) as emulated:
            participant_sim = DemoParticipant(hand, emulated.bracelet, folder).start()
            emulated.cell.add_cleanup(participant_sim.stop)
            trials = TrialRunner(emulated.cell, protocol, participant, participant_sim).run()
            delays = cell_delays(emulated.cell)
    finally:
        trajectory.unlink(missing_ok=True)
        trajectory_dir.rmdir()
    rows = participant_sim.rows
    for key in ("simulated_delay_s", "measured_s", "system_delay_s", "bracelet_delay_s", "sampling_delay_s",
                "mocap_delay_s"):
        delays[key] = _stats([r.get(key) for r in rows if r.get("system_delay_s") is not None])
    return _finish(folder, trials, delays, rows, config, plots)


def run_cell(config: CellConfig, protocol: Protocol, participant: str, folder: str | Path, *,
             plots: bool = True) -> RunResult:
    """The protocol on the real cell of ``config`` (robot, bracelet and mocap as configured)."""
    from coboguider.live import Cell

    if config.robot.reaction == "observe":
        raise UsageError("robot.reaction = observe: the protocol needs to move and stop the robot")
    folder = Path(folder)
    if folder.exists():
        raise UsageError(f"{folder} exists: a run never writes into an old folder")
    session = {"kind": "reaction-time", "participant": participant, "protocol": dataclasses.asdict(protocol)}
    config = protocol_config(config, protocol)
    with Cell(config, folder, auto_resume=False, drives_robot=True, session=session) as cell:
        trials = TrialRunner(cell, protocol, participant).run()
        delays = cell_delays(cell)
    return _finish(folder, trials, delays, [], config, plots)


def _finish(folder: Path, trials: list[TrialResult], delays: dict, rows: list[dict], config: CellConfig,
            plots: bool) -> RunResult:
    summary = summarize(trials, trials[0].participant if trials else "")
    (folder / SUMMARY_FILE).write_text(json.dumps({"summary": _summary_dict(summary), "delays": delays,
                                                   "paper": PAPER}, indent=1, default=str) + "\n")
    if plots and summary.measured:
        write_plots([summary], trials, {t.participant: folder for t in trials}, folder,
                    config.safety.hand_speed_threshold_m_s)
    return RunResult(folder, trials, summary, delays, rows)


def write_plots(per: Sequence[Summary], trials: Sequence[TrialResult], folders: dict[str, Path], out: Path,
                threshold_m_s: float) -> list[Path]:
    """``participants.png`` (fig. 4) and ``trial-fastest.png`` / ``trial-slowest.png`` (figs. 5-6;
    only for trials whose folder holds the cell's recording)."""
    from coboguider.io.recording import ASSESSMENT_FILE, BODIES_FILE

    out.mkdir(parents=True, exist_ok=True)
    written = [plot_participants(per, out / "participants.png")]
    timed = [t for t in trials if t.reaction_time_s is not None]
    if timed:
        for name, trial in (("fastest", min(timed, key=lambda t: t.reaction_time_s)),
                            ("slowest", max(timed, key=lambda t: t.reaction_time_s))):
            folder = folders[trial.participant]
            if not ((folder / ASSESSMENT_FILE).exists() and (folder / BODIES_FILE).exists()):
                log.warning("no recording in %s: no plot of the %s trial", folder, name)
                continue
            written.append(plot_trial(folder, trial, out / f"trial-{name}.png", threshold_m_s))
    return written


def format_run(result: RunResult) -> str:
    """A readable summary of a run (and, for the demo, measured vs simulated)."""
    lines = [f"run folder: {result.folder}", format_report([result.summary], result.summary)]
    d = result.delays
    if result.simulated:
        sim, meas, system = d.get("simulated_delay_s", {}), d.get("measured_s", {}), d.get("system_delay_s", {})
        if system.get("n"):
            lines.append(f"demo: simulated mean {sim['mean_s']:.4f} s, measured mean {meas['mean_s']:.4f} s over "
                         f"{system['n']} trials; system delay mean {system['mean_s'] * 1e3:.1f} ms "
                         f"(max {system['max_s'] * 1e3:.1f} ms)")
            for key, what in (("bracelet_delay_s", "onset -> bracelet rendered"),
                              ("sampling_delay_s", "hand crosses the threshold -> mocap sample"),
                              ("mocap_delay_s", "mocap sample -> received")):
                s = d.get(key, {})
                if s.get("n"):
                    lines.append(f"  {what}: mean {s['mean_s'] * 1e3:.2f} ms, max {s['max_s'] * 1e3:.2f} ms")
    loop = d.get("loop_arrival_to_cue", {})
    if loop.get("n"):
        lines.append(f"monitor loop sample arrival -> cue: median {loop['median_s'] * 1e6:.0f} µs, "
                     f"p99 {loop['p99_s'] * 1e6:.0f} µs")
    return "\n".join(lines)


# --------------------------------------------------------------------------- command line


def add_parser(commands) -> argparse.ArgumentParser:
    """Add ``reaction-time`` (run the protocol) and ``reaction-time report DIR...`` to an
    ``argparse`` subparsers object; each sets ``func`` to :func:`main_run` / :func:`main_report`."""
    p = commands.add_parser("reaction-time", help="measure the worker's reaction time to the bracelet (paper sec. IV)")
    add_run_arguments(p)
    sub = p.add_subparsers(dest="reaction_time_command")
    report = sub.add_parser("report", help="summarise trials.csv files of several participants")
    report.add_argument("dirs", nargs="+", help="run folders (or trials.csv files)")
    report.add_argument("--out", default="reaction-time-report", help="folder for the plots and summary.json")
    report.add_argument("--config", default=str(DEFAULT_CONFIG), help="configuration copied by --write-config")
    report.add_argument("--write-config", metavar="OUT.toml", help="write --config with the measured t_r")
    report.add_argument("--no-plots", action="store_true", help="no PNG figures")
    report.set_defaults(func=main_report)
    return p


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--participant", help="participant ID (letters, digits, _ . -)")
    p.add_argument("--trials", type=int, default=10, help="trials (default 10, as the paper)")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="cell configuration TOML "
                   "(default models/ur10_reaction_time.toml: PSD 0.20 m, HAD 0.40 m)")
    p.add_argument("--speed", type=float, default=0.05, help="TCP approach speed, m/s")
    p.add_argument("--return-speed", type=float, default=0.2, help="TCP speed back to the start pose, m/s")
    p.add_argument("--standoff", type=float, default=0.10, help="approach target: TCP this far above the hand, m")
    p.add_argument("--timeout", type=float, default=3.0, help="no reaction this long after the onset, s")
    p.add_argument("--stimulus-intensity", type=float, default=1.0, help="lowest WARN intensity, 0..1")
    p.add_argument("--out", help="run folder (default recordings/reaction-time-<participant>-<time>)")
    p.add_argument("--tcp-only", action="store_true", help="the paper's TCP-only distance")
    p.add_argument("--demo", action="store_true", help="against the emulated cell with a simulated hand")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated hand (--demo)")
    p.add_argument("--demo-host", default="127.0.0.1", help="loopback address of the emulators (--demo)")
    p.add_argument("--write-config", metavar="OUT.toml", help="write --config with the measured t_r")
    p.add_argument("--no-plots", action="store_true", help="no PNG figures")
    p.set_defaults(func=main_run)


def main_run(args: argparse.Namespace) -> int:
    """``coboguider reaction-time``: run the protocol, print the result."""
    if not args.participant:
        raise UsageError("--participant is required to run the protocol")
    config = load_config(args.config)
    if args.tcp_only:
        config = config.with_robot(tcp_only=True)
    protocol = Protocol(trials=args.trials, speed_m_s=args.speed, return_speed_m_s=args.return_speed,
                        standoff_m=args.standoff, reaction_timeout_s=args.timeout,
                        stimulus_intensity=args.stimulus_intensity)
    folder = Path(args.out) if args.out else Path("recordings") / time.strftime(
        f"reaction-time-{args.participant}-%Y%m%d-%H%M%S")
    print(f"reaction-time protocol: participant {args.participant}, {args.trials} trials, approach "
          f"{args.speed} m/s, HAD {config.safety.fixed_d_ha_m} m, PSD {config.safety.psd_m} m"
          f"{' (emulated cell, simulated hand)' if args.demo else ''}; trials go to {folder / TRIALS_FILE}",
          flush=True)
    if config.safety.fixed_d_ha_m is None:
        print("warning: the configuration has no fixed_d_ha_m: HAD follows eq. 3, not the paper's constant 0.40 m")
    if args.demo:
        result = run_demo(config, protocol, args.participant, folder, seed=args.seed, host=args.demo_host,
                          plots=not args.no_plots)
    else:
        result = run_cell(config, protocol, args.participant, folder, plots=not args.no_plots)
    print(format_run(result))
    if args.write_config:
        print(f"wrote {write_config(args.config, args.write_config, result.summary.mean_s)} "
              f"(safety.reaction_time_s = {result.summary.mean_s:.4f})")
    return 0


def main_report(args: argparse.Namespace) -> int:
    """``coboguider reaction-time report DIR...``: statistics over several participants' trials."""
    trials: list[TrialResult] = []
    folders: dict[str, Path] = {}
    for d in args.dirs:
        path = Path(d)
        these = read_trials(path)
        folder = path if path.is_dir() else path.parent
        for t in these:
            folders.setdefault(t.participant, folder)
        trials += these
    per, overall = summaries(trials)
    print(format_report(per, overall))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / SUMMARY_FILE).write_text(json.dumps({"participants": [_summary_dict(s) for s in per],
                                                "overall": _summary_dict(overall), "paper": PAPER}, indent=1) + "\n")
    if not args.no_plots and overall.measured:
        threshold = load_config(args.config).safety.hand_speed_threshold_m_s
        for path in write_plots(per, trials, folders, out, threshold):
            print(f"wrote {path}")
    if args.write_config:
        print(f"wrote {write_config(args.config, args.write_config, overall.mean_s)} "
              f"(safety.reaction_time_s = {overall.mean_s:.4f})")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m coboguider.reaction_time ...`` (the same as ``coboguider reaction-time ...``)."""
    parser = argparse.ArgumentParser(prog="python -m coboguider.reaction_time", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    add_parser(commands)
    args = parser.parse_args(["reaction-time", *(argv if argv is not None else sys.argv[1:])])
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM ends the run like Ctrl-C
    try:
        return args.func(args)
    except (ConfigError, ValueError, OSError, RuntimeError) as exc:
        print(f"coboguider reaction-time: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
