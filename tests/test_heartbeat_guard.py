"""The heartbeat the robot side checks: the shipped URScript guard run by the emulated controller,
the watchdog relay, and the monitor's faults against both (docs/cell-setup.md, "Heartbeat").

The emulated controller runs the shipped guard file itself (its URScript interpreter); the
heartbeat is written by the real ur_rtde client (``RTDEIOInterface.setInputIntRegister``), as the
link child writes it. The fault tests run the shipped configuration's ``coboguider run`` against
the emulated controller behind a veth pair (``coboguider.tools.bench.guard_cell``) and assert
that the robot leaves normal running after each fault, never how fast (``coboguider bench
--guard`` measures that). Loopback addresses 127.0.0.161-.163 are this file's.
"""

from __future__ import annotations

import re
import time

import pytest
from support import start_emulator, stop_emulator, wait_for

from coboguider.config import DEFAULT_CONFIG_PATH, load_config
from coboguider.emulators.ur_controller.urscript import URScriptError, translate
from coboguider.io.robot.guard import GUARD_STOP_SEEN, GUARD_TRIPPED, GUARD_WATCHING, cell_guard, guard_script
from coboguider.io.robot.probes import dashboard_command
from coboguider.tools.bench.guard_cell import (
    ALREADY_STOPPED,
    BACK_TO_NORMAL,
    FAULTS,
    Monitor,
    Trial,
    guard_cell,
    run_trial,
    thaw_thread,
    wait_running,
)
from coboguider.tools.bench.guard_faults import MAX_ATTEMPTS_PER_TRIAL, fault_trials

DEADLINE_S = 30.0
"""How long a test waits for what must come (a poll: returns as soon as it holds)."""
TRIALS = 2
"""Trials per fault here (the bench runs 20)."""


def test_the_shipped_guard_is_in_the_emulated_subset_and_takes_the_cells_values():
    text = cell_guard(load_config(DEFAULT_CONFIG_PATH).robot)
    assert "cg_timeout_s = 0.1\n" in text and "cg_stop = 1\n" in text and "cg_input_register = 18\n" in text
    python = translate(text)
    assert "def cg_guard():" in python and "yield" in python and "_run(cg_guard()" in python
    other = guard_script(20, 21, 0.25, "halt", 3)
    assert "cg_input_register = 20\n" in other and "cg_timeout_s = 0.25\n" in other and "cg_stop = 3\n" in other
    with pytest.raises(ValueError):
        guard_script(18, 18, 0.1, "pause", 0)


@pytest.mark.parametrize(
    "line", ["import os", "x = __import__('os')", "y = [a for a in b]", "lambda: 1", "a = 1; b = 2", "thread t():"]
)
def test_urscript_outside_the_subset_is_refused(line):
    with pytest.raises(URScriptError):
        translate(line)


class Robot:
    """The real ur_rtde IO and receive interfaces on an emulated controller (the link child's)."""

    def __init__(self, host: str):
        import rtde_io
        import rtde_receive

        self.host = host
        self.rx = rtde_receive.RTDEReceiveInterface(host, 500.0)
        self.io = rtde_io.RTDEIOInterface(host)
        self.n = 0

    def beat(self, value_sign: int, times: int = 1, wave_output: int | None = None) -> None:
        for _ in range(times):
            self.n += 1
            assert self.io.setInputIntRegister(18, value_sign * self.n)
            if wave_output is not None:
                self.io.setStandardDigitalOut(wave_output, self.n % 2 == 0)
            time.sleep(0.01)

    def guard(self) -> int:
        return self.rx.getOutputIntRegister(18)

    def safety(self) -> str:
        return dashboard_command(self.host, "safetymode", 5.0).split()[-1]

    def close(self) -> None:
        self.io.disconnect()
        self.rx.disconnect()


@pytest.fixture
def guarded(tmp_path):
    """An emulated controller whose program runs the shipped guard (stop: the safeguard output)."""
    script = tmp_path / "guard.script"
    script.write_text(cell_guard(load_config(DEFAULT_CONFIG_PATH).robot))
    host = "127.0.0.161"
    proc = start_emulator(
        host, "--safeguard-output", "0", "--safeguard-reset", "automatic", "--cell-script", str(script)
    )
    robot = Robot(host)
    yield robot
    robot.close()
    stop_emulator(proc)


def beating_until(robot: Robot, sign: int, condition) -> bool:
    """Beat (``sign``: +1 run, -1 STOP) until ``condition()`` holds or the deadline passes."""
    deadline = time.monotonic() + DEADLINE_S
    while not condition():
        if time.monotonic() > deadline:
            return False
        robot.beat(sign, 5)
    return True


