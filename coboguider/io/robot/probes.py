"""Plain-socket questions to a UR controller, each with a deadline, and the start-up check.

ur_rtde's constructors hold the GIL and have no timeout, so before them the controller is
asked in plain Python (socket timeouts): the RTDE protocol and controller version (30004),
the dashboard (29999: ``PolyscopeVersion``, ``get robot model``), the script port (30003).
Nothing here changes the robot's state: these are questions only.

:func:`preflight` refuses, in one line naming the setting, what would harm the cell or
cannot work: an RTDE rate the controller does not offer (a CB-Series controller, software 3.x,
runs RTDE at 125 Hz at most), a robot model that is not the configured one, an e-Series in
local control when a reaction needs the dashboard, and an RTDE input field ur_rtde's
``RTDEIOInterface`` would claim that another client or a fieldbus already holds (ur_rtde would
refuse to start; CoboGuider names the field and its likely owner). A UR's
``get robot model`` names the model without its series (``UR10`` for a UR10 and a UR10e); the
series follows from the software version (3.x CB-Series, 5.x e-Series), as in the Universal
Robots Client Library's ``robotSeriesFromTypeAndVersion``.
"""

from __future__ import annotations

import re
import socket
import struct
from dataclasses import dataclass

from coboguider.io.robot.link_config import DASHBOARD_REACTIONS, URLinkConfig
from coboguider.io.robot.ur_protocol import (
    DASHBOARD_PORT,
    HEADER,
    MAX_RTDE_HZ,
    MSG_CONTROL_VERSION,
    MSG_PROTOCOL_VERSION,
    MSG_SETUP_INPUTS,
    RTDE_PORT,
    RTDE_PROTOCOL_VERSION,
    SCRIPT_PORT,
    pack_message,
)

CB3_MAX_RTDE_HZ = MAX_RTDE_HZ[3]
"""Highest RTDE output rate of a CB-Series controller, Hz."""


def _deadline_socket(host: str, port: int, deadline_s: float) -> socket.socket:
    sock = socket.create_connection((host, port), timeout=deadline_s)
    sock.settimeout(deadline_s)
    return sock


def _recv_exact(sock: socket.socket, n: int) -> bytes | None:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            return None
        data += chunk
    return data


def read_package(sock: socket.socket) -> bytes | None:
    """One whole RTDE package from a TCP stream (its size header included; a reply may arrive in
    pieces), or None if the peer closed the connection first."""
    header = _recv_exact(sock, HEADER.size)
    if header is None:
        return None
    rest = _recv_exact(sock, max(0, HEADER.unpack(header)[0] - HEADER.size))
    return None if rest is None else header + rest


def rtde_controller_version(host: str, deadline_s: float) -> tuple[tuple[int, ...] | None, str | None]:
    """Ask ``host``:30004 for RTDE protocol 2, then the controller version.

    Returns ``(version, None)`` (major, minor, bugfix, build) or ``(None, why not)``.
    """
    try:
        with _deadline_socket(host, RTDE_PORT, deadline_s) as sock:
            sock.sendall(pack_message(MSG_PROTOCOL_VERSION, struct.pack(">H", RTDE_PROTOCOL_VERSION)))
            reply = read_package(sock)
            if reply is None:
                return None, "RTDE peer closed the connection during the version request"
            if len(reply) != 4 or reply[2] != MSG_PROTOCOL_VERSION or reply[3] != 1:
                return None, f"RTDE peer refused protocol version {RTDE_PROTOCOL_VERSION} (reply {reply!r})"
            sock.sendall(pack_message(MSG_CONTROL_VERSION))
            reply = read_package(sock)
            if reply is None or len(reply) < 19 or reply[2] != MSG_CONTROL_VERSION:
                return None, f"RTDE peer gave no controller version (reply {reply!r})"
            return struct.unpack(">IIII", reply[3:19]), None
    except OSError as exc:
        return None, f"RTDE version request to {host}:{RTDE_PORT} failed: {exc or type(exc).__name__}"


def probe_rtde(host: str, deadline_s: float) -> str | None:
    """None if ``host``:30004 speaks RTDE protocol 2 and tells its version, else why not."""
    return rtde_controller_version(host, deadline_s)[1]


