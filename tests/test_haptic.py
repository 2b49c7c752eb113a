"""Haptics: cue mapping, wire protocol, and the driver on a real pty against the Python emulator and
the bracelet firmware's own protocol core."""

from __future__ import annotations

import json
import logging
import math
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from coboguider.haptics import CUE_OFF, CUE_STOP, HapticCue, cue_for
from coboguider.emulators.firmware_bracelet import FirmwareBracelet, build_firmware_host
from coboguider.emulators.recyglide import (
    STATE_OFF,
    CommandError,
    DeviceState,
    RecyGlideEmulator,
    apply_command,
    parse_command,
)
from coboguider.io.haptic import RecyGlide
from coboguider.io.haptic_protocol import FrameError, commands_for, decode_frame, encode_frame, expected_state
from coboguider.io.mocap import quaternion_multiply
from coboguider.state import Assessment, Level
from support import wait_for

WATCHDOG_S = 0.3
DEADLINE_S = 10.0
"""How long a test waits for a device or driver state that must come (a poll: it returns as soon
as the state is there, so a busy machine makes the test slower, never red)."""
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def assessment(level: Level, intensity: float = 0.6, direction=(0.0, -1.0, 0.0)) -> Assessment:
    empty = np.zeros((1, 1))
    return Assessment(
        t=0.0, level=level, reason="test", body="hand", link="forearm_link", distance=0.3,
        d_ps=0.2, d_ha=0.4, v_approach=0.1, direction=np.asarray(direction, dtype=float),
        intensity=intensity, distances=empty, d_ha_all=empty, v_approach_all=empty,
    )


def quat_about(axis, angle_rad: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.array([*(axis * math.sin(angle_rad / 2)), math.cos(angle_rad / 2)])


def rotate(q, v) -> np.ndarray:
    qv = quaternion_multiply(quaternion_multiply(q, [*v, 0.0]), [-q[0], -q[1], -q[2], q[3]])
    return qv[:3]


def renders(bracelet, cue: HapticCue) -> bool:
    return bracelet.state.wire() == expected_state(commands_for(cue))


# --------------------------------------------------------------------------- mapping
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
    with caplog.at_level(logging.WARNING, logger="coboguider.haptics"):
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
    with caplog.at_level(logging.WARNING, logger="coboguider.haptics"):
        cue = cue_for(assessment(Level.WARN, 0.4, direction=(0.0, -1.0, 0.0)), orientation)
    assert cue == HapticCue(left=0.4, right=0.4, position=0.0, force=0.4)
    assert ("unusable" in caplog.text) == (orientation is not None)


def test_unusable_direction_drives_both_motors():
    for direction in [(0.0, 0.0, 0.0), (np.nan, 1.0, 0.0)]:
        cue = cue_for(assessment(Level.WARN, 0.4, direction=direction), IDENTITY)
        assert cue.left == cue.right == 0.4


unit_quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: np.asarray(q) / np.linalg.norm(q))
unit_vectors = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
    lambda v: np.linalg.norm(v) > 0.1).map(lambda v: np.asarray(v) / np.linalg.norm(v))


@settings(max_examples=200, deadline=None)
@given(unit_quaternions, unit_quaternions, unit_vectors, st.floats(0, 1))
def test_cue_is_frame_invariant_and_bounded(q_forearm, q_world, direction, intensity):
    """Turning the whole scene (forearm and threat) by any rotation changes nothing."""
    cue = cue_for(assessment(Level.WARN, intensity, direction), q_forearm)
    turned = cue_for(assessment(Level.WARN, intensity, rotate(q_world, direction)),
                     quaternion_multiply(q_world, q_forearm))
    for a, b in [(cue.left, turned.left), (cue.right, turned.right), (cue.position, turned.position)]:
        assert a == pytest.approx(b, abs=1e-9)
    assert 0.0 <= cue.left <= 1.0 and 0.0 <= cue.right <= 1.0 and -1.0 <= cue.position <= 1.0
    assert max(cue.left, cue.right) == pytest.approx(intensity)


# --------------------------------------------------------------------------- protocol
def test_frame_round_trip_and_rejections():
    frame = encode_frame("C 12 -0.250 0.800")
    assert frame == b"$C 12 -0.250 0.800*42\n"  # the example in docs/haptic-protocol.md
    assert decode_frame(frame[:-1]) == "C 12 -0.250 0.800"
    corrupted = frame[:-1].replace(b"0.800", b"0.900")
    for line, reason in [
        (corrupted, "checksum"),
        (b"C 12 -0.250 0.800*00", "framing"),
        (frame[:-1] + b"\r", "framing"),
        (b"$" + b"H 1" * 30 + b"*00", "length"),
        (b"$H $1*00", "framing"),
    ]:
        with pytest.raises(FrameError) as err:
            decode_frame(line)
        assert err.value.reason == reason


