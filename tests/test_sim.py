"""The simulated cell: robot program, hand model, reaction model and the closed loop.

Closed-loop checks read the written recording back with the trace readers and replay it
through a fresh Monitor, so they test what a user of the recording would see.
"""

import json
import math

import numpy as np
import pinocchio as pin
import pytest

from coboguider.config import BodyPart, CellConfig, RobotConfig
from coboguider.emulators.ur_controller import UR10_SPEED_LIMITS_RAD_S, load_trajectory_csv
from coboguider.io.traces import read_body_traces, read_robot_trace
from coboguider.kinematics.robot_models import load_robot
from coboguider.monitor import Monitor
from coboguider.sim import (
    WITHDRAW_S,
    ASSEMBLY_POINT_M,
    WAYPOINTS_RAD,
    HandModel,
    RobotProgram,
    SimConfig,
    main,
    withdrawal_waypoint,
    quintic,
    shelf_geometry,
    simulate,
)
from coboguider.state import BodyState, Level, RobotState

RATE_HZ = 125.0
DT = 1.0 / RATE_HZ
A = np.asarray(ASSEMBLY_POINT_M)
WITHDRAW_SPEED_M_S = 0.1
"""Speed toward the bench that counts as an intentional withdrawal (the paper's threshold)."""


@pytest.fixture(scope="module")
def program():
    return RobotProgram()


def run(tmp_path, name, **changes):
    """Simulate at 125 Hz (robot and hand) into tmp_path/name; return result, truth and replay."""
    sim = SimConfig(**{"duration_s": 12.0, "robot_rate_hz": RATE_HZ, "mocap_rate_hz": RATE_HZ, **changes})
    config = CellConfig()
    result = simulate(config, sim, tmp_path / name)
    truth = json.loads(result.truth_json.read_text())
    return result, truth, replay(result, config)


def replay(result, config):
    """Read the recording back and step a fresh Monitor through it (one hand sample per step)."""
    robot = read_robot_trace(result.robot_csv)
    hand = read_body_traces(result.bodies_csv)["hand"]
    assert np.array_equal(robot.t, hand.t)
    monitor = Monitor(config)
    levels = []
    for k, t in enumerate(robot.t):
        body = BodyState("hand", t, hand.position[k], hand.velocity[k])
        levels.append(monitor.step(RobotState(t, robot.q[k], robot.qd[k]), {"hand": body}, t).level)
    return robot, hand, np.array(levels)


def warn_onsets(robot, levels):
    """Times where the level rises from CLEAR."""
    rising = (levels[1:] > Level.CLEAR) & (levels[:-1] == Level.CLEAR)
    return robot.t[1:][rising]


def withdrawal_start(hand, after_s):
    """First time after ``after_s`` the hand, away from the bench, moves toward it faster
    than the threshold."""
    offset = hand.position - A
    dist = np.linalg.norm(offset, axis=1)
    toward = -(hand.velocity * offset).sum(axis=1) / np.maximum(dist, 1e-9)
    hits = np.flatnonzero((hand.t > after_s) & (dist > 0.1) & (toward > WITHDRAW_SPEED_M_S))
    return hand.t[hits[0]] if len(hits) else math.inf


# --------------------------------------------------------------------------- building blocks


def test_quintic_meets_its_boundary_conditions():
    rng = np.random.default_rng(7)
    start, end = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    seg = quintic(1.5, 0.7, start, end)
    for t, expected in ((1.5, start), (2.2, end)):
        for got, want in zip(seg.at(t), expected):
            np.testing.assert_allclose(got, want, atol=1e-12)
    h = 1e-6
    for t in (1.6, 1.9, 2.1):
        p0, v0, a0 = seg.at(t - h)
        p1, v1, _ = seg.at(t + h)
        np.testing.assert_allclose((p1 - p0) / (2 * h), seg.at(t)[1], atol=1e-6)
        np.testing.assert_allclose((v1 - v0) / (2 * h), seg.at(t)[2], atol=1e-5)


