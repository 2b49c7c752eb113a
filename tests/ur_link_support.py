"""Helpers and fixtures shared by the tests that drive the real ur_rtde client against the UR
controller emulator (a subprocess on its own loopback address: ports 30004/29999/30003 are fixed).

A test module uses a fixture by importing it (pytest then finds it in the module's namespace).
"""

from __future__ import annotations

import dataclasses
import re
import socket
import time
from typing import Any

import numpy as np
import pytest
from support import start_emulator, stop_emulator

from coboguider.config import HeartbeatConfig, RobotConfig
from coboguider.io.robot import URLinkConfig, URRobot
from coboguider.io.robot.ur_protocol import DASHBOARD_PORT

RAMP_RAD_S = 0.02
"""The test trajectory's q0 grows at this rate, so q0 tells the playback time."""
DEADLINE_S = 60.0
"""How long a test waits for a state that must come (a poll: it returns as soon as it holds)."""
BLOCK_S = 2.0
"""How far past its deadline a call may return before the test fails: a deadline that does not
fire leaves ur_rtde blocked for good (or for its own timeouts, seconds to minutes), while a busy
machine delays the return by milliseconds. The measured times are printed."""


def trajectory_q(tau_s: np.ndarray) -> np.ndarray:
    """Test trajectory (rad) at playback times ``tau_s`` (s), shape (n, 6)."""
    tau = np.atleast_1d(tau_s)
    return np.stack(
        [
            -1.0 + RAMP_RAD_S * tau,
            -1.2 + 0.3 * np.sin(0.5 * tau),
            1.5 + 0.2 * np.cos(0.3 * tau),
            -1.6 + 0.1 * tau / 60,
            -1.57 + 0 * tau,
            0.4 * np.sin(0.2 * tau),
        ],
        axis=1,
    )


def trajectory_qd(tau_s: np.ndarray) -> np.ndarray:
    tau = np.atleast_1d(tau_s)
    return np.stack(
        [
            RAMP_RAD_S + 0 * tau,
            0.15 * np.cos(0.5 * tau),
            -0.06 * np.sin(0.3 * tau),
            0.1 / 60 + 0 * tau,
            0 * tau,
            0.08 * np.cos(0.2 * tau),
        ],
        axis=1,
    )


def dashboard(host: str, command: str) -> str:
    """Send one dashboard line, return the answer."""
    with socket.create_connection((host, DASHBOARD_PORT), timeout=2.0) as sock:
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


_ROBOT_KEYS = {f.name for f in dataclasses.fields(RobotConfig)}


def link_to(host: str, **kw) -> URLinkConfig:
    """A link to the emulator at ``host``: ``[robot]`` settings (RobotConfig's) and the link's own by
    name; unless given, no escalation and no heartbeat (a test names what it exercises)."""
    robot: dict[str, Any] = {"escalation": (), "heartbeat": HeartbeatConfig(enabled=False)}
    robot.update({k: kw.pop(k) for k in list(kw) if k in _ROBOT_KEYS})
    return URLinkConfig(RobotConfig(host=host, **robot), **kw)


def connected(host: str, **kw) -> URRobot:
    robot = URRobot(link_to(host, **kw))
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


def fresh_state(robot: URRobot, timeout_s: float = DEADLINE_S):
    """The robot's next fresh state (``read()`` is None while its samples are stale: a starved
    emulator or reader), polled; fails the test after ``timeout_s``."""
    states: list = []
    wait_for(lambda: states.append(robot.read()) or states[-1] is not None, timeout_s)
    return states[-1]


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


def emulator_status(host: str, field: str) -> float:
    """One number of the emulated controller's ``emulator status`` line, e.g. ``commands`` (the
    state-changing requests it has received) or ``tau`` (the loaded program's counter, s: time
    along its motion at full speed)."""
    return float(re.search(rf"\b{field}=([0-9.]+)", dashboard(host, "emulator status")).group(1))


def commands_received(host: str) -> int:
    """How many state-changing requests the emulated controller has received."""
    return int(emulator_status(host, "commands"))


def program_counter(host: str) -> float:
    """The loaded program's counter, s (time along its motion at full speed)."""
    return emulator_status(host, "tau")