cues = st.builds(
    HapticCue,
    left=st.floats(-0.5, 1.5), right=st.floats(-0.5, 1.5),
    position=st.floats(-2.0, 2.0), force=st.floats(-0.5, 1.5), stop=st.booleans(),
)
states = st.sampled_from([STATE_OFF, DeviceState("STOP", 0.0, 1.0, 1.0, 1.0),
                          DeviceState("CUE", -0.5, 0.2, 0.1, 0.9)])


@settings(max_examples=300, deadline=None)
@given(cues, states)
def test_driver_commands_render_the_expected_state_on_the_device(cue, state):
    """The driver's expectation and the device's command semantics agree, from any state."""
    for seq, body in enumerate(commands_for(cue)):
        name, _, args = body.partition(" ")
        state = apply_command(state, parse_command(f"{name} {seq}" + (f" {args}" if args else "")))
    assert state.wire() == expected_state(commands_for(cue))


@pytest.mark.parametrize("body, reason", [
    ("X 1", "unknown-command"), ("C 1 0.5 0.500", "number"), ("C 1 1.500 0.000", "range"),
    ("V 2 0.100", "arity"), ("H 70000", "seq"), ("H 01", "seq"), ("H  1", "syntax"),
    ("H 1 0.000", "arity"), ("V 3 0.100 -0.100", "range"), ("C 4 1e-1 0.000", "number"),
])
def test_device_rejects_malformed_commands(body, reason):
    with pytest.raises(CommandError) as err:
        parse_command(body)
    assert err.value.reason == reason


# --------------------------------------------------------------------------- the device on a pty
# Every device-side test runs twice: against the Python emulator and against the bracelet
# firmware's own protocol core (firmware/bracelet, built for this host, serving a pty). Tests of
# misbehaving devices (fault = "deaf" / "err") need the emulator and say so.
EMULATOR_ONLY = pytest.mark.parametrize("bracelet", ["emulator"], indirect=True)


@pytest.fixture(scope="session")
def firmware_host(tmp_path_factory) -> Path:
    """The firmware core's host program, built once per session."""
    return build_firmware_host(tmp_path_factory.mktemp("bracelet-build"))


@pytest.fixture(params=["emulator", "firmware"])
def bracelet(request, tmp_path):
    if request.param == "emulator":
        device = RecyGlideEmulator(tmp_path / "recyglide", watchdog_s=WATCHDOG_S, log_path=tmp_path / "rx.jsonl")
    else:
        device = FirmwareBracelet(request.getfixturevalue("firmware_host"), tmp_path / "recyglide",
                                  tmp_path / "rx.jsonl", watchdog_s=WATCHDOG_S)
    device.start()
    yield device
    device.stop()


@pytest.fixture
def raw_port(bracelet):
    port = serial.Serial(str(bracelet.link), 115200, timeout=0.5)
    yield port
    port.close()


def exchange(port: serial.Serial, line: bytes) -> str:
    port.write(line)
    reply = port.readline()
    assert reply.endswith(b"\n"), f"no reply to {line!r}"
    return decode_frame(reply[:-1])


def test_device_answers_malformed_lines_with_err(bracelet, raw_port, tmp_path):
    good = encode_frame("C 7 0.500 0.500")
    cases = [
        (b"C 1 0.000 0.000\n", "ERR - framing"),
        (good.replace(b"0.500 0.500", b"0.500 0.600"), "ERR - checksum"),
        (encode_frame("Z 2"), "ERR - unknown-command"),
        (encode_frame("C 3 0.5 0.500"), "ERR 3 number"),
        (encode_frame("C 4 1.500 0.000"), "ERR 4 range"),
        (encode_frame("V 5 0.100"), "ERR 5 arity"),
        (encode_frame("H 70000"), "ERR - seq"),
        (good[:-1] + b"\r\n", "ERR - framing"),
        (b"A" * 200 + b"\n", "ERR - length"),
    ]
    for line, reply in cases:
        assert exchange(raw_port, line) == reply
    assert bracelet.state == STATE_OFF, "a rejected command changed the outputs"
    assert exchange(raw_port, good) == "OK 7 CUE 0.500 0.500 0.000 0.000"
    assert exchange(raw_port, encode_frame("H 8")) == "OK 8 CUE 0.500 0.500 0.000 0.000"
    received = bracelet.received
    assert [r.reply.split(" ")[0] for r in received] == ["ERR"] * len(cases) + ["OK", "OK"]
    assert received[-2].command.values == (0.5, 0.5)
    logged = [json.loads(s) for s in (tmp_path / "rx.jsonl").read_text().splitlines()]
    assert [r["reply"] for r in logged if "line" in r] == [r.reply for r in received]


