"""The Haptic Potential Field equations (paper sec. II) and the ISO/TS 15066 separation distance.

Pure functions on NumPy arrays or floats; every argument is SI (m, s, m/s).
Directions point from the robot (a link's witness point) towards the body part.

``d_ha`` is a human-side *warning* radius. It is not a certified protective separation
distance: CoboGuider runs on top of the robot's own certified safety functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal, TypeVar, cast, overload

import numpy as np

from coboguider.core import stopping

F = TypeVar("F", float, np.ndarray)
"""A float, or an array of floats: a function of ``F`` gives a float for a float (the live step's
scalars) and an array for an array (pairs, blocks)."""

StoppingModel = Literal["linear", "constant"]
"""How the robot's stopping distance follows its speed (:class:`IsoSeparation`)."""

_ONES_3 = np.ones(3)
"""Row-wise dot products as ``(a * b) @ _ONES_3``: one fast call instead of a reduction."""


def weighted_relative_velocity(v_robot: np.ndarray, v_body: np.ndarray, k_r: float, k_h: float) -> np.ndarray:
    """Weighted relative velocity ``v_wRH = k_r * v_r - k_h * v_h`` (paper eq. 4), m/s.

    Args:
        v_robot: velocity of the robot point (link witness point or TCP), m/s, array (..., 3).
        v_body: velocity of the body part, m/s, array (..., 3).
        k_r, k_h: dimensionless weights of the robot and body velocities.
    """
    v: np.ndarray = k_r * v_robot - k_h * v_body
    return v


def approach_speed(
    v_robot: np.ndarray, v_body: np.ndarray, direction: np.ndarray, k_r: float, k_h: float
) -> np.ndarray:
    """Approach speed ``V_a``, m/s: the component of ``v_wRH`` along the robot->body direction.

    Positive when the robot moves towards the body, or the body towards the robot.

    Args:
        v_robot, v_body: as in :func:`weighted_relative_velocity`, shape (..., 3).
        direction: unit vector from the robot point to the body, shape (..., 3).
    """
    v_a: np.ndarray = (weighted_relative_velocity(v_robot, v_body, k_r, k_h) * direction) @ _ONES_3
    return v_a


def haptic_radius(
    v_approach: F,
    reaction_time_s: float | np.ndarray,
    accel_m_s2: float = 0.0,
    psd_growth_s: float = 0.0,
    moving: np.ndarray | bool = True,
    start_accel_m_s2: float = 0.0,
    robot_accel_m_s2: float | np.ndarray = 0.0,
    robot_growth_s: float = 0.0,
) -> F:
    """HPF inflation radius ``r_h``, m: ``V_a t_r`` when approaching, else 0 (paper eq. 2), plus
    what the body adds within ``t_r`` speeding up towards the robot at ``a``: ``a t_r^2 / 2`` more
    closing in, and ``a t_r T_g`` more PSD where the PSD grows with the body's speed by ``T_g``
    per m/s (ISO/TS 15066's ``S_h = v_h (T_r + T_s)``). So the pair is inside the HPF wherever
    such a speed-up could bring it inside its PSD within ``t_r``: a WARN leads that STOP by ``t_r``.

    ``a`` is ``accel_m_s2`` where the body is ``moving`` towards the robot (a reach under way) and
    ``start_accel_m_s2`` elsewhere (a reach not begun: a STOP within ``t_r`` of a reach's start is
    warned of only so).

    The robot's side, likewise: its point speeding up towards the body at ``A``
    (``robot_accel_m_s2``, the measured approach acceleration, :func:`robot_approach_accel`) closes in
    ``A t_r^2 / 2`` more within ``t_r`` and adds ``A t_r T_gr`` to the PSD, which grows with the
    robot's speed towards the body by ``T_gr`` per m/s (ISO/TS 15066's ``S_r + S_s = v_r (T_r + T_s / 2)``,
    :func:`iso_robot_time_s`): ``r_h`` gets ``A t_r (t_r / 2 + T_gr)`` (docs/ssm.md, "The robot's side").

    Args:
        v_approach: approach speed ``V_a``, m/s.
        reaction_time_s: the worker's reaction time ``t_r``, s (one, or each pair's, broadcast
            against ``v_approach``).
        accel_m_s2: bound on a moving body's acceleration towards the robot, m/s^2 (0: the paper's).
        psd_growth_s: ``T_g``, s (0 for a constant PSD).
        moving: where the body moves towards the robot (bool, broadcast against ``v_approach``).
        start_accel_m_s2: the same bound for a body that is not moving towards it, m/s^2 (0: none).
        robot_accel_m_s2: ``A``, the robot point's acceleration towards the body, m/s^2 (>= 0,
            broadcast against ``v_approach``; 0: the paper's HPF).
        robot_growth_s: ``T_gr``, s (0 for a constant PSD).
    """
    r_h: F = np.maximum(v_approach, 0.0) * reaction_time_s
    if accel_m_s2 > 0.0 or start_accel_m_s2 > 0.0:
        accel = np.where(moving, accel_m_s2, start_accel_m_s2)
        r_h = cast(F, r_h + accel * reaction_time_s * (reaction_time_s / 2.0 + psd_growth_s))
    if np.any(robot_accel_m_s2):
        r_h = cast(F, r_h + robot_accel_m_s2 * reaction_time_s * (reaction_time_s / 2.0 + robot_growth_s))
    return r_h


