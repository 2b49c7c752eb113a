"""The monitor step: levels, whole-arm vs TCP-only, hysteresis, and fail-safe input handling."""

import dataclasses
import logging

import numpy as np
import pinocchio as pin
import pytest
from support import HAND_CELL

from coboguider.config import UR10_LINKS, CellConfig
from coboguider.core.state import BodyState, Level, RobotState
from coboguider.kinematics.distances import WholeArmQuery
from coboguider.kinematics.robot_models import load_robot
from coboguider.monitor import Monitor
from coboguider.monitor.time_alignment import alignment_bound_m

Q = np.array([0.0, -0.6, 0.9, -1.8, -1.57, 0.0])  # an arm reaching forward, elbow up
DT = 0.002


def elbow_position(q=Q):
    model, _, _ = load_robot(HAND_CELL.robot.model)
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    return data.oMi[model.getJointId("elbow_joint")].translation.copy()


def run(monitor, centre, q=Q, qd=np.zeros(6), v_body=np.zeros(3), steps=200, t0=0.0):
    """Step a monitor with a fixed scene for ``steps`` samples; return the last assessment."""
    for i in range(steps):
        t = t0 + i * DT
        a = monitor.step(RobotState(t, q, qd), {"hand": BodyState("hand", t, np.asarray(centre), v_body)}, t)
    return a


def hand_at_distance(monitor, target, q=Q, direction=(0.0, 0.0, 1.0)):
    """A hand centre above the elbow whose distance to the nearest link is ``target`` m."""
    elbow, up = elbow_position(q), np.asarray(direction)
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = (lo + hi) / 2
        d = monitor.query.compute(q, np.zeros(6), (elbow + mid * up)[None]).distance.min()
        lo, hi = (mid, hi) if d < target else (lo, mid)
    return elbow + lo * up


@pytest.fixture
def monitor():
    return Monitor(HAND_CELL)


def test_starts_in_stop_and_releases_after_hold(monitor):
    far = elbow_position() + np.array([0.0, 0.0, 1.0])
    first = run(monitor, far, steps=1)
    assert first.level == Level.STOP
    hold_steps = int(monitor.config.safety.release_hold_s / DT) + 2
    assert run(monitor, far, steps=hold_steps).level == Level.CLEAR


def test_levels_follow_distance(monitor):
    for target, level in ((0.6, Level.CLEAR), (0.2, Level.STOP)):
        m = Monitor(HAND_CELL)
        a = run(m, hand_at_distance(m, target))
        assert a.level == level, (target, a)
        assert a.distance == pytest.approx(target, abs=1e-6)


def test_robot_speeding_toward_hand_grows_the_field():
    m = Monitor(HAND_CELL)
    centre = hand_at_distance(m, 0.35)
    assert run(m, centre).level == Level.CLEAR
    # shoulder_lift turning so that the elbow rises towards the hand above it
    m2 = Monitor(HAND_CELL)
    qd = np.array([0.0, -1.0, 0.0, 0.0, 0.0, 0.0])
    a = run(m2, centre, qd=qd, steps=1)
    assert a.v_approach > 0.3
    assert a.d_ha == pytest.approx(0.25 + a.v_approach * 0.3243)
    a = run(m2, centre, qd=qd)
    assert a.level == Level.WARN and a.link in UR10_LINKS
    assert 0.0 < a.intensity < 1.0


def test_hand_near_elbow_far_from_tcp_whole_arm_stops_tcp_only_clear():
    whole, tcp = Monitor(HAND_CELL), Monitor(HAND_CELL.with_robot(tcp_only=True))
    centre = hand_at_distance(whole, 0.15)
    a_whole, a_tcp = run(whole, centre), run(tcp, centre)
    assert a_whole.level == Level.STOP and a_whole.link in ("upper_arm_link", "forearm_link")
    assert a_tcp.level == Level.CLEAR and a_tcp.distance > 0.5
    assert a_tcp.link_names == ("tcp",)


def test_body_inside_link_is_stop(monitor):
    forearm = UR10_LINKS.index("forearm_link")
    q_ = monitor.query
    q_.place_and_query(Q, np.zeros((1, 3)))  # the Python path's placements (the core keeps its own)
    centroid = q_._link_placements[forearm].act(q_._centroids_in_shape[forearm])
    a = run(monitor, centroid)
    assert a.level == Level.STOP and a.distance <= 0.0 and a.intensity == 1.0