def dashboard_command(host: str, command: str, deadline_s: float) -> str:
    """Send one dashboard command (port 29999) and return its answer line.

    Raises:
        OSError: no answer within ``deadline_s``, or the connection failed.
    """
    with _deadline_socket(host, DASHBOARD_PORT, deadline_s) as sock:
        f = sock.makefile("rwb", buffering=0)
        f.readline()
        f.write(command.encode() + b"\n")
        return f.readline().decode(errors="replace").strip()


def probe_dashboard(host: str, deadline_s: float) -> str | None:
    """Read the dashboard welcome and ask ``PolyscopeVersion``; None if answered, else why not."""
    try:
        version = dashboard_command(host, "PolyscopeVersion", deadline_s)
    except OSError as exc:
        return f"dashboard {host}:{DASHBOARD_PORT} did not answer: {exc or type(exc).__name__}"
    return None if version else "dashboard gave no PolyscopeVersion"


def probe_script_port(host: str, deadline_s: float) -> str | None:
    """TCP connect to the script port 30003; None if it accepts, else why not."""
    try:
        with _deadline_socket(host, SCRIPT_PORT, deadline_s):
            return None
    except OSError as exc:
        return f"script port {host}:{SCRIPT_PORT} refused: {exc or type(exc).__name__}"


def robot_model(host: str, deadline_s: float) -> tuple[str | None, str]:
    """The controller's robot model as CoboGuider names it (``"ur10"``, ``"ur10e"``...) and the
    dashboard's own words for it; ``(None, why not)`` when the dashboard cannot tell."""
    try:
        model = dashboard_command(host, "get robot model", deadline_s)
        version = dashboard_command(host, "PolyscopeVersion", deadline_s)
    except OSError as exc:
        return None, f"dashboard {host}:{DASHBOARD_PORT} did not answer: {exc or type(exc).__name__}"
    major = re.match(r"URSoftware (\d+)\.", version)
    if not re.fullmatch(r"UR\d+", model) or major is None:
        return None, f"dashboard answered get robot model {model!r}, PolyscopeVersion {version!r}"
    series = "e" if int(major.group(1)) >= 5 else ""
    return model.lower() + series, f"get robot model: {model}, {version}"


@dataclass(frozen=True)
class Expected:
    """What the configuration expects of the controller.

    Attributes:
        host: controller address.
        frequency_hz: RTDE rate asked for, Hz (-1: ur_rtde's default for the controller).
        model: configured robot model (``"ur10"``, ``"ur10e"``), None: not checked.
        deadline_s: deadline of each question, s.
        dashboard_reaction: a configured reaction acting through the dashboard (named in the
            refusal), empty: none does.
        input_fields: the RTDE input fields the link will claim (empty: none).
    """

    host: str
    frequency_hz: float
    model: str | None
    deadline_s: float
    dashboard_reaction: str = ""
    input_fields: tuple[str, ...] = ()

    @classmethod
    def of(cls, link: URLinkConfig) -> Expected:
        """What a robot link's settings expect."""
        dashboard = next((m for m in link.modes if m in DASHBOARD_REACTIONS), "")
        fields = io_interface_fields(link.robot.upper_range_registers) if link.uses_io else ()
        return cls(
            link.robot.host, link.robot.rtde_frequency_hz, link.robot.model, link.connect_deadline_s, dashboard, fields
        )


def io_interface_fields(upper_range_registers: bool) -> tuple[str, ...]:
    """The RTDE input fields ur_rtde 1.6's ``RTDEIOInterface`` claims (its 16 input recipes):
    the standard, tool and configurable digital outputs, the speed slider, the analog outputs and
    input registers 18-23 (42-47 with ``use_upper_range_registers``)."""
    base = 24 if upper_range_registers else 0
    return (
        "standard_digital_output_mask",
        "standard_digital_output",
        "tool_digital_output_mask",
        "tool_digital_output",
        "speed_slider_mask",
        "speed_slider_fraction",
        "standard_analog_output_mask",
        "standard_analog_output_type",
        "standard_analog_output_0",
        "standard_analog_output_1",
        "configurable_digital_output_mask",
        "configurable_digital_output",
        *(f"input_int_register_{base + i}" for i in range(18, 24)),
        *(f"input_double_register_{base + i}" for i in range(18, 23)),
    )


