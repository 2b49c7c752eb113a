"""URRobot with the real ur_rtde client against the UR controller emulator (a subprocess).

Each emulator runs on its own loopback address (ports 30004/29999/30003 are fixed).
Measured numbers are printed (run with ``-s`` to see them).
"""

from __future__ import annotations

import logging
import math
import re
import socket
import struct
import threading
import time

import numpy as np
import pytest

from coboguider.io.robot import URLinkConfig, URRobot
from coboguider.io.ur_probes import Expected, preflight, read_package
from support import PORTS, speed_fraction, start_emulator, stop_emulator


RAMP_RAD_S = 0.02
"""The test trajectory's q0 grows at this rate, so q0 tells the playback time."""
DEADLINE_S = 15.0
"""How long a test waits for a state that must come (a poll: it returns as soon as it holds)."""
BLOCK_S = 2.0
"""How far past its deadline a call may return before the test fails: a deadline that does not
fire leaves ur_rtde blocked for good (or for its own timeouts, seconds to minutes), while a busy
machine delays the return by milliseconds. The measured times are printed."""


def trajectory_q(tau_s: np.ndarray) -> np.ndarray:
    """Test trajectory (rad) at playback times ``tau_s`` (s), shape (n, 6)."""
    tau = np.atleast_1d(tau_s)
    return np.stack([-1.0 + RAMP_RAD_S * tau, -1.2 + 0.3 * np.sin(0.5 * tau), 1.5 + 0.2 * np.cos(0.3 * tau),
                     -1.6 + 0.1 * tau / 60, -1.57 + 0 * tau, 0.4 * np.sin(0.2 * tau)], axis=1)


def trajectory_qd(tau_s: np.ndarray) -> np.ndarray:
    tau = np.atleast_1d(tau_s)
    return np.stack([RAMP_RAD_S + 0 * tau, 0.15 * np.cos(0.5 * tau), -0.06 * np.sin(0.3 * tau),
                     0.1 / 60 + 0 * tau, 0 * tau, 0.08 * np.cos(0.2 * tau)], axis=1)


def dashboard(host: str, command: str) -> str:
    """Send one dashboard line, return the answer."""
    with socket.create_connection((host, 29999), timeout=2.0) as sock:
        f = sock.makefile("rwb", buffering=0)
        f.readline()
        f.write(command.encode() + b"\n")
        return f.readline().decode().strip()


def ramp_emulator_on(tmp_path_factory, host: str):
    """Generator for a fixture: an emulator playing the ramp test trajectory on ``host``."""
    csv = tmp_path_factory.mktemp("traj") / "ramp.csv"
    tau = np.arange(0.0, 120.0, 0.01)
    np.savetxt(csv, np.column_stack([tau, trajectory_q(tau)]), delimiter=",", header="t,q0,q1,q2,q3,q4,q5")
    proc = start_emulator(host, "--trajectory", str(csv))
    yield host
    stop_emulator(proc)


@pytest.fixture(scope="module")
def ramp_emulator(tmp_path_factory):
    """Emulator playing the test trajectory, on 127.0.0.41."""
    yield from ramp_emulator_on(tmp_path_factory, "127.0.0.41")


@pytest.fixture(scope="module")
def emulator():
    """Emulator playing the built-in part-supply motion, on 127.0.0.42."""
    proc = start_emulator("127.0.0.42")
    yield "127.0.0.42"
    stop_emulator(proc)


@pytest.fixture
def fault_emulator(request):
    """A fresh emulator for fault injection, on the address given by the test's parameter."""
    proc = start_emulator(request.param)
    yield request.param
    stop_emulator(proc)


@pytest.fixture
def idle_emulator(request):
    """A fresh emulator whose program is not running (CoboGuider drives the robot), on the
    address given by the test's parameter."""
    proc = start_emulator(request.param, "--program", "stopped")
    yield request.param
    stop_emulator(proc)


