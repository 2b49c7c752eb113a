"""The monitor step: robot state + body states -> an :class:`~coboguider.state.Assessment`.

For every (body part, link) pair the monitor takes the signed distance ``d``, the unit
direction link -> body, the velocity of the link's witness point ``v_r`` and the body's
velocity ``v_h``, and applies the paper's equations (sec. II):

    V_a  = (k_r v_r - k_h v_h) . direction
    r_h  = max(V_a, 0) t_r
    d_ha = min(d_hmax, d_ps + r_h)

The robot's joints are first extrapolated to the newest body sample's time (``q + qd·Δt``,
:mod:`coboguider.time_alignment`), so both are assessed at one instant.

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

import bisect
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from coboguider.config import CellConfig, SafetyConfig
from coboguider.field import (
    activation_distance,
    approach_speed,
    haptic_intensity,
    haptic_radius,
    iso_separation_distance,
)
from coboguider.kinematics.distances import PairGeometry, distance_query
from coboguider.kinematics.model_check import ModelCheck
from coboguider.limits import body_in_range, body_range_reason, joint_limits, robot_in_range, robot_range_reason
from coboguider.state import Assessment, BodyState, Level, RobotState
from coboguider.time_alignment import align_robot, alignment_bound_m

log = logging.getLogger(__name__)



@dataclass(slots=True)
class PairApproach:
    """How fast every (body, link) pair closes in: the part of the field that depends on the
    pair geometry and the weights ``k_r``, ``k_h`` only, not on the other safety parameters.

    Attributes:
        v_approach: approach speed ``V_a`` of every pair, m/s (> 0 approaching).
        robot_toward: speed of the link's witness point towards the body, m/s (the ISO
            ``S_r`` input); None when not computed.
        body_toward: speed of the body towards the link's witness point, m/s (the ISO
            ``S_h`` input); None when not computed.
    """

    v_approach: np.ndarray
    robot_toward: np.ndarray | None = None
    body_toward: np.ndarray | None = None


def pair_approach(geo: PairGeometry, v_body: np.ndarray, safety: SafetyConfig, *,
                  iso_speeds: bool) -> PairApproach:
    """Approach speeds of every (body, link) pair; any leading axes.

    Args:
        geo: pair geometry (distances, directions, witness-point velocities).
        v_body: body velocity of each pair, m/s, broadcastable to ``geo.velocity``.
        safety: the safety parameters (only ``k_r`` and ``k_h`` are used).
        iso_speeds: also the robot's and the body's speeds towards each other (needed
            for ``psd_mode = "iso"``).
    """
    v_a = approach_speed(geo.velocity, v_body, geo.direction, safety.k_r, safety.k_h)
    if not iso_speeds:
        return PairApproach(v_a)
    robot_toward = (geo.velocity * geo.direction).sum(axis=-1)
    body_toward = -(v_body * geo.direction).sum(axis=-1)
    return PairApproach(v_a, robot_toward, body_toward)


def pair_limits(approach: PairApproach, safety: SafetyConfig, extra_robot_uncertainty_m: float = 0.0):
    """The protective separation and activation distances of every pair (paper eq. 2-3).

    ``extra_robot_uncertainty_m`` (m) is added to ``Z_r`` in ``"iso"`` mode (e.g. the bound of
    pairing the samples in time, :func:`coboguider.time_alignment.alignment_bound_m`).

    Returns:
        ``(d_ps, d_ha)``: protective separation distances (m; a float in ``"constant"``
        mode) and activation distances (m), the shape of ``approach.v_approach``.
    """
    s, v_a = safety, approach.v_approach
    if s.psd_mode == "iso":
        d_ps = (iso_separation_distance(approach.robot_toward, approach.body_toward, s.iso, s.stale_limit_s)
                + extra_robot_uncertainty_m)
    else:
        d_ps = s.psd_m
    if s.fixed_d_ha_m is None:
        d_ha = activation_distance(d_ps, haptic_radius(v_a, s.reaction_time_s), s.d_hmax_m)
    else:
        d_ha = np.maximum(s.fixed_d_ha_m, d_ps) + 0.0 * v_a
    return d_ps, d_ha


def pair_field(geo: PairGeometry, v_body: np.ndarray, safety: SafetyConfig, extra_robot_uncertainty_m: float = 0.0):
    """The paper's equations for every (body, link) pair; any leading axes.

    Args:
        geo: pair geometry (distances, directions, witness-point velocities).
        v_body: body velocity of each pair, m/s, broadcastable to ``geo.velocity``.
        safety: the safety parameters.
        extra_robot_uncertainty_m: added to ``Z_r`` in ``"iso"`` mode, m (see :func:`pair_limits`).

    Returns:
        ``(v_approach, d_ps, d_ha)``: approach speeds (m/s), protective separation
        distances (m; a float in ``"constant"`` mode) and activation distances (m).
    """
    approach = pair_approach(geo, v_body, safety, iso_speeds=safety.psd_mode == "iso")
    d_ps, d_ha = pair_limits(approach, safety, extra_robot_uncertainty_m)
    return approach.v_approach, d_ps, d_ha


class LevelFilter:
    """Hysteresis on the level: raised at once, released only when held clear long enough.

    A level is released when every pair has been ``hysteresis_m`` beyond the boundary that
    raised it for ``release_hold_s``. It starts at STOP (nothing assessed yet). Logs one
    line per level change and per new bad-input reason unless ``announce`` is False
    (offline replays report events in files instead).
    """

    def __init__(self, safety: SafetyConfig, announce: bool = True):
        self._announce = announce
        self._hysteresis_m = safety.hysteresis_m
        self._hold_s = safety.release_hold_s
        self.level = Level.STOP
        self.reason = "starting: no input assessed yet"
        self._release_since: float | None = None
        self._by_proximity = False
        """The level was raised by a body inside a boundary (not by bad input or start-up): a
        held level then says so in its reason."""

    def update(self, now: float, stop_margin: float, warn_margin: float, body: str, link: str) -> Level:
        """New level from the smallest margins to the PSD and HPF boundaries (m, < 0 inside).

        Args:
            now: time, s.
            stop_margin: min over pairs of ``d - d_ps``, m.
            warn_margin: min over pairs of ``d - d_ha``, m.
            body, link: the pair the margins point at, for the reason.
        """
        if stop_margin < 0.0:
            raw = Level.STOP
        elif warn_margin < 0.0:
            raw = Level.WARN
        else:
            raw = Level.CLEAR
        level = self.level
        if raw >= level:
            self._release_since = None
            if raw != Level.CLEAR:
                self._set(raw, f"{body} inside {link} {'PSD' if raw == Level.STOP else 'HPF'}")
                self._by_proximity = True
            else:
                self._set(raw, "clear")
            return raw
        h = self._hysteresis_m
        held = Level.STOP if stop_margin < h else Level.WARN if warn_margin < h else Level.CLEAR
        if held >= level:
            self._release_since = None
        elif self._release_since is None:
            self._release_since = now
        elif now - self._release_since >= self._hold_s:
            self._release_since = None
            if held == Level.CLEAR:
                self._set(held, "clear")
            else:
                where = "inside" if warn_margin < 0.0 else "within the hysteresis band of"
                self._set(held, f"{body} {where} {link} HPF")
            return self.level
        if self._by_proximity:
            zone = "PSD" if level == Level.STOP else "HPF"
            self.reason = (f"held {level.name}: {body} left {link} {zone}; released once "
                           f"{self._hysteresis_m:g} m beyond it for {self._hold_s:g} s")
        return self.level

    def update_block(self, t: np.ndarray, stop_margin: np.ndarray, warn_margin: np.ndarray,
                     missing: Sequence[str | None], pair_of: Callable[[int], tuple[str, str]],
                     visit: np.ndarray | None = None) -> tuple[np.ndarray, list[str | None]]:
        """The levels of a block of samples, exactly as :meth:`update` (and :meth:`force_stop`
        for a sample whose input is missing) called at every sample would give them.

        :meth:`update` and :meth:`force_stop` are called only at the samples that can change
        the filter's state (level, release start); the samples in between keep the level.
        A sample leaves a settled state (no release pending) at level ``L`` unchanged when
        its raw level is ``L``, or below ``L`` while the hysteresis still holds ``L``; during
        a release it changes the state only when the hysteresis holds ``L`` again or the
        hold time is over. Visiting a sample that leaves the state unchanged changes nothing
        but the reason, so ``visit`` adds samples whose reason is wanted.

        Args:
            t: sample times, s, increasing, (T,).
            stop_margin, warn_margin: as in :meth:`update`, m, (T,).
            missing: per sample None, or why its input is missing (STOP).
            pair_of: sample index -> (body, link) the margins point at, for the reasons.
            visit: samples to visit in any case, bool (T,).

        Returns:
            the level after each sample, int8 :class:`~coboguider.state.Level` values, (T,), and
            the reason after each visited sample (None at the others). A reason that depends on
            earlier samples ("held ...") may differ from :meth:`update`'s at every sample; one
            set by the sample itself (a rise, a release, missing input) is the same.
        """
        n, h = len(t), self._hysteresis_m
        bad = np.array([m is not None for m in missing], dtype=bool)
        raw = np.where(stop_margin < 0.0, Level.STOP, np.where(warn_margin < 0.0, Level.WARN, Level.CLEAR))
        held = np.where(stop_margin < h, Level.STOP, np.where(warn_margin < h, Level.WARN, Level.CLEAR))
        raw[bad] = held[bad] = Level.STOP  # force_stop changes the state as a raw STOP does
        index = np.arange(n)

        def next_true(mask: np.ndarray) -> np.ndarray:
            """For each sample, the first index at or after it where ``mask`` holds (n: none)."""
            return np.minimum.accumulate(np.where(mask, index, n)[::-1])[::-1]

        forced = np.zeros(n, dtype=bool) if visit is None else np.asarray(visit, dtype=bool)
        settled_change = {L: next_true(forced | ~((raw == L) | ((raw < L) & (held >= L)))) for L in Level}
        release_cancel = {L: next_true(forced | (held >= L)) for L in (Level.WARN, Level.STOP)}
        times = t.tolist()
        out = np.empty(n, dtype=np.int8)
        reasons: list[str | None] = [None] * n
        i = 0
        while i < n:
            level, since = self.level, self._release_since
            if since is None:
                j = int(settled_change[level][i])
            else:
                hold_over = bisect.bisect_left(times, True, lo=i, key=lambda now: now - since >= self._hold_s)
                j = min(int(release_cancel[level][i]), hold_over)
            out[i:j] = level
            if j >= n:
                break
            if bad[j]:
                self.force_stop(missing[j])
            else:
                self.update(times[j], float(stop_margin[j]), float(warn_margin[j]), *pair_of(j))
            out[j], reasons[j] = self.level, self.reason
            i = j + 1
        return out, reasons

    def force_stop(self, reason: str) -> None:
        """STOP because the input is bad; the release then needs a full hold again.

        Logged when the level changes or the kind of problem does (the text before the
        first ``:``), not at every step of one episode (whose numbers change).
        """
        self._release_since = None
        self._by_proximity = False
        if self._announce and (self.level != Level.STOP
                               or reason.split(":", 1)[0] != self.reason.split(":", 1)[0]):
            log.warning("STOP: %s", reason)
        self.level, self.reason = Level.STOP, reason

    def _set(self, level: Level, reason: str) -> None:
        if self._announce and level != self.level:
            log.log(logging.WARNING if level == Level.STOP else logging.INFO, "%s: %s", level.name, reason)
        self.level, self.reason = level, reason


class Monitor:
    """Whole-arm (or TCP-only) Haptic Potential Field monitor.

    Args:
        config: the cell configuration; ``config.robot.tcp_only`` selects the paper's
            TCP-only baseline instead of the whole arm (the only switch: a command-line
            flag makes a configuration with it set, :meth:`CellConfig.with_robot`).
    """

    def __init__(self, config: CellConfig):
        self.config = config
        self.tcp_only = config.robot.tcp_only
        radii = tuple(b.radius_m for b in config.bodies)
        self.query = distance_query(config.robot, radii)
        self.body_names = tuple(b.name for b in config.bodies)
        self.link_names = tuple(self.query.link_names)
        self._iso = config.safety.psd_mode == "iso"
        self.levels = LevelFilter(config.safety)
        self._optical_lost_since: dict[str, float] = {}
        self._nan = np.full((len(self.body_names), len(self.link_names)), np.nan)
        self._centres = np.empty((len(self.body_names), 3))
        self._velocities = np.empty((len(self.body_names), 3))
        model = config.robot.ur_model
        self._joint_limits = joint_limits(model)
        self.model_check = ModelCheck(config.robot)
        self._reach_m = model.reach_m

    @property
    def level(self) -> Level:
        """The current level (after hysteresis)."""
        return self.levels.level

    def step(self, robot: RobotState | None, bodies: Mapping[str, BodyState], now: float) -> Assessment:
        """Assess one instant.

        Args:
            robot: newest robot sample (None if there is none).
            bodies: newest sample of each body part, by name.
            now: current time on the same clock as the samples' ``t``, s.
        """
        problem = self._check_robot(robot, now) or self._check_bodies(bodies, now)
        if problem:
            return self._unsafe_input(now, problem, robot, bodies)
        safety = self.config.safety
        body_t = max(bodies[n].t for n in self.body_names)
        q, dt = align_robot(robot.q, robot.qd, robot.t, body_t, safety.stale_limit_s)
        geo = self.query.compute(q, robot.qd, self._centres)
        v_body = self._velocities if len(self.body_names) == 1 else self._velocity_of_pair()
        v_a, d_ps, d_ha = pair_field(geo, v_body, safety, alignment_bound_m(dt, self._reach_m) if self._iso else 0.0)
        distance = geo.distance
        stop_margins = distance - d_ps
        warn_margins = distance - d_ha
        stop_pair = int(stop_margins.argmin())
        warn_pair = int(warn_margins.argmin())
        stop_margin, warn_margin = float(stop_margins[stop_pair]), float(warn_margins[warn_pair])
        pair = stop_pair if stop_margin < 0.0 else warn_pair
        n_links = geo.n_links
        level = self.levels.update(now, stop_margin, warn_margin, self.body_names[pair // n_links], self.link_names[pair % n_links])
        pair_distance = float(distance[pair])
        pair_d_ps = float(d_ps[pair]) if self._iso else d_ps
        pair_d_ha = float(d_ha[pair])
        intensity = 1.0 if level == Level.STOP else haptic_intensity(pair_distance, pair_d_ps, pair_d_ha)
        return Assessment(
            t=now,
            level=level,
            reason=self.levels.reason,
            body=self.body_names[pair // n_links],
            link=self.link_names[pair % n_links],
            distance=pair_distance,
            d_ps=pair_d_ps,
            d_ha=pair_d_ha,
            v_approach=float(v_a[pair]),
            direction=geo.direction[pair],
            intensity=intensity,
            distances=distance.reshape(-1, n_links),
            d_ha_all=d_ha.reshape(-1, n_links),
            v_approach_all=v_a.reshape(-1, n_links),
            body_names=self.body_names,
            link_names=self.link_names,
            sample_times=(robot.t, *[bodies[n].t for n in self.body_names]),
        )

    def _velocity_of_pair(self) -> np.ndarray:
        """Body velocities repeated for each link, (n_bodies * n_links, 3)."""
        return np.repeat(self._velocities, len(self.link_names), axis=0)

    def _unsafe_input(self, now: float, reason: str, robot: RobotState | None,
                      bodies: Mapping[str, BodyState]) -> Assessment:
        self.levels.force_stop(reason)
        times = (_time_of(robot), *[_time_of(bodies.get(n)) for n in self.body_names])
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
        )

    def _check_robot(self, robot: RobotState | None, now: float) -> str | None:
        if robot is None:
            return "no robot sample"
        limit = self.config.safety.stale_limit_s
        age = now - robot.t
        if not -limit <= age <= limit:
            return f"robot sample stale: age {age:.3f} s outside ±{limit:.3f} s"
        q, qd = robot.q, robot.qd
        if getattr(q, "shape", None) != (6,) or getattr(qd, "shape", None) != (6,):
            return f"robot sample malformed: q shape {np.shape(q)}, qd shape {np.shape(qd)}, expected (6,)"
        if not robot_in_range(q, qd, self._joint_limits):
            return robot_range_reason(q, qd, self.config.robot.ur_model)
        if robot.tcp_pose is not None:
            return self.model_check.reason(q, robot.tcp_pose)
        return None

    def _check_bodies(self, bodies: Mapping[str, BodyState], now: float) -> str | None:
        s = self.config.safety
        for i, name in enumerate(self.body_names):
            body = bodies.get(name)
            if body is None:
                return f"no sample of body part {name!r}"
            age = now - body.t
            if not -s.stale_limit_s <= age <= s.stale_limit_s:
                return f"{name} sample stale: age {age:.3f} s outside ±{s.stale_limit_s:.3f} s"
            if body.conflict:
                return f"conflicting mocap streams for {name}: {body.conflict}"
            p, v = body.position, body.velocity
            if getattr(p, "shape", None) != (3,) or getattr(v, "shape", None) != (3,):
                return f"{name} sample malformed: position shape {np.shape(p)}, velocity shape {np.shape(v)}"
            if not body_in_range(p, v):
                return body_range_reason(name, p, v)
            if not body.optical:
                since = self._optical_lost_since.setdefault(name, body.t)
                if body.t - since > s.imu_only_limit_s:
                    return f"{name} tracked by IMU only for {body.t - since:.3f} s > {s.imu_only_limit_s:.3f} s"
            elif self._optical_lost_since:
                self._optical_lost_since.pop(name, None)
            self._centres[i] = p
            self._velocities[i] = v
        return None


def _time_of(sample) -> float:
    """A sample's time, s, or NaN when there is none (or it has no usable time)."""
    t = getattr(sample, "t", math.nan)
    return float(t) if isinstance(t, (int, float)) else math.nan
