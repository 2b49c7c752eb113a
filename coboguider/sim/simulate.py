"""The closed loop of the simulated cell: monitor, robot program and hand, written as a recording.

Units: SI (m, s, rad, m/s, rad/s); positions in the controller's ``base`` frame.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.state import BodyState, Level, RobotState
from coboguider.errors import UsageError
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
from coboguider.kinematics.body_parts import BodyPartPlacer
from coboguider.live.reaction_policy import ReactionSettings, ReactionState, react
from coboguider.monitor import Monitor
from coboguider.sim.feedback import HAPTIC, VISUAL, Feedback
from coboguider.sim.hand import Action, HandModel, Stimulus
from coboguider.sim.playback import DelayedCommands, Playback, next_playback
from coboguider.sim.program import WAYPOINTS_RAD, RobotProgram, ShelfGeometry, shelf_geometry
from coboguider.sim.scenarios import SCENARIOS, bench_point
from coboguider.sim.worker import HAND, forearm_tracker

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------- closed loop


@dataclass(frozen=True)
class SimConfig:
    """Parameters of a simulation run.

    Attributes:
        duration_s: simulated time, s.
        robot_rate_hz: robot sample and monitor rate, Hz (500: e-Series RTDE).
        mocap_rate_hz: hand sample rate, Hz.
        seed: seed of every random choice.
        feedback: ``"haptic"``, ``"visual"`` or ``"none"``.
        haptic_reaction_mean_s, haptic_reaction_sd_s, haptic_miss_rate: haptic reaction model.
        visual_reaction_mean_s, visual_reaction_sd_s, visual_miss_rate: visual reaction model.
        min_reaction_s: reaction delays are clipped to at least this, s.
        impatient_probability: chance per cycle of an impatient reach.
        shelf_every: shelf reach in cycle 0 and every ``shelf_every``-th cycle (0: never).
        scenario: where the hand is (:data:`~coboguider.sim.scenarios.SCENARIOS`): ``"shift"``
            (reaches), ``"pass-by"`` or ``"approach"`` (a hand that stays at one point).
    """

    duration_s: float = 20.0
    robot_rate_hz: float = 500.0
    mocap_rate_hz: float = 500.0
    seed: int = 0
    feedback: str = "haptic"
    haptic_reaction_mean_s: float = HAPTIC.reaction_mean_s
    haptic_reaction_sd_s: float = HAPTIC.reaction_sd_s
    haptic_miss_rate: float = HAPTIC.miss_rate
    visual_reaction_mean_s: float = VISUAL.reaction_mean_s
    visual_reaction_sd_s: float = VISUAL.reaction_sd_s
    visual_miss_rate: float = VISUAL.miss_rate
    min_reaction_s: float = HAPTIC.min_reaction_s
    impatient_probability: float = 0.5
    shelf_every: int = 3
    scenario: str = "shift"

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and self.robot_rate_hz > 0 and self.mocap_rate_hz > 0):
            raise ValueError("duration_s, robot_rate_hz and mocap_rate_hz must be positive")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r} (one of {', '.join(SCENARIOS)})")
        self.feedback_model()  # validates the feedback name and the reaction parameters

    def feedback_model(self) -> Feedback:
        """The :class:`Feedback` model selected by ``feedback``."""
        if self.feedback == "haptic":
            return Feedback(
                "haptic",
                self.haptic_reaction_mean_s,
                self.haptic_reaction_sd_s,
                self.haptic_miss_rate,
                self.min_reaction_s,
            )
        if self.feedback == "visual":
            return Feedback(
                "visual",
                self.visual_reaction_mean_s,
                self.visual_reaction_sd_s,
                self.visual_miss_rate,
                self.min_reaction_s,
            )
        return Feedback(self.feedback, min_reaction_s=self.min_reaction_s)


@dataclass(frozen=True)
class SimResult:
    """What a simulation wrote and what happened.

    Attributes:
        robot_csv, bodies_csv, truth_json: the files written.
        n_robot_samples, n_body_samples: rows written.
        actions: the hand's reaches as they happened.
        stimuli: the stimuli with the reaction delays drawn.
        shelf: nominal shelf-reach geometry.
        time_stopped_s: simulated time the robot stood at rest for a stop (speed scaling 0), s.
        min_distance_m: smallest monitored distance hand <-> robot over the run, m.
        cycles_completed: robot cycles finished.
        program_time_s: how far the robot program got, s (each step counted at the robot's
            actual speed scaling: 1 at full speed, less while slowed, braking or ramping up).
        psd_breaches: with a ``judge``, how many times the hand was inside a whole-arm PSD (the
            judge's) with no stop in force; 0 without.
        breach_s: with a ``judge``, the time the hand was so inside a PSD, s.
        judge_min_distance_m: with a ``judge``, the smallest distance it saw, m (else NaN).
        slowed_s: time the robot ran with a speed slider below 1 in force and no stop, s.
        warn_leads_s: for each STOP onset from a body inside a PSD, how long the level had been
            WARN before it (0 for a STOP straight from CLEAR), s.
        warn_s: time the monitor's level was WARN, s (the warning's cost: the worker's bracelet on).
    """

    robot_csv: Path
    bodies_csv: Path
    truth_json: Path
    n_robot_samples: int
    n_body_samples: int
    actions: list[Action]
    stimuli: list[Stimulus]
    shelf: ShelfGeometry
    time_stopped_s: float
    min_distance_m: float
    cycles_completed: int
    program_time_s: float = 0.0
    psd_breaches: int = 0
    breach_s: float = 0.0
    judge_min_distance_m: float = math.nan
    slowed_s: float = 0.0
    warn_leads_s: tuple[float, ...] = ()
    warn_s: float = 0.0


def simulate(config: CellConfig, sim: SimConfig, out_dir: str | Path, judge: CellConfig | None = None) -> SimResult:
    """Run the closed-loop cell and write ``robot.csv``, ``bodies.csv`` and ``truth.json``.

    Each robot step: the program gives ``q`` and ``qd`` at program time ``tau``; the hand is
    sampled at the mocap rate (the monitor sees the newest sample); the monitor assesses both.
    A rise of the level stimulates the hand: WARN's onset, and STOP's (the bracelet's intensity
    jumps to 1, :func:`~coboguider.monitor.decision.cue_intensity`).

    The robot reacts as the live cell's reaction policy says
    (:func:`~coboguider.live.reaction_policy.react`, fed each assessment's level and
    ``speed_ratio``), and plays its program as a UR does (:mod:`coboguider.sim.playback`): tau
    advances by the actual speed scaling ``s`` robot periods per step and ``qd`` is the
    programmed speed times ``s``. While a stop is in force (the policy's effective level is
    STOP) the robot brakes along its path and is at rest ``T_s`` later
    (``[safety.iso]``'s :attr:`~coboguider.core.field.IsoSeparation.stopping_time_s`, UR's stopping data); ``s`` follows the speed slider (1 unless speed
    scaling is configured) and comes back up after a stop within the controller's acceleration
    limits. A command takes effect the robot's reaction time after it was sent
    (``[safety.iso] robot_reaction_time_s``).

    ``judge``: a second configuration (normally the whole arm with the same safety parameters)
    whose monitor only watches: a step where the hand is inside one of its PSDs and no stop is
    in force after the step (the robot neither braking nor at rest) counts as a PSD breach
    (``SimResult.psd_breaches``, ``breach_s``). Braking inside a PSD is what the PSD is sized
    for (its ``S_s``), not a breach.

    Raises:
        UsageError: the configuration's parts are not those of one tracker carrying ``"hand"``
            (:func:`~coboguider.sim.worker.forearm_tracker`), or the
            mocap period is longer than the monitor's stale limit.
        FileExistsError: a file of the recording already exists (a recording is never overwritten).
    """
    tracker = forearm_tracker(config)
    if 1.0 / sim.mocap_rate_hz > config.safety.stale_limit_s:
        raise UsageError(
            f"mocap period {1 / sim.mocap_rate_hz:.4f} s exceeds the stale limit "
            f"{config.safety.stale_limit_s} s: the monitor would always STOP"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    truth_path = out / "truth.json"
    if truth_path.exists():
        raise FileExistsError(f"{truth_path} exists: a recording is never overwritten")
    program = RobotProgram(model=config.robot.model)
    hand = HandModel(
        program,
        sim.seed,
        sim.feedback_model(),
        sim.impatient_probability,
        sim.shelf_every,
        bench_point(program, sim.scenario),
        reaches=sim.scenario == "shift",
    )
    shelf = shelf_geometry(program, config.robot, next(b.radius_m for b in config.bodies if b.name == HAND))
    placer = BodyPartPlacer(config.bodies)
    monitor = Monitor(config)
    n_steps = int(math.floor(sim.duration_s * sim.robot_rate_hz + 1e-9)) + 1
    robot_dt = 1.0 / sim.robot_rate_hz
    level = monitor.level
    advanced = 0.0  # robot periods the program has advanced: tau = advanced / rate
    playback = Playback(scaling=0.0)  # at rest: the monitor starts in STOP
    stopping_time_s = config.safety.iso.stopping_time_s
    at_robot = DelayedCommands(config.safety.iso.robot_reaction_time_s)
    settings = ReactionSettings.of(config, auto_resume=True)
    reaction = ReactionState()
    judge_monitor = None if judge is None else Monitor(judge, announce=False)
    breaches, breach_steps, breaching, judge_min = 0, 0, False, math.inf
    stopped_steps, slowed_steps, warn_steps, n_body, j = 0, 0, 0, 0, 0
    warn_since: float | None = None  # since when the level has been WARN (None: it is not)
    warn_leads: list[float] = []
    min_distance = math.inf
    parts: dict[str, BodyState] = {}
    with RobotTraceWriter(out / "robot.csv") as robot_out, BodyTraceWriter(out / "bodies.csv") as body_out:
        for k in range(n_steps):
            t = k / sim.robot_rate_hz
            tau = advanced / sim.robot_rate_hz
            q, programmed = program.state(tau)
            if playback.at_rest:
                qd = np.zeros(6)
                stopped_steps += 1
            else:
                qd = programmed * playback.scaling
            hand.follow_program(tau, t)
            while j / sim.mocap_rate_hz <= t + 1e-9:
                t_body = j / sim.mocap_rate_hz
                p, v = hand.state(t_body)
                for part in placer.place(tracker.sample(t_body, p, v)):
                    parts[part.name] = part
                    body_out.write_state(part)
                n_body, j = n_body + 1, j + 1
            robot = RobotState(t, q, qd)
            robot_out.write_state(robot)
            assessment = monitor.step(robot, parts, t)
            if assessment.inputs_ok:
                min_distance = min(min_distance, float(assessment.distances.min()))
            if assessment.level > level:  # a new cue: WARN's onset, or the bracelet's full intensity at STOP
                stimulus = hand.stimulate(t)
                log.info(
                    "t=%.3f s: %s onset (%s): stimulus, %s",
                    t,
                    assessment.level.name,
                    assessment.reason,
                    stimulus.outcome,
                )
            if assessment.level == Level.STOP and level != Level.STOP and assessment.reason.kind == "proximity":
                warn_leads.append(0.0 if warn_since is None else t - warn_since)
            if assessment.level == Level.WARN:
                warn_since = t if warn_since is None else warn_since
                warn_steps += 1
            else:
                warn_since = None
            level = assessment.level
            reaction, _ = react(
                reaction,
                level,
                True,
                playback.at_rest,
                False,
                t,
                settings,
                assessment.speed_ratio,
                assessment.slider_ratio,
                playback.scaling,  # what the controller reports (RTDE speed_scaling) with this sample
            )
            stopping = reaction.stop is not None
            at_robot.send(t, reaction.slider, stopping)
            playback = next_playback(
                playback, at_robot.slider, at_robot.stop, float(np.abs(programmed).max()), robot_dt, stopping_time_s
            )
            advanced += playback.scaling
            slowed_steps += at_robot.slider < 1.0 and not at_robot.stop
            if judge_monitor is not None:
                judged = judge_monitor.step(robot, parts, t)
                inside = judged.inputs_ok and judged.distance < judged.d_ps
                breaches += inside and not stopping and not breaching
                breaching = inside and not stopping
                breach_steps += breaching
                if judged.inputs_ok:
                    judge_min = min(judge_min, float(judged.distances.min()))
    stimuli = hand.stimuli
    actions = [a for a in hand.actions if a.t_start_s <= sim.duration_s]
    truth = {
        "seed": sim.seed,
        "sim_config": asdict(sim),
        "feedback_model": asdict(sim.feedback_model()),
        "program": {
            "period_s": program.period_s,
            "segments": [[name, *program.segment(name)] for name in program.segment_names],
            "waypoints_rad": {k: list(v) for k, v in WAYPOINTS_RAD.items()},
        },
        "assembly_point_m": hand.assembly_point_m.tolist(),
        "events": [_event(a, shelf) for a in actions],
        "stimuli": [asdict(s) for s in stimuli],
        "reaction_delays_s": [s.delay_s for s in stimuli if s.delay_s is not None],
        "robot_stopped_s": stopped_steps * robot_dt,
        "program_time_s": advanced / sim.robot_rate_hz,
    }
    with open(truth_path, "x") as f:
        json.dump(truth, f, indent=1, sort_keys=True)
        f.write("\n")
    return SimResult(
        out / "robot.csv",
        out / "bodies.csv",
        truth_path,
        n_steps,
        n_body,
        actions,
        stimuli,
        shelf,
        stopped_steps * robot_dt,
        min_distance,
        int(advanced / sim.robot_rate_hz // program.period_s),
        advanced / sim.robot_rate_hz,
        breaches,
        breach_steps * robot_dt,
        judge_min if judge is not None else math.nan,
        slowed_steps * robot_dt,
        tuple(warn_leads),
        warn_steps * robot_dt,
    )


def _event(action: Action, shelf: ShelfGeometry) -> dict:
    r = action.reach
    event = {
        "kind": r.kind,
        "cycle": r.cycle,
        "t_start_s": action.t_start_s,
        "t_end_s": action.t_end_s,
        "target_m": list(r.target_m),
        "reach_s": r.reach_s,
        "hold_s": r.hold_s,
        "back_s": r.back_s,
        "withdrawn_at_s": action.withdrawn_at_s,
    }
    if r.kind == "shelf":
        event.update(
            expected_nearest_link=shelf.nearest_link,
            nominal_min_whole_arm_m=shelf.min_whole_arm_m,
            nominal_min_tcp_m=shelf.min_tcp_m,
        )
    return event
