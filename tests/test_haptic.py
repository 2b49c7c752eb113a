"""The haptic bracelet device (the Python emulator and the bracelet firmware's own protocol core) on a
real pty. The cue mapping is tested in test_cues.py, the wire protocol's host side in
test_haptic_protocol.py, the driver in test_haptic_driver.py."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial
from bracelets import DEADLINE_S, FIRMWARE_ONLY, WATCHDOG_S

from coboguider.emulators.recyglide import STATE_LOST, STATE_OFF, CommandError, parse_command
from coboguider.io.haptic.protocol import decode_frame, encode_frame


# --------------------------------------------------------------------------- device commands
@pytest.mark.parametrize(
    "body, reason",
    [
        ("X 1", "unknown-command"),
        ("C 1 0.5 0.500", "number"),
        ("C 1 1.500 0.000", "range"),
        ("V 2 0.100", "arity"),
        ("H 70000", "seq"),
        ("H 01", "seq"),
        ("H  1", "syntax"),
        ("H 1 0.000", "arity"),
        ("V 3 0.100 -0.100", "range"),
        ("C 4 1e-1 0.000", "number"),
    ],
)
def test_device_rejects_malformed_commands(body, reason):
    with pytest.raises(CommandError) as err:
        parse_command(body)
    assert err.value.reason == reason


# --------------------------------------------------------------------------- the device on a pty
# Every device-side test runs twice: against the Python emulator and against the bracelet
# firmware's own protocol core (firmware/bracelet, built for this host, serving a pty). Tests of
# misbehaving devices (fault = "deaf" / "err") need the emulator and say so.


@pytest.fixture
def raw_port(bracelet):
    port = serial.Serial(str(bracelet.link), 115200, timeout=DEADLINE_S)  # a read returns at its newline
    yield port
    port.close()


def exchange(port: serial.Serial, line: bytes) -> str:
    """Write ``line``, read the device's reply (within DEADLINE_S, whatever shorter timeout a test
    set to collect replies: the device answers when it is scheduled, late on a busy machine)."""
    port.write(line)
    timeout, port.timeout = port.timeout, DEADLINE_S
    try:
        reply = port.readline()
    finally:
        port.timeout = timeout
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
    # Garbage keeps arriving but must not feed the watchdog. Sent for DEADLINE_S at most: a
    # watchdog fed by the garbage never fires; one that fires does so a period after the last
    # valid command (checked below on the device's clock), which a starved device may see late.
    while bracelet.state.mode == "CUE" and time.monotonic() - start < DEADLINE_S:
        raw_port.write(encode_frame("H 2").replace(b"H", b"Q"))
        replies.append(raw_port.readline())
    assert bracelet.state == STATE_LOST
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
    # heartbeats keep the "monitor lost" pattern (and report it); the next cue ends it
    assert exchange(raw_port, encode_frame("H 3")) == "OK 3 LOST 0.000 0.000 0.000 0.000"
    assert exchange(raw_port, encode_frame("V 4 0.000 0.300")) == "OK 4 CUE 0.000 0.000 0.000 0.300"


@pytest.mark.parametrize("program", ["emulator", "firmware"])
def test_device_program_runs_standalone(program, request, tmp_path):
    link = tmp_path / "standalone"
    command = (
        [sys.executable, "-m", "coboguider.emulators.recyglide"]
        if program == "emulator"
        else [str(request.getfixturevalue("firmware_host"))]
    )
    proc = subprocess.Popen(
        [*command, "--link", str(link)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/") and str(link.resolve()) == path
        with serial.Serial(str(link), 115200, timeout=DEADLINE_S) as port:
            assert exchange(port, encode_frame("S 9")) == "OK 9 STOP 0.000 1.000 1.000 1.000"
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0
    assert not link.exists()


MOTOR_MIN_DUTY, MOTOR_MAX_DUTY = 60, 153  # firmware/bracelet/src/cues.h kDefaultActuators
SERVO_CENTRE_US, SERVO_HALF_TRAVEL_US, STOP_HALF_PERIOD_MS = 1500, 500, 100
LOST_PULSE_MS, LOST_PERIOD_MS = 100, 1000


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

    def stop_phases() -> set[bool]:
        """The pulse phases (on / off) the heartbeats sampled so far, each sample checked."""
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
        return phases

    start = time.monotonic()
    seq = 6
    # heartbeats sample the pattern for 4.5 half periods, and on until both phases were sampled
    # (a starved test or device samples less often; the pattern goes on while STOP is held)
    while time.monotonic() - start < 4.5 * STOP_HALF_PERIOD_MS / 1000 or (
        time.monotonic() - start < DEADLINE_S and stop_phases() != {True, False}
    ):
        assert exchange(raw_port, encode_frame(f"H {seq}")).startswith(f"OK {seq} STOP")
        seq += 1
        time.sleep(0.013)
    assert stop_phases() == {True, False}


@FIRMWARE_ONLY
def test_firmware_plays_the_monitor_lost_pattern_when_its_host_goes_silent(bracelet, raw_port):
    """After the watchdog (no valid command for its period) both motors play a double pulse once a
    second (100 ms on, off, on, then off), not silence; heartbeats sample it and keep it."""
    assert exchange(raw_port, encode_frame("V 1 0.300 0.300")).startswith("OK 1 CUE")
    deadline = time.monotonic() + DEADLINE_S
    while bracelet.state.mode != "LOST" and time.monotonic() < deadline:
        time.sleep(0.01)
    lost_t = next(t for t, text in bracelet.events if text.startswith("watchdog"))
    assert decode_frame(raw_port.readline()[:-1]) == "EVT WATCHDOG"

    def lost_phases() -> set[int]:
        """The pattern's 100 ms phases the heartbeats sampled so far, each sample checked."""
        phases = set()
        for t, out in bracelet.outputs[1:]:
            elapsed_ms = (t - lost_t) * 1000.0
            if not 3.0 < elapsed_ms % LOST_PULSE_MS < LOST_PULSE_MS - 3.0:
                continue  # too near a flank for the firmware's millisecond clock
            phase = int(elapsed_ms % LOST_PERIOD_MS // LOST_PULSE_MS)
            expected = MOTOR_MAX_DUTY if phase in (0, 2) else 0
            phases.add(phase)
            assert (out["left_duty"], out["right_duty"]) == (expected, expected), (elapsed_ms, out)
        return phases

    seq = 2
    # 2.2 periods of heartbeats, and on until the phases below were sampled (a starved test or
    # device samples less often; the pattern repeats every second while heartbeats keep it)
    while time.monotonic() - lost_t < 2.2 * LOST_PERIOD_MS / 1000 or (
        time.monotonic() - lost_t < DEADLINE_S and not {0, 1, 2, 5} <= lost_phases()
    ):
        assert exchange(raw_port, encode_frame(f"H {seq}")).startswith(f"OK {seq} LOST")
        seq += 1
        time.sleep(0.013)
    assert {0, 1, 2, 5} <= lost_phases()  # both pulses, the gap between them and the pause were sampled
