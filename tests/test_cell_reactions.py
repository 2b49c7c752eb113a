"""The live monitor beside the cell's own program: each reaction mode through a CLEAR -> WARN ->
STOP -> CLEAR episode, stop escalation, and the start-up refusals.

Emulated cell (coboguider.tools.demo.EmulatedCell) with the real ur_rtde client; the emulated
controller plays the cell's program (a slow base sweep that keeps the arm's shape) and reports
its program counter on ``emulator status``. The hand follows the moving elbow: 0.45 m above it
is WARN (constant HAD 0.6 m), 0.16 m above it is inside the PSD (STOP). Loopback addresses
127.0.0.91-.99 are this file's.
"""

from __future__ import annotations

import csv
import re
import socket
import threading
import time

import numpy as np
import pinocchio as pin
import pytest
from support import EMULATOR_COMMAND_S, wait_for
from test_live import FAR, Q_STILL, Hand, Running, cell

from coboguider.cli import main as cli_main
from coboguider.config import DEFAULT_CONFIG_PATH
from coboguider.core.state import Level
from coboguider.io.robot.probes import dashboard_command
from coboguider.kinematics.robot_models import load_robot
from coboguider.live.reactions import COMMANDS_FILE
from coboguider.tools.bench.stop_time import sweep_program
from coboguider.tools.demo import EmulatedCell, start_robot_emulator


def sweep_trajectory(path):
    """The cell's program (bench.stop_time.sweep_program): the base joint sweeps +-0.3 rad at a constant
    0.15 rad/s (a triangle: no slow turning point looks like a stop), the rest holds Q_STILL."""
    return sweep_program(path, Q_STILL)


def status(host: str) -> dict[str, str]:
    """The emulated controller's ``emulator status`` as a dict of its fields."""
    return dict(re.findall(r"(\w+)=(\S+)", dashboard_command(host, "emulator status", EMULATOR_COMMAND_S)))


POLL_S = 0.05
DEADLINE_S = 15.0
"""How long a test waits for a condition that must come (a poll: it returns as soon as it holds;
a loaded machine makes it later, a reaction that never comes fails it)."""
"""Polling period of the dashboard questions, s (each costs the emulated controller a thread)."""


class Watch:
    """Polls the controller during an episode, on one dashboard connection: program state and
    counter, slider, with the monitor's level."""

    def __init__(self, emulated: EmulatedCell, run: Running):
        self.emulated, self.run, self.rows = emulated, run, []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        # the emulator answers when it is scheduled: seconds on a loaded machine (a timeout here
        # would end the watch, and the episode's checks would see no rows)
        with socket.create_connection((self.emulated.config.robot.host, 29999), timeout=EMULATOR_COMMAND_S) as sock:
            f = sock.makefile("rwb", buffering=0)
            f.readline()

            def ask(command: str) -> str:
                f.write(command.encode() + b"\n")
                return f.readline().decode().strip()

            while not self._stop.wait(POLL_S):
                level = self.run.level
                s = dict(re.findall(r"(\w+)=(\S+)", ask("emulator status")))
                self.rows.append((time.monotonic(), level, ask("programState"), float(s["tau"]), float(s["slider"])))

    def stop(self) -> list:
        self._stop.set()
        self._thread.join(2 * EMULATOR_COMMAND_S)  # its question in flight is answered first
        return self.rows


def commands(folder) -> list[dict]:
    with open(folder / COMMANDS_FILE, newline="") as f:
        return list(csv.DictReader(f))


