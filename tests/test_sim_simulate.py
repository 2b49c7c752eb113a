"""The closed loop of the simulated cell (:mod:`coboguider.sim.simulate`).

Closed-loop checks read the written recording back with the trace readers and replay it
through a fresh Monitor, so they test what a user of the recording would see.
"""

import json
import math

import numpy as np
import pytest
from support import HAND_CELL

from coboguider.config import BodyPart, CellConfig, RobotConfig
from coboguider.core.state import BodyState, Level, RobotState
from coboguider.core.stopping import PROGRAM_STOP_DECEL_RAD_S2
from coboguider.io.traces import read_body_traces, read_robot_trace
from coboguider.monitor import Monitor
from coboguider.sim import ASSEMBLY_POINT_M, RobotProgram, SimConfig, simulate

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
    config = HAND_CELL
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


def cue_onsets(robot, levels):
    """Times where the level rises (from CLEAR, and from WARN to STOP: the bracelet's full intensity)."""
    rising = levels[1:] > levels[:-1]
    return robot.t[1:][rising]


def withdrawal_start(hand, after_s):
    """First time after ``after_s`` the hand, away from the bench, moves toward it faster
    than the threshold."""
    offset = hand.position - A
    dist = np.linalg.norm(offset, axis=1)
    toward = -(hand.velocity * offset).sum(axis=1) / np.maximum(dist, 1e-9)
    hits = np.flatnonzero((hand.t > after_s) & (dist > 0.1) & (toward > WITHDRAW_SPEED_M_S))
    return hand.t[hits[0]] if len(hits) else math.inf