def connected(host: str, **kw) -> URRobot:
    robot = URRobot(URLinkConfig(host=host, **kw))
    assert robot.connect()
    return robot


def collect(robot: URRobot, duration_s: float) -> list:
    states, end = [], time.monotonic() + duration_s
    while time.monotonic() < end:
        state = robot.read()
        if state is not None:
            states.append((robot.controller_timestamp_s, state))
        time.sleep(0.0002)
    return states


def controller_steps(timestamps_s, period_s: float) -> np.ndarray:
    """The controller-clock spacing of consecutive samples, in controller periods: whole numbers
    (a starved emulator or reader skips periods, never shortens one)."""
    steps = np.diff(np.asarray(timestamps_s)) / period_s
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
    return np.round(steps)


def wait_for(predicate, timeout_s: float = DEADLINE_S, period_s: float = 0.001) -> float:
    """Seconds until ``predicate()`` holds; fails the test after ``timeout_s``."""
    start = time.monotonic()
    while not predicate():
        assert time.monotonic() - start < timeout_s, "condition not met in time"
        time.sleep(period_s)
    return time.monotonic() - start


def moving(robot: URRobot) -> bool:
    state = robot.read()
    return state is not None and float(np.max(np.abs(state.qd))) > 0.05


def still(robot: URRobot) -> bool:
    state = robot.read()
    return state is not None and float(np.max(np.abs(state.qd))) < 1e-9


# --- streaming -------------------------------------------------------------------


def test_stream_matches_trajectory(ramp_emulator):
    with connected(ramp_emulator, reaction="observe") as robot:
        states = collect(robot, 1.0)
    ts = np.array([t for t, _ in states])
    q = np.array([s.q for _, s in states])
    qd = np.array([s.qd for _, s in states])
    local = np.array([s.t for _, s in states])
    assert np.all(np.diff(ts) > 0) and np.all(np.diff(local) > 0)
    rate_hz = len(states) / (local[-1] - local[0])
    spacing_s = float(np.median(np.diff(ts)))
    print(f"\nstream: {rate_hz:.0f} samples/s read, controller spacing {spacing_s * 1e3:.2f} ms, "
          f"controller clock / wall clock {(ts[-1] - ts[0]) / (local[-1] - local[0]):.3f}")
    steps = controller_steps(ts, 0.002)  # e-Series: 500 Hz, the controller clock in 2 ms steps
    assert steps.min() == 1  # consecutive packages seen (how many depends on the load)
    tau = (q[:, 0] + 1.0) / RAMP_RAD_S
    np.testing.assert_allclose(q, trajectory_q(tau), atol=1e-4)
    np.testing.assert_allclose(qd, trajectory_qd(tau), atol=2e-3)
    # Playback runs on the controller clock at speed fraction 1.
    assert (tau[-1] - tau[0]) / (ts[-1] - ts[0]) == pytest.approx(1.0, abs=0.01)


def test_cb3_streams_at_125_hz():
    proc = start_emulator("127.0.0.46", "--model", "ur10")
    try:
        with connected("127.0.0.46", reaction="observe") as robot:
            states = collect(robot, 0.4)
    finally:
        stop_emulator(proc)
    assert controller_steps([t for t, _ in states], 0.008).min() == 1  # CB3: 125 Hz


@pytest.mark.parametrize("model, host", [("ur10", "127.0.0.121"), ("ur10e", "127.0.0.122")])
def test_emulator_reports_the_models_calibrated_tcp_pose(model, host, tmp_path):
    import rtde_receive

    from coboguider.kinematics.ur_models import MODELS, dh_flange_pose

    q = np.array([0.3, -1.2, 1.4, -1.0, -1.5, 0.2])
    still = tmp_path / "still.csv"
    np.savetxt(still, [[0.0, *q], [1.0, *q]], delimiter=",", header="t,q0,q1,q2,q3,q4,q5")
    proc = start_emulator(host, "--model", model, "--trajectory", str(still))
    try:
        receive = rtde_receive.RTDEReceiveInterface(host)
        reported_q, pose = np.array(receive.getActualQ()), np.array(receive.getActualTCPPose())
        receive.disconnect()
    finally:
        stop_emulator(proc)
    np.testing.assert_allclose(reported_q, q, atol=1e-9)
    nominal = dh_flange_pose(MODELS[model].dh, q)[:3, 3]
    # the emulated factory calibration: a few mm from nominal DH, as on a real controller
    assert 1e-4 < np.linalg.norm(pose[:3] - nominal) < 0.003
    other = dh_flange_pose(MODELS["ur10e" if model == "ur10" else "ur10"].dh, q)[:3, 3]
    assert np.linalg.norm(pose[:3] - other) > 0.02