def test_the_guard_stops_the_robot_when_the_heartbeat_stops_and_releases_only_after_a_live_stop(guarded):
    r = guarded
    # at program start nobody beats: tripped, the safeguard output low
    assert wait_for(lambda: r.guard() == GUARD_TRIPPED and r.safety() == "SAFEGUARD_STOP", DEADLINE_S)
    assert beating_until(r, +1, lambda: r.guard() == GUARD_TRIPPED)  # running beats alone do not release it
    r.beat(+1, 20)
    assert r.guard() == GUARD_TRIPPED
    assert beating_until(r, -1, lambda: r.guard() == GUARD_STOP_SEEN)  # a live monitor says STOP
    assert beating_until(r, +1, lambda: r.guard() == GUARD_WATCHING)  # then lets the robot run
    assert r.io.setStandardDigitalOut(0, True)  # the monitor's release
    assert beating_until(r, +1, lambda: r.safety() == "NORMAL")
    # the heartbeat stops (the monitor hangs, dies, or the network goes): tripped, output low again
    assert wait_for(lambda: r.guard() == GUARD_TRIPPED and r.safety() == "SAFEGUARD_STOP", DEADLINE_S)
    r.beat(+1, 20)  # a monitor that comes back beating "run" does not release it by itself
    assert r.guard() == GUARD_TRIPPED and r.safety() == "SAFEGUARD_STOP"


def test_the_guard_trips_when_the_monitor_says_stop(guarded):
    r = guarded
    assert beating_until(r, -1, lambda: r.guard() == GUARD_STOP_SEEN)
    assert beating_until(r, +1, lambda: r.guard() == GUARD_WATCHING)
    r.io.setStandardDigitalOut(0, True)
    assert beating_until(r, +1, lambda: r.safety() == "NORMAL")
    r.beat(-1)  # STOP: the guard stops the robot itself, whatever the monitor's reactions do
    assert beating_until(r, -1, lambda: r.safety() == "SAFEGUARD_STOP")


@pytest.mark.parametrize(
    "stop, safety, program", [("protective_stop", "PROTECTIVE_STOP", "PAUSED"), ("halt", None, "STOPPED")]
)
def test_the_guards_other_stops(tmp_path, stop, safety, program):
    script = tmp_path / "guard.script"
    script.write_text(guard_script(18, 18, 0.1, stop, 0))
    host = "127.0.0.162"
    proc = start_emulator(host, "--cell-script", str(script))
    robot = Robot(host)
    try:
        assert wait_for(lambda: robot.guard() == GUARD_TRIPPED, DEADLINE_S)
        assert wait_for(lambda: dashboard_command(host, "programState", 5.0).split()[0] == program, DEADLINE_S)
        if safety is not None:
            assert robot.safety() == safety
    finally:
        robot.close()
        stop_emulator(proc)


def test_the_watchdog_relay_opens_the_safeguard_circuit_when_the_wave_stops(tmp_path):
    host = "127.0.0.163"
    proc = start_emulator(
        host,
        "--safeguard-output",
        "0",
        "--safeguard-reset",
        "automatic",
        "--watchdog-output",
        "1",
        "--watchdog-timeout",
        "0.1",
    )
    robot = Robot(host)
    try:
        assert robot.io.setStandardDigitalOut(0, True)
        assert robot.safety() == "SAFEGUARD_STOP"  # no wave since power-up: open
        deadline = time.monotonic() + DEADLINE_S
        while robot.safety() != "NORMAL" and time.monotonic() < deadline:
            robot.beat(+1, 5, wave_output=1)
        assert robot.safety() == "NORMAL"
        assert wait_for(lambda: robot.safety() == "SAFEGUARD_STOP", DEADLINE_S)  # the wave stopped
        status = dashboard_command(host, "emulator status", 5.0)
        outputs = int(status.split("outputs=")[1].split()[0])
        assert "relay_open=True" in status and outputs & 1  # the safeguard output itself is still high
    finally:
        robot.close()
        stop_emulator(proc)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    with guard_cell(tmp_path_factory.mktemp("guard")) as made:
        yield made


@pytest.mark.parametrize("fault", FAULTS)
def test_every_fault_of_the_monitor_stops_the_robot(cell, tmp_path, fault):
    """The shipped configuration, the guard in the cell's program, the watchdog relay: after each
    fault the robot leaves normal running (the bench measures how fast)."""
    side, files = cell
    # a trial where the robot had stopped by itself just before the fault proves nothing: repeated
    got = fault_trials(fault, TRIALS, lambda i: run_trial(fault, side, files, tmp_path / f"run-{i}", DEADLINE_S))
    assert len(got.timed) == TRIALS, got
    assert all(t.left_s is not None for t in got.timed), f"{fault}: the robot kept running ({got.timed})"
    # at rest only after leaving normal running: it brakes for UR's stopping time
    assert all(t.rest_s is None or t.rest_s > t.left_s for t in got.timed), got.timed