def test_hysteresis_does_not_chatter_at_the_psd_boundary():
    m = Monitor(HAND_CELL)
    base = hand_at_distance(m, 0.25)
    run(m, base + np.array([0.0, 0.0, 1.0]), steps=200, t0=-1.0)
    assert m.level == Level.CLEAR
    levels = []
    for i in range(2000):
        t = i * DT
        wobble = 0.005 * np.sin(2 * np.pi * 5 * t)  # 5 mm at 5 Hz across the boundary
        body = BodyState("hand", t, base + np.array([0.0, 0.0, wobble]), np.zeros(3))
        levels.append(m.step(RobotState(t, Q, np.zeros(6)), {"hand": body}, t).level)
    levels = [Level.CLEAR] + levels
    changes = sum(1 for a, b in zip(levels, levels[1:]) if a != b)
    assert changes == 1 and levels[-1] == Level.STOP  # one entry, then no chatter


def test_release_needs_hysteresis_margin_and_hold():
    m = Monitor(HAND_CELL)
    run(m, hand_at_distance(m, 0.2))
    assert m.level == Level.STOP
    just_out = hand_at_distance(m, 0.26)  # beyond PSD but inside the 2 cm band
    assert run(m, just_out, steps=300, t0=1.0).level == Level.STOP
    out = hand_at_distance(m, 0.3)
    assert run(m, out, steps=50, t0=2.0).level == Level.STOP  # 0.1 s < release_hold_s
    assert run(m, out, steps=200, t0=2.1).level != Level.STOP


@pytest.mark.parametrize(
    "robot, body, why",
    [
        (RobotState(0.0, np.full(6, np.nan), np.zeros(6)), None, "not finite"),
        (RobotState(0.0, Q, np.array([0, 0, np.inf, 0, 0, 0.0])), None, "not finite"),
        (RobotState(0.0, Q[:5], np.zeros(6)), None, "malformed"),
        (RobotState(0.0, np.degrees(Q), np.zeros(6)), None, "out of range"),
        (None, None, "no robot sample"),
        (RobotState(-1.0, Q, np.zeros(6)), None, "stale"),
        (RobotState(0.0, Q, np.zeros(6)), BodyState("hand", 0.0, np.array([np.nan, 0, 0]), np.zeros(3)), "hand"),
        (RobotState(0.0, Q, np.zeros(6)), BodyState("hand", 0.0, np.array([1.0, 0]), np.zeros(3)), "malformed"),
        (RobotState(0.0, Q, np.zeros(6)), BodyState("hand", 0.0, np.array([900.0, 0, 0]), np.zeros(3)), "range"),
        (RobotState(0.0, Q, np.zeros(6)), BodyState("hand", -0.2, np.array([1.0, 0, 1]), np.zeros(3)), "stale"),
        (RobotState(0.0, Q, np.zeros(6)), BodyState("hand", 0.3, np.array([1.0, 0, 1]), np.zeros(3)), "stale"),
    ],
)
def test_bad_input_is_stop_with_a_reason(robot, body, why, caplog):
    m = Monitor(HAND_CELL)
    far = elbow_position() + np.array([0.0, 0.0, 1.0])
    run(m, far, steps=200)
    assert m.level == Level.CLEAR
    body = body or BodyState("hand", 0.0, far, np.zeros(3))
    with caplog.at_level(logging.WARNING, logger="coboguider.monitor"):
        a = m.step(robot, {"hand": body}, 0.0)
    assert a.level == Level.STOP and not a.inputs_ok
    assert why in a.reason.text
    assert any(why in r.getMessage() for r in caplog.records)


def test_missing_body_part_is_stop():
    m = Monitor(HAND_CELL)
    run(m, elbow_position() + np.array([0.0, 0.0, 1.0]))
    a = m.step(RobotState(1.0, Q, np.zeros(6)), {}, 1.0)
    assert a.level == Level.STOP and "no sample of body part 'hand'" in a.reason.text