def episode(tmp_path, host: str, reaction: str, **robot):
    """Run CLEAR -> WARN -> STOP -> CLEAR with the program running; what was seen."""
    config = cell(
        host,
        robot={
            "reaction": reaction,
            "escalation": (),
            "speed_scaling": True,
            "warn_speed_fraction": 0.3,
            "stopping_time_s": 1.0,  # the emulated UR10 brakes for 0.5 s (UR's stopping data), then rest
            **robot,
        },
        safety={"fixed_d_ha_m": 0.6},
    )
    hand = Hand()
    model, _, _ = load_robot(config.robot.model)
    data = model.createData()
    with (
        EmulatedCell(
            tmp_path / "rec", config, motion=hand, trajectory=sweep_trajectory(tmp_path / "sweep.csv")
        ) as emulated,
        Running(emulated) as run,
    ):
        loop = emulated.loop

        def above_elbow(height_m):
            def position():
                pin.forwardKinematics(model, data, loop.robot.q)
                return data.oMi[3].translation + np.array([0.0, 0.0, height_m])

            return position

        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        assert wait_for(lambda: float(status(host)["tau"]) > 0.3, DEADLINE_S, POLL_S)  # the cell's program runs
        watch = Watch(emulated, run)
        time.sleep(0.3)
        hand.follow = above_elbow(0.45)
        assert wait_for(lambda: run.level == Level.WARN, DEADLINE_S)
        time.sleep(0.6)
        hand.follow = above_elbow(0.16)
        assert wait_for(lambda: run.level == Level.STOP, DEADLINE_S)
        stop_t = time.monotonic()
        time.sleep(1.2)
        hand.follow = None
        hand.position = FAR
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        clear_t = time.monotonic()
        assert wait_for(lambda: float(status(host)["slider"]) == 1.0, DEADLINE_S, POLL_S)  # once CLEAR has held 0.5 s
        time.sleep(1.0)
        rows = watch.stop()
        episodes = [e for e in emulated.cell.reactions.episodes if e.onset_t <= stop_t][-1:]  # the STOP in force
        episodes += [e for e in emulated.cell.reactions.episodes if e.onset_t > stop_t]
    return [r for r in rows if r[0] >= clear_t], rows, episodes, commands(tmp_path / "rec")


def check_program_kept_running(rows):
    """The program was never stopped or restarted: always the cell's program, never STOPPED, its
    counter never went back; it advanced after the episode."""
    assert all(r[2].endswith("cell.urp") and not r[2].startswith("STOPPED") for r in rows), {r[2] for r in rows}
    taus = [r[3] for r in rows]
    assert all(b >= a for a, b in zip(taus, taus[1:])), "the program counter went back"
    assert taus[-1] > taus[0]


SLIDER_BOUND_S = 0.2
"""WARN or STOP seen by the watch -> the controller's slider at most the WARN value (an idle machine)."""
BLOCK_S = 2.0
"""How far past ``SLIDER_BOUND_S`` the slider may come down before the test fails: a busy machine
delays the reactions thread, the link child and the watch's own polls by tens to hundreds of ms; a
slider command that waits for a reply timeout, or never goes, takes seconds."""


def check_slider_never_above_warn(rows, cmds, warn=0.3):
    """While WARN or STOP: no slider command above the WARN value was sent; the controller's slider
    came down to at most the WARN value (within ``SLIDER_BOUND_S``, printed; fails only ``BLOCK_S``
    past it) and, once there, did not rise above it while the level held."""
    assert all(
        float(c["value"]) <= warn + 1e-9 for c in cmds if c["kind"] == "slider" and c["level"] in ("WARN", "STOP")
    )
    assert any(r[4] <= warn + 1e-9 for r in rows if r[1] in (Level.WARN, Level.STOP)), "the slider never came down"
    since, last, down, slowest = None, None, False, 0.0
    for t, level, _, _, slider in rows:
        if level in (Level.WARN, Level.STOP):
            if last not in (Level.WARN, Level.STOP):
                since, down = t, False
            if slider <= warn + 1e-9:
                down = True
            else:
                assert not down, ("the slider rose above WARN while the level held", level, slider)
                slowest = max(slowest, t - since)
                assert t - since <= SLIDER_BOUND_S + BLOCK_S, (level, slider, t - since)
        last = level
    late = "  LATE (busy machine?)" if slowest > SLIDER_BOUND_S else ""
    print(
        f"\n  slider above WARN at most {slowest * 1e3:.0f} ms into WARN/STOP (bound {SLIDER_BOUND_S * 1e3:.0f} ms){late}"
    )