def robot_approach_accel(acceleration: np.ndarray, direction: np.ndarray, bound_m_s2: float) -> np.ndarray:
    """The robot point's acceleration towards the body that the HPF takes, m/s^2: its component
    along the robot->body direction, where positive (speeding up towards the body, or slowing its
    retreat), and at most ``bound_m_s2``; elsewhere 0. NaN (a pair not read) counts as the bound.

    Args:
        acceleration: the link witness point's acceleration, base frame, m/s^2, (..., 3).
        direction: unit vector from the witness point to the body, (..., 3).
        bound_m_s2: the largest acceleration taken, m/s^2 (``[safety] robot_accel_m_s2``): it
            bounds what a measured (differenced) acceleration can add to the HPF.
    """
    toward = (acceleration * direction) @ _ONES_3
    taken: np.ndarray = np.where(np.isnan(toward), bound_m_s2, np.clip(toward, 0.0, bound_m_s2))
    return taken


def activation_distance(d_ps: float | np.ndarray, r_h: F, d_hmax: float) -> F:
    """Haptic activation distance ``d_ha = min(d_hmax, d_ps + r_h)`` (paper eq. 3), m.

    Args:
        d_ps: protective separation distance, m.
        r_h: HPF inflation radius, m.
        d_hmax: maximum activation distance (the robot's reach), m.
    """
    d_ha: F = np.minimum(d_hmax, d_ps + r_h)
    return d_ha


@overload
def haptic_intensity(distance: float, d_ps: float, d_ha: float) -> float: ...


@overload
def haptic_intensity(distance: np.ndarray, d_ps: float | np.ndarray, d_ha: np.ndarray) -> np.ndarray: ...


def haptic_intensity(
    distance: float | np.ndarray, d_ps: float | np.ndarray, d_ha: float | np.ndarray
) -> float | np.ndarray:
    """Haptic intensity in [0, 1], graded by how deep the body is in the field; any shapes
    that broadcast (a float for floats).

    0 at or beyond the HPF boundary (``distance >= d_ha``), rising linearly to 1 at the
    PSD boundary (``distance <= d_ps``). All arguments in m. Scalars take Python's ``max`` and
    ``min`` (the live step's path: numpy's ufuncs cost microseconds on a scalar), arrays numpy's;
    the same operations, so the same bits.
    """
    span, depth_m = d_ha - d_ps, d_ha - distance
    if isinstance(span, np.ndarray) or isinstance(depth_m, np.ndarray):
        graded: np.ndarray = np.clip(depth_m / np.maximum(span, 1e-9), 0.0, 1.0)
        return graded
    return min(max(depth_m / max(span, 1e-9), 0.0), 1.0)


ISO_13855_NEAR_M = 0.5
"""ISO 13855 (2010; kept by the 2024 revision): the hand/arm approach speed ``K = 2000 mm/s``
holds for separation distances up to 500 mm; where ``S`` computed with it exceeds 500 mm,
``K = 1600 mm/s`` is used instead, and ``S`` is at least 500 mm."""


