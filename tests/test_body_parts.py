"""Body parts placed by their tracker's pose: the placement maths, the hand covered ahead of the
forearm tracker in every orientation, and the fail-safe without an orientation."""

import dataclasses
import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from coboguider.config import PAPER_BODY_PARTS, BodyPart, CellConfig, RobotConfig
from coboguider.core.state import BodyState, Level, RobotState
from coboguider.kinematics.body_parts import BodyPartPlacer, part_placement, place_part
from coboguider.kinematics.distances import WholeArmQuery
from coboguider.monitor import Monitor

HAND_AHEAD_M = 0.12
"""The issue's hand: 0.12 m beyond the forearm tracker along its axis (+x)."""

unit_quaternions = (
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)
    .filter(lambda v: np.linalg.norm(v) > 0.1)
    .map(lambda v: np.asarray(v) / np.linalg.norm(v))
)
vectors = st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3).map(np.asarray)


def tracker(position, orientation=None, velocity=(0.0, 0.0, 0.0), angular_velocity=None, t=0.0):
    return BodyState(
        "forearm",
        t,
        np.asarray(position, dtype=float),
        np.asarray(velocity, dtype=float),
        None if orientation is None else np.asarray(orientation, dtype=float),
        angular_velocity=None if angular_velocity is None else np.asarray(angular_velocity, dtype=float),
    )


@settings(max_examples=300, deadline=None)
@given(unit_quaternions, vectors, vectors, vectors, unit_quaternions)
def test_placement_is_the_rigid_motion_of_a_point_on_the_tracker(q, p, v, w, part_q):
    """position = p + R r, velocity = v + ω × (R r), orientation = q ⊗ q_r, checked against scipy."""
    part = BodyPart(
        "hand",
        0.05,
        tracker="forearm",
        xyz_m=(0.12, -0.03, 0.02),
        rpy_rad=tuple(Rotation.from_quat(part_q).as_euler("xyz")),
    )
    placed = place_part(tracker(p, q, v, w), part_placement(part))
    assert placed is not None and placed.name == "hand"
    arm = Rotation.from_quat(q).apply(part.xyz_m)
    np.testing.assert_allclose(placed.position, p + arm, atol=1e-12)
    np.testing.assert_allclose(placed.velocity, v + np.cross(w, arm), atol=1e-12)
    expected = (Rotation.from_quat(q) * Rotation.from_quat(part_q)).as_matrix()
    np.testing.assert_allclose(Rotation.from_quat(placed.orientation).as_matrix(), expected, atol=1e-9)


def test_unknown_angular_velocity_counts_as_zero_and_a_centred_sphere_needs_no_orientation():
    part = part_placement(BodyPart("hand", 0.05, tracker="forearm", xyz_m=(0.12, 0.0, 0.0)))
    placed = place_part(tracker((1.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0), velocity=(0.3, 0.0, 0.0)), part)
    assert placed is not None
    np.testing.assert_allclose(placed.position, (1.12, 0.0, 0.5))
    np.testing.assert_allclose(placed.velocity, (0.3, 0.0, 0.0))
    centred = place_part(tracker((1.0, 0.0, 0.5)), part_placement(BodyPart("wrist", 0.05, tracker="forearm")))
    assert centred is not None and np.array_equal(centred.position, (1.0, 0.0, 0.5))


def test_a_placed_part_keeps_every_other_field_of_its_tracker_sample():
    """Time, optical flag, conflict and angular velocity pass through unchanged, for a part on the
    tracker and one away from it (a field added to BodyState must be handed on here too)."""
    sample = dataclasses.replace(
        tracker((1.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0), (0.1, 0.0, 0.0), (0.0, 0.0, 2.0), t=3.5),
        optical=False,
        conflict="two streams",
    )
    kept = {f.name for f in dataclasses.fields(BodyState)} - {"name", "position", "velocity", "orientation"}
    for offset in ((0.0, 0.0, 0.0), (0.12, 0.0, 0.0)):
        placed = place_part(sample, part_placement(BodyPart("hand", 0.05, tracker="forearm", xyz_m=offset)))
        assert placed is not None and placed.name == "hand"
        for name in kept:
            assert np.array_equal(getattr(placed, name), getattr(sample, name)), name
    assert not np.array_equal(placed.position, sample.position)  # the part away from it did move


