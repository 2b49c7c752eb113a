"""``coboguider reaction-time``: the paper's reaction-time protocol (sec. IV) on a live cell.

Modules: :mod:`.protocol` (settings, the trial runner), :mod:`.kinematics` (the approach's IK),
:mod:`.stopwatch` (a sink of the monitor loop), :mod:`.trials` (``trials.csv`` and statistics),
:mod:`.demo` (the emulated cell with a simulated hand), :mod:`.run` (one run, what it writes),
:mod:`.plots`, :mod:`.config_file` (writing the measured ``t_r`` back), :mod:`.cli`.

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
(:class:`~coboguider.tools.demo.EmulatedCell`) with a simulated hand (:class:`DemoHand`) whose
reaction delay is drawn from :data:`coboguider.sim.HAPTIC`, and measures those system delays
separately (``DIR/simulated.csv``, ``DIR/summary.json``).

Stimulus: the monitor grades the WARN intensity from 0 at the HAD boundary; during the
protocol every WARN cue is raised to at least :attr:`Protocol.stimulus_intensity` (default 1:
a constant stimulus, as in the paper; the cell's ``[haptic] warn_floor``, :func:`protocol_config`),
so the stimulus is felt at HAD entry, not once the robot is deep in the field.

Units: SI (m, s, rad, m/s); times are ``time.monotonic()`` seconds, positions robot base frame.
"""

from __future__ import annotations

from coboguider.experiments.reaction_time.cli import DEFAULT_CONFIG, add_parser, main
from coboguider.experiments.reaction_time.config_file import (
    DEFAULT_PERCENTILE,
    ChosenReactionTime,
    chosen_reaction_time,
    write_config,
)
from coboguider.experiments.reaction_time.demo import (
    DEMO_SEED_Q,
    DemoHand,
    DemoParticipant,
    run_demo,
    threshold_time,
)
from coboguider.experiments.reaction_time.kinematics import ArmKinematics, IKResult
from coboguider.experiments.reaction_time.plots import participants_figure, trial_figure, write_plots
from coboguider.experiments.reaction_time.protocol import RETRIED, Observer, Protocol, TrialRunner
from coboguider.experiments.reaction_time.run import RunResult, format_run, protocol_config, run_cell
from coboguider.experiments.reaction_time.stopwatch import Stopwatch, TrialEvents
from coboguider.experiments.reaction_time.trials import (
    PAPER,
    TRIAL_COLUMNS,
    TRIALS_FILE,
    Summary,
    TrialResult,
    read_trials,
    summaries,
    summarize,
)

__all__ = [
    "DEFAULT_CONFIG",
    "DEMO_SEED_Q",
    "PAPER",
    "RETRIED",
    "TRIALS_FILE",
    "TRIAL_COLUMNS",
    "ArmKinematics",
    "DemoHand",
    "DemoParticipant",
    "IKResult",
    "Observer",
    "Protocol",
    "RunResult",
    "Stopwatch",
    "Summary",
    "TrialEvents",
    "TrialResult",
    "TrialRunner",
    "add_parser",
    "format_run",
    "main",
    "participants_figure",
    "protocol_config",
    "read_trials",
    "run_cell",
    "run_demo",
    "summaries",
    "summarize",
    "threshold_time",
    "trial_figure",
    "write_config",
    "DEFAULT_PERCENTILE",
    "ChosenReactionTime",
    "chosen_reaction_time",
    "write_plots",
]
