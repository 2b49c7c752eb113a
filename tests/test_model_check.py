"""The model check: the monitor's kinematics against the controller's own actual_TCP_pose.

Live: the real ur_rtde client reads the emulated controller (a subprocess playing a model with
a factory calibration); the monitor STOPs with the reason for a wrong model, TCP or base.
Replay: the same on the actual_TCP_pose columns of a recorded robot trace.
"""

import dataclasses
import json

import numpy as np
import pytest
from support import HAND_CELL, start_emulator, stop_emulator
from ur_link_support import connected

from coboguider.config import CellConfig, RobotConfig
from coboguider.core.state import BodyState, Level, RobotState
from coboguider.core.ur_models import MODELS
from coboguider.emulators.ur_controller.kinematics import calibrated_dh, tcp_pose
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter, open_robot_trace
from coboguider.kinematics.model_check import ModelCheck
from coboguider.monitor import Monitor
from coboguider.offline.replay import replay
from coboguider.offline.replay.trace_check import check_robot_trace

Q = np.array([0.3, -1.2, 1.4, -1.0, -1.5, 0.2])
FAR = np.array([0.0, 0.0, 2.5])  # a hand far above the robot: only bad input can STOP (inputs_ok False)
DEFAULT = HAND_CELL


def with_robot(**changes) -> CellConfig:
    return dataclasses.replace(DEFAULT, robot=dataclasses.replace(DEFAULT.robot, **changes))


def controller_pose(model: str, q: np.ndarray, tcp=(0.0, 0.0, 0.0)) -> np.ndarray:
    """What a factory-calibrated controller of ``model`` reports as actual_TCP_pose."""
    return np.array(tcp_pose(calibrated_dh(MODELS[model]), q, np.asarray(tcp, dtype=float)))


def step(config: CellConfig, q: np.ndarray, pose: np.ndarray, centre=FAR):
    monitor = Monitor(config)
    hand = {"hand": BodyState("hand", 0.0, np.asarray(centre, dtype=float), np.zeros(3))}
    return monitor.step(RobotState(0.0, q, np.zeros(6), tcp_pose=pose), hand, 0.0)


def test_the_right_model_agrees_within_the_factory_calibration():
    check = ModelCheck(RobotConfig(model="ur10e"))
    gaps = [
        check.disagreement_m(q, controller_pose("ur10e", q))
        for q in np.random.default_rng(5).uniform(-np.pi, np.pi, (500, 6))
    ]
    print(f"\nmodel vs calibrated controller: median {np.median(gaps) * 1e3:.2f} mm, max {max(gaps) * 1e3:.2f} mm")
    assert 0.0005 < max(gaps) < DEFAULT.robot.model_check_limit_m  # a real calibration's few mm, not zero


@pytest.mark.parametrize(
    "config, pose, least_mm",
    [
        (with_robot(model="ur10"), controller_pose("ur10e", Q), 20),  # wrong model
        (with_robot(tcp_xyz_m=(0.0, 0.0, 0.1)), controller_pose("ur10e", Q), 95),  # wrong TCP offset
        (DEFAULT, controller_pose("ur10e", Q) * (-1, -1, 1, 1, 1, 1), 200),  # base turned by pi
    ],
)
def test_a_wrong_model_tcp_or_base_stops_with_the_reason(config, pose, least_mm):
    assert step(DEFAULT, Q, controller_pose("ur10e", Q)).inputs_ok  # the right model passes
    a = step(config, Q, pose)
    assert a.level == Level.STOP and not a.inputs_ok
    assert a.reason.text.startswith("robot model disagrees with the controller by ")
    assert a.reason.text.split(" mm:")[0].endswith(tuple(str(n) for n in range(10)))
    assert int(a.reason.text.split("by ")[1].split(" mm")[0]) >= least_mm
    assert "wrong model, TCP or base?" in a.reason.text


def test_a_non_finite_tcp_pose_stops():
    pose = controller_pose("ur10e", Q)
    pose[1] = np.nan
    assert step(DEFAULT, Q, pose).level == Level.STOP


