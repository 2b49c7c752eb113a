"""The paper's equations against hand-computed cases."""

import numpy as np
import pytest

from coboguider.field import (
    IsoSeparation,
    activation_distance,
    approach_speed,
    haptic_intensity,
    haptic_radius,
    iso_separation_distance,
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
    iso = IsoSeparation(
        human_speed_m_s=1.6,
        robot_reaction_time_s=0.1,
        robot_stopping_time_s=0.3,
        robot_stopping_distance_m=0.1,
        intrusion_distance_m=0.05,
        human_position_uncertainty_m=0.01,
        robot_position_uncertainty_m=0.002,
    )
    # S_h = 1.6 * 0.4 = 0.64, S_r = 0.5 * 0.1 = 0.05, S_s = 0.1, C + Z_d + Z_r = 0.062
    assert iso_separation_distance(0.5, 0.2, iso) == pytest.approx(0.852)
    # a measured body speed above the assumed one is used; receding robot counts as 0
    assert iso_separation_distance(-0.5, 2.0, iso) == pytest.approx(2.0 * 0.4 + 0.1 + 0.062)