def test_device_watchdog_turns_off_without_valid_commands(bracelet, raw_port):
    assert exchange(raw_port, encode_frame("V 1 0.800 0.800")).startswith("OK 1 CUE")
    start = time.monotonic()
    raw_port.timeout = 0.05
    replies = []
    # Garbage keeps arriving but must not feed the watchdog.
    while bracelet.state.mode == "CUE" and time.monotonic() - start < 3 * WATCHDOG_S:
        raw_port.write(encode_frame("H 2").replace(b"H", b"Q"))
        replies.append(raw_port.readline())
    assert bracelet.state == STATE_OFF  # within 3 periods: a watchdog fed by the garbage never fires
    # On the device's own clock: not before one period after the last valid command.
    last_valid = max(r.t for r in bracelet.received if r.reply.startswith("OK"))
    fired = next(t for t, text in bracelet.events if text.startswith("watchdog"))
    assert fired - last_valid >= WATCHDOG_S - 1e-3
    raw_port.timeout = 0.2
    deadline = time.monotonic() + DEADLINE_S  # the device's event may still be on its way
    while not any(line.startswith(b"EVT WATCHDOG") for line in replies) and time.monotonic() < deadline:
        replies.append(raw_port.readline())
    replies += raw_port.readlines()
    bodies = [decode_frame(line[:-1]) for line in replies if line]
    assert set(bodies) == {"ERR - checksum", "EVT WATCHDOG"}
    assert bodies.count("EVT WATCHDOG") == 1
    assert any(text.startswith("watchdog") for _, text in bracelet.events)