@dataclass(frozen=True)
class IsoSeparation:
    """Inputs of the ISO/TS 15066 (eq. 1; ISO 10218-2:2025 annex) protective separation distance.

    ``S_p = S_h + S_r + S_s + C + Z_d + Z_r`` with ``S_h = v_h (T_r + T_s)``, ``S_r = v_r T_r``
    and ``S_s`` the robot's stopping distance. ``T_r`` is the whole system's reaction time: the
    robot's own, plus the monitor's (a sample may be up to the stale limit old when it is
    assessed, and the step and the command take ``monitor_delay_s``).

    Attributes:
        human_speed_m_s: ``K`` for hand/arm approach near the hazard, m/s (ISO 13855: 2.0 m/s
            while ``S_p <= 0.5 m``, :data:`ISO_13855_NEAR_M`); a measured approach speed of the
            body above it is used instead.
        human_speed_far_m_s: ``K`` where ``S_p`` computed with ``human_speed_m_s`` exceeds
            0.5 m, m/s (ISO 13855: 1.6 m/s, and ``S_p`` at least 0.5 m).
        robot_reaction_time_s: the robot system's part of ``T_r``: from the stop signal (the
            safeguard-stop input, a dashboard command) to the start of braking, s.
        monitor_delay_s: the monitor's own part of ``T_r`` beyond the stale limit: the step and
            the command leaving it, s (``coboguider bench --live``, docs/latency.md).
        robot_stopping_time_s: ``T_s``, time for the robot to come to rest, s, at every speed
            (an e-Series whose safety configuration sets a Stopping Time Limit: that limit; a
            measured value); None (the default): from UR's published stopping data at
            ``robot_max_speed_m_s`` and ``payload_kg`` (:func:`coboguider.core.stopping.stopping_time_s`;
            :attr:`stopping_time_s` is the value used).
        payload_kg: the payload at the tool flange, kg (UR's stopping data: the time at the next
            payload the data have, never a lower one).
        stopping_model: how ``S_s`` follows the robot's speed: ``"linear"`` (a constant
            deceleration to rest within ``T_s``: ``S_s = v_r T_s / 2``) or ``"constant"``
            (``robot_stopping_distance_m`` at every speed, e.g. the largest value of UR's table).
        robot_stopping_distance_m: ``S_s`` with ``stopping_model = "constant"``, m.
        robot_max_speed_m_s: the robot's largest speed, m/s: set it to the TCP speed limit of the
            robot's own safety configuration. A configuration whose ``S_p`` at this speed
            reaches ``d_hmax_m`` leaves no warning band: refused.
        intrusion_distance_m: C, intrusion distance of a body part past the sensing field, m.
        human_position_uncertainty_m: Z_d, mocap position uncertainty, m.
        robot_position_uncertainty_m: Z_r, robot position uncertainty, m.
    """

    human_speed_m_s: float = 2.0
    human_speed_far_m_s: float = 1.6
    robot_reaction_time_s: float = 0.1
    monitor_delay_s: float = 0.01
    robot_stopping_time_s: float | None = None
    payload_kg: float = 10.0
    stopping_model: StoppingModel = "linear"
    robot_stopping_distance_m: float = 0.1
    robot_max_speed_m_s: float = 1.5
    intrusion_distance_m: float = 0.0
    human_position_uncertainty_m: float = 0.01
    robot_position_uncertainty_m: float = 0.001

    @cached_property
    def stopping_time_s(self) -> float:
        """``T_s``, s: :attr:`robot_stopping_time_s` when set, else UR's published stopping time
        at the TCP speed limit :attr:`robot_max_speed_m_s` with :attr:`payload_kg` at full
        extension (the worst; UR's table is at 100 % extension)."""
        if self.robot_stopping_time_s is not None:
            return self.robot_stopping_time_s
        return stopping.stopping_time_s(self.robot_max_speed_m_s, self.payload_kg)


def iso_human_time_s(iso: IsoSeparation, stale_limit_s: float = 0.0) -> float:
    """``T_r + T_s``: how much ``S_p`` grows per m/s of the body's speed (``S_h``), s."""
    return iso.robot_reaction_time_s + stale_limit_s + iso.monitor_delay_s + iso.stopping_time_s


