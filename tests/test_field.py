"""The paper's equations against hand-computed cases."""

import dataclasses

import numpy as np
import pytest

from coboguider.config import CellConfig, ConfigError
from coboguider.core.field import (
    IsoSeparation,
    activation_distance,
    approach_speed,
    haptic_intensity,
    haptic_radius,
    iso_robot_time_s,
    iso_separation_distance,
    robot_approach_accel,
    weighted_relative_velocity,
)

UP = np.array([0.0, 0.0, 1.0])  # robot -> hand direction in these cases


def test_weighted_relative_velocity_hand_computed():
    v = weighted_relative_velocity(np.array([0.2, 0.0, 0.1]), np.array([0.0, 0.3, 0.0]), 2.0, 0.5)
    np.testing.assert_allclose(v, [0.4, -0.15, 0.2])


def test_robot_moving_toward_hand_raises_approach_speed():
    assert approach_speed(np.array([0.0, 0.0, 0.5]), np.zeros(3), UP, 1.0, 1.0) == pytest.approx(0.5)


def test_hand_moving_toward_robot_raises_approach_speed():
    # the hand moves down, towards the robot below it
    assert approach_speed(np.zeros(3), np.array([0.0, 0.0, -0.4]), UP, 1.0, 1.0) == pytest.approx(0.4)


def test_weights_scale_each_contribution():
    v_a = approach_speed(np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, -0.4]), UP, 0.5, 2.0)
    assert v_a == pytest.approx(0.5 * 0.5 + 2.0 * 0.4)


def test_receding_gives_zero_radius():
    v_a = approach_speed(np.array([0.0, 0.0, -0.3]), np.array([0.0, 0.0, 0.2]), UP, 1.0, 1.0)
    assert v_a == pytest.approx(-0.5)
    assert haptic_radius(v_a, 0.3243) == 0.0


def test_sideways_motion_does_not_approach():
    assert approach_speed(np.array([0.7, 0.0, 0.0]), np.array([0.0, 0.5, 0.0]), UP, 1.0, 1.0) == 0.0


def test_radius_and_activation_distance_hand_computed():
    r_h = haptic_radius(0.8, 0.3243)
    assert r_h == pytest.approx(0.25944)
    assert activation_distance(0.25, r_h, 1.3) == pytest.approx(0.50944)


def test_activation_distance_capped_by_reach():
    r_h = haptic_radius(5.0, 0.3243)  # 1.62 m
    assert activation_distance(0.25, r_h, 1.3) == 1.3


def test_acceleration_bounds_widen_the_field_moving_and_at_rest():
    """r_h = V_a t_r + a t_r (t_r / 2 + T_g), with a moving body's bound and a resting body's own."""
    t_r, t_g = 0.3, 0.46
    speed_up = t_r * (t_r / 2 + t_g)  # 0.183 s^2
    moving = np.array([True, False])
    r_h = haptic_radius(np.array([0.5, 0.5]), t_r, 5.0, t_g, moving, 1.0)
    np.testing.assert_allclose(r_h, [0.15 + 5.0 * speed_up, 0.15 + 1.0 * speed_up])
    assert haptic_radius(np.array([0.5, 0.5]), t_r, 5.0, t_g, moving)[1] == pytest.approx(0.15)  # no start bound
    assert haptic_radius(-0.2, t_r, 0.0, t_g, False, 1.0) == pytest.approx(
        speed_up
    )  # at rest, receding: still a reach away
    assert haptic_radius(0.5, t_r, 0.0, t_g, True, 0.0) == pytest.approx(0.15)  # both 0: the paper's


