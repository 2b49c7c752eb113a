"""URRobot (coboguider.io.robot.ur_robot) with the real ur_rtde client against the UR controller
emulator (a subprocess): streaming, the reactions, the faults.

Each emulator runs on its own loopback address (ports 30004/29999/30003 are fixed).
Measured numbers are printed (run with ``-s`` to see them).
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time

import numpy as np
import pytest
from support import PORTS, speed_fraction, start_emulator, stop_emulator
from ur_link_support import (  # noqa: F401 - the fixtures, found by name
    BLOCK_S,
    RAMP_RAD_S,
    collect,
    commands_received,
    connected,
    controller_steps,
    dashboard,
    emulator,
    emulator_status,
    fault_emulator,
    fresh_state,
    idle_emulator,
    link_to,
    moving,
    program_counter,
    ramp_emulator,
    still,
    trajectory_q,
    trajectory_qd,
    wait_for,
)

from coboguider.io.robot import URRobot

# --- streaming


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
    print(
        f"\nstream: {rate_hz:.0f} samples/s read, controller spacing {spacing_s * 1e3:.2f} ms, "
        f"controller clock / wall clock {(ts[-1] - ts[0]) / (local[-1] - local[0]):.3f}"
    )
    steps = controller_steps(ts, 0.002)  # e-Series: 500 Hz, the controller clock in 2 ms steps
    assert steps.min() == 1  # consecutive packages seen (how many depends on the load)
    tau = (q[:, 0] + 1.0) / RAMP_RAD_S
    np.testing.assert_allclose(q, trajectory_q(tau), atol=1e-4)
    np.testing.assert_allclose(qd, trajectory_qd(tau), atol=2e-3)
    # Playback runs on the controller clock at speed fraction 1.
    assert (tau[-1] - tau[0]) / (ts[-1] - ts[0]) == pytest.approx(1.0, abs=0.01)


def test_read_refuses_repeated_sample(ramp_emulator, caplog):
    with connected(ramp_emulator, reaction="observe") as robot:
        wait_for(lambda: robot.read() is not None)
        with caplog.at_level(logging.DEBUG, logger="coboguider.io.robot.ur_robot"):
            # read again at once: same controller timestamp (a loaded machine may let the next
            # 2 ms sample in between now and then, so try a few times)
            refused, deadline = 0, time.monotonic() + 1.0
            while refused < 5 and time.monotonic() < deadline:
                if robot.read() is not None:  # a new sample: an immediate second read must refuse
                    refused += robot.read() is None
        assert refused == 5
        assert "no new sample" in caplog.text


# --- reactions that leave the cell's program in charge ----------------------------


def test_safeguard_output_stops_the_robot_and_after_the_manual_reset_the_program_continues_where_it_was():
    """UR's default safety configuration: Safeguard Reset on inputs 0 and 1 (a button). Raising the
    output is not enough: the robot stays stopped until the reset is pressed."""
    host = "127.0.0.48"
    proc = start_emulator(host, "--safeguard-output", "3")
    try:
        with connected(host, reaction="safeguard_output", safeguard_output=3) as robot:
            assert dashboard(host, "safetystatus") == "Safetystatus: SAFEGUARD_STOP"  # outputs are low at boot
            assert robot.release()  # the output reads back high
            assert robot.status().output_high(3)
            # the cell's program was running when the boot's low output stopped it: at rest once the
            # UR's stopping time has passed, and it stays so, as nobody pressed the reset
            wait_for(lambda: still(robot))
            time.sleep(0.3)
            assert still(robot) and robot.status().safety_mode == 5
            assert dashboard(host, "play") == "Failed to execute: play"
            dashboard(host, "emulator reset")
            wait_for(lambda: moving(robot))
            assert dashboard(host, "programState") == "PLAYING cell.urp"
            t0 = time.monotonic()
            assert robot.stop()
            wait_for(lambda: still(robot))
            print(f"\nsafeguard output: command -> at rest in {(time.monotonic() - t0) * 1e3:.0f} ms")
            status = robot.status()
            assert status.speed_scaling == 0.0 and status.safety_mode == 5 and not status.output_high(3)
            assert status.safety_status_bits & (1 << 4)  # safeguard stopped
            assert dashboard(host, "programState") == "PLAYING cell.urp"  # never stopped: held by safety
            held = program_counter(host)
            dashboard(host, "emulator reset")  # a reset while the input is still low does nothing
            time.sleep(0.2)
            assert program_counter(host) == held
            assert robot.release()
            time.sleep(0.2)
            assert program_counter(host) == held
            dashboard(host, "emulator reset")
            wait_for(lambda: moving(robot))
            assert held < program_counter(host) < held + 2.0  # continued from where it was
    finally:
        stop_emulator(proc)


def test_automatic_safeguard_reset_continues_once_the_output_is_high():
    host = "127.0.0.141"
    proc = start_emulator(host, "--safeguard-output", "2", "--safeguard-reset", "automatic")
    try:
        with connected(host, reaction="safeguard_output", safeguard_output=2) as robot:
            assert robot.release()
            wait_for(lambda: moving(robot))
            assert robot.stop()
            wait_for(lambda: still(robot))
            assert robot.release()
            wait_for(lambda: moving(robot))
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
            "PLAYING"
        )
        assert robot.stop() and dashboard(emulator, "stop") == "Stopped"  # the operator stops the program
        assert not robot.release()  # never play a stopped program (it would restart from its first line)
        assert dashboard(emulator, "programState") == "STOPPED cell.urp"
        assert dashboard(emulator, "play") == "Starting program"  # the operator restarts it: from the beginning
        assert program_counter(emulator) < 0.1


def test_pause_is_answered_once_pausing_is_complete_and_its_deadline_fits_the_braking(tmp_path, caplog):
    """The base sweeps at 2 rad/s: the pause brakes for 0.5 s of controller time before the dashboard
    answers. The pause deadline (2 s) fits it, though the call deadline (0.2 s) would not; with a
    pause deadline shorter than the braking the answer is late, and the pause counts only by the
    program state read back afterwards."""
    from coboguider.tools.bench.stop_time import sweep_program

    host = "127.0.0.153"
    fast = sweep_program(tmp_path / "fast.csv", (-0.019, -1.351, 1.867, -2.087, -1.571, -1.589), 1.0, 2.0)
    proc = start_emulator(host, "--trajectory", str(fast))
    try:
        with connected(host, reaction="pause", call_deadline_s=0.2) as robot:
            wait_for(lambda: moving(robot))
            assert robot.stop()
            assert emulator_status(host, "program") == 4  # PAUSED when answered, not PAUSING
            assert robot.release()
            wait_for(lambda: moving(robot))
        with connected(host, reaction="pause", pause_deadline_s=0.05) as robot:
            wait_for(lambda: moving(robot))
            with caplog.at_level(logging.ERROR, logger="coboguider.io.robot.ur_robot"):
                assert robot.stop()  # no answer within 0.05 s, but programState reads back PAUSED
            assert "did not answer in time" in caplog.text
            wait_for(lambda: emulator_status(host, "program") == 4)
            assert robot.stop()  # again: "Failed to execute: pause" (paused already), and held
            assert dashboard(host, "pause") == "Failed to execute: pause"
            assert robot.release()  # the late pause was CoboGuider's: play
            wait_for(lambda: moving(robot))
    finally:
        stop_emulator(proc)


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
    with connected(
        host, reaction="stop_j", escalation=("speed_stop",), drives_robot=True, connect_deadline_s=10.0
    ) as robot:
        assert dashboard(host, "programState") == "PLAYING <unnamed>"  # the script replaced the program
        wait_for(lambda: still(robot))  # ... which stopped
        start = fresh_state(robot).q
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
        # 5 s of the controller's clock (a loaded machine runs the emulated controller late: poll)
        stopped_at = emulator_status(host, "t")
        wait_for(lambda: emulator_status(host, "t") >= stopped_at + 5.0, 30.0, 0.1)
        assert dashboard(host, "unlock protective stop") == "Protective stop releasing"
        wait_for(lambda: robot.status().safety_mode == 1)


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
        with caplog.at_level(logging.WARNING, logger="coboguider.io.robot.ur_robot"):
            assert robot.read() is None
        assert "controller timestamp stuck" in caplog.text
        # A command on the silent link blocks inside ur_rtde: the deadline returns control.
        t0 = time.monotonic()
        assert not robot.stop()
        blocked_s = time.monotonic() - t0
        print(f"stopJ on the silent link abandoned after {blocked_s * 1e3:.0f} ms (deadline 300 ms)")
        assert 0.3 <= blocked_s < 0.3 + BLOCK_S  # never before the deadline (load only delays)
        assert dashboard(host, "emulator resume").startswith("emulator: silent=False")
        # If the blocked call is still blocked when the link closes, the control interface is kept
        # undisconnected, with its connection, and the controller keeps the RTDE input registers it
        # claimed: in this process a new one is refused (the link child ends itself then, so that
        # its connections close: tests/test_link_process.py). If the call returned first (the
        # controller answers again; on a busy machine before the link closes), or ur_rtde's own
        # reconnect closed its connection, it is disconnected and the link works again.
        with caplog.at_level(logging.ERROR, logger="coboguider.io.robot.deadline_calls"):
            reconnected = robot.reconnect()
        if reconnected:
            wait_for(lambda: robot.read() is not None and robot.is_alive())
            assert robot.stop()
        else:
            assert robot.holds_abandoned and "already in use" in caplog.text, caplog.text


@pytest.mark.parametrize("idle_emulator", ["127.0.0.44"], indirect=True)
def test_dropped_link_detected_and_reconnected(idle_emulator):
    host = idle_emulator
    with connected(
        host, reaction="stop_j", drives_robot=True, connect_deadline_s=0.5, disconnect_deadline_s=0.7
    ) as robot:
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
        robot = URRobot(link_to(host, reaction="stop_j", drives_robot=True, connect_deadline_s=0.3))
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