def test_read_refuses_repeated_sample(ramp_emulator, caplog):
    with connected(ramp_emulator, reaction="observe") as robot:
        wait_for(lambda: robot.read() is not None)
        with caplog.at_level(logging.DEBUG, logger="coboguider.io.robot"):
            # read again at once: same controller timestamp (a loaded machine may let the next
            # 2 ms sample in between now and then, so try a few times)
            refused, deadline = 0, time.monotonic() + 1.0
            while refused < 5 and time.monotonic() < deadline:
                if robot.read() is not None:  # a new sample: an immediate second read must refuse
                    refused += robot.read() is None
        assert refused == 5
        assert "no new sample" in caplog.text


# --- start-up checks: nothing is sent to a controller that must not be used ----------


def emulator_status(host: str, field: str) -> float:
    """One number of the emulated controller's ``emulator status`` line, e.g. ``commands`` (the
    state-changing requests it has received) or ``tau`` (the loaded program's counter, s: time
    along its motion at full speed)."""
    return float(re.search(rf"\b{field}=([0-9.]+)", dashboard(host, "emulator status")).group(1))


def commands_received(host: str) -> int:
    """How many state-changing requests the emulated controller has received."""
    return int(emulator_status(host, "commands"))


def test_cb3_refuses_500_hz_and_the_link_says_so_in_one_line(caplog):
    host = "127.0.0.47"
    proc = start_emulator(host, "--model", "ur10")
    try:
        with socket.create_connection((host, 30004), timeout=2.0) as sock:  # what the controller answers
            sock.sendall(struct.pack(">HBH", 5, ord("V"), 2) + struct.pack(">HBd", 3 + 8 + 8, ord("O"), 500.0)
                         + b"actual_q")
            version, setup = read_package(sock), read_package(sock)  # TCP: a reply may come in pieces
        assert version == struct.pack(">HB", 4, ord("V")) + b"\x01"
        assert setup[2] == ord("O") and setup[3] == 0  # recipe id 0: setup failed
        why = preflight(Expected(host, 500.0, "ur10", 1.0))
        assert why is not None and "\n" not in why
        assert "robot.frequency_hz = 500" in why and "CB-Series" in why and "125 Hz" in why
        with caplog.at_level(logging.ERROR, logger="coboguider.io.robot"):
            assert not URRobot(URLinkConfig(host=host, frequency_hz=500.0, reaction="safeguard_output")).connect()
        assert "125 Hz" in caplog.text
        assert preflight(Expected(host, 125.0, "ur10", 1.0)) is None
        assert commands_received(host) == 0
    finally:
        stop_emulator(proc)


def test_wrong_robot_model_is_refused_naming_both(emulator):
    why = preflight(Expected(emulator, 500.0, "ur10", 1.0))
    assert why == ("robot.model = ur10, but the controller at 127.0.0.42 is a ur10e "
                   "(get robot model: UR10, URSoftware 5.11.1.108318 (Mar 22 2021))")
    assert preflight(Expected(emulator, 500.0, "ur10e", 1.0)) is None
    assert dashboard(emulator, "get robot model") == "UR10"  # the series is in the software version