def test_the_robot_speeding_up_towards_the_body_widens_the_field():
    """r_h gets A t_r (t_r / 2 + T_gr): a link speeding up at A closes in A t_r^2 / 2 more within t_r,
    and its PSD grows by T_gr per m/s of its speed towards the body (ISO: T_r + T_s / 2)."""
    t_r = 0.3
    iso = IsoSeparation(robot_reaction_time_s=0.1, monitor_delay_s=0.01, robot_stopping_time_s=0.5)
    t_gr = iso_robot_time_s(iso, stale_limit_s=0.05)
    assert t_gr == pytest.approx(0.1 + 0.05 + 0.01 + 0.5 / 2)
    assert iso_robot_time_s(IsoSeparation(stopping_model="constant", monitor_delay_s=0.01)) == pytest.approx(0.11)
    # the S_p it stands for: v_r = A t_r more speed gives S_p(v_r + A t_r) - S_p(v_r) = A t_r T_gr
    a = 2.0
    grown = iso_separation_distance(0.4 + a * t_r, 0.0, iso, 0.05) - iso_separation_distance(0.4, 0.0, iso, 0.05)
    assert grown == pytest.approx(a * t_r * t_gr)
    r_h = haptic_radius(np.array([0.5, 0.5, -0.2]), t_r, robot_accel_m_s2=np.array([a, 0.0, a]), robot_growth_s=t_gr)
    np.testing.assert_allclose(r_h, [0.15 + a * t_r * (t_r / 2 + t_gr), 0.15, a * t_r * (t_r / 2 + t_gr)])
    assert haptic_radius(0.5, t_r, robot_accel_m_s2=0.0, robot_growth_s=t_gr) == pytest.approx(0.15)  # the paper's


def test_only_the_robots_speeding_up_towards_the_body_counts_up_to_the_bound():
    accel = np.array([[0.0, 0.0, 1.5], [0.0, 0.0, -1.5], [3.0, 0.0, 9.0], [np.nan, np.nan, np.nan]])
    np.testing.assert_array_equal(robot_approach_accel(accel, np.array([UP] * 4), 5.0), [1.5, 0.0, 5.0, 5.0])


def test_vectorised_over_pairs():
    v_r = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    v_a = approach_speed(v_r, np.zeros(3), np.array([UP, UP]), 1.0, 1.0)
    np.testing.assert_allclose(activation_distance(0.2, haptic_radius(v_a, 0.5), 1.3), [0.7, 0.2])


def test_intensity_graded_by_depth():
    assert haptic_intensity(0.6, 0.25, 0.5) == 0.0
    assert haptic_intensity(0.5, 0.25, 0.5) == 0.0
    assert haptic_intensity(0.375, 0.25, 0.5) == pytest.approx(0.5)
    assert haptic_intensity(0.25, 0.25, 0.5) == 1.0
    assert haptic_intensity(-0.1, 0.25, 0.5) == 1.0


def test_iso_separation_distance_hand_computed():
    """S_p = S_h + S_r + S_s + C + Z_d + Z_r at several speeds, worked by hand."""
    iso = IsoSeparation(
        human_speed_m_s=2.0,
        human_speed_far_m_s=1.6,
        robot_reaction_time_s=0.1,
        monitor_delay_s=0.01,
        robot_stopping_time_s=0.3,
        stopping_model="linear",
        intrusion_distance_m=0.05,
        human_position_uncertainty_m=0.01,
        robot_position_uncertainty_m=0.002,
    )
    stale = 0.05  # T_r = 0.1 + 0.05 + 0.01 = 0.16 s; T_r + T_s = 0.46 s; C + Z_d + Z_r = 0.062 m
    # robot at rest, body still: K = 2.0 gives 0.92 + 0.062 > 0.5 m, so ISO 13855's K = 1.6:
    assert iso_separation_distance(0.0, 0.0, iso, stale) == pytest.approx(1.6 * 0.46 + 0.062)
    # robot at 0.5 m/s: S_r = 0.5 * 0.16 = 0.08, S_s = 0.5 * 0.3 / 2 = 0.075
    assert iso_separation_distance(0.5, 0.0, iso, stale) == pytest.approx(1.6 * 0.46 + 0.08 + 0.075 + 0.062)
    # robot at 1.0 m/s: S_r = 0.16, S_s = 0.15
    assert iso_separation_distance(1.0, 0.0, iso, stale) == pytest.approx(1.6 * 0.46 + 0.16 + 0.15 + 0.062)
    # a body measured at 2.5 m/s (above both K): its own speed; a receding robot counts as 0
    assert iso_separation_distance(-0.5, 2.5, iso, stale) == pytest.approx(2.5 * 0.46 + 0.062)
    # a body measured at 1.8 m/s: above K = 1.6 (far), so 1.8 is used
    assert iso_separation_distance(0.0, 1.8, iso, stale) == pytest.approx(1.8 * 0.46 + 0.062)
    # the stale limit is part of T_r: 0.1 s more adds 0.1 * (v_h + v_r)
    assert iso_separation_distance(1.0, 0.0, iso, stale + 0.1) - iso_separation_distance(
        1.0, 0.0, iso, stale
    ) == pytest.approx(0.1 * (1.6 + 1.0))
    # near the hazard (short stopping): K = 2.0 while S_p stays within 0.5 m
    quick = IsoSeparation(
        robot_reaction_time_s=0.02,
        monitor_delay_s=0.0,
        robot_stopping_time_s=0.1,
        human_position_uncertainty_m=0.0,
        robot_position_uncertainty_m=0.0,
    )
    assert iso_separation_distance(0.2, 0.0, quick, 0.0) == pytest.approx(2.0 * 0.12 + 0.2 * 0.02 + 0.2 * 0.1 / 2)
    # ... and where K = 2.0 would give just over 0.5 m, 1.6 is used but S_p is at least 0.5 m
    edge = IsoSeparation(
        robot_reaction_time_s=0.1,
        monitor_delay_s=0.0,
        robot_stopping_time_s=0.16,
        human_position_uncertainty_m=0.0,
        robot_position_uncertainty_m=0.0,
    )
    assert iso_separation_distance(0.0, 0.0, edge, 0.0) == pytest.approx(0.5)  # 2.0 * 0.26 = 0.52 -> 1.6: 0.416
    # the constant stopping model: S_s whatever the speed
    constant = dataclasses.replace(iso, stopping_model="constant", robot_stopping_distance_m=0.1)
    assert iso_separation_distance(1.0, 0.0, constant, stale) == pytest.approx(1.6 * 0.46 + 0.16 + 0.1 + 0.062)
    # vectorised over pairs
    got = iso_separation_distance(np.array([0.0, 0.5, 1.0]), np.zeros(3), iso, stale)
    assert got == pytest.approx([1.6 * 0.46 + 0.062, 1.6 * 0.46 + 0.155 + 0.062, 1.6 * 0.46 + 0.31 + 0.062])


