"""The one safety decision: pair geometry + safety parameters -> margins, deciding pair, intensity.

For every (body part, link) pair, with the signed distance ``d``, the unit direction
link -> body, the velocity of the link's witness point ``v_r`` and the body's velocity ``v_h``
(paper sec. II):

    V_a  = (k_r v_r - k_h v_h) . direction
    r_h  = max(V_a, 0) t_r
    d_ha = min(d_hmax, d_ps + r_h)

``d_ps`` is the configured PSD, or in ``psd_mode = "iso"`` the ISO/TS 15066 separation
distance of the pair's speeds towards each other; ``r_h`` grows, where configured, by the bounds
on the body's acceleration and by the link's measured acceleration towards the body
(:func:`~coboguider.core.field.haptic_radius`). The decision is the smallest margin to a
PSD (``d - d_ps``) and to an HPF (``d - d_ha``) over the pairs (m, < 0 inside), the pair that
decides (the one inside a PSD, else the deepest in its HPF) and its haptic intensity.

The same functions serve every caller, over any leading axes: the live step
(:class:`~coboguider.monitor.Monitor`, one instant: leading axes ``()``), replay and the audit
(:mod:`coboguider.offline.replay`, a block of samples: ``(T,)``) and the simulator (through the
monitor). The level itself comes from these margins through the
:class:`~coboguider.monitor.LevelFilter` (hysteresis), which is sequential.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import overload

import numpy as np

from coboguider.config import CellConfig, SafetyConfig
from coboguider.core.field import (
    activation_distance,
    approach_speed,
    haptic_intensity,
    haptic_radius,
    iso_allowed_robot_speed,
    iso_allowed_robot_speed_ahead,
    iso_human_time_s,
    iso_robot_time_s,
    iso_separation_distance,
    passing_shares,
    robot_approach_accel,
)
from coboguider.core.state import Level
from coboguider.core.stopping import SliderLead
from coboguider.core.ur_models import MIN_SPEED_FRACTION
from coboguider.kinematics.distances import PairGeometry


@dataclass(slots=True)
class PairApproach:
    """How fast every (body, link) pair closes in: the part of the field that depends on the
    pair geometry and the weights ``k_r``, ``k_h`` only, not on the other safety parameters.

    Attributes:
        v_approach: approach speed ``V_a`` of every pair, m/s (> 0 approaching), (..., n_pairs).
        robot_toward: speed of the link's witness point towards the body, m/s (the ISO
            ``S_r`` input); None when not computed.
        body_toward: speed of the body towards the link's witness point, m/s (the ISO
            ``S_h`` input); None when not computed.
        robot_accel: the acceleration of the link's witness point towards the body that the HPF
            takes, m/s^2 (:func:`~coboguider.core.field.robot_approach_accel`: >= 0, at most
            ``robot_accel_m_s2``); None when not computed (the paper's HPF).
        robot_across: speed of the link's witness point relative to the body across the direction
            link -> body, m/s (>= 0; the slider's prediction of a link passing the body,
            :func:`~coboguider.core.field.passing_shares`); None when not computed (a straight
            approach is assumed).
        centre_distance: distance of the link's witness point to the body's centre (the
            separation plus the body's radius), m; None with ``robot_across``.
    """

    v_approach: np.ndarray
    robot_toward: np.ndarray | None = None
    body_toward: np.ndarray | None = None
    robot_accel: np.ndarray | None = None
    robot_across: np.ndarray | None = None
    centre_distance: np.ndarray | None = None

    def of_pairs(self, pairs: np.ndarray) -> PairApproach:
        """The approach of some pairs only (indices into the last axis), e.g. one worker's."""

        def take(values: np.ndarray | None) -> np.ndarray | None:
            return None if values is None else values[..., pairs]

        return PairApproach(
            self.v_approach[..., pairs],
            take(self.robot_toward),
            take(self.body_toward),
            take(self.robot_accel),
            take(self.robot_across),
            take(self.centre_distance),
        )


def pair_approach(
    geo: PairGeometry,
    v_body: np.ndarray,
    safety: SafetyConfig,
    *,
    iso_speeds: bool,
    body_radius_m: np.ndarray | None = None,
) -> PairApproach:
    """Approach speeds of every (body, link) pair; any leading axes.

    Args:
        geo: pair geometry (distances, directions, witness-point velocities and, where
            computed, accelerations), robot base frame.
        v_body: body velocity of each pair, m/s, broadcastable to ``geo.velocity``.
        safety: the safety parameters (``k_r``, ``k_h``, and ``robot_accel_m_s2`` bounds the
            witness points' accelerations towards the bodies where ``geo`` has them).
        iso_speeds: also the robot's and the body's speeds towards each other (needed
            for ``psd_mode = "iso"``).
        body_radius_m: with ``iso_speeds``, each pair's body radius (m, broadcastable to
            ``geo.distance``): also the witness point's speed across the direction and its
            distance to the body's centre (the slider's prediction of a link passing the body).
    """
    v_a = approach_speed(geo.velocity, v_body, geo.direction, safety.k_r, safety.k_h)
    robot_accel = None
    if geo.acceleration is not None and safety.robot_accel_m_s2 > 0.0:
        robot_accel = robot_approach_accel(geo.acceleration, geo.direction, safety.robot_accel_m_s2)
    if not iso_speeds:
        return PairApproach(v_a, robot_accel=robot_accel)
    robot_toward = (geo.velocity * geo.direction).sum(axis=-1)
    body_toward = -(v_body * geo.direction).sum(axis=-1)
    if body_radius_m is None:
        return PairApproach(v_a, robot_toward, body_toward, robot_accel)
    relative = geo.velocity - v_body
    across = relative - (relative * geo.direction).sum(axis=-1)[..., None] * geo.direction
    robot_across = np.sqrt((across * across).sum(axis=-1))
    return PairApproach(v_a, robot_toward, body_toward, robot_accel, robot_across, geo.distance + body_radius_m)


def pair_reaction_times(config: CellConfig, body_names: Sequence[str], n_links: int) -> np.ndarray | None:
    """The reaction time ``t_r`` of every (body, link) pair, body-major, s: that of the body
    part's worker (:meth:`CellConfig.reaction_time_s`); None when every worker has the cell's
    (``[safety] reaction_time_s``: the decision then takes that one number)."""
    if all(w.reaction_time_s is None for w in config.workers):
        return None
    worker = {b.name: b.worker for b in config.bodies}
    return np.repeat([config.reaction_time_s(worker[name]) for name in body_names], n_links)


def pair_limits(
    approach: PairApproach,
    safety: SafetyConfig,
    extra_robot_uncertainty_m: float = 0.0,
    reaction_time_s: np.ndarray | float | None = None,
) -> tuple[np.ndarray | float, np.ndarray]:
    """The protective separation and activation distances of every pair (paper eq. 2-3, with
    the bounds on the body's acceleration and the robot's measured one in ``r_h``:
    :func:`~coboguider.core.field.haptic_radius`).

    ``extra_robot_uncertainty_m`` (m) is added to ``Z_r`` in ``"iso"`` mode (e.g. the bound of
    pairing the samples in time, :func:`coboguider.monitor.time_alignment.alignment_bound_m`).
    ``reaction_time_s``: each pair's ``t_r`` (s, the last axis of ``approach``; its worker's,
    :func:`pair_reaction_times`); None: ``safety.reaction_time_s`` for every pair.

    Returns:
        ``(d_ps, d_ha)``: protective separation distances (m; a float in ``"constant"``
        mode) and activation distances (m), the shape of ``approach.v_approach``.
    """
    s, v_a = safety, approach.v_approach
    d_ps: np.ndarray | float
    if s.psd_mode == "iso":
        if approach.robot_toward is None or approach.body_toward is None:
            raise ValueError("psd_mode 'iso' needs the pair speeds towards each other (iso_speeds=True)")
        d_ps = (
            iso_separation_distance(approach.robot_toward, approach.body_toward, s.iso, s.stale_limit_s)
            + extra_robot_uncertainty_m
        )
    else:
        d_ps = s.psd_m
    if s.fixed_d_ha_m is None:
        growth_s = 0.0
        moving: np.ndarray | bool = True
        if s.hand_accel_m_s2 > 0.0 or s.hand_start_accel_m_s2 > 0.0:  # (else the paper's r_h: nothing to grow)
            growth_s = iso_human_time_s(s.iso, s.stale_limit_s) if s.psd_mode == "iso" else 0.0
            # the body's own movement towards the link where it is known ("iso"), else the pair's approach
            toward = v_a if approach.body_toward is None else approach.body_toward
            moving = np.asarray(toward > s.hand_speed_threshold_m_s)
        robot_accel: np.ndarray | float = 0.0
        robot_growth_s = 0.0
        if approach.robot_accel is not None:  # the robot's side (robot_accel_m_s2 > 0)
            robot_accel = approach.robot_accel
            robot_growth_s = iso_robot_time_s(s.iso, s.stale_limit_s) if s.psd_mode == "iso" else 0.0
        t_r = s.reaction_time_s if reaction_time_s is None else reaction_time_s
        r_h = haptic_radius(
            v_a, t_r, s.hand_accel_m_s2, growth_s, moving, s.hand_start_accel_m_s2, robot_accel, robot_growth_s
        )
        d_ha = activation_distance(d_ps, r_h, s.d_hmax_m)
    else:
        d_ha = np.maximum(s.fixed_d_ha_m, d_ps) + 0.0 * v_a
    return d_ps, d_ha


SCREEN_SPEED_SLACK = 1e-9
"""Relative slack on the speed bounds of :func:`screen_pairs`: it covers the rounding of the
approach speeds they bound, and directions whose norm is not exactly 1 (coal's witness points
and distances agree to ~2e-13 relative on the UR10, tests/test_pair_screen.py)."""


def ratio_exact_below(separation_scaling: bool) -> float:
    """Below which speed ratio :func:`screen_pairs` keeps it exact: with separation scaling
    ``2 / MIN_SPEED_FRACTION`` (above it, even the lowest slider times the ratio is 2: the
    slider the reaction policy sets is 1 either way), else 1 (below it the robot is faster
    than the separation allows)."""
    return 2.0 / MIN_SPEED_FRACTION if separation_scaling else 1.0


@dataclass(frozen=True, slots=True)
class PairScreen:
    """The pairs whose witness points and velocities the decision needs, and bounds for the others.

    Attributes:
        read: the pairs to compute exactly (bool, the shape of the distances).
        bound: upper bounds of every pair's approach speed and speeds towards each other, m/s
            (floats for one instant, (T, 1) for a block).
        threshold_m: every pair nearer than this is read, m (a float, or (T,)).
    """

    read: np.ndarray
    bound: PairApproach
    threshold_m: np.ndarray | float

    def fill(self, approach: PairApproach) -> PairApproach:
        """``approach`` with the bounds in place of the pairs left out."""
        read, bound = self.read, self.bound

        def pick(exact: np.ndarray | None, upper: np.ndarray | None) -> np.ndarray | None:
            return None if exact is None or upper is None else np.where(read, exact, upper)

        straight = None if approach.robot_across is None else np.zeros(())  # a bound: no passing assumed
        return PairApproach(
            np.where(read, approach.v_approach, bound.v_approach),
            pick(approach.robot_toward, bound.robot_toward),
            pick(approach.body_toward, bound.body_toward),
            pick(approach.robot_accel, bound.robot_accel),
            pick(approach.robot_across, straight),
            approach.centre_distance,
        )


def screen_pairs(
    distance: np.ndarray,
    link_speed: float | np.ndarray,
    body_speed: float | np.ndarray,
    safety: SafetyConfig,
    extra_robot_uncertainty_m: float = 0.0,
    exact_ratio_below: float = 1.0,
    lead: SliderLead | None = None,
    reaction_time_s: np.ndarray | None = None,
) -> PairScreen:
    """The pairs that could be inside, or within ``hysteresis_m`` of, their PSD or HPF: every pair
    nearer than one distance computed from the largest speeds alone; for one instant or a block.

    A pair's approach speed ``V_a = (k_r v_r - k_h v_h) . n`` (``n`` a unit vector) is at most
    ``|k_r| s_r + |k_h| s_h``, with ``s_r`` and ``s_h`` the largest speeds of any point of any
    link and of any body part, and its speeds towards each other at most ``s_r`` and ``s_h``
    (and the robot's acceleration towards the body the HPF takes at most ``robot_accel_m_s2``).
    ``d_ps`` and ``d_ha`` (:func:`pair_limits`, both modes) only grow with these speeds, so at the
    bounds they bound every pair's. A pair at least ``hysteresis_m`` beyond both bounds is that
    far outside its PSD and HPF: it leaves the level, raised or held (:class:`LevelFilter`), as
    it is. In ``"iso"`` mode a pair is also read where its speed ratio could be below
    ``exact_ratio_below``: nearer than ``S_p`` at ``exact_ratio_below * s_r`` (the ratio of a pair
    at distance ``d`` is at least ``allowed(d, s_h) / s_r``, and ``allowed(d) >= v`` wherever
    ``S_p(v) <= d``); with a ``lead``, also where its slider ratio could be: nearer than that
    plus ``(exact_ratio_below * s_r + s_h) * T``, the predicted separation's shortfall at those
    speeds over the longest lead ``T`` (:attr:`~coboguider.core.stopping.SliderLead.longest_s`;
    :func:`~coboguider.core.field.iso_allowed_robot_speed_ahead` falls with its lead). The nearest
    pair is always read.

    Args:
        distance: signed distance of every pair, m, (n_pairs,) for one instant or (T, n_pairs).
        link_speed: the largest speed of any point of any link, m/s: a float, or (T,) for a block
            (:meth:`~coboguider.kinematics.distances.WholeArmQuery.link_speed_bound`).
        body_speed: the largest speed of any point of any body part, m/s, a float or (T,).
        safety: the safety parameters.
        extra_robot_uncertainty_m: as in :func:`decide`, m.
        exact_ratio_below: in ``"iso"`` mode, read every pair whose speed ratio could be below this.
        lead: as in :func:`decide`.
        reaction_time_s: as in :func:`decide` (the bound takes the largest).
    """
    slack = 1.0 + SCREEN_SPEED_SLACK
    # one instant: numpy scalars, whose arithmetic costs far less than that of 0-d arrays
    number: Callable[[float | np.ndarray], np.ndarray] = np.float64 if distance.ndim == 1 else np.asarray  # type: ignore[assignment]
    robot, body = number(link_speed) * slack, number(body_speed) * slack
    accel = number(safety.robot_accel_m_s2) if safety.robot_accel_m_s2 > 0.0 else None  # the largest taken
    bound = PairApproach(abs(safety.k_r) * robot + abs(safety.k_h) * body, robot, body, accel)
    longest_t_r = None if reaction_time_s is None else float(reaction_time_s.max())
    d_ps, d_ha = pair_limits(bound, safety, extra_robot_uncertainty_m, longest_t_r)
    threshold = np.maximum(d_ps, d_ha) + safety.hysteresis_m
    if safety.psd_mode == "iso" and exact_ratio_below > 1.0:  # at 1 the PSD bound covers it
        ratio_m = iso_separation_distance(robot * exact_ratio_below, body, safety.iso, safety.stale_limit_s)
        if lead is not None:  # the slider's prediction solves S_p in its near form at every distance
            near = dataclasses.replace(safety.iso, human_speed_far_m_s=safety.iso.human_speed_m_s)
            fastest = robot * exact_ratio_below
            ahead_m = iso_separation_distance(fastest, body, near, safety.stale_limit_s)
            ratio_m = np.maximum(ratio_m, ahead_m + (fastest + body) * number(lead.longest_s))
        threshold = np.maximum(threshold, ratio_m * slack + extra_robot_uncertainty_m)
    if distance.ndim == 1:
        read = distance < threshold
        read[distance.argmin()] = True
        return PairScreen(read, bound, threshold)
    read = distance < threshold[:, None]
    read[np.arange(len(distance)), distance.argmin(axis=1)] = True
    accel_bound = None if accel is None else np.full((len(distance), 1), safety.robot_accel_m_s2)
    return PairScreen(
        read, PairApproach(bound.v_approach[:, None], robot[:, None], body[:, None], accel_bound), threshold
    )


@dataclass(frozen=True, slots=True)
class PairDecision:
    """The decision over the pairs: for one instant (0-d arrays) or a block of T samples (arrays (T,)).

    Attributes:
        stop_margin: smallest ``d - d_ps`` over the pairs, m (< 0: inside a PSD).
        warn_margin: smallest ``d - d_ha`` over the pairs, m (< 0: inside an HPF).
        pair: index of the deciding pair (the one of ``stop_margin`` when it is < 0, else the
            one of ``warn_margin``), pairs flattened body-major.
        distance, d_ps, d_ha, v_approach: the deciding pair's distance (m), PSD (m), HPF
            activation distance (m) and approach speed (m/s).
        intensity: the deciding pair's depth in its field, in [0, 1] (:func:`haptic_intensity`);
            the bracelet's intensity is 1 at STOP whatever the depth (:func:`cue_intensity`).
        d_ha_all: the activation distance of every pair, m, (n_pairs,) or (T, n_pairs).
        d_ps_all: the protective separation distance of every pair, m, the shape of ``d_ha_all``
            (a float in ``"constant"`` mode: ``psd_m``, every pair's).
        speed_ratio: in ``psd_mode = "iso"``, the smallest over the pairs whose link approaches
            its body of ``allowed / actual`` robot speed towards the body, where ``allowed`` is the
            largest for which ``S_p <= d`` (:func:`~coboguider.core.field.iso_allowed_robot_speed`):
            below 1 the robot is faster than the separation allows; ``inf`` when no link
            approaches, and in ``"constant"`` mode (its PSD does not depend on speed).
        slider_ratio: with a ``lead`` (:func:`decide`), the same with the separation predicted
            as far ahead as the slider takes to be in force (:func:`pair_speed_ratios`): the share
            of its current speed the robot may keep so that a slider set now keeps ``S_p <= d``
            once it is in force; ``inf`` where ``speed_ratio`` is, and without a ``lead``.
    """

    stop_margin: np.ndarray
    warn_margin: np.ndarray
    pair: np.ndarray
    distance: np.ndarray
    d_ps: np.ndarray
    d_ha: np.ndarray
    v_approach: np.ndarray
    intensity: np.ndarray
    d_ha_all: np.ndarray
    d_ps_all: np.ndarray | float
    speed_ratio: np.ndarray
    slider_ratio: np.ndarray

    def of_pair(self, values: np.ndarray) -> np.ndarray:
        """The deciding pair's entry of a per-pair array: ``(n_pairs, *k) -> (*k)`` for one
        instant, ``(T, n_pairs, *k) -> (T, *k)`` for a block."""
        picked: np.ndarray = values[np.arange(len(self.pair)), self.pair] if self.pair.ndim else values[int(self.pair)]
        return picked


def decide(
    distance: np.ndarray,
    approach: PairApproach,
    safety: SafetyConfig,
    extra_robot_uncertainty_m: float = 0.0,
    screen: PairScreen | None = None,
    lead: SliderLead | None = None,
    reaction_time_s: np.ndarray | None = None,
) -> PairDecision:
    """The safety decision over the pairs (paper eq. 2-3 and the level's margins).

    One instant (the live step) or a block of samples (replay, the audit) give the same values
    sample by sample; the instant takes scalar steps, which cost the live step less.

    With a ``screen`` (:func:`screen_pairs`; ``approach`` then holds its bounds for the pairs
    it leaves out, :meth:`PairScreen.fill`), those pairs take part in ``d_ha_all`` and ``d_ps_all``
    with their bounds and in nothing else: each is at least ``hysteresis_m`` outside its PSD and HPF, so the
    level is the one of every pair, and so are the deciding pair and its values wherever its
    margin is below ``hysteresis_m`` (where a pair decides the level), and the speed ratio
    wherever it is below the ``exact_ratio_below`` the screen was made with. Beyond, the deciding pair is one
    of the pairs read (they always hold the nearest).

    Args:
        distance: signed distance of every pair, m, (n_pairs,) for one instant or (T, n_pairs).
        approach: the pairs' approach speeds (:func:`pair_approach`), m/s, the shape of ``distance``.
        safety: the safety parameters.
        extra_robot_uncertainty_m: added to ``Z_r`` in ``"iso"`` mode, m (:func:`pair_limits`).
        screen: the pairs to decide on, from the same distances, safety parameters and uncertainty.
        lead: in ``"iso"`` mode, also the slider ratio with the separation predicted as far ahead
            as a slider takes to be in force (floats, or (T,) for a block; :attr:`PairDecision.slider_ratio`).
        reaction_time_s: each pair's ``t_r``, s, (n_pairs,) (:func:`pair_reaction_times`); None:
            ``safety.reaction_time_s`` for every pair.
    """
    d_ps, d_ha = pair_limits(approach, safety, extra_robot_uncertainty_m, reaction_time_s)
    ratio: np.ndarray | None = None
    ahead: np.ndarray | None = None
    if safety.psd_mode == "iso" and approach.robot_toward is not None and approach.body_toward is not None:
        read = None if screen is None else screen.read
        toward_r, toward_b = approach.robot_toward, approach.body_toward
        ratio = speed_ratio(distance, toward_r, toward_b, safety, extra_robot_uncertainty_m, read)
        if lead is not None:
            per_pair = lead if distance.ndim == 1 else lead.per_sample()
            passing = None
            if approach.robot_across is not None and approach.centre_distance is not None:
                passing = (approach.robot_across, approach.centre_distance)
            ahead = speed_ratio(
                distance, toward_r, toward_b, safety, extra_robot_uncertainty_m, read, per_pair, passing
            )
    stop_margins, warn_margins = distance - d_ps, distance - d_ha
    if screen is not None:
        stop_margins = np.where(screen.read, stop_margins, np.inf)
        warn_margins = np.where(screen.read, warn_margins, np.inf)
    v_a = approach.v_approach
    if distance.ndim == 1:
        stop_pair, warn_pair = stop_margins.argmin(), warn_margins.argmin()
        stop_margin, warn_margin = stop_margins[stop_pair], warn_margins[warn_pair]
        pair = stop_pair if stop_margin < 0.0 else warn_pair
        pair_d_ps = d_ps[pair] if isinstance(d_ps, np.ndarray) else np.float64(d_ps)
        pair_distance, pair_d_ha = distance[pair], d_ha[pair]
        one = np.asarray
        return PairDecision(
            one(stop_margin),
            one(warn_margin),
            one(pair),
            one(pair_distance),
            one(pair_d_ps),
            one(pair_d_ha),
            one(v_a[pair]),
            one(haptic_intensity(pair_distance, pair_d_ps, pair_d_ha)),
            d_ha,
            d_ps,
            one(np.inf if ratio is None else ratio),
            one(np.inf if ahead is None else ahead),
        )
    rows = np.arange(len(distance))
    stop_pair, warn_pair = stop_margins.argmin(axis=-1), warn_margins.argmin(axis=-1)
    stop_margin, warn_margin = stop_margins[rows, stop_pair], warn_margins[rows, warn_pair]
    pair = np.where(stop_margin < 0.0, stop_pair, warn_pair)
    pair_d_ps = d_ps[rows, pair] if isinstance(d_ps, np.ndarray) else np.full(len(rows), d_ps)
    pair_distance, pair_d_ha = distance[rows, pair], d_ha[rows, pair]
    return PairDecision(
        stop_margin,
        warn_margin,
        pair,
        pair_distance,
        pair_d_ps,
        pair_d_ha,
        v_a[rows, pair],
        haptic_intensity(pair_distance, pair_d_ps, pair_d_ha),
        d_ha,
        d_ps,
        np.full(len(rows), np.inf) if ratio is None else ratio,
        np.full(len(rows), np.inf) if ahead is None else ahead,
    )


def speed_ratio(
    distance: np.ndarray,
    robot_toward: np.ndarray,
    body_toward: np.ndarray,
    safety: SafetyConfig,
    extra_robot_uncertainty_m: float = 0.0,
    read: np.ndarray | None = None,
    lead: SliderLead | None = None,
    passing: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """ISO speed and separation monitoring: how much of its speed the robot may keep, (...).

    The smallest over the pairs (those of ``read``, bool, when given) of :func:`pair_speed_ratios`
    (``inf`` when no link approaches its body). Arrays (..., n_pairs), distances in m; ``lead``
    (broadcastable) and ``passing`` as in :func:`pair_speed_ratios`.
    """
    ratios = pair_speed_ratios(distance, robot_toward, body_toward, safety, extra_robot_uncertainty_m, lead, passing)
    if read is not None:
        ratios = np.where(read, ratios, np.inf)
    smallest: np.ndarray = ratios.min(axis=-1)
    return smallest


def pair_speed_ratios(
    distance: np.ndarray,
    robot_toward: np.ndarray,
    body_toward: np.ndarray,
    safety: SafetyConfig,
    extra_robot_uncertainty_m: float = 0.0,
    lead: SliderLead | None = None,
    passing: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """For every pair whose link approaches its body (``robot_toward > 0``, m/s), the largest
    robot speed towards the body for which ``S_p <= d`` over the actual one; ``inf`` for the
    others. Arrays (..., n_pairs), distances in m, speeds in m/s.

    With a ``lead`` the separation is the one predicted as far ahead as a slider set now takes to
    be in force: the robot's reaction and one period, then the ramp (:class:`~coboguider.core.stopping.SliderLead`,
    :func:`~coboguider.core.field.iso_allowed_robot_speed_ahead`). The window is the longest (a
    ramp to rest) whatever share the slider keeps, so a slider set now can always still come down
    later. Either way the ratio falls as ``robot_toward`` or ``body_toward`` grow (the allowed speed
    falls with the body's speed; ahead, it grows with the robot's by less than the robot's), so
    speeds that bound the actual ones give a ratio that bounds it from below.

    ``passing``: each pair's witness-point speed across the direction relative to the body (m/s)
    and its distance to the body's centre (m) (:attr:`PairApproach.robot_across`,
    :attr:`PairApproach.centre_distance`): ahead, a link passing its body covers only the share of
    its straight-line approach, and keeps only the share of its speed towards it, that
    :func:`~coboguider.core.field.passing_shares` predicts over the shortest window (``fixed_s +
    ramp_s / 2``); None: a straight approach. The ratio grows with the speed across, so a speed
    across of 0 bounds it from below.

    Ahead, a pair for which no slider keeps ``S_p <= d`` once it is in force (the allowed speed is
    0: the body alone, or the robot's travel before any slider acts, closes the gap) has the ratio
    1: the robot keeps its speed. A STOP is then coming whatever the slider does (``d < S_p(v_actual)``,
    braking from the actual speed as ``S_p`` allows for); lowering the slider first would only make
    that stop cost more than stopping alone (a slider ramps down within the controller's limits,
    abruptly where the programmed speed is low, and holds the robot at its floor after the release).
    """
    iso, stale = safety.iso, safety.stale_limit_s
    approaching = robot_toward > 0.0
    speed = np.where(approaching, robot_toward, 1.0)
    if lead is None:
        allowed = iso_allowed_robot_speed(distance, body_toward, iso, stale, extra_robot_uncertainty_m)
    else:
        share: float | np.ndarray = 1.0
        kept: float | np.ndarray = 1.0
        if passing is not None:
            window_s = lead.fixed_s + lead.ramp_s / 2.0
            share, kept = passing_shares(distance, passing[1], robot_toward, passing[0], window_s)
        allowed = iso_allowed_robot_speed_ahead(
            distance,
            robot_toward,
            body_toward,
            iso,
            lead.fixed_s,
            lead.ramp_s,
            stale,
            extra_robot_uncertainty_m,
            share,
            kept,
        )
    with np.errstate(over="ignore"):  # a denormal approach speed allows any multiple of it: inf is right
        ratio = allowed / speed
    if lead is not None:  # no slider keeps S_p <= d once in force: a STOP is coming, which slowing cannot avoid
        ratio = np.where(allowed > 0.0, ratio, 1.0)
    return np.where(approaching, ratio, np.inf)


@overload
def cue_intensity(level: Level, intensity: float) -> float: ...


@overload
def cue_intensity(level: np.ndarray, intensity: np.ndarray) -> np.ndarray: ...


def cue_intensity(level: Level | np.ndarray, intensity: float | np.ndarray) -> float | np.ndarray:
    """The bracelet's intensity for a level: 1 at STOP, else the depth in the field, [0, 1]; for
    one instant, or a block (levels (T,) int8 :class:`~coboguider.core.state.Level` values)."""
    if isinstance(level, np.ndarray):
        return np.where(level == Level.STOP, 1.0, intensity)
    return 1.0 if level == Level.STOP else float(intensity)