def likely_owner(field: str) -> str:
    """Who on a UR cell most likely holds RTDE input field ``field``, and what to do about it."""
    register = re.fullmatch(r"input_(?:int|double|bit)_register_(\d+)", field)
    if register and int(register.group(1)) < 24:
        return (
            "a fieldbus adapter (EtherNet/IP, PROFINET, Modbus: a PLC) or another ur_rtde program; UR's RTDE "
            "guide leaves registers 24-47 to RTDE clients: set robot.upper_range_registers = true"
        )
    if register:
        return "another RTDE client using the upper registers (a second ur_rtde program, a ROS driver)"
    return (
        "another RTDE client (a ROS driver, a second CoboGuider) or a fieldbus adapter writing it; stop it, or "
        "choose reactions that need no RTDEIOInterface (pause)"
    )


def input_conflict(host: str, fields: tuple[str, ...], deadline_s: float) -> str | None:
    """Ask ``host``:30004 for one input recipe of ``fields`` and disconnect (no data is sent): None
    when the controller would give them, else one line naming the field in use (RTDE guide: it
    answers ``IN_USE`` for a field another client or a fieldbus holds) and its likely owner."""
    try:
        with _deadline_socket(host, RTDE_PORT, deadline_s) as sock:
            sock.sendall(pack_message(MSG_PROTOCOL_VERSION, struct.pack(">H", RTDE_PROTOCOL_VERSION)))
            if read_package(sock) is None:
                return "RTDE peer closed the connection during the version request"
            sock.sendall(pack_message(MSG_SETUP_INPUTS, ",".join(fields).encode()))
            reply = read_package(sock)
    except OSError as exc:
        return f"RTDE input check at {host}:{RTDE_PORT} failed: {exc or type(exc).__name__}"
    if reply is None or len(reply) < 4 or reply[2] != MSG_SETUP_INPUTS:
        return f"RTDE peer gave no input recipe answer (reply {reply!r})"
    types = reply[4:].decode(errors="replace").split(",")
    for field, kind in zip(fields, types):
        if kind == "IN_USE":
            return (
                f"RTDE input {field} is in use on the controller at {host}, and ur_rtde's RTDEIOInterface claims it: "
                f"likely {likely_owner(field)}"
            )
    if reply[3] == 0:
        return f"the controller at {host} refused the RTDEIOInterface input fields (types {','.join(types)})"
    return None


def remote_control_refusal(host: str, reaction: str, deadline_s: float) -> str | None:
    """Why an e-Series controller cannot take ``reaction``'s dashboard commands, or None.

    PolyScope 5 (from 5.6) refuses every state-changing dashboard command while the robot is in
    *local control* ("Command is not allowed due to safety reasons..."); ``is in remote control``
    says which (a controller before 5.6 does not understand it: it has no local mode)."""
    try:
        answer = dashboard_command(host, "is in remote control", deadline_s).strip().lower()
    except OSError as exc:
        return f"dashboard {host}:{DASHBOARD_PORT} did not answer is in remote control: {exc or type(exc).__name__}"
    if answer == "false":
        return (
            f"robot reaction {reaction} needs dashboard commands, but the e-Series controller at {host} is in local "
            f"control: enable Settings > System > Remote Control on the teach pendant and switch the robot to Remote "
            f"Control (the profile icon, top right)"
        )
    return None


def preflight(expected: Expected) -> str | None:
    """None when the controller is the configured one and offers the configured RTDE rate, else
    one line saying what differs and which setting to change. Asks questions only."""
    if expected.model is not None:
        model, words = robot_model(expected.host, expected.deadline_s)
        if model is None:
            return f"cannot check robot.model = {expected.model}: {words}"
        if model != expected.model:
            return f"robot.model = {expected.model}, but the controller at {expected.host} is a {model} ({words})"
    version, why = rtde_controller_version(expected.host, expected.deadline_s)
    if version is None:
        return why
    if version[0] <= 3 and expected.frequency_hz > CB3_MAX_RTDE_HZ:
        return (
            f"robot.frequency_hz = {expected.frequency_hz:g}: the controller at {expected.host} runs software "
            f"{'.'.join(map(str, version[:3]))} (CB-Series), whose RTDE runs at most {CB3_MAX_RTDE_HZ:g} Hz"
        )
    if version[0] >= 5 and expected.dashboard_reaction:
        why = remote_control_refusal(expected.host, expected.dashboard_reaction, expected.deadline_s)
        if why:
            return why
    if expected.input_fields:
        return input_conflict(expected.host, expected.input_fields, expected.deadline_s)
    return None