@pytest.mark.parametrize("program", ["emulator", "firmware"])
def test_device_program_runs_standalone(program, request, tmp_path):
    link = tmp_path / "standalone"
    command = ([sys.executable, "-m", "coboguider.emulators.recyglide"] if program == "emulator"
               else [str(request.getfixturevalue("firmware_host"))])
    proc = subprocess.Popen([*command, "--link", str(link)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            cwd=Path(__file__).resolve().parents[1])
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/") and str(link.resolve()) == path
        with serial.Serial(str(link), 115200, timeout=1.0) as port:
            assert exchange(port, encode_frame("S 9")) == "OK 9 STOP 0.000 1.000 1.000 1.000"
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0
    assert not link.exists()


FIRMWARE_ONLY = pytest.mark.parametrize("bracelet", ["firmware"], indirect=True)
MOTOR_MIN_DUTY, MOTOR_MAX_DUTY = 60, 153  # firmware/bracelet/src/cues.h kDefaultActuators
SERVO_CENTRE_US, SERVO_HALF_TRAVEL_US, STOP_HALF_PERIOD_MS = 1500, 500, 100


@FIRMWARE_ONLY
def test_firmware_renders_cues_on_its_motors_and_servo(bracelet, raw_port):
    """The firmware's cue layer: graded PWM per motor, the servo at the contact position while it
    presses, centred otherwise; STOP pulses both motors at full duty, on and off every 100 ms."""
    def duty(intensity: float) -> int:
        return 0 if intensity <= 0 else MOTOR_MIN_DUTY + round((MOTOR_MAX_DUTY - MOTOR_MIN_DUTY) * intensity + 1e-9)

    for body in ["V 1 0.500 1.000", "C 2 -1.000 0.500", "V 3 0.002 0.000", "C 4 0.400 0.000"]:
        assert exchange(raw_port, encode_frame(body)).startswith(f"OK {body.split()[1]} ")
    outputs = [out for _, out in bracelet.outputs]
    assert outputs == [
        {"left_duty": duty(0.5), "right_duty": MOTOR_MAX_DUTY, "servo_us": SERVO_CENTRE_US},
        {"left_duty": duty(0.5), "right_duty": MOTOR_MAX_DUTY, "servo_us": SERVO_CENTRE_US - SERVO_HALF_TRAVEL_US},
        {"left_duty": MOTOR_MIN_DUTY, "right_duty": 0, "servo_us": SERVO_CENTRE_US - SERVO_HALF_TRAVEL_US},
        {"left_duty": MOTOR_MIN_DUTY, "right_duty": 0, "servo_us": SERVO_CENTRE_US},
    ]
    assert exchange(raw_port, encode_frame("S 5")).startswith("OK 5 STOP")
    start = time.monotonic()
    seq = 6
    while time.monotonic() - start < 4.5 * STOP_HALF_PERIOD_MS / 1000:  # heartbeats sample the pattern
        assert exchange(raw_port, encode_frame(f"H {seq}")).startswith(f"OK {seq} STOP")
        seq += 1
        time.sleep(0.013)
    (t_stop, on), *beats = [(t, out) for t, out in bracelet.outputs[4:]]
    assert on == {"left_duty": MOTOR_MAX_DUTY, "right_duty": MOTOR_MAX_DUTY, "servo_us": SERVO_CENTRE_US}
    phases = set()
    for t, out in beats:
        elapsed_ms = (t - t_stop) * 1000.0
        if not 3.0 < elapsed_ms % STOP_HALF_PERIOD_MS < STOP_HALF_PERIOD_MS - 3.0:
            continue  # too near a flank for the firmware's millisecond clock
        pulse_on = int(elapsed_ms // STOP_HALF_PERIOD_MS) % 2 == 0
        phases.add(pulse_on)
        expected = MOTOR_MAX_DUTY if pulse_on else 0
        assert (out["left_duty"], out["right_duty"]) == (expected, expected), (elapsed_ms, out)
    assert phases == {True, False}


# --------------------------------------------------------------------------- driver against the device
@pytest.fixture
def driver(bracelet):
    glide = RecyGlide(str(bracelet.link), reopen_initial_s=0.02, reopen_max_s=0.1)
    assert wait_for(lambda: glide.healthy, DEADLINE_S), glide.last_error
    yield glide
    glide.close()


def cue_commands(bracelet) -> list:
    return [r.command for r in bracelet.received if r.command is not None and r.command.name != "H"]


def test_cues_arrive_in_order(bracelet, driver):
    sent = [HapticCue(0.1 * i, 0.05 * i, -0.9 + 0.3 * i, 0.1 + 0.1 * i) for i in range(1, 7)]
    for cue in sent:
        driver.send(cue)
        assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S), bracelet.state
    positions = [c.values[0] for c in cue_commands(bracelet) if c.name == "C"]
    assert positions == pytest.approx([cue.position for cue in sent])
    seqs = [r.command.seq for r in bracelet.received if r.command is not None]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_newest_cue_wins_a_burst(bracelet, driver):
    n = 300
    burst = [HapticCue(0.5, 0.5, -1.0 + 2.0 * i / (n - 1), 0.5) for i in range(n)]
    for cue in burst:
        driver.send(cue)
    assert wait_for(lambda: renders(bracelet, burst[-1]), DEADLINE_S), bracelet.state
    stats = driver.stats()
    assert stats.cues_sent == n
    assert stats.cues_superseded + stats.cues_written + stats.cues_unchanged == n
    assert stats.cues_superseded >= n // 2, stats
    positions = [c.values[0] for c in cue_commands(bracelet) if c.name == "C"]
    assert positions == sorted(positions) and positions[-1] == 1.0
    assert len(positions) < n


def test_stop_pattern_arrives_and_off_clears_it(bracelet, driver):
    driver.send(HapticCue(0.3, 0.0, 0.6, 0.3))
    assert wait_for(lambda: bracelet.state.mode == "CUE", DEADLINE_S)
    driver.send(CUE_STOP)
    assert wait_for(lambda: bracelet.state.mode == "STOP", DEADLINE_S)
    assert bracelet.state.wire() == "STOP 0.000 1.000 1.000 1.000"
    assert cue_commands(bracelet)[-1].name == "S"
    driver.send(CUE_OFF)
    assert wait_for(lambda: bracelet.state == STATE_OFF, DEADLINE_S)
    assert cue_commands(bracelet)[-1].name == "O"


def test_heartbeat_keeps_the_device_on(bracelet, driver):
    cue = HapticCue(0.4, 0.4, 0.0, 0.4)
    driver.send(cue)
    assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S)
    start = time.monotonic()
    time.sleep(3 * WATCHDOG_S)
    assert renders(bracelet, cue)
    assert not any(text.startswith("watchdog") for _, text in bracelet.events)
    times = [r.t for r in bracelet.received if r.t >= start and r.command is not None]
    heartbeats = [r for r in bracelet.received if r.t >= start and r.command and r.command.name == "H"]
    # Without heartbeats the device would be off after one period; with them it stayed on for
    # three (above), every gap shorter than its watchdog. How many came depends on how often the
    # driver's thread ran: at least one per period is what keeps the device on.
    assert len(heartbeats) >= 3 and max(np.diff(times)) < WATCHDOG_S
    assert driver.healthy