def iso_robot_time_s(iso: IsoSeparation, stale_limit_s: float = 0.0) -> float:
    """How much ``S_p`` grows per m/s of the robot's speed towards the body (``S_r + S_s``), s:
    ``T_r + T_s / 2`` with the ``"linear"`` stopping model, ``T_r`` with ``"constant"``."""
    return _iso_linear(iso, stale_limit_s, 0.0)[0]


def iso_separation_distance(
    v_robot_toward: F, v_body_toward: float | np.ndarray, iso: IsoSeparation, stale_limit_s: float = 0.0
) -> F:
    """ISO/TS 15066 protective separation distance ``S_p``, m; arrays broadcast.

    Args:
        v_robot_toward: speed of the robot point towards the body, m/s (negative values count as 0).
        v_body_toward: measured speed of the body towards the robot, m/s (negative values count
            as 0); ISO 13855's ``K`` is used where it is larger.
        iso: stopping data and uncertainties.
        stale_limit_s: the monitor's stale limit, s: the oldest a sample can be when assessed,
            part of ``T_r``.
    """
    v_body = np.maximum(v_body_toward, 0.0)
    v_r = np.maximum(v_robot_toward, 0.0)
    t_r = iso.robot_reaction_time_s + stale_limit_s + iso.monitor_delay_s
    s_s = v_r * iso.stopping_time_s / 2.0 if iso.stopping_model == "linear" else iso.robot_stopping_distance_m
    rest = (
        v_r * t_r + s_s + iso.intrusion_distance_m + iso.human_position_uncertainty_m + iso.robot_position_uncertainty_m
    )
    t_h = t_r + iso.stopping_time_s
    near = np.maximum(v_body, iso.human_speed_m_s) * t_h + rest
    far = np.maximum(np.maximum(v_body, iso.human_speed_far_m_s) * t_h + rest, ISO_13855_NEAR_M)
    s_p: F = np.where(near > ISO_13855_NEAR_M, far, near)
    return s_p


def iso_allowed_robot_speed(
    distance: F,
    v_body_toward: float | np.ndarray,
    iso: IsoSeparation,
    stale_limit_s: float = 0.0,
    extra_robot_uncertainty_m: float = 0.0,
) -> F:
    """The largest robot speed towards the body for which ``S_p <= distance``, m/s (0 when even a
    robot at rest is too close): :func:`iso_separation_distance` solved for ``v_r``; arrays broadcast.

    ``S_p`` grows linearly with ``v_r`` at the rate ``T_r + T_s / 2`` (``stopping_model =
    "linear"``) or ``T_r`` (``"constant"``), so the solution is closed form. ISO 13855's approach
    speed switch (:data:`ISO_13855_NEAR_M`): below 0.5 m the hand/arm speed ``K = 2.0 m/s``
    applies; at or beyond it ``S_p`` is ``max(S_p(1.6 m/s), 0.5 m)``.

    Args:
        distance: separation distance of the pair, m.
        v_body_toward: measured speed of the body towards the robot, m/s.
        iso, stale_limit_s: as in :func:`iso_separation_distance`.
        extra_robot_uncertainty_m: added to ``Z_r``, m (as the monitor does for pairing in time).
    """
    v_body = np.maximum(v_body_toward, 0.0)
    t_h = iso_human_time_s(iso, stale_limit_s)
    per_speed, rest = _iso_linear(iso, stale_limit_s, extra_robot_uncertainty_m)
    near = (distance - np.maximum(v_body, iso.human_speed_m_s) * t_h - rest) / per_speed
    far = (distance - np.maximum(v_body, iso.human_speed_far_m_s) * t_h - rest) / per_speed
    allowed = np.maximum(np.where(distance >= ISO_13855_NEAR_M, far, near), 0.0)
    return cast(F, allowed)  # for a float distance numpy gives a float64 (a float)