def test_program_visits_the_waypoints_with_the_tool_down(program):
    model, _, _ = load_robot("ur10")  # the waypoints were taught on a UR10 (CB3)
    data = model.createData()
    tool = model.getFrameId("tool0")
    expected_tcp = {"home": (-0.45, 0.0, 0.5), "tray_up": (-0.1, -0.75, 0.35), "tray": (-0.1, -0.75, 0.15),
                    "drop_up": (-0.75, -0.15, 0.35), "drop": (-0.75, -0.15, 0.12)}
    reached = {"home": "to_tray_up", "tray": "grip", "drop": "release", "tray_up": "transfer",
               "drop_up": "descend_drop"}
    for name, segment in reached.items():
        q, qd = program.state(program.segment(segment)[0] + 1e-9)
        np.testing.assert_allclose(q, WAYPOINTS_RAD[name], atol=1e-9)
        np.testing.assert_allclose(qd, 0.0, atol=1e-6)
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[tool].translation, expected_tcp[name], atol=0.01)
        assert data.oMf[tool].rotation[2, 2] < -0.999  # tool z axis points down
    assert program.period_s == 9.0


def test_program_is_smooth_looping_and_within_ur10_speed_limits(program):
    t, q = program.sample(1000.0, 2 * program.period_s)
    qd = np.array([program.state(tk)[1] for tk in t])
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[1:-1], qd[1:-1], atol=2e-3)
    assert np.abs(np.diff(q, axis=0)).max() < 0.01  # no jump, the loop closes too
    assert np.all(np.abs(qd).max(axis=0) < 0.85 * UR10_SPEED_LIMITS_RAD_S)
    np.testing.assert_allclose(program.state(3.3)[0], program.state(3.3 + 2 * program.period_s)[0], atol=1e-12)


def test_trajectory_csv_plays_in_the_controller_emulator(program, tmp_path):
    path = program.write_trajectory_csv(tmp_path / "cycle.csv", rate_hz=100.0)
    played = load_trajectory_csv(str(path))  # the emulator's own reader
    assert played.period_s == pytest.approx(program.period_s)
    for tau in (0.37, 4.3, 8.95, 12.1):
        np.testing.assert_allclose(played.sample(tau)[0], program.state(tau)[0], atol=2e-4)


def test_shelf_reach_is_near_the_elbow_and_far_from_the_tcp(program):
    model, _, _ = load_robot(CellConfig().robot.model)
    data = model.createData()
    t0, t1 = program.segment("transfer")
    pin.forwardKinematics(model, data, program.state((t0 + t1) / 2)[0])
    elbow = data.oMi[model.getJointId("elbow_joint")].translation
    np.testing.assert_allclose(program.shelf_point(), elbow + (0, 0, 0.30), atol=1e-12)
    cfg = CellConfig()
    geo = shelf_geometry(program, cfg.robot, cfg.bodies[0].radius_m)
    assert geo.min_whole_arm_m < cfg.safety.psd_m
    assert geo.min_whole_arm_m == pytest.approx(0.19, abs=0.02)
    assert geo.min_tcp_m > 0.5
    assert geo.nearest_link in ("upper_arm_link", "forearm_link")


# --------------------------------------------------------------------------- the hand


def test_reaction_delays_follow_the_feedback_model(program):
    haptic, visual, none = (HandModel(program, seed=3, feedback=f) for f in ("haptic", "visual", "none"))
    stimuli = {}
    for name, hand in (("haptic", haptic), ("visual", visual), ("none", none)):
        stimuli[name] = [hand.stimulate(10.0 * i) for i in range(400)]
    h = np.array([s.delay_s for s in stimuli["haptic"]])
    assert h.mean() == pytest.approx(0.3243, abs=0.01)
    assert h.std() == pytest.approx(0.0715, abs=0.01)
    assert h.min() >= 0.1
    v = [s.delay_s for s in stimuli["visual"] if s.outcome != "missed"]
    assert np.mean(v) == pytest.approx(0.6, abs=0.03)
    assert sum(s.outcome == "missed" for s in stimuli["visual"]) / 400 == pytest.approx(0.3, abs=0.06)
    assert all(s.delay_s is None and s.outcome == "no_feedback" for s in stimuli["none"])
    assert all(s.outcome == "not_reaching" for s in stimuli["haptic"])  # never scheduled a reach