def test_a_configuration_without_a_warning_band_at_full_speed_is_refused():
    """ISO mode: where S_p at the robot's maximum speed reaches d_hmax, d_ha = min(d_hmax, ...)
    leaves no warning band: the worker would get a STOP without a warning."""
    base = CellConfig()
    quick = dataclasses.replace(base.safety.iso, robot_stopping_time_s=0.3)
    ok = base.with_safety(psd_mode="iso", iso=quick)  # 1.212 m at 1.5 m/s < d_hmax 1.3 m
    assert iso_separation_distance(1.5, 0.0, ok.safety.iso, ok.safety.stale_limit_s) < ok.safety.d_hmax_m
    # UR's stopping data (500 ms at a TCP speed limit of 1.5 m/s, 10 kg): 1.682 m, no band below the reach
    with pytest.raises(ConfigError, match="no warning band would be left"):
        base.with_safety(psd_mode="iso")
    base.with_safety(psd_mode="constant")  # not used in constant mode
    base.with_safety(psd_mode="iso", d_hmax_m=1.7)
    with pytest.raises(ConfigError, match="no warning band"):
        base.with_safety(psd_mode="iso", iso=quick, d_hmax_m=1.0)


def test_the_allowed_robot_speed_is_the_iso_equation_solved_for_it():
    from coboguider.core.field import iso_allowed_robot_speed

    iso = IsoSeparation(robot_stopping_time_s=0.3)  # T_r = 0.1 + 0.05 + 0.01 = 0.16 s, T_s = 0.3 s, Z_d + Z_r = 0.011 m
    stale = 0.05
    # 0.40 m, hand at rest: K = 2.0 m/s near the hazard: 2.0 * 0.46 + 0.011 = 0.931 m > 0.40: no speed is safe
    assert iso_allowed_robot_speed(0.40, 0.0, iso, stale) == 0.0
    # 1.20 m (beyond 0.5 m: K = 1.6 m/s): v = (1.2 - 1.6 * 0.46 - 0.011) / (0.16 + 0.15) = 1.4613 m/s
    v = float(iso_allowed_robot_speed(1.20, 0.0, iso, stale))
    assert v == pytest.approx((1.2 - 1.6 * 0.46 - 0.011) / 0.31)
    assert float(iso_separation_distance(v, 0.0, iso, stale)) == pytest.approx(1.20)
    # a body approaching at 2.5 m/s (above K) uses its own speed
    assert float(iso_allowed_robot_speed(1.60, 2.5, iso, stale)) == pytest.approx((1.6 - 2.5 * 0.46 - 0.011) / 0.31)
    constant = dataclasses.replace(iso, stopping_model="constant", robot_stopping_distance_m=0.2)
    assert float(iso_allowed_robot_speed(1.20, 0.0, constant, stale)) == pytest.approx(
        (1.2 - 1.6 * 0.46 - 0.211) / 0.16
    )


