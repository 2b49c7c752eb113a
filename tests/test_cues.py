"""Cues: an assessment mapped to what the bracelet renders (coboguider.monitor.cues)."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from coboguider.core.reasons import Reason
from coboguider.core.state import Assessment, Level
from coboguider.io.haptic.protocol import commands_for
from coboguider.monitor.cues import CUE_OFF, CUE_STOP, HapticCue, cue_for

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def assessment(level: Level, intensity: float = 0.6, direction=(0.0, -1.0, 0.0)) -> Assessment:
    empty = np.zeros((1, 1))
    return Assessment(
        t=0.0,
        level=level,
        reason=Reason("proximity", "test"),
        body="hand",
        link="forearm_link",
        distance=0.3,
        d_ps=0.2,
        d_ha=0.4,
        v_approach=0.1,
        direction=np.asarray(direction, dtype=float),
        intensity=intensity,
        distances=empty,
        d_ha_all=empty,
        v_approach_all=empty,
    )


def quat_about(axis, angle_rad: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.array([*(axis * math.sin(angle_rad / 2)), math.cos(angle_rad / 2)])


def rotate(q, v) -> np.ndarray:
    """``v`` rotated by ``q`` (x, y, z, w), by scipy: an oracle independent of coboguider.core.quaternions."""
    return Rotation.from_quat(q).apply(v)


def compose(a, b) -> np.ndarray:
    """The rotation ``b`` then ``a`` as a quaternion (x, y, z, w), by scipy."""
    return (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()


def test_threat_from_the_left_drives_the_left_motor():
    # Link on the base +y side of the hand; tracker aligned with the base: +y is "left".
    cue = cue_for(assessment(Level.WARN, 0.6, direction=(0.0, -1.0, 0.0)), IDENTITY)
    assert cue == HapticCue(left=0.6, right=0.0, position=1.0, force=0.6)


def test_forearm_rolled_over_swaps_the_sides():
    rolled = quat_about([1, 0, 0], math.pi)  # palm up: tracker +y now points to base -y
    cue = cue_for(assessment(Level.WARN, 0.6, direction=(0.0, -1.0, 0.0)), rolled)
    assert cue.left == pytest.approx(0.0, abs=1e-12)
    assert cue.right == pytest.approx(0.6)
    assert cue.position == pytest.approx(-1.0)


def test_forearm_yawed_maps_base_x_to_left():
    yawed = quat_about([0, 0, 1], math.pi / 2)  # tracker +y -> base -x
    cue = cue_for(assessment(Level.WARN, 0.5, direction=(1.0, 0.0, 0.0)), yawed)  # link at -x
    assert (cue.left, cue.right) == pytest.approx((0.5, 0.0), abs=1e-12)


def test_threat_between_left_and_above_blends_the_motors():
    direction = -np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)  # link up-left of the hand
    cue = cue_for(assessment(Level.WARN, 0.8, direction=direction), IDENTITY)
    assert cue.left == pytest.approx(0.8)
    assert cue.right == pytest.approx(0.8 * (1.0 - math.sqrt(0.5)))
    assert cue.position == pytest.approx(math.sqrt(0.5))


def test_threat_from_above_drives_both_motors_equally():
    cue = cue_for(assessment(Level.WARN, 0.7, direction=(0.0, 0.0, 1.0)), IDENTITY)  # link below
    assert cue.left == pytest.approx(0.7) and cue.right == pytest.approx(0.7)
    assert cue.position == pytest.approx(0.0)


@pytest.mark.parametrize("intensity", [0.0, 0.1, 0.25, 0.5, 0.9, 1.0])
def test_intensity_grades_the_cue(intensity):
    cue = cue_for(assessment(Level.WARN, intensity, direction=(0.0, 1.0, 0.0)), IDENTITY)
    assert max(cue.left, cue.right) == pytest.approx(intensity)
    assert cue.force == pytest.approx(intensity)
    assert cue.right == pytest.approx(intensity) and cue.left == pytest.approx(0.0)


def test_bad_intensity_fails_safe(caplog):
    assert cue_for(assessment(Level.WARN, 1.7), IDENTITY).force == 1.0
    assert cue_for(assessment(Level.WARN, -0.3), IDENTITY).force == 0.0
    with caplog.at_level(logging.WARNING, logger="coboguider.monitor.cues"):
        cue = cue_for(assessment(Level.WARN, float("nan")), IDENTITY)
    assert cue.force == 1.0 and cue.left == 1.0
    assert "not finite" in caplog.text


def test_stop_level_is_the_stop_pattern_and_clear_is_off():
    assert cue_for(assessment(Level.STOP, 0.2), IDENTITY) == CUE_STOP
    assert cue_for(assessment(Level.STOP, 0.2), None).stop
    assert cue_for(assessment(Level.CLEAR, 0.9), IDENTITY) == CUE_OFF
    assert commands_for(CUE_STOP) == ("S",)
    assert commands_for(CUE_OFF) == ("O",)


@pytest.mark.parametrize(
    "orientation",
    [None, [np.nan, 0, 0, 1], [0, 0, 0, 0], [0, 0, 1], [0, 0, 0, 3.0]],
)
def test_unknown_orientation_drives_both_motors(orientation, caplog):
    with caplog.at_level(logging.WARNING, logger="coboguider.monitor.cues"):
        cue = cue_for(assessment(Level.WARN, 0.4, direction=(0.0, -1.0, 0.0)), orientation)
    assert cue == HapticCue(left=0.4, right=0.4, position=0.0, force=0.4)
    assert ("unusable" in caplog.text) == (orientation is not None)


def test_unusable_direction_drives_both_motors():
    for direction in [(0.0, 0.0, 0.0), (np.nan, 1.0, 0.0)]:
        cue = cue_for(assessment(Level.WARN, 0.4, direction=direction), IDENTITY)
        assert cue.left == cue.right == 0.4


unit_quaternions = (
    st.lists(st.floats(-1, 1), min_size=4, max_size=4)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: np.asarray(q) / np.linalg.norm(q))
)
unit_vectors = (
    st.lists(st.floats(-1, 1), min_size=3, max_size=3)
    .filter(lambda v: np.linalg.norm(v) > 0.1)
    .map(lambda v: np.asarray(v) / np.linalg.norm(v))
)


@settings(max_examples=200, deadline=None)
@given(unit_quaternions, unit_quaternions, unit_vectors, st.floats(0, 1))
def test_cue_is_frame_invariant_and_bounded(q_forearm, q_world, direction, intensity):
    """Turning the whole scene (forearm and threat) by any rotation changes nothing."""
    cue = cue_for(assessment(Level.WARN, intensity, direction), q_forearm)
    turned = cue_for(assessment(Level.WARN, intensity, rotate(q_world, direction)), compose(q_world, q_forearm))
    for a, b in [(cue.left, turned.left), (cue.right, turned.right), (cue.position, turned.position)]:
        assert a == pytest.approx(b, abs=1e-9)
    assert 0.0 <= cue.left <= 1.0 and 0.0 <= cue.right <= 1.0 and -1.0 <= cue.position <= 1.0
    assert max(cue.left, cue.right) == pytest.approx(intensity)
