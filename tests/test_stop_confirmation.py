"""Stops confirmed on the controller's own state and watched for the whole STOP; releases in the
order the robot can follow (coboguider.live.reactions with coboguider.io.robot.stop_evidence).

The production path: RobotReactions on a RobotLinkProcess (the real ur_rtde client in its child
process) against the UR controller emulator, whose default is UR's: a manual Safeguard Reset.
The test plays the monitor: it sets the level and hands the reactions every robot sample. Each
emulator runs on its own loopback address, 127.0.0.142-.148.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import socket
import threading

import numpy as np
from support import EMULATOR_COMMAND_S, start_emulator, stop_emulator, wait_for
from ur_link_support import dashboard, emulator_status

from coboguider.config import CellConfig
from coboguider.core.state import Level
from coboguider.io.robot.link_config import URLinkConfig
from coboguider.io.robot.link_process import RobotLinkProcess
from coboguider.io.robot.ur_protocol import SCRIPT_PORT
from coboguider.live.reactions import COMMANDS_FILE, RobotReactions
from coboguider.tools.bench.stop_time import sweep_program

Q0 = (-0.019, -1.351, 1.867, -2.087, -1.571, -1.589)
DEADLINE_S = 20.0
"""How long a test waits for a state that must come (a poll: it returns as soon as it holds)."""


def still_program(path):
    np.savetxt(path, [[0.0, *Q0], [1.0, *Q0]], delimiter=",", header="t,q0,q1,q2,q3,q4,q5", comments="")
    return path


class Driven:
    """RobotReactions on a robot link to ``host``, the level set by the test, fed every sample."""

    def __init__(self, host: str, folder, auto_resume: bool = False, **robot):
        base = CellConfig()
        self.config = dataclasses.replace(base, robot=dataclasses.replace(base.robot, host=host, **robot))
        self.folder = folder
        self.link = RobotLinkProcess(URLinkConfig.of(self.config))
        # a loaded machine can start the link child after connect()'s budget: it goes on connecting
        assert self.link.connect() or wait_for(self.link.is_alive, DEADLINE_S, 0.05)
        self.reactions = RobotReactions(self.link, self.config, auto_resume=auto_resume, folder=folder)
        self.level = Level.STOP
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._feed, daemon=True)
        self._thread.start()

    def _feed(self) -> None:
        while not self._stop.is_set():
            self.reactions.update(self.level, True, self.link.wait(0.02))

    def rows(self) -> list[dict]:
        with open(self.folder / COMMANDS_FILE, newline="") as f:
            return [r for r in csv.DictReader(f) if r["note"] != "monitor ending"]

    def kinds(self) -> list[tuple[str, str]]:
        return [(r["kind"], r["mode"]) for r in self.rows() if r["kind"] != "slider"]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.reactions.close()
        self.link.close()


def in_order(items: list, wanted: list) -> bool:
    """``wanted`` appears in ``items`` in this order (other items between: a busy machine can make a
    command late, and the policy then sends it again)."""
    rest = iter(items)
    return all(any(item == w for item in rest) for w in wanted)


def wait_rows(driven: Driven, predicate) -> list[dict]:
    assert wait_for(lambda: predicate(driven.rows()), DEADLINE_S, 0.05), driven.kinds()
    return driven.rows()


def test_a_dwelling_robot_is_not_confirmed_by_an_output_that_is_not_wired(tmp_path, caplog):
    """At rest at the STOP onset (a wait in the program), the output not wired to the safeguard
    input: rest alone would confirm at once; the controller says safety NORMAL, so the stop is
    retried, escalated to a pause and confirmed only once the program reads back PAUSED."""
    host = "127.0.0.142"
    proc = start_emulator(host, "--trajectory", str(still_program(tmp_path / "still.csv")))
    try:
        driven = Driven(host, tmp_path, reaction="safeguard_output", escalation=("pause",), stopping_time_s=0.3)
        try:
            with caplog.at_level(logging.WARNING, logger="coboguider.live.reactions"):
                rows = wait_rows(driven, lambda rows: any(r["kind"] == "confirmed" for r in rows))
        finally:
            driven.close()
    finally:
        stop_emulator(proc)
    kinds = driven.kinds()
    first_confirmed = kinds.index(("confirmed", "pause"))
    assert kinds[:3] == [("stop", "safeguard_output"), ("stop", "safeguard_output"), ("stop", "pause")]
    # confirmed only after the pause (a busy machine may make the first pause late: then it is sent again)
    assert set(kinds[2:first_confirmed]) == {("stop", "pause")}
    retry = rows[1]
    assert "reads back low" in retry["note"] and "wired to a Safeguard Stop input" in retry["note"]
    assert retry["safety_mode"] == "1" and int(retry["output_bits"]) & 1 == 0  # output 0 low (1: the heartbeat wave)
    confirmed = next(r for r in rows if r["kind"] == "confirmed")
    assert confirmed["runtime_state"] == "4"  # PAUSED, as read back
    assert "wired to a Safeguard Stop input" in caplog.text


def test_an_output_the_cells_program_writes_is_named_and_the_stop_escalates(tmp_path, caplog):
    """The cell's program sets the same output high (and it is not wired): CoboGuider's low output
    reads back high, which is a reason in the log and in robot_commands.csv."""
    host = "127.0.0.143"
    program = sweep_program(tmp_path / "sweep.csv", Q0)
    proc = start_emulator(host, "--trajectory", str(program), "--program-writes-output", "0")
    try:
        driven = Driven(host, tmp_path, reaction="safeguard_output", escalation=("pause",), stopping_time_s=0.5)
        try:
            with caplog.at_level(logging.WARNING, logger="coboguider.live.reactions"):
                wait_rows(driven, lambda rows: any(r["kind"] == "confirmed" for r in rows))
        finally:
            driven.close()
    finally:
        stop_emulator(proc)
    notes = [r["note"] for r in driven.rows() if r["kind"] == "stop" and r["mode"] == "safeguard_output"][1:]
    assert any("digital output 0 reads back high" in n and "another writer" in n for n in notes), notes
    assert "reads back high" in caplog.text
    assert [k for k in driven.kinds() if k[0] == "confirmed"] == [("confirmed", "pause")]


def test_motion_after_confirmation_sends_the_stop_again(tmp_path):
    """Confirmed PAUSED; the operator presses play: the motion is seen, recorded as lost, the pause
    is sent again and confirmed afresh."""
    host = "127.0.0.144"
    proc = start_emulator(host, "--trajectory", str(sweep_program(tmp_path / "sweep.csv", Q0)))
    try:
        driven = Driven(host, tmp_path, reaction="pause", escalation=(), stop_retries=2)
        try:
            wait_rows(driven, lambda rows: any(r["kind"] == "confirmed" for r in rows))
            assert dashboard(host, "play") == "Starting program"
            rows = wait_rows(driven, lambda rows: [r["kind"] for r in rows].count("confirmed") == 2)
            assert dashboard(host, "programState") == "PAUSED cell.urp"
        finally:
            driven.close()
    finally:
        stop_emulator(proc)
    kinds = [k for k, _ in driven.kinds()]
    assert kinds[0] == "stop" and in_order(kinds, ["confirmed", "lost", "stop", "confirmed"]), kinds
    lost = next(r for r in rows if r["kind"] == "lost")
    assert "joint speed" in lost["note"] or "not PAUSED" in lost["note"]


def test_an_output_raised_by_another_program_while_stopped_is_driven_low_again(tmp_path):
    """Confirmed by the safeguard stop; a secondary program raises the output (manual reset: the
    robot stays stopped, but one press of the reset would start it): the output reading back high
    is a lost stop, and the output is driven low again. (Output 1 is the heartbeat's wave.)"""
    host = "127.0.0.145"
    program = sweep_program(tmp_path / "sweep.csv", Q0)
    proc = start_emulator(host, "--trajectory", str(program), "--safeguard-output", "2")
    try:
        driven = Driven(host, tmp_path, reaction="safeguard_output", escalation=(), safeguard_output=2)
        try:
            wait_rows(driven, lambda rows: any(r["kind"] == "confirmed" for r in rows))
            with socket.create_connection((host, SCRIPT_PORT), timeout=EMULATOR_COMMAND_S) as sock:
                sock.sendall(b"sec lamp():\n  set_standard_digital_out(2, True)\nend\n")
            rows = wait_rows(driven, lambda rows: [r["kind"] for r in rows].count("confirmed") == 2)
            assert int(emulator_status(host, "outputs")) & 0b100 == 0  # low again
        finally:
            driven.close()
    finally:
        stop_emulator(proc)
    lost = next(r for r in rows if r["kind"] == "lost")
    assert "digital output 2 reads back high" in lost["note"]
    kinds = [k for k, _ in driven.kinds()]
    assert kinds[0] == "stop" and in_order(kinds, ["confirmed", "lost", "stop", "confirmed"]), kinds


def test_release_raises_the_output_first_waits_for_the_manual_reset_then_plays(tmp_path):
    """The monitor's fail-safe STOP at start-up (the output is low from power-up), escalated to a
    pause, is released in the order the robot can follow: the output high, then, once the
    Safeguard Reset is pressed (safety NORMAL), play; the play that found the reset not pressed is
    recorded as not done and retried."""
    host = "127.0.0.146"
    program = sweep_program(tmp_path / "sweep.csv", Q0)
    proc = start_emulator(host, "--trajectory", str(program), "--safeguard-output", "0")
    try:
        driven = Driven(
            host,
            tmp_path,
            auto_resume=True,
            reaction="safeguard_output",
            escalation=("pause",),
            stop_retries=0,
            stopping_time_s=0.05,  # escalates to the pause before the safeguard stop is held
        )
        try:
            wait_rows(driven, lambda rows: ("stop", "pause") in [(r["kind"], r["mode"]) for r in rows])
            assert wait_for(lambda: dashboard(host, "programState") == "PAUSED cell.urp", DEADLINE_S, 0.05)
            driven.level = Level.CLEAR
            wait_rows(driven, lambda rows: any(r["kind"] == "release" and r["mode"] == "pause" for r in rows))
            assert int(emulator_status(host, "outputs")) & 1  # the output is high
            assert dashboard(host, "programState") == "PAUSED cell.urp"  # the reset is not pressed yet
            dashboard(host, "emulator reset")
            rows = wait_rows(
                driven,
                lambda rows: any(r["kind"] == "release" and r["mode"] == "pause" and r["sent"] == "1" for r in rows),
            )
            assert wait_for(lambda: dashboard(host, "programState") == "PLAYING cell.urp", DEADLINE_S, 0.05)
        finally:
            driven.close()
    finally:
        stop_emulator(proc)
    releases = [(r["mode"], r["sent"], r["note"]) for r in rows if r["kind"] == "release"]
    assert releases[0][:2] == ("safeguard_output", "1") and releases[1][:2] == ("pause", "0")
    assert releases[-1][:2] == ("pause", "1") and "retry" in releases[-1][2]
    assert all(mode == "pause" for mode, _, _ in releases[1:])  # the output was raised once