def test_same_seed_gives_byte_identical_files(tmp_path):
    sim = SimConfig(duration_s=6.0, robot_rate_hz=RATE_HZ, mocap_rate_hz=250.0, seed=5)
    a = simulate(HAND_CELL, sim, tmp_path / "a")
    simulate(HAND_CELL, sim, tmp_path / "b")
    for name in ("robot.csv", "bodies.csv", "truth.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert a.n_body_samples == 2 * (a.n_robot_samples - 1) + 1
    c = simulate(HAND_CELL, SimConfig(**{**vars(sim), "seed": 6}), tmp_path / "c")
    assert (tmp_path / "c" / "bodies.csv").read_bytes() != (tmp_path / "a" / "bodies.csv").read_bytes()
    assert c.n_robot_samples == a.n_robot_samples


def test_haptic_worker_withdraws_one_reaction_time_after_the_warning(tmp_path):
    result, truth, (robot, hand, levels) = run(tmp_path, "haptic", duration_s=30.0, seed=2, feedback="haptic")
    onsets = cue_onsets(robot, levels)
    np.testing.assert_array_equal(onsets, [s["t_s"] for s in truth["stimuli"]])
    reacted = [s for s in truth["stimuli"] if s["outcome"] == "withdrew"]
    assert len(reacted) >= 3
    measured = []
    for s in reacted:
        lag = withdrawal_start(hand, s["t_s"]) - s["t_s"]
        assert s["delay_s"] <= lag <= s["delay_s"] + 0.15
        measured.append(lag)
    drawn = [s["delay_s"] for s in reacted]  # the paper's 0.3243 +- 0.0715 s, within 3 standard errors
    assert np.mean(drawn) == pytest.approx(0.3243, abs=3 * 0.0715 / math.sqrt(len(drawn)))
    assert np.mean(drawn) <= np.mean(measured) <= np.mean(drawn) + 0.15
    kinds = {e["kind"] for e in truth["events"] if e["withdrawn_at_s"] is not None}
    assert kinds == {"shelf", "impatient"}


def test_visual_worker_reacts_later_and_without_feedback_never(tmp_path):
    lags = {}
    for feedback in ("haptic", "visual"):
        _, truth, (robot, hand, levels) = run(tmp_path, feedback, duration_s=30.0, seed=2, feedback=feedback)
        lags[feedback] = [
            withdrawal_start(hand, s["t_s"]) - s["t_s"] for s in truth["stimuli"] if s["outcome"] == "withdrew"
        ]
    assert lags["visual"] and np.mean(lags["visual"]) > np.mean(lags["haptic"]) + 0.15

    result, truth, (robot, hand, levels) = run(tmp_path, "none", duration_s=30.0, seed=2, feedback="none")
    assert (levels == Level.STOP).sum() > (levels[:50] == Level.STOP).sum()  # reaches caused STOPs
    for event in truth["events"]:
        assert event["withdrawn_at_s"] is None
        hold = (hand.t >= event["t_start_s"] + event["reach_s"]) & (
            hand.t <= event["t_start_s"] + event["reach_s"] + event["hold_s"]
        )
        np.testing.assert_allclose(hand.position[hold], np.tile(event["target_m"], (hold.sum(), 1)), atol=1e-9)
        back = event["t_start_s"] + event["reach_s"] + event["hold_s"]
        assert withdrawal_start(hand, event["t_start_s"]) >= back


def test_robot_brakes_over_the_stopping_time_at_a_stop_and_qd_matches_q(tmp_path, program):
    result, truth, (robot, hand, levels) = run(tmp_path, "brake", duration_s=20.0, seed=2, feedback="none")
    iso = CellConfig().safety.iso
    t_s = iso.stopping_time_s  # UR's stopping data: 0.5 s at the 1.5 m/s TCP speed limit, 10 kg
    react_steps = math.ceil(iso.robot_reaction_time_s * RATE_HZ - 1e-9)  # the STOP reaches the robot
    brake_steps = math.ceil(t_s * RATE_HZ - 1e-9)  # it brakes from the next step on, at rest T_s later
    # the program's own largest joint acceleration, rad/s^2: the path bends while the robot brakes
    t, _ = program.sample(1000.0, program.period_s)
    programmed_acc = np.abs(np.gradient(np.array([program.state(tk)[1] for tk in t]), t, axis=0)).max()
    speed = np.abs(robot.qd).max(axis=1)
    onsets = np.flatnonzero((levels[1:] == Level.STOP) & (levels[:-1] != Level.STOP)) + 1
    checked = 0
    for onset in onsets:
        k = onset + react_steps  # the robot starts braking after this step
        tolerance = np.abs(robot.qd[k]) * DT + programmed_acc * (t_s / 2) ** 2 / 2 + 1e-9
        if np.all(np.abs(robot.qd[k]) * t_s / 2 <= tolerance) or not np.all(
            levels[onset : k + brake_steps + 1] == Level.STOP
        ):
            continue  # too slow to tell a braking robot from a frozen one, or the STOP ended before rest
        assert np.all(
            speed[onset : k + brake_steps] > 0.0
        )  # still moving until the STOP arrives and while it brakes ...
        assert speed[k + brake_steps] == 0.0  # ... and at rest T_s after braking began
        travelled = robot.q[k + brake_steps] - robot.q[k]
        # S_s = v T_s / 2 per joint, within one step of speed and the bend of the path over T_s / 2
        # (a robot frozen at the STOP, travelled = 0, fails this for the joint that was fast enough)
        np.testing.assert_array_less(np.abs(travelled - robot.qd[k] * t_s / 2), tolerance)
        checked += 1
    assert checked >= 2
    at_rest = speed == 0.0
    assert 1.0 < truth["robot_stopped_s"] <= at_rest.sum() * DT + 1e-9  # at rest for a stop, or in a dwell
    still = at_rest[1:] & at_rest[:-1] & (levels[:-1] == Level.STOP)
    assert np.array_equal(robot.q[1:][still], robot.q[:-1][still])
    moving = ~at_rest[:-2] & ~at_rest[1:-1] & ~at_rest[2:]
    central = (robot.q[2:] - robot.q[:-2]) / (2 * DT)
    np.testing.assert_allclose(central[moving], robot.qd[1:-1][moving], atol=0.02)
    # no jump in speed: braking (v / T_s), the slider's and the restart's ramps, the program's own
    acc = np.abs(np.diff(robot.qd, axis=0)).max() / DT
    assert acc <= speed.max() / t_s + PROGRAM_STOP_DECEL_RAD_S2 + programmed_acc
    hand_central = (hand.position[2:] - hand.position[:-2]) / (2 * DT)
    np.testing.assert_allclose(hand_central, hand.velocity[1:-1], atol=0.03)
    assert np.linalg.norm(hand.velocity, axis=1).max() < 3.0


def test_tcp_only_monitor_misses_the_shelf_reach(tmp_path):
    sim = SimConfig(duration_s=6.0, robot_rate_hz=RATE_HZ, mocap_rate_hz=RATE_HZ, seed=0)
    whole = simulate(HAND_CELL, sim, tmp_path / "whole")
    tcp_cfg = CellConfig(robot=RobotConfig(tcp_only=True))
    tcp = simulate(tcp_cfg, sim, tmp_path / "tcp")
    shelf_w = next(a for a in whole.actions if a.reach.kind == "shelf")
    shelf_t = next(a for a in tcp.actions if a.reach.kind == "shelf")
    assert any(shelf_w.t_start_s <= s.t_s < shelf_w.back_start_s for s in whole.stimuli)
    assert shelf_w.withdrawn_at_s is not None
    assert not any(shelf_t.t_start_s <= s.t_s < shelf_t.back_start_s for s in tcp.stimuli)
    # TCP-only stood still only at start-up (the monitor starts in STOP, the release reaches the robot
    # its reaction time later), never for the shelf reach; the whole-arm robot stopped for it
    safety = CellConfig().safety
    start_up_s = safety.release_hold_s + safety.iso.robot_reaction_time_s
    assert shelf_t.withdrawn_at_s is None and tcp.time_stopped_s <= start_up_s + 2 * DT
    # braking over UR's stopping time (0.5 s), the whole-arm robot lost program time for the reach
    # (it may not come to rest before the hand is withdrawn and the stop ends)
    assert whole.program_time_s < tcp.program_time_s - 0.1


def test_bad_setups_are_refused(tmp_path):
    sim = SimConfig(duration_s=1.0, robot_rate_hz=RATE_HZ, mocap_rate_hz=RATE_HZ)
    two = CellConfig(bodies=(BodyPart("hand", 0.05), BodyPart("elbow", 0.06)))
    with pytest.raises(ValueError, match="one tracker carrying a part"):
        simulate(two, sim, tmp_path / "two")
    with pytest.raises(ValueError, match="stale limit"):
        simulate(HAND_CELL, SimConfig(duration_s=1.0, mocap_rate_hz=10.0), tmp_path / "slow")
    with pytest.raises(ValueError, match="feedback"):
        SimConfig(feedback="telepathic")
    simulate(HAND_CELL, sim, tmp_path / "once")
    with pytest.raises(FileExistsError):
        simulate(HAND_CELL, sim, tmp_path / "once")