@EMULATOR_ONLY
def test_silent_device_times_out_and_driver_restores_the_cue(bracelet, driver, caplog):
    cue = HapticCue(0.0, 0.7, -0.5, 0.7)
    driver.send(cue)
    assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S)
    bracelet.fault = "deaf"
    with caplog.at_level(logging.WARNING, logger="coboguider.io.haptic"):
        assert wait_for(lambda: not driver.healthy, DEADLINE_S)
        assert wait_for(lambda: bracelet.state == STATE_OFF, DEADLINE_S)  # device-side fail-safe
        assert wait_for(lambda: driver.stats().timeouts >= 3, DEADLINE_S)
    assert "no reply" in driver.last_error
    assert caplog.text.count("no reply") == 1, "one warning per silence, not one per heartbeat"
    bracelet.fault = None
    assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S), "driver did not re-send the cue"
    assert wait_for(lambda: driver.healthy, DEADLINE_S)
    assert driver.stats().resends >= 2  # once at connect, once after the device went off


@EMULATOR_ONLY
def test_err_replies_are_counted_and_make_the_driver_unhealthy(bracelet, driver, caplog):
    bracelet.fault = "err"
    with caplog.at_level(logging.WARNING, logger="coboguider.io.haptic"):
        assert wait_for(lambda: driver.stats().err_replies >= 2, DEADLINE_S)
        assert wait_for(lambda: not driver.healthy, DEADLINE_S)
    assert "device answered ERR" in caplog.text and "busy" in caplog.text
    bracelet.fault = None
    assert wait_for(lambda: driver.healthy, DEADLINE_S)


def test_device_disappears_and_returns(bracelet, driver):
    driver.send(HapticCue(0.2, 0.2, 0.0, 0.2))
    assert wait_for(lambda: bracelet.state.mode == "CUE", DEADLINE_S)
    bracelet.disappear()
    gone = time.perf_counter()
    assert wait_for(lambda: not driver.healthy, DEADLINE_S)
    unhealthy_after_s = time.perf_counter() - gone
    assert not driver.connected
    sent_before = driver.stats().cues_sent
    durations, results = [], []

    def send_while_gone():
        for i in range(2000):
            t0 = time.perf_counter()
            results.append(driver.send(HapticCue(0.9, 0.1, i / 2000.0, 0.9)))
            durations.append(time.perf_counter() - t0)

    # send() while the device is gone must not block: proved structurally, the 2000 calls all
    # return while the device is still gone (it comes back only after this thread has ended,
    # so a send() that waited for the port could not return). The deadline is seconds, about a
    # thousand times what the calls take, so only a real block misses it, never a busy machine.
    sender = threading.Thread(target=send_while_gone, daemon=True)
    sender.start()
    sender.join(timeout=10.0)
    assert not sender.is_alive(), "send() blocked while the device was gone"
    assert results == [False] * 2000  # none written: the port is gone
    last = HapticCue(0.9, 0.1, 0.75, 0.9)
    driver.send(last)
    stats = driver.stats()
    assert stats.cues_sent - sent_before == 2001
    assert wait_for(lambda: "cannot open port" in driver.last_error, DEADLINE_S)  # at least one failed reopen attempt
    bracelet.reappear()
    back = time.perf_counter()
    assert wait_for(lambda: driver.healthy, DEADLINE_S), driver.last_error
    reconnect_s = time.perf_counter() - back
    assert wait_for(lambda: renders(bracelet, last), DEADLINE_S), bracelet.state  # the newest cue, held meanwhile
    stats = driver.stats()
    assert stats.connects == 2 and stats.port_losses == 1
    print(f"\nunhealthy {unhealthy_after_s * 1e3:.2f} ms after the device vanished; "
          f"healthy {reconnect_s * 1e3:.1f} ms after it returned; send() while gone: "
          f"median {statistics.median(durations) * 1e6:.1f} us, max {max(durations) * 1e6:.1f} us")