def iso_allowed_robot_speed_ahead(
    distance: F,
    v_robot_toward: float | np.ndarray,
    v_body_toward: float | np.ndarray,
    iso: IsoSeparation,
    fixed_s: float | np.ndarray,
    ramp_s: float | np.ndarray,
    stale_limit_s: float = 0.0,
    extra_robot_uncertainty_m: float = 0.0,
    covered_share: float | np.ndarray = 1.0,
    toward_share: float | np.ndarray = 1.0,
) -> F:
    """The largest robot speed towards the body ``v`` for which ``S_p(v)`` stays within the
    separation *predicted* ``T_lead = fixed_s + ramp_s`` ahead, m/s; arrays broadcast.

    A slider set now is in force ``T_lead`` later: the robot keeps its current speed towards the
    body ``v_r`` for ``fixed_s`` (its reaction and one monitor period), then its speed scaling ramps
    at the controller's limit, from ``v_r`` to rest in ``ramp_s``, and holds at the new speed; the
    body closes in at ``v_h`` all along. Slowed to ``v = rho v_r`` (``rho <= 1``), the robot covers
    at most ``v_r fixed_s + v_r ramp_s (1 + rho^2) / 2`` in ``T_lead`` (``rho`` solves a quadratic);
    sped up (``v > v_r``), at most ``v T_lead``. ``v`` keeps ``S_p(v) <= d`` at ``t + T_lead`` while
    these speeds hold (docs/ssm.md); a robot or a body speeding up towards the other within
    ``T_lead`` is not foreseen: the STOP (``d < S_p(v_actual)``) covers it, and the prediction never
    raises one.

    A link passing the body covers less than its straight-line approach, and is slower towards it
    once the slider is in force (:func:`passing_shares`): ``covered_share`` ``k`` (in [0, 1]) scales
    what the robot covers towards the body (``k v_r`` in place of ``v_r`` above), ``toward_share``
    ``g`` (in [0, 1]) its speed towards the body at the window's end, where ``S_p`` is taken
    (``S_p(g v)``); 1 and 1: the straight line.

    ``S_p`` is solved in ISO 13855's near form (hand/arm speed ``K = human_speed_m_s``) at every
    distance: ``S_p(v)`` never exceeds it (the far form's ``K`` is smaller and its 0.5 m floor applies
    only where the near form is above 0.5 m), so the speed found is never above the one the exact
    ``S_p`` allows; beyond 0.5 m it can be lower.

    Args:
        distance: separation distance of the pair, m.
        v_robot_toward: the robot point's current speed towards the body, m/s.
        v_body_toward: measured speed of the body towards the robot, m/s.
        iso, stale_limit_s, extra_robot_uncertainty_m: as in :func:`iso_allowed_robot_speed`.
        fixed_s, ramp_s: the parts of ``T_lead``, s (>= 0; :class:`~coboguider.core.stopping.SliderLead`).
        covered_share: ``k``, the share of the straight-line approach the robot covers (1: all of it).
        toward_share: ``g``, the share of its speed towards the body the robot keeps by the window's end.
    """
    v_body = np.maximum(v_body_toward, 0.0)
    v_r = np.maximum(v_robot_toward, 0.0)
    lead_s = fixed_s + ramp_s
    per_speed, rest = _iso_linear(iso, stale_limit_s, extra_robot_uncertainty_m)
    room = distance - np.maximum(v_body, iso.human_speed_m_s) * iso_human_time_s(iso, stale_limit_s) - rest
    room = room - v_body * lead_s
    grown = per_speed * toward_share  # S_p's growth with the speed v now, by the window's end
    slack = np.maximum(room - covered_share * v_r * (fixed_s + ramp_s / 2.0), 0.0)
    # a subnormal v_r makes ``curve`` overflow to inf: ``slower`` is then 0, as in the compiled core
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        faster = room / (grown + lead_s * covered_share)  # sped up to v > v_r: covering up to k v for T_lead
        # slowed: g per v + k (ramp v^2 / v_r) / 2 <= room - k v_r (fixed + ramp / 2) =: D, in a stable form
        curve = np.where(v_r > 0.0, 2.0 * ramp_s * slack * covered_share / np.where(v_r > 0.0, v_r, 1.0), 0.0)
        slower = np.where(slack > 0.0, 2.0 * slack / (grown + np.sqrt(grown * grown + curve)), 0.0)
    allowed = np.where(faster > v_r, faster, slower)
    return cast(F, allowed)