def test_a_spoiled_trial_is_repeated_until_the_requested_number_is_timed():
    """Trials that find the robot stopped before the fault, or never running, are repeated and
    counted; a fault that never yields a timed trial gives up after the attempts' bound."""
    outcomes = iter([Trial("sigkill", 0.0, ALREADY_STOPPED), RuntimeError("never ran"), Trial("sigkill", 0.1, "x")])

    def attempt(i):
        got = next(outcomes, Trial("sigkill", 0.12, "x", 0.6))
        if isinstance(got, Exception):
            raise got
        return got

    got = fault_trials("sigkill", 3, attempt)
    assert [t.left_s for t in got.timed] == [0.1, 0.12, 0.12] and (got.stopped_before, got.never_running) == (1, 1)
    assert got.repeated() == " (+2 repeated: 1 stopped before the fault, 1 never running)"
    hopeless = fault_trials("sigkill", 2, lambda i: Trial("sigkill", 0.0, ALREADY_STOPPED))
    assert hopeless.timed == [] and hopeless.stopped_before == MAX_ATTEMPTS_PER_TRIAL * 2


def test_after_a_trip_the_robot_stays_stopped_until_the_monitor_has_held_valid_input(cell, tmp_path):
    """The loop frozen until the guard trips, then thawed: its inputs are fresh at once (the
    receiver threads went on), yet the monitor STOPs and the robot runs again no sooner than a
    release hold after the thaw.

    The STOP's reason is the trip, or a sample the thawed loop took late (its first step can come
    more than the stale limit after its read on a busy machine: once in CI, "age 0.054 s"). The
    guard leaves its tripped state when it sees a live monitor's STOP, whatever its reason, so a
    stale STOP first means the trip is never read; either way the release needs a full hold."""
    side, (config_path, key) = cell
    hold_s = load_config(config_path).safety.release_hold_s
    monitor = Monitor(config_path, key, tmp_path / "run")
    try:
        wait_running(monitor, side, 120.0)
        t0 = time.time()
        monitor.inject("loop_frozen", side)
        assert side.left_normal_after(t0, DEADLINE_S) is not None
        time.sleep(0.3)
        logged_before = len(monitor.log_path.read_text())
        thawed = time.time()
        thaw_thread(monitor.proc.pid)
        back = side.logged_after(BACK_TO_NORMAL, thawed, 120.0)
        assert back is not None, "the robot never ran again"
        assert back[0] - thawed >= hold_s
        after_thaw = monitor.log_path.read_text()[logged_before:]
        assert re.search(r"STOP: (heartbeat guard tripped|\w+ sample stale|no \w+ sample)", after_thaw), after_thaw
    finally:
        monitor.end("loop_frozen", side)


def test_a_folder_that_holds_a_recording_is_refused_before_anything_is_sent(tmp_path, capsys):
    """`coboguider run --out` naming an earlier recording: refused in one line before the robot
    link opens; the controller received nothing and its program plays on."""
    from coboguider.cli import main as cli_main
    from coboguider.io.mocap.keys import new_key_ring, write_key_file

    host = "127.0.0.164"
    proc = start_emulator(host, "--safeguard-output", "0")
    try:
        key = tmp_path / "mocap.key"
        write_key_file(key, new_key_ring())
        cfg = tmp_path / "cell.toml"
        cfg.write_text(
            DEFAULT_CONFIG_PATH.read_text()
            .replace('host = "127.0.0.1"', f'host = "{host}"', 1)
            .replace('key_file = ""', f'key_file = "{key}"')
            .replace('bracelet_port = "/dev/rfcomm0"', 'bracelet_port = ""')
            .replace("bind_port = 50555", "bind_port = 0")
        )
        earlier = tmp_path / "rec"
        earlier.mkdir()
        (earlier / "robot.csv").write_text("an earlier recording\n")
        assert cli_main(["run", "--config", str(cfg), "--out", str(earlier), "--duration", "1"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"recording folder {earlier} already holds a recording (robot.csv)" in err[0], err
        assert sorted(p.name for p in earlier.iterdir()) == ["robot.csv"]  # nothing written there
        status = dashboard_command(host, "emulator status", 5.0)
        assert "commands=0 " in status and "program=2 " in status, status  # nothing sent, still playing
    finally:
        stop_emulator(proc)