def test_script_reactions_are_refused_on_a_cell_program():
    for reaction in ("stop_j", "speed_stop", "protective_stop"):
        with pytest.raises(ValueError, match=f"robot reaction {reaction} needs ur_rtde's control script"):
            URLinkConfig(reaction=reaction)
    with pytest.raises(ValueError, match="protective_stop needs"):
        URLinkConfig(reaction="safeguard_output", escalation=("pause", "protective_stop"))
    assert URLinkConfig(reaction="stop_j", external_control_urcap=True).uses_script
    assert URLinkConfig(reaction="stop_j", drives_robot=True).uses_script
    assert not URLinkConfig(reaction="safeguard_output", escalation=("pause", "slider")).uses_script


# --- reactions that leave the cell's program in charge ----------------------------


def program_counter(host: str) -> float:
    """The loaded program's counter, s (time along its motion at full speed)."""
    return emulator_status(host, "tau")


def test_safeguard_output_stops_the_robot_and_the_program_continues_where_it_was(tmp_path_factory):
    host = "127.0.0.48"
    proc = start_emulator(host, "--safeguard-output", "3")
    try:
        with connected(host, reaction="safeguard_output", safeguard_output=3) as robot:
            assert dashboard(host, "safetystatus") == "Safetystatus: SAFEGUARD_STOP"  # outputs are low at boot
            assert robot.release()
            wait_for(lambda: moving(robot))
            assert dashboard(host, "programState") == "PLAYING cell.urp"
            t0 = time.monotonic()
            assert robot.stop()
            wait_for(lambda: still(robot))
            print(f"\nsafeguard output: command -> at rest in {(time.monotonic() - t0) * 1e3:.0f} ms")
            assert dashboard(host, "safetystatus") == "Safetystatus: SAFEGUARD_STOP"
            assert robot.status().speed_scaling == 0.0 and robot.status().safety_mode == 5
            assert dashboard(host, "programState") == "PLAYING cell.urp"  # never stopped: held by safety
            held = program_counter(host)
            time.sleep(0.2)
            assert program_counter(host) == held
            assert robot.release()
            wait_for(lambda: moving(robot))
            assert held < program_counter(host) < held + 2.0  # continued from where it was
    finally:
        stop_emulator(proc)


def test_pause_is_released_only_for_a_program_we_paused(emulator):
    with connected(emulator, reaction="pause") as robot:
        wait_for(lambda: moving(robot))
        assert not robot.release()  # nothing paused by us: no play
        assert robot.stop()
        assert dashboard(emulator, "programState") == "PAUSED cell.urp"
        wait_for(lambda: still(robot))
        held = program_counter(emulator)
        assert robot.release()
        wait_for(lambda: moving(robot))
        assert held <= program_counter(emulator) < held + 2.0 and dashboard(emulator, "programState").startswith(
            "PLAYING")
        assert robot.stop() and dashboard(emulator, "stop") == "Stopped"  # the operator stops the program
        assert not robot.release()  # never play a stopped program (it would restart from its first line)
        assert dashboard(emulator, "programState") == "STOPPED cell.urp"
        assert dashboard(emulator, "play") == "Starting program"  # the operator restarts it: from the beginning
        assert program_counter(emulator) < 0.1


def test_slider_reaction_scales_the_program_in_time(ramp_emulator):
    with connected(ramp_emulator, reaction="slider") as robot:
        try:
            for asked, reported in [(0.5, 0.5), (0.0, 0.01), (-3.0, 0.01), (7.0, 1.0), (math.nan, 0.01)]:
                assert robot.set_speed_fraction(asked)
                wait_for(lambda: speed_fraction(robot) == pytest.approx(reported))
                assert not robot.status().protective_stop  # a slider at 0 then >0 would trip it
            assert robot.set_speed_fraction(0.25)
            wait_for(lambda: robot.status().speed_scaling == pytest.approx(0.25))
            states = collect(robot, 0.3)
            ts = np.array([t for t, _ in states])
            q0 = np.array([s.q[0] for _, s in states])
            assert (q0[-1] - q0[0]) / (ts[-1] - ts[0]) == pytest.approx(0.25 * RAMP_RAD_S, rel=0.02)
            assert robot.stop()
            wait_for(lambda: speed_fraction(robot) == pytest.approx(0.01))
        finally:
            robot.set_speed_fraction(1.0)