def test_imu_only_tracking_too_long_is_stop():
    m = Monitor(HAND_CELL)
    far = elbow_position() + np.array([0.0, 0.0, 1.0])
    run(m, far)
    levels = []
    for i in range(200):
        t = 1.0 + i * DT
        body = BodyState("hand", t, far, np.zeros(3), optical=False)
        levels.append(m.step(RobotState(t, Q, np.zeros(6)), {"hand": body}, t))
    assert levels[10].level == Level.CLEAR  # short IMU-only spells are tolerated
    assert levels[-1].level == Level.STOP and "IMU only" in levels[-1].reason.text


def test_several_body_parts_each_checked():
    from coboguider.config import BodyPart

    cfg = CellConfig(bodies=(BodyPart("hand", 0.05), BodyPart("elbow", 0.08, 1)))
    m = Monitor(cfg)
    near = hand_at_distance(Monitor(HAND_CELL), 0.15)
    far = near + np.array([0.0, 0.0, 1.0])
    for i in range(200):
        t = i * DT
        bodies = {"hand": BodyState("hand", t, far, np.zeros(3)), "elbow": BodyState("elbow", t, near, np.zeros(3))}
        a = m.step(RobotState(t, Q, np.zeros(6)), bodies, t)
    assert a.level == Level.STOP and a.body == "elbow"
    assert a.distances.shape == (2, 7)
    assert a.distances[1].min() == pytest.approx(0.15 - 0.03, abs=1e-6)


def test_iso_mode_psd_grows_with_speeds():
    """``d_ps`` of the threatening pair follows ISO/TS 15066 eq. 1 with the measured speeds:
    worked by hand for a still scene, a body approaching at 1.0 and 2.5 m/s, and the arm
    swinging toward the body (its witness point's speed read from the distance query)."""
    cfg = HAND_CELL.with_safety(psd_mode="iso", d_hmax_m=2.0)  # UR's stopping data: S_p(1.5 m/s) = 1.68 m
    iso, stale = cfg.safety.iso, cfg.safety.stale_limit_s
    assert iso.stopping_time_s == 0.5  # UR10/CB3 manual 1.6.2: 500 ms at a TCP speed limit of 1.5 m/s, 10 kg
    t_h = iso.robot_reaction_time_s + stale + iso.monitor_delay_s + iso.stopping_time_s  # 0.66 s
    rest = iso.intrusion_distance_m + iso.human_position_uncertainty_m + iso.robot_position_uncertainty_m
    m = Monitor(cfg)
    hand = hand_at_distance(m, 0.6)
    a = run(m, hand)
    assert a.d_ps == pytest.approx(1.6 * t_h + rest)  # 1.067 m > 0.6 m: STOP on the ISO distance
    assert a.level == Level.STOP
    down = np.array([0.0, 0.0, -1.0])  # toward the elbow below the hand
    assert run(Monitor(cfg), hand, v_body=1.0 * down).d_ps == pytest.approx(1.6 * t_h + rest)  # below K
    fast = run(Monitor(cfg), hand, v_body=2.5 * down)
    geo = m.query.compute(Q, np.zeros(6), hand[None])
    v_h = float(-(2.5 * down) @ geo.direction[m.link_names.index(fast.link)])  # its speed along the pair
    assert 2.45 < v_h <= 2.5 and fast.d_ps == pytest.approx(v_h * t_h + rest)  # above K: its own speed
    qd = np.array([0.0, -0.5, 0.0, 0.0, 0.0, 0.0])  # shoulder lift: the arm rises toward the hand
    swinging = Monitor(cfg)
    a = run(swinging, hand, qd=qd)
    geo = swinging.query.compute(Q, qd, hand[None])
    k = swinging.link_names.index(a.link)
    v_r = float(geo.velocity[k] @ geo.direction[k])
    assert v_r > 0.1  # the threatening link does move toward the hand
    t_r = iso.robot_reaction_time_s + stale + iso.monitor_delay_s
    assert a.d_ps == pytest.approx(1.6 * t_h + v_r * t_r + v_r * iso.stopping_time_s / 2 + rest, abs=1e-9)
    assert a.d_ps > run(Monitor(cfg), hand).d_ps


# ------------------------------------------------------------- robot and body paired in time