def test_hand_state_is_pure_and_its_velocity_analytic(program):
    hand = HandModel(program, seed=1)
    hand.follow_program(3.5, 3.5)  # the shelf reach of cycle 0 starts at 3.1 s
    times = np.arange(0.0, 3.5, 0.01)
    before = [hand.state(t) for t in times]
    assert hand.reaching(3.4)
    stimulus = hand.stimulate(3.5)
    assert stimulus.outcome == "withdrew"
    hand.follow_program(20.0, 20.0)
    for t, (p, v) in zip(times, before):
        p2, v2 = hand.state(t)
        assert np.array_equal(p, p2) and np.array_equal(v, v2)
    h = 1e-6
    for t in np.arange(0.0, 20.0, 0.0137):
        fd = (hand.state(t + h)[0] - hand.state(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(fd, hand.state(t)[1], atol=1e-4)
    withdrawn = hand.actions[0].withdrawn_at_s
    assert withdrawn == pytest.approx(3.5 + stimulus.delay_s)
    p_w = hand.state(withdrawn)[0]
    p_jerk, v_jerk = hand.state(withdrawn + WITHDRAW_S)
    assert np.linalg.norm(p_jerk - withdrawal_waypoint(p_w, A)) < 1e-9 and np.linalg.norm(v_jerk) < 1e-9
    p_end, v_end = hand.state(hand.actions[0].t_end_s + 0.01)
    assert np.linalg.norm(p_end - A) < 0.05 and np.linalg.norm(v_end) < 0.3
    speeds = [np.linalg.norm(hand.state(t)[1]) for t in np.arange(withdrawn, hand.actions[0].t_end_s, 0.005)]
    assert max(speeds) < 3.0  # a fast human arm movement (it was 5 m/s with one 0.35 s sweep home)


# --------------------------------------------------------------------------- closed loop


def test_same_seed_gives_byte_identical_files(tmp_path):
    sim = SimConfig(duration_s=6.0, robot_rate_hz=RATE_HZ, mocap_rate_hz=250.0, seed=5)
    a = simulate(CellConfig(), sim, tmp_path / "a")
    simulate(CellConfig(), sim, tmp_path / "b")
    for name in ("robot.csv", "bodies.csv", "truth.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert a.n_body_samples == 2 * (a.n_robot_samples - 1) + 1
    c = simulate(CellConfig(), SimConfig(**{**vars(sim), "seed": 6}), tmp_path / "c")
    assert (tmp_path / "c" / "bodies.csv").read_bytes() != (tmp_path / "a" / "bodies.csv").read_bytes()
    assert c.n_robot_samples == a.n_robot_samples


def test_haptic_worker_withdraws_one_reaction_time_after_the_warning(tmp_path):
    result, truth, (robot, hand, levels) = run(tmp_path, "haptic", duration_s=30.0, seed=2, feedback="haptic")
    onsets = warn_onsets(robot, levels)
    np.testing.assert_array_equal(onsets, [s["t_s"] for s in truth["stimuli"]])
    reacted = [s for s in truth["stimuli"] if s["outcome"] == "withdrew"]
    assert len(reacted) >= 3
    measured = []
    for s in reacted:
        lag = withdrawal_start(hand, s["t_s"]) - s["t_s"]
        assert s["delay_s"] <= lag <= s["delay_s"] + 0.15
        measured.append(lag)
    assert np.mean(measured) == pytest.approx(0.3243, abs=0.1)
    kinds = {e["kind"] for e in truth["events"] if e["withdrawn_at_s"] is not None}
    assert kinds == {"shelf", "impatient"}


def test_visual_worker_reacts_later_and_without_feedback_never(tmp_path):
    lags = {}
    for feedback in ("haptic", "visual"):
        _, truth, (robot, hand, levels) = run(tmp_path, feedback, duration_s=30.0, seed=2, feedback=feedback)
        lags[feedback] = [withdrawal_start(hand, s["t_s"]) - s["t_s"]
                          for s in truth["stimuli"] if s["outcome"] == "withdrew"]
    assert lags["visual"] and np.mean(lags["visual"]) > np.mean(lags["haptic"]) + 0.15

    result, truth, (robot, hand, levels) = run(tmp_path, "none", duration_s=30.0, seed=2, feedback="none")
    assert (levels == Level.STOP).sum() > (levels[:50] == Level.STOP).sum()  # reaches caused STOPs
    for event in truth["events"]:
        assert event["withdrawn_at_s"] is None
        hold = (hand.t >= event["t_start_s"] + event["reach_s"]) & (
            hand.t <= event["t_start_s"] + event["reach_s"] + event["hold_s"])
        np.testing.assert_allclose(hand.position[hold], np.tile(event["target_m"], (hold.sum(), 1)), atol=1e-9)
        back = event["t_start_s"] + event["reach_s"] + event["hold_s"]
        assert withdrawal_start(hand, event["t_start_s"]) >= back


def test_robot_is_frozen_while_stop_and_qd_matches_q(tmp_path, program):
    result, truth, (robot, hand, levels) = run(tmp_path, "freeze", duration_s=20.0, seed=2, feedback="none")
    frozen = np.concatenate(([True], levels[:-1] == Level.STOP))  # the monitor starts in STOP
    assert frozen[1:].sum() > 100
    tau_steps = np.cumsum(~frozen)  # advanced after every step that was not STOP
    for k in range(len(robot.t)):
        q, qd = program.state(tau_steps[k] / RATE_HZ)
        assert np.array_equal(robot.q[k], q)
        assert np.array_equal(robot.qd[k], np.zeros(6) if frozen[k] else qd)
    assert truth["robot_stopped_s"] == pytest.approx(frozen.sum() * DT)
    moving = ~frozen[:-2] & ~frozen[1:-1] & ~frozen[2:]
    central = (robot.q[2:] - robot.q[:-2]) / (2 * DT)
    np.testing.assert_allclose(central[moving], robot.qd[1:-1][moving], atol=2e-3)
    still = frozen[1:] & frozen[:-1]
    assert np.array_equal(robot.q[1:][still], robot.q[:-1][still])
    hand_central = (hand.position[2:] - hand.position[:-2]) / (2 * DT)
    np.testing.assert_allclose(hand_central, hand.velocity[1:-1], atol=0.03)
    assert np.linalg.norm(hand.velocity, axis=1).max() < 3.0


def test_tcp_only_monitor_misses_the_shelf_reach(tmp_path):
    sim = SimConfig(duration_s=6.0, robot_rate_hz=RATE_HZ, mocap_rate_hz=RATE_HZ, seed=0)
    whole = simulate(CellConfig(), sim, tmp_path / "whole")
    tcp_cfg = CellConfig(robot=RobotConfig(tcp_only=True))
    tcp = simulate(tcp_cfg, sim, tmp_path / "tcp")
    shelf_w = next(a for a in whole.actions if a.reach.kind == "shelf")
    shelf_t = next(a for a in tcp.actions if a.reach.kind == "shelf")
    assert any(shelf_w.t_start_s <= s.t_s < shelf_w.back_start_s for s in whole.stimuli)
    assert shelf_w.withdrawn_at_s is not None
    assert not any(shelf_t.t_start_s <= s.t_s < shelf_t.back_start_s for s in tcp.stimuli)
    assert shelf_t.withdrawn_at_s is None and tcp.time_stopped_s < 0.25


def test_bad_setups_are_refused(tmp_path):
    sim = SimConfig(duration_s=1.0, robot_rate_hz=RATE_HZ, mocap_rate_hz=RATE_HZ)
    two = CellConfig(bodies=(BodyPart("hand", 0.05), BodyPart("elbow", 0.06)))
    with pytest.raises(ValueError, match="one body part"):
        simulate(two, sim, tmp_path / "two")
    with pytest.raises(ValueError, match="stale limit"):
        simulate(CellConfig(), SimConfig(duration_s=1.0, mocap_rate_hz=10.0), tmp_path / "slow")
    with pytest.raises(ValueError, match="feedback"):
        SimConfig(feedback="telepathic")
    simulate(CellConfig(), sim, tmp_path / "once")
    with pytest.raises(FileExistsError):
        simulate(CellConfig(), sim, tmp_path / "once")


def test_command_line_writes_a_recording(tmp_path, capsys):
    assert main(["--out", str(tmp_path / "cli"), "--duration", "1", "--seed", "4", "--feedback", "visual",
                 "--robot-rate", "125", "--mocap-rate", "125"]) == 0
    truth = json.loads((tmp_path / "cli" / "truth.json").read_text())
    assert truth["seed"] == 4 and truth["sim_config"]["feedback"] == "visual"
    assert len(read_robot_trace(tmp_path / "cli" / "robot.csv").t) == 126
    assert "robot + " in capsys.readouterr().out