def test_each_joint_is_checked_against_the_models_limits():
    pose = controller_pose("ur10e", Q)
    q = Q.copy()
    q[2] = 7.0  # beyond +-2 pi
    a = step(DEFAULT, q, pose)
    assert a.level == Level.STOP and "elbow_joint at 7.000 rad" in a.reason.text
    monitor, hand = Monitor(DEFAULT), {"hand": BodyState("hand", 0.0, FAR, np.zeros(3))}
    fast_wrist = np.array([0.0, 0.0, 0.0, 0.0, 3.1, 0.0])  # wrists may turn 180 deg/s
    assert monitor.step(RobotState(0.0, Q, fast_wrist), hand, 0.0).inputs_ok
    fast_base = np.array([2.5, 0.0, 0.0, 0.0, 0.0, 0.0])  # the base may not: 120 deg/s
    a = monitor.step(RobotState(0.0, Q, fast_base), hand, 0.0)
    assert a.level == Level.STOP and "shoulder_pan_joint at 2.500 rad/s" in a.reason.text


@pytest.mark.parametrize(
    "emulated, configured, tcp, host, passes",
    [
        ("ur10e", with_robot(), (0.0, 0.0, 0.0), "127.0.0.123", True),
        ("ur10e", with_robot(model="ur10", frequency_hz=125.0), (0.0, 0.0, 0.0), "127.0.0.124", False),
        ("ur10e", with_robot(), (0.0, 0.0, 0.12), "127.0.0.125", False),  # the pendant has a TCP we lack
    ],
)
def test_live_model_check_against_the_emulated_controller(emulated, configured, tcp, host, passes):
    proc = start_emulator(host, "--model", emulated, "--tcp", *map(str, tcp))
    try:
        with connected(host, reaction="observe") as robot:
            state = None
            while state is None:
                state = robot.read()
    finally:
        stop_emulator(proc)
    assert state.tcp_pose is not None and state.tcp_pose.shape == (6,)
    monitor = Monitor(configured)
    a = monitor.step(state, {"hand": BodyState("hand", state.t, FAR, np.zeros(3))}, state.t)
    if passes:
        assert a.inputs_ok, a.reason.text
        # a point 0.1 m above the controller's own TCP is 0.1 m from the flange in the monitor
        tcp_only = Monitor(dataclasses.replace(configured, robot=dataclasses.replace(configured.robot, tcp_only=True)))
        above = state.tcp_pose[:3] + (0.0, 0.0, 0.1)
        b = tcp_only.step(state, {"hand": BodyState("hand", state.t, above, np.zeros(3))}, state.t)
        radius = configured.bodies[0].radius_m
        assert b.distance + radius == pytest.approx(0.1, abs=0.003)  # the calibration's few mm
    else:
        assert a.level == Level.STOP and "robot model disagrees with the controller" in a.reason.text


def write_trace(folder, model, tcp=(0.0, 0.0, 0.0), rate_hz=125.0, duration_s=1.0, axes=(1, 1, 1, 1, 1, 1)):
    """robot.csv with the calibrated controller's actual_TCP_pose (its components times ``axes``:
    (-1, -1, 1, ...) is a pose in the URDF's base_link, turned by pi), and a far hand."""
    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(int(rate_hz * duration_s)) / rate_hz
    with RobotTraceWriter(folder / "robot.csv") as w:
        for ti in t:
            q = Q + np.array([0.2, -0.1, 0.1, 0.0, 0.0, 0.0]) * np.sin(ti)
            w.write(ti, q, np.zeros(6), controller_pose(model, q, tcp) * np.asarray(axes))
    with BodyTraceWriter(folder / "bodies.csv") as w:
        for ti in t:
            w.write("hand", ti, FAR, (0.0, 0.0, 0.0))
    return folder