@pytest.mark.parametrize("model", ["linear", "constant"])
def test_at_the_allowed_speed_the_separation_fits_and_above_it_does_not(model):
    from coboguider.core.field import iso_allowed_robot_speed

    iso = IsoSeparation(stopping_model=model)
    rng = np.random.default_rng(3)
    d, v_h = rng.uniform(0.0, 3.0, 20_000), rng.uniform(-1.0, 3.0, 20_000)
    v = iso_allowed_robot_speed(d, v_h, iso, 0.05)
    ok = v > 0.0
    assert ok.sum() > 5_000 and (~ok).sum() > 1_000
    assert (iso_separation_distance(v[ok], v_h[ok], iso, 0.05) <= d[ok] + 1e-9).all()
    assert (iso_separation_distance(v[ok] + 1e-3, v_h[ok], iso, 0.05) > d[ok]).all()
    assert (iso_separation_distance(0.0, v_h[~ok], iso, 0.05) >= d[~ok] - 1e-9).all()


def test_the_allowed_speed_counts_every_term_of_the_separation():
    """Non-zero intrusion C, uncertainties, stale limit and extra uncertainty, worked by hand."""
    from coboguider.core.field import iso_allowed_robot_speed

    iso = IsoSeparation(
        robot_reaction_time_s=0.1,
        monitor_delay_s=0.02,
        robot_stopping_time_s=0.3,
        intrusion_distance_m=0.2,
        human_position_uncertainty_m=0.03,
        robot_position_uncertainty_m=0.01,
    )
    # T_r = 0.1 + 0.05 + 0.02 = 0.17 s, T_r + T_s = 0.47 s; C + Z_d + Z_r + extra = 0.2 + 0.03 + 0.01 + 0.04 = 0.28 m
    v = float(iso_allowed_robot_speed(1.5, 0.0, iso, 0.05, 0.04))
    assert v == pytest.approx((1.5 - 1.6 * 0.47 - 0.28) / (0.17 + 0.15))
    assert float(iso_separation_distance(v, 0.0, iso, 0.05)) + 0.04 == pytest.approx(1.5)
    # the intrusion distance alone: 0.2 m less room is 0.2 / 0.32 m/s less speed
    no_c = dataclasses.replace(iso, intrusion_distance_m=0.0)
    assert float(iso_allowed_robot_speed(1.5, 0.0, no_c, 0.05, 0.04)) - v == pytest.approx(0.2 / 0.32)
    constant = dataclasses.replace(iso, stopping_model="constant", robot_stopping_distance_m=0.1)
    assert float(iso_allowed_robot_speed(1.5, 0.0, constant, 0.05, 0.04)) == pytest.approx(
        (1.5 - 1.6 * 0.47 - 0.28 - 0.1) / 0.17
    )


def test_near_the_hazard_the_allowed_speed_uses_the_hand_arm_speed_until_half_a_metre():
    """Short stopping data: S_p stays below 0.5 m, so ISO 13855's K = 2.0 m/s applies below 0.5 m
    and 1.6 m/s from 0.5 m on."""
    from coboguider.core.field import iso_allowed_robot_speed

    quick = IsoSeparation(
        robot_reaction_time_s=0.02,
        monitor_delay_s=0.0,
        robot_stopping_time_s=0.1,
        intrusion_distance_m=0.01,
        human_position_uncertainty_m=0.0,
        robot_position_uncertainty_m=0.0,
    )
    # T_r = 0.02 s, T_r + T_s = 0.12 s, per speed T_r + T_s / 2 = 0.07 s
    near = float(iso_allowed_robot_speed(0.3, 0.0, quick))
    assert near == pytest.approx((0.3 - 2.0 * 0.12 - 0.01) / 0.07)
    assert float(iso_separation_distance(near, 0.0, quick)) == pytest.approx(0.3)
    assert float(iso_allowed_robot_speed(0.3, 2.2, quick)) == pytest.approx((0.3 - 2.2 * 0.12 - 0.01) / 0.07)
    below = float(iso_allowed_robot_speed(np.nextafter(0.5, 0.0), 0.0, quick))
    assert below == pytest.approx((0.5 - 2.0 * 0.12 - 0.01) / 0.07)
    at = float(iso_allowed_robot_speed(0.5, 0.0, quick))
    assert at == pytest.approx((0.5 - 1.6 * 0.12 - 0.01) / 0.07)
    # a body faster than both K counts in both branches
    assert float(iso_allowed_robot_speed(0.6, 2.5, quick)) == pytest.approx((0.6 - 2.5 * 0.12 - 0.01) / 0.07)
    assert float(iso_allowed_robot_speed(0.6, 1.8, quick)) == pytest.approx((0.6 - 1.8 * 0.12 - 0.01) / 0.07)
    # a body moving away counts as still, and a pair too near for any speed gets 0
    assert float(iso_allowed_robot_speed(0.3, -1.0, quick)) == pytest.approx(near)
    assert float(iso_allowed_robot_speed(0.2, 0.0, quick)) == 0.0
    got = iso_allowed_robot_speed(np.array([0.2, 0.3, 0.5]), np.zeros(3), quick)
    assert got == pytest.approx([0.0, near, at])