def test_parts_away_from_a_tracker_without_orientation_are_not_placed_and_logged_once(caplog):
    placer = BodyPartPlacer(PAPER_BODY_PARTS)
    with caplog.at_level(logging.WARNING, logger="coboguider.kinematics.body_parts"):
        assert placer.place(tracker((1.0, 0.0, 0.5))) == []
        assert placer.place(tracker((1.0, 0.0, 0.5))) == []
    assert sum("sent no orientation" in r.getMessage() for r in caplog.records) == 1
    names = [s.name for s in placer.place(tracker((1.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)))]
    assert names == ["hand", "forearm"]
    assert placer.place(BodyState("head", 0.0, np.zeros(3), np.zeros(3))) == []  # carries no part


def test_a_monitor_whose_tracker_sends_no_orientation_stops():
    monitor = Monitor(CellConfig())
    placer = BodyPartPlacer(monitor.config.bodies)
    q = np.array([0.0, -1.2, 1.2, -1.5, -1.57, 0.0])
    bodies = {s.name: s for s in placer.place(tracker((1.0, 0.6, 0.8), (0.0, 0.0, 0.0, 1.0)))}
    assert monitor.step(RobotState(0.0, q, np.zeros(6)), bodies, 0.0).inputs_ok
    unoriented = {n: BodyState(n, 0.01, s.position, s.velocity) for n, s in bodies.items()}
    a = monitor.step(RobotState(0.01, q, np.zeros(6)), unoriented, 0.01)
    assert a.level == Level.STOP and not a.inputs_ok and "orientation" in a.reason.text


@pytest.fixture(scope="module")
def queries():
    robot = RobotConfig()
    return WholeArmQuery(robot, PAPER_BODY_PARTS), WholeArmQuery(robot, (1e-6,)), WholeArmQuery(robot, (0.05,))


def distances_of(query_parts, point_query, q, position, orientation):
    """Per-link distance from the placed default parts (min over the parts) and from the hand point."""
    placer = BodyPartPlacer(PAPER_BODY_PARTS)
    parts = placer.place(tracker(position, orientation))
    centres = np.array([s.position for s in parts])
    rotations = np.array([Rotation.from_quat(s.orientation).as_matrix() for s in parts])
    geo = query_parts.compute(q, np.zeros(6), centres, rotations)
    hand_point = np.asarray(position) + Rotation.from_quat(orientation).apply((HAND_AHEAD_M, 0.0, 0.0))
    point = point_query.compute(q, np.zeros(6), hand_point[None])
    return geo.distance.reshape(len(parts), -1).min(axis=0), point.distance


@settings(max_examples=300, deadline=None)
@given(
    unit_quaternions,
    st.lists(st.floats(-np.pi, np.pi), min_size=6, max_size=6),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
)
def test_a_hand_ahead_of_the_forearm_tracker_is_covered_in_every_orientation(queries, orientation, q, position):
    """The distance the monitor uses (from the placed parts) is never more than the distance from
    the point 0.12 m ahead of the tracker along its axis: the hand is inside the parts."""
    parts, point, _ = queries
    position = np.asarray(position) + (0.0, 0.0, 0.5)
    from_parts, from_hand = distances_of(parts, point, np.asarray(q), position, orientation)
    assert np.all(from_parts <= from_hand + 1e-6)


def test_a_sphere_on_the_tracker_does_not_cover_that_hand(queries):
    """What the property test guards against: the older sphere centred on the tracker misses the
    hand when the forearm points at a link (so the property could fail)."""
    parts, point, centred = queries
    q = np.array([0.0, -1.2, 1.2, -1.5, -1.57, 0.0])
    start = np.array([0.9, 0.7, 1.2])  # a point well away from the arm (checked below)
    geo = point.compute(q, np.zeros(6), start[None])
    k = int(geo.distance.argmin())
    witness = geo.witness[k]
    assert geo.distance[k] > 0.3
    towards_link = (witness - start) / np.linalg.norm(witness - start)
    # on the segment start -> witness, so the link's nearest point stays the witness (a convex hull)
    position = witness - towards_link * (HAND_AHEAD_M + 0.06)  # the hand 0.06 m short of the link
    orientation = Rotation.align_vectors([towards_link], [[1.0, 0.0, 0.0]])[0].as_quat()
    from_parts, from_hand = distances_of(parts, point, q, position, orientation)
    from_centred = centred.compute(q, np.zeros(6), position[None]).distance
    assert from_hand[k] == pytest.approx(0.06, abs=1e-4)
    assert from_parts[k] <= from_hand[k] + 1e-6
    assert from_centred[k] == pytest.approx(HAND_AHEAD_M + 0.06 - 0.05, abs=1e-4)  # misses the hand by 0.07 m