@pytest.mark.parametrize(
    "config, trace_model, tcp, axes, passes",
    [
        (DEFAULT, "ur10e", (0.0, 0.0, 0.0), (1, 1, 1, 1, 1, 1), True),
        (with_robot(model="ur10"), "ur10e", (0.0, 0.0, 0.0), (1, 1, 1, 1, 1, 1), False),  # wrong model
        (DEFAULT, "ur10e", (0.0, 0.0, 0.12), (1, 1, 1, 1, 1, 1), False),  # a TCP we lack
        (DEFAULT, "ur10e", (0.0, 0.0, 0.0), (-1, -1, 1, 1, 1, 1), False),  # base turned by pi
    ],
    ids=["right", "wrong-model", "wrong-tcp", "wrong-base"],
)
def test_replay_checks_the_recorded_tcp_pose(tmp_path, config, trace_model, tcp, axes, passes):
    rec = write_trace(tmp_path / "rec", trace_model, tcp, axes=axes)
    summary = replay(rec / "robot.csv", rec / "bodies.csv", config, tmp_path / "out", baseline=False)
    check = json.loads((tmp_path / "out" / "summary.json").read_text())["model_check"]
    assert check["samples"] == 125 and check["max_disagreement_m"] == summary["model_check"]["max_disagreement_m"]
    levels = (tmp_path / "out" / "assessment.csv").read_text()
    if passes:
        assert 0.0 < check["max_disagreement_m"] < config.robot.model_check_limit_m and check["reason"] == ""
        assert "disagrees" not in levels
    else:
        assert check["max_disagreement_m"] > 0.02 and check["samples_beyond_limit"] == 125
        assert check["reason"].startswith("robot model disagrees with the controller by ")
        assert summary["metrics"]["whole_arm"]["time_stop_s"] > 0.9


def test_replay_checks_the_rows_its_reader_parsed_as_the_file_itself_gives_them(tmp_path):
    """The model check takes the rows the trace reader kept as parsed (the file is read once),
    and they are the file's rows: several text blocks, a row recorded twice (which the reader
    drops and the check counts, as it always did), poses beyond the limit and missing ones."""
    rec = write_trace(tmp_path / "rec", "ur10e", duration_s=48.0)
    lines = (rec / "robot.csv").read_text().splitlines()
    assert sum(map(len, lines)) > 1 << 20  # more than one block of text
    lines.insert(100, lines[100])  # the same sample twice
    for k in (7, 2000, 3500):
        cells = lines[k].split(",")
        lines[k] = ",".join(cells[:13] + [repr(float(cells[13]) + 0.05)] + cells[14:])  # 50 mm off
    lines[9] = ",".join(lines[9].split(",")[:13] + ["nan"] * 6)
    (rec / "robot.csv").write_text("\n".join(lines) + "\n")
    source = open_robot_trace(rec / "robot.csv")
    assert source.as_read is not None and source.as_read.rows == len(lines) - 1
    assert source.skipped == {"repeated_sample": 1}
    kept, read_again = check_robot_trace(source, DEFAULT.robot), check_robot_trace(rec / "robot.csv", DEFAULT.robot)
    assert kept is not None and read_again is not None
    assert kept.summary() == read_again.summary() and kept.samples == len(lines) - 2
    assert kept.beyond_t_s.tolist() == read_again.beyond_t_s.tolist() and len(kept.beyond_t_s) == 3


def test_a_row_that_is_not_plain_numbers_leaves_the_model_check_to_read_the_file(tmp_path):
    rec = write_trace(tmp_path / "rec", "ur10e")
    lines = (rec / "robot.csv").read_text().splitlines()
    lines[5] = ",".join(lines[5].split(",")[:13] + ["", *lines[5].split(",")[14:]])  # an empty pose cell
    (rec / "robot.csv").write_text("\n".join(lines) + "\n")
    source = open_robot_trace(rec / "robot.csv")
    assert source.as_read is None and source.samples == len(lines) - 1  # the reader needs no pose
    check = check_robot_trace(source, DEFAULT.robot)
    assert check is not None and check.samples == len(lines) - 2  # the row without a pose is not checked


@pytest.mark.parametrize("plain", [True, False], ids=["rows-as-read", "file-read-again"])
def test_a_trace_that_starts_with_a_byte_order_mark_is_checked_like_one_without(tmp_path, plain):
    rec = write_trace(tmp_path / "rec", "ur10e", tcp=(0.0, 0.0, 0.12))  # a TCP we lack: every row beyond
    lines = (rec / "robot.csv").read_text().splitlines()
    if not plain:
        lines[5] = ",".join(lines[5].split(",")[:13] + ["", *lines[5].split(",")[14:]])  # an empty pose cell
    (rec / "robot.csv").write_bytes(b"\xef\xbb\xbf" + ("\n".join(lines) + "\n").encode())
    source = open_robot_trace(rec / "robot.csv")
    assert (source.as_read is not None) == plain
    check = check_robot_trace(source, DEFAULT.robot)
    assert check is not None and check.samples == len(lines) - (1 if plain else 2)
    assert len(check.beyond_t_s) == check.samples and check.reason is not None