def test_a_robot_sample_20_ms_older_than_the_hand_is_extrapolated_to_the_hands_time():
    """The arm turns on its base joint with the flange at 1 m/s; the hand's sample is 20 ms newer
    than the robot's. The monitor's distance is the one at the hand's time (within 3 mm), not at
    the robot sample's time (about 20 mm off)."""
    config = HAND_CELL
    model, _, _ = load_robot(config.robot.model)
    data, tool = model.createData(), model.getFrameId("tool0")
    q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
    pin.computeJointJacobians(model, data, q0)
    pin.updateFramePlacements(model, data)
    qd = np.zeros(6)
    qd[0] = 1.0 / np.linalg.norm(pin.getFrameJacobian(model, data, tool, pin.LOCAL_WORLD_ALIGNED)[:3, 0])
    t_robot, t_body = 10.0, 10.02
    q_then = q0 + qd * (t_body - t_robot)  # constant joint speed: the arm at the hand's time
    pin.computeJointJacobians(model, data, q_then)
    pin.updateFramePlacements(model, data)
    ahead = pin.getFrameJacobian(model, data, tool, pin.LOCAL_WORLD_ALIGNED)[:3, 0]
    hand = data.oMf[tool].translation + 0.25 * ahead / np.linalg.norm(ahead)  # ahead of the flange, in its path
    query = WholeArmQuery(config.robot, (config.bodies[0].radius_m,))
    truth = query.compute(q_then, qd, hand[None, :]).distance.min()
    at_robot_time = query.compute(q0, qd, hand[None, :]).distance.min()
    a = Monitor(config).step(
        RobotState(t_robot, q0, qd), {"hand": BodyState("hand", t_body, hand, np.zeros(3))}, t_body
    )
    assert a.inputs_ok
    assert abs(a.distances.min() - truth) < 0.003, (a.distances.min(), truth)
    assert abs(at_robot_time - truth) > 0.01  # the pairing matters: unaligned, the test would fail


def test_the_iso_separation_grows_by_the_alignment_bound():
    config = HAND_CELL
    iso = dataclasses.replace(config, safety=dataclasses.replace(config.safety, psd_mode="iso"))
    q, qd = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0]), np.zeros(6)
    hand = np.array([0.6, 0.3, 0.6])
    d_ps = {}
    for dt in (0.0, 0.02):
        a = Monitor(iso).step(
            RobotState(1.0, q, qd), {"hand": BodyState("hand", 1.0 + dt, hand, np.zeros(3))}, 1.0 + dt
        )
        d_ps[dt] = a.d_ps
    assert d_ps[0.02] - d_ps[0.0] == pytest.approx(alignment_bound_m(0.02, config.robot.ur_model.reach_m))


def test_the_bracelet_says_what_the_level_says_while_warn_is_held():
    """WARN held by the hysteresis (the body has left the field: graded intensity 0) still
    sends a cue, at ``[haptic] warn_floor``; a WARN deep in the field keeps its graded intensity."""
    from coboguider.monitor.cues import cue_for

    config = HAND_CELL
    floor = config.haptic.warn_floor
    assert floor > 0.0
    m = Monitor(config)
    assert run(m, elbow_position() + np.array([0.0, 0.0, 1.0])).level == Level.CLEAR  # started up
    hand = hand_at_distance(m, 0.32)
    toward = np.array([0.0, 0.0, -0.6])  # the hand moves toward the elbow below it: V_a > 0
    a = run(m, hand, v_body=toward, steps=100, t0=0.5)
    assert a.level == Level.WARN and a.d_ha > a.distance and a.intensity > 0.0
    assert max(cue_for(a, None, floor).left, floor) == max(a.intensity, floor)
    a = run(m, hand, steps=5, t0=1.0)  # it stops: d_ha falls back to the PSD, the body is outside
    assert a.level == Level.WARN and a.distance > a.d_ha and a.intensity == 0.0  # held
    held = cue_for(a, None, floor)
    assert held.left == held.right == held.force == floor  # felt, not off
    assert cue_for(a, None, 0.0).left == 0.0  # the paper's graded intensity alone: nothing
    released = run(m, hand, steps=400, t0=1.1)
    assert released.level == Level.CLEAR and cue_for(released, None, floor).left == 0.0
