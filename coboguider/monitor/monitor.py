"""The live monitor step: robot state + body states -> an :class:`~coboguider.core.state.Assessment`.

One step checks its inputs (:class:`~coboguider.monitor.input_checks.InputChecks`), extrapolates
the robot's joints to the newest body sample's time (``q + qd·Δt``,
:mod:`coboguider.monitor.time_alignment`, so both are assessed at one instant), computes the pair
geometry (:mod:`coboguider.kinematics.distances`), takes the one safety decision
(:func:`~coboguider.monitor.decide`) and filters the level (:class:`~coboguider.monitor.LevelFilter`).

Each worker gets a level of its own, from its own parts (:class:`~coboguider.core.state.WorkerLevel`:
what its bracelet says); the robot's level is the most severe over every part of every worker,
so a part with no bracelet (a head, a torso) still stops the robot.

A body inside some pair's PSD (``d < d_ps``) is STOP, inside some pair's HPF (``d < d_ha``)
is WARN, otherwise CLEAR. A level is raised at once and released only when every pair is
``hysteresis_m`` beyond the boundary for ``release_hold_s`` (no chatter at a boundary).

Fail-safe: a missing, stale, non-finite, out-of-range or wrongly shaped input gives STOP
with the reason in ``Assessment.reason`` and one log line per change of reason. The step
never raises on bad input.

This is a human-side warning layer on top of the robot's certified safety functions;
``d_ha`` is a warning radius, not a certified protective separation distance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.quaternions import QUATERNION_NORM_TOLERANCE, rotation_matrix
from coboguider.core.reasons import Reason
from coboguider.core.state import Assessment, BodyState, Level, RobotState, WorkerLevel
from coboguider.core.stopping import slider_lead
from coboguider.kinematics.compiled import core_safety
from coboguider.kinematics.distances import WholeArmQuery, distance_query
from coboguider.monitor.decision import (
    PairApproach,
    PairScreen,
    cue_intensity,
    decide,
    pair_approach,
    pair_reaction_times,
    ratio_exact_below,
    screen_pairs,
)
from coboguider.monitor.input_checks import InputChecks, sample_time
from coboguider.monitor.joint_accel import JointAccel
from coboguider.monitor.level_filter import LevelFilter
from coboguider.monitor.time_alignment import align_robot, alignment_bound_m


class Decided(NamedTuple):
    """The decision over the pairs at one instant, as floats (:class:`~coboguider.monitor.decision.PairDecision`)."""

    stop_margin: float
    warn_margin: float
    pair: int
    distance: float
    d_ps: float
    d_ha: float
    v_approach: float
    intensity: float
    speed_ratio: float
    slider_ratio: float


class Monitor:
    """Whole-arm (or TCP-only) Haptic Potential Field monitor.

    Args:
        config: the cell configuration; ``config.robot.tcp_only`` selects the paper's
            TCP-only baseline instead of the whole arm (the only switch: a command-line
            flag makes a configuration with it set, :meth:`CellConfig.with_robot`).
        announce: log level changes and bad-input reasons (off for a monitor that only judges).
        compiled: the compiled core (:mod:`coboguider.kinematics.compiled`) takes the whole-arm
            step where it is built (None), never (False: the Python reference), or always (True).

    With ``config.safety.screen_pairs`` (whole arm only), the witness points and velocities of
    only the pairs that could be inside their PSD or HPF are read
    (:func:`~coboguider.monitor.decision.screen_pairs`), on the Python path: the compiled core
    reads every pair in less time than the screen saves.

    On the compiled path a step is one call from the samples' objects to the decision
    (``Core.live_step``: the input checks, the alignment in time, the geometry and the decision),
    wherever the core can vouch for the inputs; else the Python checks run and say why (or find
    them usable, and the core takes the step from there). The level filters stay in Python.
    """

    def __init__(self, config: CellConfig, announce: bool = True, compiled: bool | None = None):
        self.config = config
        self.tcp_only = config.robot.tcp_only
        self.query = distance_query(config.robot, config.bodies, None if config.safety.screen_pairs else compiled)
        self.body_names = tuple(b.name for b in config.bodies)
        self.link_names = tuple(self.query.link_names)
        self._iso = config.safety.psd_mode == "iso"
        self.levels = LevelFilter(config.safety, announce)
        self.checks = InputChecks(config)
        self._nan = np.full((len(self.body_names), len(self.link_names)), np.nan)
        self._psd = np.full_like(self._nan, config.safety.psd_m)  # every pair's d_ps in "constant" mode
        self._centres = np.empty((len(self.body_names), 3))
        self._velocities = np.empty((len(self.body_names), 3))
        self._capsules = [i for i, b in enumerate(config.bodies) if b.shape == "capsule"]
        self._rotations = np.tile(np.eye(3), (len(self.body_names), 1, 1)) if self._capsules else None
        self._reach_m = config.robot.ur_model.reach_m
        self._screened = self.query if config.safety.screen_pairs and isinstance(self.query, WholeArmQuery) else None
        self._ratio_exact_below = ratio_exact_below(config.robot.separation_scaling)
        self._slider_ahead = self._iso and config.robot.separation_scaling
        self._period_s = 1.0 / config.robot.ur_model.rtde_frequency_hz
        self.worker_names = tuple(w.name for w in config.workers)
        n_links = len(self.link_names)
        self._worker_pairs = [
            np.array([i * n_links + k for i, b in enumerate(config.bodies) if b.worker == w for k in range(n_links)])
            for w in self.worker_names
        ]
        self._worker_filters = [LevelFilter(config.safety, announce=False) for _ in self.worker_names]
        self._n_links = n_links
        # each pair's body radius, m: the slider's prediction of a link passing the body (decision.pair_approach)
        self._pair_radius = np.repeat([b.radius_m for b in config.bodies], n_links) if self._slider_ahead else None
        whole_arm = isinstance(self.query, WholeArmQuery) and self._screened is None
        self._core = self.query.core if isinstance(self.query, WholeArmQuery) and whole_arm else None
        self._pair_t_r = pair_reaction_times(config, self.body_names, n_links)
        # the HPF's robot side measures the joints' accelerations from successive samples (else none)
        self._joint_accel = JointAccel(config.safety.stale_limit_s) if config.safety.robot_accel_m_s2 > 0.0 else None
        self._no_accel = np.zeros(6)
        if self._core is not None:
            fixed_s = slider_lead(config.safety.iso.robot_reaction_time_s, np.zeros(6), self._period_s).fixed_s
            self._core.set_safety(
                core_safety(config.safety, float(fixed_s) if self._slider_ahead else None),
                [self.worker_names.index(b.worker) for b in config.bodies],
                [config.reaction_time_s(b.worker) for b in config.bodies],
            )
            self._core.set_inputs(self.checks.core_inputs(self.body_names), QUATERNION_NORM_TOLERANCE)

    @property
    def path(self) -> str:
        """``compiled`` or ``python``: which path the step takes (:mod:`coboguider.kinematics.compiled`)."""
        return "python" if self._core is None else "compiled"

    @property
    def level(self) -> Level:
        """The current level (after hysteresis)."""
        return self.levels.level

    def step(self, robot: RobotState | None, bodies: Mapping[str, BodyState], now: float) -> Assessment:
        """Assess one instant.

        Args:
            robot: newest robot sample (None if there is none).
            bodies: newest sample of each body part, by name (robot base frame).
            now: current time on the same clock as the samples' ``t``, s.
        """
        qdd = self._no_accel if self._joint_accel is None else self._joint_accel.update(robot)
        if self._core is not None and not self.checks.tracking_imu_only:
            fast = self._core.live_step(robot, bodies, now, qdd)
            if fast is not None:  # the core vouched for the inputs: the samples to the decision in one call
                times, *pairs, stop, warn, pair, distance, d_ps, d_ha, v_a, depth, ratio, ahead, workers = fast
                decided = Decided(stop, warn, pair, distance, d_ps, d_ha, v_a, depth, ratio, ahead)
                return self._assessment(now, times, pairs, decided, workers)
        problem = self.checks.robot_problem(robot, now) or self._take_bodies(bodies, now)
        if problem or robot is None:
            return self._unsafe_input(now, problem or Reason("stale", "no robot sample"), robot, bodies)
        safety = self.config.safety
        times = (robot.t, *[bodies[n].t for n in self.body_names])
        body_t = max(times[1:])
        q, dt = align_robot(robot.q, robot.qd, robot.t, body_t, safety.stale_limit_s)
        extra_m = alignment_bound_m(dt, self._reach_m) if self._iso else 0.0
        if self._core is not None:  # the compiled core: geometry and decision in one call
            out = self._core.step(q, robot.qd, self._centres, self._rotations, self._velocities, extra_m, qdd)
            *pairs, stop, warn, pair, distance, d_ps, d_ha, v_a, depth, ratio, ahead, worker_decisions = out
            decided = Decided(stop, warn, pair, distance, d_ps, d_ha, v_a, depth, ratio, ahead)
            return self._assessment(now, times, pairs, decided, worker_decisions)
        lead = slider_lead(safety.iso.robot_reaction_time_s, robot.qd, self._period_s) if self._slider_ahead else None
        screen: PairScreen | None = None
        if self._screened is None:
            geo = self.query.compute(q, robot.qd, self._centres, self._rotations)
        else:
            distance = self._screened.distances(q, self._centres, self._rotations)
            body_speed = math.sqrt(max(x * x + y * y + z * z for x, y, z in self._velocities.tolist()))
            link_speed = float(self._screened.link_speed_bound(robot.qd).max())
            screen = screen_pairs(
                distance, link_speed, body_speed, safety, extra_m, self._ratio_exact_below, lead, self._pair_t_r
            )
            if screen.read.all():
                screen = None
            geo = self._screened.pair_geometry(
                distance, robot.qd, self._centres, None if screen is None else screen.read, self._rotations
            )
        if self._joint_accel is not None:
            geo.acceleration = self.query.witness_acceleration(q, qdd, geo)
        n_links = geo.n_links
        v_body = self._velocities if len(self.body_names) == 1 else np.repeat(self._velocities, n_links, axis=0)
        approach = pair_approach(geo, v_body, safety, iso_speeds=self._iso, body_radius_m=self._pair_radius)
        if screen is not None:
            approach = screen.fill(approach)
        d = decide(geo.distance, approach, safety, extra_m, screen, lead, self._pair_t_r)
        decided = Decided(
            float(d.stop_margin),
            float(d.warn_margin),
            int(d.pair),
            float(d.distance),
            float(d.d_ps),
            float(d.d_ha),
            float(d.v_approach),
            float(d.intensity),
            float(d.speed_ratio),
            float(d.slider_ratio),
        )
        worker_decisions = ()
        if len(self.worker_names) > 1:
            worker_decisions = self._worker_decisions(geo.distance, approach, extra_m)
        d_ps_all = d.d_ps_all.reshape(-1, n_links) if isinstance(d.d_ps_all, np.ndarray) else self._psd
        pairs = [geo.distance.reshape(-1, n_links), geo.direction, approach.v_approach.reshape(-1, n_links), d_ps_all]
        return self._assessment(now, times, [*pairs, d.d_ha_all.reshape(-1, n_links)], decided, worker_decisions)

    def _assessment(
        self,
        now: float,
        times: tuple[float, ...],
        pairs: Sequence[np.ndarray],
        d: Decided,
        worker_decisions: Sequence[tuple[float, float, int, float]],
    ) -> Assessment:
        """The assessment of one instant from the decision over the pairs (either path): ``times`` the
        samples' (robot, then each part's), s; ``pairs``: every pair's distance (m), direction (n_pairs, 3;
        pairs flattened body-major), ``V_a`` (m/s), ``d_ps`` (m) and ``d_ha`` (m), each (n_bodies, n_links)."""
        distance, direction, v_approach, d_ps_all, d_ha_all = pairs
        n_links = self._n_links
        body, link = self.body_names[d.pair // n_links], self.link_names[d.pair % n_links]
        level = self.levels.update(now, d.stop_margin, d.warn_margin, body, link)
        intensity = cue_intensity(level, d.intensity)
        pair_direction = direction[d.pair]
        workers: tuple[WorkerLevel, ...]
        if len(self.worker_names) == 1:
            workers = (WorkerLevel(self.worker_names[0], level, intensity, pair_direction, body, link),)
        else:
            workers = self._worker_levels(now, direction, worker_decisions)
        return Assessment(
            t=now,
            level=level,
            reason=self.levels.reason,
            body=body,
            link=link,
            distance=d.distance,
            d_ps=d.d_ps,
            d_ha=d.d_ha,
            v_approach=d.v_approach,
            direction=pair_direction,
            intensity=intensity,
            distances=distance,
            d_ha_all=d_ha_all,
            v_approach_all=v_approach,
            body_names=self.body_names,
            link_names=self.link_names,
            sample_times=times,
            speed_ratio=d.speed_ratio,
            slider_ratio=d.slider_ratio,
            workers=workers,
            d_ps_all=d_ps_all,
        )

    def _worker_decisions(
        self, distance: np.ndarray, approach: PairApproach, extra_m: float
    ) -> list[tuple[float, float, int, float]]:
        """Each worker's decision over that worker's pairs alone: margins (m), deciding pair, depth."""
        decisions = []
        t_r = self._pair_t_r
        for pairs in self._worker_pairs:
            own = None if t_r is None else t_r[pairs]
            d = decide(distance[pairs], approach.of_pairs(pairs), self.config.safety, extra_m, reaction_time_s=own)
            decisions.append((float(d.stop_margin), float(d.warn_margin), int(pairs[int(d.pair)]), float(d.intensity)))
        return decisions

    def _worker_levels(
        self, now: float, direction: np.ndarray, decisions: Sequence[tuple[float, float, int, float]]
    ) -> tuple[WorkerLevel, ...]:
        """Each worker's level from its decision (:meth:`_worker_decisions`, or the core's)."""
        n_links, levels = len(self.link_names), []
        for name, levels_filter, (stop, warn, pair, depth) in zip(self.worker_names, self._worker_filters, decisions):
            body, link = self.body_names[pair // n_links], self.link_names[pair % n_links]
            level = levels_filter.update(now, stop, warn, body, link)
            levels.append(WorkerLevel(name, level, cue_intensity(level, depth), direction[pair], body, link))
        return tuple(levels)

    def _take_bodies(self, bodies: Mapping[str, BodyState], now: float) -> Reason | None:
        """Check every body part's sample and copy the usable ones; the first problem, or None."""
        for i, name in enumerate(self.body_names):
            body = bodies.get(name)
            problem = self.checks.body_problem(name, body, now)
            if problem or body is None:
                return problem
            self._centres[i] = body.position
            self._velocities[i] = body.velocity
        for i in self._capsules:  # a capsule's axis needs the part's orientation
            orientation = bodies[self.body_names[i]].orientation
            rotation = None if orientation is None else rotation_matrix(orientation)
            if rotation is None:
                return Reason(
                    "bad_input",
                    f"body part {self.body_names[i]!r} is a capsule and its orientation is missing or malformed",
                )
            assert self._rotations is not None
            self._rotations[i] = rotation
        return None

    def _unsafe_input(
        self, now: float, reason: Reason, robot: RobotState | None, bodies: Mapping[str, BodyState]
    ) -> Assessment:
        self.levels.force_stop(reason)
        for levels_filter in self._worker_filters:
            levels_filter.force_stop(reason)
        times = (sample_time(robot), *[sample_time(bodies.get(n)) for n in self.body_names])
        return Assessment(
            t=now,
            level=Level.STOP,
            reason=reason,
            body="",
            link="",
            distance=math.nan,
            d_ps=math.nan,
            d_ha=math.nan,
            v_approach=math.nan,
            direction=np.zeros(3),
            intensity=1.0,
            distances=self._nan,
            d_ha_all=self._nan,
            v_approach_all=self._nan,
            body_names=self.body_names,
            link_names=self.link_names,
            inputs_ok=False,
            sample_times=times,
            speed_ratio=0.0,
            slider_ratio=0.0,
            workers=tuple(WorkerLevel(w, Level.STOP, 1.0, np.zeros(3), "", "") for w in self.worker_names),
            d_ps_all=self._nan,
        )