def test_the_intensity_of_arrays_is_the_intensity_of_their_elements():
    distance = np.array([0.6, 0.5, 0.375, 0.25, -0.1])
    got = haptic_intensity(distance, 0.25, np.full(5, 0.5))
    assert got.tolist() == [haptic_intensity(float(d), 0.25, 0.5) for d in distance]
    assert got.tolist() == [0.0, 0.0, 0.5, 1.0, 1.0]


def test_a_field_without_a_band_gives_no_intensity_outside_and_full_intensity_inside():
    """d_ha = d_ps (no warning band, e.g. a body at rest with a fixed d_ha at the PSD): no
    division by zero."""
    for d_ps in (0.25, np.array([0.25, 0.25, 0.25])):
        got = haptic_intensity(np.array([0.3, 0.25, 0.2]), d_ps, d_ps)
        assert np.asarray(got).tolist() == [0.0, 0.0, 1.0]
        assert haptic_intensity(0.3, 0.25, 0.25) == 0.0 and haptic_intensity(0.2, 0.25, 0.25) == 1.0
        assert haptic_intensity(0.25 - 1e-10, 0.25, 0.25) == pytest.approx(0.1)


def test_a_body_moving_away_counts_as_still_whatever_the_hand_arm_speed():
    """A body speed below ISO 13855's K never counts (K is used), and one away from the robot
    counts as 0: with a (configured) K below 1 m/s, 0.2 m/s away gives K, not more."""
    from coboguider.core.field import iso_allowed_robot_speed

    slow_k = IsoSeparation(
        human_speed_m_s=0.5, human_speed_far_m_s=0.4, robot_stopping_time_s=0.3
    )  # T_r + T_s = 0.41 s
    rest = 0.011
    assert float(iso_separation_distance(0.0, -0.2, slow_k)) == pytest.approx(0.5 * 0.41 + rest)  # below 0.5 m
    assert float(iso_separation_distance(0.0, 0.2, slow_k)) == pytest.approx(0.5 * 0.41 + rest)
    assert float(iso_separation_distance(0.0, 0.7, slow_k)) == pytest.approx(0.7 * 0.41 + rest)
    assert float(iso_allowed_robot_speed(1.0, -0.2, slow_k)) == pytest.approx((1.0 - 0.4 * 0.41 - rest) / 0.26)
    assert float(iso_allowed_robot_speed(0.3, 0.2, slow_k)) == pytest.approx((0.3 - 0.5 * 0.41 - rest) / 0.26)


def test_a_bound_on_the_hands_acceleration_grows_the_radius_of_a_moving_hand_only():
    t_r, a, growth = 0.3243, 5.0, 0.46
    # a t_r^2 / 2 more closing in, a t_r T_g more PSD: 0.263 + 0.746 m on top of V_a t_r
    moving = haptic_radius(0.8, t_r, a, growth, moving=True)
    assert moving == pytest.approx(0.8 * t_r + a * t_r * t_r / 2 + a * t_r * growth)
    assert haptic_radius(0.8, t_r, a, growth, moving=False) == pytest.approx(0.8 * t_r)
    assert haptic_radius(0.8, t_r) == haptic_radius(0.8, t_r, 0.0, growth)  # 0: the paper's radius, same bits
    both = haptic_radius(np.array([0.8, 0.8]), t_r, a, growth, moving=np.array([True, False]))
    assert both.tolist() == pytest.approx([moving, 0.8 * t_r])