def check_at_rest_in_time(episodes, stopping_time_s=1.0):
    """The STOP of the episode (in force when the hand inside the PSD was seen as STOP) was
    confirmed: the robot at rest within the configured confirmation time (the emulated
    controller's stopping time from UR's data, 0.5 s, plus the link's reaction)."""
    stop = episodes[0]
    assert stop.command_t is not None and stop.at_rest_t is not None
    assert stop.at_rest_t - stop.onset_t <= stopping_time_s
    print(
        f"\n  STOP onset -> command accepted {1e3 * (stop.command_t - stop.onset_t):.1f} ms, "
        f"-> at rest {1e3 * (stop.at_rest_t - stop.onset_t):.0f} ms ({', '.join(stop.modes)})"
    )


def test_safeguard_output_episode(tmp_path):
    _, rows, episodes, cmds = episode(tmp_path, "127.0.0.91", "safeguard_output")
    check_program_kept_running(rows)
    check_slider_never_above_warn(rows, cmds)
    check_at_rest_in_time(episodes)
    stopped = [r for r in rows if r[1] == Level.STOP]
    assert stopped and all(r[2] == "PLAYING cell.urp" for r in stopped)  # held by the safety system, not paused
    assert [c["mode"] for c in cmds if c["kind"] == "release"][-1] == "safeguard_output"


def test_pause_episode(tmp_path):
    after, rows, episodes, cmds = episode(tmp_path, "127.0.0.92", "pause")
    check_program_kept_running(rows)
    check_slider_never_above_warn(rows, cmds)
    check_at_rest_in_time(episodes)
    assert any(r[2] == "PAUSED cell.urp" for r in rows if r[1] == Level.STOP)
    assert any(r[2] == "PLAYING cell.urp" for r in after)  # play sent: the program paused by us continues


def test_slider_episode(tmp_path):
    _, rows, episodes, cmds = episode(tmp_path, "127.0.0.93", "slider")
    check_program_kept_running(rows)
    check_slider_never_above_warn(rows, cmds)
    check_at_rest_in_time(episodes)  # 1 % of a 0.15 rad/s sweep is below the rest speed
    assert min(r[4] for r in rows if r[1] == Level.STOP) == pytest.approx(0.01)


def test_observe_episode_sends_nothing_and_records_what_it_would_have_sent(tmp_path):
    _, rows, episodes, cmds = episode(tmp_path, "127.0.0.94", "observe")
    check_program_kept_running(rows)
    assert all(r[4] == 1.0 for r in rows)  # no slider sent
    assert {c["kind"] for c in cmds} >= {"stop", "slider"} and all(c["sent"] == "" for c in cmds)
    moving = [r[3] for r in rows if r[1] == Level.STOP]
    assert moving[-1] > moving[0]  # the robot was never stopped