def test_observe_link_never_commands(ramp_emulator):
    before = commands_received(ramp_emulator)
    with connected(ramp_emulator, reaction="observe") as robot:
        assert not robot.stop()
        assert not robot.set_speed_fraction(0.3)
        wait_for(lambda: moving(robot))
        assert robot.status().target_speed_fraction == 1.0
    assert commands_received(ramp_emulator) == before


# --- script reactions: only where CoboGuider drives the robot ---------------------


@pytest.mark.parametrize("fault_emulator", ["127.0.0.49"], indirect=True)
def test_control_script_stops_the_cell_program_and_its_stops_act_on_its_own_motion(fault_emulator):
    host = fault_emulator
    assert dashboard(host, "programState") == "PLAYING cell.urp"
    # ur_rtde finds a program running: "A script was running on the controller, killing it!"
    with connected(host, reaction="stop_j", escalation=("speed_stop",), drives_robot=True,
                   connect_deadline_s=10.0) as robot:
        assert dashboard(host, "programState") == "PLAYING <unnamed>"  # the script replaced the program
        wait_for(lambda: still(robot))  # ... which stopped
        start = collect(robot, 0.05)[-1][1].q
        assert robot.move_j(start + np.array([0.8, 0, 0, 0, 0, 0]), 0.5, 1.0)
        wait_for(lambda: moving(robot))
        assert robot.stop("speed_stop")  # speedStop ends a speedJ only: the moveJ goes on
        time.sleep(0.1)
        assert moving(robot)
        t0 = time.monotonic()
        assert robot.stop("stop_j")  # asynchronous: returns before the robot is at rest
        returned_s = time.monotonic() - t0
        wait_for(lambda: still(robot))
        print(f"\nstopJ returned after {returned_s * 1e3:.0f} ms, at rest after {(time.monotonic() - t0) * 1e3:.0f} ms")
    assert dashboard(host, "programState") == "PLAYING <unnamed>"  # the script outlives the link; the
    assert dashboard(host, "stop") == "Stopped"  # cell's program does not come back: the operator restarts it,
    assert dashboard(host, "play") == "Starting program"
    assert program_counter(host) < 0.1  # from its beginning


@pytest.mark.parametrize("idle_emulator", ["127.0.0.50"], indirect=True)
def test_protective_stop_can_be_unlocked_only_after_5_s(idle_emulator):
    host = idle_emulator
    with connected(host, reaction="protective_stop", drives_robot=True) as robot:
        assert not robot.status().protective_stop
        assert robot.stop()
        wait_for(lambda: robot.status().protective_stop)
        wait_for(lambda: robot.status().speed_scaling == 0.0)
        assert dashboard(host, "play") == "Failed to execute: play"
        assert dashboard(host, "safetystatus") == "Safetystatus: PROTECTIVE_STOP"
        assert dashboard(host, "unlock protective stop").startswith("Cannot unlock protective stop until 5s")
        time.sleep(5.0)
        assert dashboard(host, "unlock protective stop") == "Protective stop releasing"
        wait_for(lambda: robot.status().safety_mode == 1)


@pytest.mark.parametrize("idle_emulator", ["127.0.0.40"], indirect=True)
def test_unknown_script_command_is_a_runtime_error(idle_emulator):
    import rtde_control

    control = rtde_control.RTDEControlInterface(idle_emulator)
    try:
        assert control.moveL([0.5, 0.1, 0.4, 0.0, 3.14, 0.0], 0.1, 0.1) is False  # not implemented here
        assert not control.isProgramRunning()
        assert dashboard(idle_emulator, "programState") == "STOPPED cell.urp"
    finally:
        control.disconnect()


# --- faults -----------------------------------------------------------------------