@pytest.mark.parametrize("bad", [None, HapticCue(left="loud"), HapticCue(0.5, float("nan"), 0.0, 0.5)])
def test_malformed_cue_renders_the_stop_pattern(bracelet, driver, bad, caplog):
    with caplog.at_level(logging.ERROR, logger="coboguider.io.haptic"):
        driver.send(bad)
        assert wait_for(lambda: bracelet.state.mode == "STOP", DEADLINE_S)
    assert "STOP pattern" in caplog.text
    good = HapticCue(0.1, 0.2, 0.3, 0.4)
    driver.send(good)  # the writer thread survived
    assert wait_for(lambda: renders(bracelet, good), DEADLINE_S)


def test_close_turns_the_bracelet_off(bracelet):
    glide = RecyGlide(str(bracelet.link))
    glide.send(HapticCue(0.5, 0.5, 0.0, 0.5))
    assert wait_for(lambda: bracelet.state.mode == "CUE", DEADLINE_S)
    glide.close()  # waits (bounded) for the device to confirm "O"
    assert bracelet.state == STATE_OFF
    assert cue_commands(bracelet)[-1].name == "O"
    n = len(bracelet.received)
    glide.close()
    glide.send(CUE_STOP)  # after close: ignored, no exception, nothing written
    time.sleep(0.05)
    assert len(bracelet.received) == n and not glide.connected


def test_round_trip_numbers(bracelet, driver):
    n = 300
    end_to_end = []
    written_by_send = []
    for i in range(n):
        cue = HapticCue(0.5, 0.5, -1.0 + 2.0 * i / (n - 1), (i % 10) / 10 + 0.05)
        t0 = time.perf_counter()
        written_by_send.append(driver.send(cue))
        assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S, poll_s=2e-5)
        end_to_end.append(time.perf_counter() - t0)
        time.sleep(driver.min_interval_s)
    stats = driver.stats()
    assert stats.write_latency.n >= n and stats.round_trip.n >= 2 * n
    assert stats.err_replies == 0 and stats.bad_replies == 0
    # Every cue was written, none held back and superseded; cues due at once (min_interval_s
    # passed) are written by send() itself, in the caller's thread, before it returns (no
    # hand-over). The rare exception is load, not design: a cue that meets the rest of a partial
    # write, or a re-send the port thread just made, is finished by the port thread.
    assert stats.cues_written == n and stats.cues_superseded == 0
    assert sum(written_by_send) > 0.9 * n, ([i for i, w in enumerate(written_by_send) if not w], stats)
    # (The latencies are printed; sub-millisecond medians on an idle 2-core VM.)
    print(f"\nsend->written median {stats.write_latency.median_s * 1e6:.0f} us, "
          f"p99 {stats.write_latency.p99_s * 1e6:.0f} us; "
          f"written->reply median {stats.round_trip.median_s * 1e6:.0f} us, "
          f"p99 {stats.round_trip.p99_s * 1e6:.0f} us; "
          f"send->device state median {statistics.median(end_to_end) * 1e6:.0f} us, "
          f"p99 {np.percentile(end_to_end, 99) * 1e6:.0f} us")


def test_mode_changes_go_at_once_finer_updates_are_rate_limited(bracelet):
    # "At once" is told from "after min_interval_s" by a margin a busy machine cannot eat: the
    # interval is 5 s, a mode change must show within 2 s.
    glide = RecyGlide(str(bracelet.link), min_interval_s=5.0)
    try:
        assert wait_for(lambda: glide.healthy, DEADLINE_S), glide.last_error
        first, finer = HapticCue(0.3, 0.3, 0.0, 0.3), HapticCue(0.6, 0.6, 0.0, 0.6)
        origin = time.perf_counter()
        glide.send(first, origin_s=origin)  # OFF -> CUE: a warning starts
        assert wait_for(lambda: renders(bracelet, first), 2.0)
        glide.send(finer)  # same mode, finer intensity: waits for min_interval_s
        assert not wait_for(lambda: renders(bracelet, finer), 0.3)
        glide.send(CUE_STOP)  # CUE -> STOP: at once
        assert wait_for(lambda: bracelet.state.mode == "STOP", 2.0)
        stats = glide.stats()
        assert stats.onset_latency.n == 2 and stats.onset_latency.max_s < 2.0
        assert stats.origin_latency.n == 2 and stats.origin_latency.median_s >= 0.0
    finally:
        glide.close()