def test_ignored_stop_is_retried_then_escalated(tmp_path):
    """The safeguard output is configured but not wired (the controller ignores it): the stop is
    retried after the stopping time, then escalated to a dashboard pause, which stops the robot."""
    config = cell(
        "127.0.0.95",
        robot={"reaction": "safeguard_output", "escalation": ("pause",), "stopping_time_s": 0.5, "stop_retries": 1},
    )
    hand = Hand()
    with (
        EmulatedCell(
            tmp_path / "rec",
            config,
            motion=hand,
            trajectory=sweep_trajectory(tmp_path / "sweep.csv"),
            emulator_options=["--model", "ur10e"],
        ) as emulated,
        Running(emulated) as run,
    ):
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        assert wait_for(lambda: float(status("127.0.0.95")["tau"]) > 0.3, DEADLINE_S, POLL_S)
        model, _, _ = load_robot(config.robot.model)
        data = model.createData()

        def near_elbow():
            pin.forwardKinematics(model, data, emulated.loop.robot.q)
            return data.oMi[3].translation + np.array([0.0, 0.0, 0.16])

        hand.follow = near_elbow
        inside_t = time.monotonic()
        assert wait_for(lambda: run.level == Level.STOP, DEADLINE_S)
        reactions = emulated.cell.reactions
        assert wait_for(
            lambda: any(e.onset_t >= inside_t and e.at_rest_t for e in reactions.episodes), DEADLINE_S, POLL_S
        )
        assert dashboard_command("127.0.0.95", "programState", EMULATOR_COMMAND_S) == "PAUSED cell.urp"
        episodes = [e for e in reactions.episodes if e.onset_t >= inside_t]
    rows = [
        c
        for c in commands(tmp_path / "rec")
        if c["kind"] in ("stop", "confirmed", "unconfirmed")
        and float(c["t_s"]) >= episodes[0].onset_t
        and c["note"] != "monitor ending"
    ]
    steps = [(c["kind"], c["mode"], float(c["since_onset_s"])) for c in rows]
    print("\n  " + "; ".join(f"{k} {m} at {t * 1e3:.0f} ms" for k, m, t in steps))
    assert [(k, m) for k, m, _ in steps][:4] == [
        ("stop", "safeguard_output"),
        ("stop", "safeguard_output"),
        ("stop", "pause"),
        ("confirmed", "pause"),
    ]
    assert steps[1][2] >= 0.5 and steps[2][2] - steps[1][2] >= 0.5  # each attempt waited the stopping time
    assert episodes[0].at_rest_t is not None and episodes[0].modes == ("safeguard_output", "pause")


@pytest.mark.parametrize(
    "model, reaction, message, options",
    [
        (
            "ur10e",
            "stop_j",
            "robot reaction stop_j needs ur_rtde's control script, and uploading it stops the program",
            [],
        ),
        (
            "ur10",
            "safeguard_output",
            "robot.model = ur10e, but the controller at 127.0.0.96 is a ur10 (get robot model: UR10",
            [],
        ),
        (  # the shipped escalation is a dashboard pause
            "ur10e",
            "safeguard_output",
            "robot reaction pause needs dashboard commands, but the e-Series controller at 127.0.0.96 is in local",
            ["--control", "local"],
        ),
        (
            "ur10e",
            "safeguard_output",
            "RTDE input speed_slider_mask is in use on the controller at 127.0.0.96",
            ["--fieldbus-inputs", "speed_slider_mask,speed_slider_fraction"],
        ),
    ],
)
def test_refused_start_up_says_why_in_one_line_and_sends_nothing(tmp_path, capsys, model, reaction, message, options):
    """A script reaction on a cell program without the URCap, a controller of another model (a
    CB3 at 500 Hz is refused the same way: tests/test_probes.py), an e-Series in local control
    for the shipped escalation, the slider held by a PLC."""
    host = "127.0.0.96"
    proc = start_robot_emulator(
        sweep_trajectory(tmp_path / "sweep.csv"), host, tmp_path / "emulator.log", extra=["--model", model, *options]
    )
    try:
        cfg = tmp_path / "cell.toml"
        cfg.write_text(
            DEFAULT_CONFIG_PATH.read_text()
            .replace('host = "127.0.0.1"', f'host = "{host}"')
            .replace('reaction = "safeguard_output"', f'reaction = "{reaction}"')
        )
        assert cli_main(["run", "--config", str(cfg), "--out", str(tmp_path / "rec"), "--duration", "1"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
        s = status(host)
        assert s["commands"] == "0" and s["script"] == "False" and s["program"] == "2"  # nothing sent, still playing
    finally:
        proc.terminate()
        proc.wait(5.0)