def passing_shares(
    distance: F,
    centre_distance: float | np.ndarray,
    v_robot_toward: float | np.ndarray,
    v_across: float | np.ndarray,
    window_s: float | np.ndarray,
) -> tuple[F, F]:
    """How a link's witness point passing the body closes in within ``window_s``, while it moves
    across the direction link -> body at ``v_across`` as well as towards it at ``v_r``: the share
    ``k`` in [0, 1] of its straight-line approach ``v_r * window_s`` it covers towards the body's
    centre, and the share ``g`` in [0, 1] of ``v_r`` left of its speed towards it at the window's
    end; m, m/s, s; arrays broadcast.

    The witness point (a point fixed to the link) and the body's centre keep their relative
    velocity: the centre distance after ``s`` is ``|rho n - (v_r n + v_across t) s|`` (``t`` a
    unit vector across ``n``), so the point closes in by ``D(s) = rho - sqrt((rho - v_r s)^2 +
    (v_across s)^2)``, at most up to its closest approach at ``s* = v_r rho / (v_r^2 + v_across^2)``:
    ``k = D(min(window_s, s*)) / (v_r window_s)``. ``D`` is concave with ``D(0) = 0``, so over any
    ``s >= window_s`` the point covers at most ``k v_r s``: ``window_s`` is the shortest window the
    slider's prediction looks over (``fixed_s + ramp_s / 2``, :func:`iso_allowed_robot_speed_ahead`).
    Its speed towards the centre, ``(v_r rho - (v_r^2 + v_across^2) s) / |...|``, falls with ``s``
    (to 0 at ``s*``): at any ``s >= window_s`` it is at most ``g v_r``, ``g`` its value at ``window_s``.

    ``k = g = 1`` (the straight line) where the point does not move across (``v_across = 0``), where
    its closest approach comes within the body's radius ``rho - d`` (a course into the body, which
    the point would be taken to pass through), and where ``d <= 0``, ``v_r <= 0`` or ``window_s <= 0``.
    This predicts the motion; it does not bound it: a link turning towards the body, or a face of
    the link wider than its witness point, can cover more. The STOP (``d < S_p(v_actual)``) does not
    depend on it.

    Args:
        distance: the pair's separation ``d``, m.
        centre_distance: the witness point's distance to the body's centre ``rho`` (``d`` plus the
            body's radius), m.
        v_robot_toward: the witness point's speed towards the body ``v_r``, m/s.
        v_across: the witness point's speed across the direction, relative to the body (>= 0), m/s.
        window_s: how far ahead, s.
    """
    usable = (distance > 0.0) & (v_robot_toward > 0.0) & (v_across > 0.0) & (window_s > 0.0)
    rho = np.where(usable, centre_distance, 1.0)
    a = np.where(usable, v_robot_toward, 1.0)
    b = np.where(usable, v_across, 0.0)
    span = np.where(usable, window_s, 0.5)  # (not used: one short of the closest approach, where left > 0)
    speed_2 = a * a + b * b
    closest_s = a * rho / speed_2
    s = np.minimum(span, closest_s)
    left = np.sqrt((rho - a * s) * (rho - a * s) + (b * s) * (b * s))
    covered = (2.0 * rho * a * s - speed_2 * s * s) / (rho + left)  # D(s) = (rho^2 - left^2) / (rho + left)
    toward = np.where(closest_s > span, (a * rho - speed_2 * span) / (a * left), 0.0)  # left: at the window's end
    passing = usable & ~((rho * b) * (rho * b) <= (rho - distance) * (rho - distance) * speed_2)
    share = np.where(passing, np.minimum(np.maximum(covered / (a * span), 0.0), 1.0), 1.0)
    kept = np.where(passing, np.minimum(np.maximum(toward, 0.0), 1.0), 1.0)
    return cast(F, share), cast(F, kept)


def _iso_linear(iso: IsoSeparation, stale_limit_s: float, extra_robot_uncertainty_m: float) -> tuple[float, float]:
    """``S_p`` as ``per_speed * v_r + S_h + rest``: the growth of ``S_p`` with the robot's speed
    (s) and what does not depend on either speed (m)."""
    t_r = iso.robot_reaction_time_s + stale_limit_s + iso.monitor_delay_s
    if iso.stopping_model == "linear":
        per_speed, s_s = t_r + iso.stopping_time_s / 2.0, 0.0
    else:
        per_speed, s_s = t_r, iso.robot_stopping_distance_m
    rest = (
        s_s
        + iso.intrusion_distance_m
        + iso.human_position_uncertainty_m
        + iso.robot_position_uncertainty_m
        + extra_robot_uncertainty_m
    )
    return per_speed, rest
