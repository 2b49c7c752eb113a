"""The start-up check (coboguider.io.robot.probes) against the UR controller emulator: nothing is
sent to a controller that must not be used (a CB3 at 500 Hz, another model, an e-Series in local
control, RTDE inputs another client holds), and a link claims only the inputs it needs.
"""

from __future__ import annotations

import logging
import socket
import struct

from support import start_emulator, stop_emulator, wait_for
from ur_link_support import commands_received, dashboard, emulator, link_to  # noqa: F401 - a fixture

from coboguider.emulators.ur_controller.dashboard import LOCAL_REFUSAL
from coboguider.io.robot import URRobot
from coboguider.io.robot.probes import Expected, preflight, read_package
from coboguider.io.robot.ur_protocol import RTDE_PORT


def test_cb3_refuses_500_hz_and_the_link_says_so_in_one_line(caplog):
    host = "127.0.0.47"
    proc = start_emulator(host, "--model", "ur10")
    try:
        with socket.create_connection((host, RTDE_PORT), timeout=2.0) as sock:  # what the controller answers
            sock.sendall(
                struct.pack(">HBH", 5, ord("V"), 2) + struct.pack(">HBd", 3 + 8 + 8, ord("O"), 500.0) + b"actual_q"
            )
            version, setup = read_package(sock), read_package(sock)  # TCP: a reply may come in pieces
        assert version == struct.pack(">HB", 4, ord("V")) + b"\x01"
        assert setup[2] == ord("O") and setup[3] == 0  # recipe id 0: setup failed
        why = preflight(Expected(host, 500.0, "ur10", 1.0))
        assert why is not None and "\n" not in why
        assert "robot.frequency_hz = 500" in why and "CB-Series" in why and "125 Hz" in why
        with caplog.at_level(logging.ERROR, logger="coboguider.io.robot.ur_robot"):
            assert not URRobot(link_to(host, model="ur10", frequency_hz=500.0, reaction="safeguard_output")).connect()
        assert "125 Hz" in caplog.text
        assert preflight(Expected(host, 125.0, "ur10", 1.0)) is None
        assert commands_received(host) == 0
    finally:
        stop_emulator(proc)


def test_wrong_robot_model_is_refused_naming_both(emulator):
    why = preflight(Expected(emulator, 500.0, "ur10", 1.0))
    assert why == (
        "robot.model = ur10, but the controller at 127.0.0.42 is a ur10e "
        "(get robot model: UR10, URSoftware 5.11.1.108318 (Mar 22 2021))"
    )
    assert preflight(Expected(emulator, 500.0, "ur10e", 1.0)) is None
    assert dashboard(emulator, "get robot model") == "UR10"  # the series is in the software version


def test_an_e_series_in_local_control_is_refused_when_a_reaction_needs_the_dashboard():
    host = "127.0.0.147"
    proc = start_emulator(host, "--control", "local")
    try:
        assert dashboard(host, "pause") == LOCAL_REFUSAL  # as PolyScope 5 answers in local control
        why = preflight(Expected.of(link_to(host, reaction="safeguard_output", escalation=("pause",))))
        assert why is not None and "\n" not in why
        assert "robot reaction pause needs dashboard commands" in why and "Remote Control" in why
        assert preflight(Expected.of(link_to(host, reaction="safeguard_output"))) is None  # no dashboard
        dashboard(host, "emulator remote")  # the pendant switched to remote control
        assert preflight(Expected.of(link_to(host, reaction="pause"))) is None
        assert commands_received(host) == 1  # only the test's own pause
    finally:
        stop_emulator(proc)


def test_a_cb3_has_no_local_mode():
    host = "127.0.0.148"
    proc = start_emulator(host, "--model", "ur10")
    try:
        assert dashboard(host, "is in remote control").startswith("could not understand")
        assert preflight(Expected.of(link_to(host, model="ur10", reaction="pause"))) is None
    finally:
        stop_emulator(proc)


def test_an_input_a_fieldbus_holds_is_named_and_the_upper_registers_avoid_it(caplog):
    """A PLC over EtherNet/IP holds input register 20, which ur_rtde's RTDEIOInterface claims in its
    lower range: one line names the field, its likely owner and the setting; with the upper range
    the link connects. The emulator refuses the field as the controller does (IN_USE)."""
    import rtde_io

    host = "127.0.0.151"
    proc = start_emulator(host, "--fieldbus-inputs", "input_int_register_20")
    try:
        why = preflight(Expected.of(link_to(host, reaction="safeguard_output")))
        assert why is not None and "\n" not in why
        assert "RTDE input input_int_register_20 is in use" in why and "robot.upper_range_registers = true" in why
        try:
            rtde_io.RTDEIOInterface(host)
            raise AssertionError("ur_rtde started on a field in use")
        except RuntimeError as exc:
            assert "already in use" in str(exc)  # what ur_rtde itself says, without the field
        with caplog.at_level(logging.ERROR, logger="coboguider.io.robot.ur_robot"):
            assert not URRobot(link_to(host, reaction="safeguard_output")).connect()
        assert "input_int_register_20" in caplog.text
        link = link_to(host, reaction="safeguard_output", upper_range_registers=True)
        assert preflight(Expected.of(link)) is None
        with URRobot(link) as robot:
            assert robot.connect()
            assert robot.release()  # the output goes high and reads back high
            # CoboGuider holds the outputs now: a second client is refused them, named
            other = preflight(Expected.of(link))
            assert other is not None and "RTDE input standard_digital_output_mask is in use" in other
            assert "another RTDE client" in other
    finally:
        stop_emulator(proc)


def test_a_link_claims_only_the_inputs_its_reactions_need():
    """A pause-only link without the slider opens no RTDEIOInterface: the cell's other clients keep
    the outputs and the slider."""
    import rtde_io

    host = "127.0.0.152"
    proc = start_emulator(host)
    try:
        assert Expected.of(link_to(host, reaction="pause")).input_fields == ()
        with URRobot(link_to(host, reaction="pause")) as robot:
            assert robot.connect()
            other = rtde_io.RTDEIOInterface(host)  # a PLC's or a ROS driver's: not refused
            try:
                assert other.setStandardDigitalOut(5, True)
                assert wait_for(lambda: robot.status().output_high(5), 5.0)
            finally:
                other.disconnect()
        assert Expected.of(link_to(host, reaction="pause", speed_slider=True)).input_fields
    finally:
        stop_emulator(proc)