@pytest.mark.parametrize("idle_emulator", ["127.0.0.43"], indirect=True)
def test_silence_is_detected_within_stale_limit(idle_emulator, caplog):
    host = idle_emulator
    with connected(host, reaction="stop_j", drives_robot=True, stale_limit_s=0.05, call_deadline_s=0.3) as robot:
        wait_for(lambda: robot.read() is not None and robot.is_alive())
        assert dashboard(host, "emulator silence").startswith("emulator: silent=True")
        t0 = time.monotonic()
        wait_for(lambda: not robot.is_alive())
        detect_s = time.monotonic() - t0
        print(f"\nsilence detected after {detect_s * 1e3:.0f} ms (stale limit 50 ms)")
        assert detect_s <= 0.05 + 0.1 + BLOCK_S  # the limit, plus up to one poll (on an idle machine)
        time.sleep(0.02)
        with caplog.at_level(logging.WARNING, logger="coboguider.io.robot"):
            assert robot.read() is None
        assert "controller timestamp stuck" in caplog.text
        # A command on the silent link blocks inside ur_rtde: the deadline returns control.
        t0 = time.monotonic()
        assert not robot.stop()
        blocked_s = time.monotonic() - t0
        print(f"stopJ on the silent link abandoned after {blocked_s * 1e3:.0f} ms (deadline 300 ms)")
        assert 0.3 <= blocked_s < 0.3 + BLOCK_S  # never before the deadline (load only delays)
        assert dashboard(host, "emulator resume").startswith("emulator: silent=False")
        assert robot.reconnect()
        wait_for(lambda: robot.read() is not None and robot.is_alive())


@pytest.mark.parametrize("idle_emulator", ["127.0.0.44"], indirect=True)
def test_dropped_link_detected_and_reconnected(idle_emulator):
    host = idle_emulator
    with connected(host, reaction="stop_j", drives_robot=True, connect_deadline_s=0.5,
                   disconnect_deadline_s=0.7) as robot:
        wait_for(lambda: robot.read() is not None)
        dashboard(host, "emulator drop")
        t0 = time.monotonic()
        wait_for(lambda: not robot.is_alive())
        print(f"\ndrop detected after {(time.monotonic() - t0) * 1e3:.0f} ms")
        assert robot.read() is None
        t0 = time.monotonic()
        assert not robot.reconnect()  # peer still down: refused, within the deadlines
        assert time.monotonic() - t0 < 0.7 + 0.5 + BLOCK_S  # the disconnect and connect deadlines
        assert not robot.is_alive() and robot.read() is None
        dashboard(host, "emulator resume")
        assert robot.reconnect()
        wait_for(lambda: robot.read() is not None and robot.is_alive())
        assert robot.stop()


def test_deadline_fires_on_mute_peer():
    """A peer that accepts TCP on all three ports but never answers."""
    host, conns, listeners = "127.0.0.45", [], []
    for port in PORTS:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        s.listen(8)
        listeners.append(s)

    def accept(s: socket.socket) -> None:
        try:
            while True:
                conns.append(s.accept()[0])
        except OSError:
            return

    for s in listeners:
        threading.Thread(target=accept, args=(s,), daemon=True).start()
    try:
        robot = URRobot(URLinkConfig(host=host, reaction="stop_j", drives_robot=True, connect_deadline_s=0.3))
        t0 = time.monotonic()
        assert not robot.connect()
        elapsed_s = time.monotonic() - t0
        print(f"\nmute peer: connect() gave up after {elapsed_s * 1e3:.0f} ms (deadline 300 ms)")
        assert 0.3 <= elapsed_s < 0.3 + BLOCK_S  # without the deadline: blocked for good
        assert conns  # the peer did accept the TCP connection
        assert robot.read() is None and not robot.is_alive() and not robot.stop()
    finally:
        for s in listeners:
            s.shutdown(socket.SHUT_RDWR)  # wakes the blocked accept()
        for s in listeners + conns:
            s.close()
