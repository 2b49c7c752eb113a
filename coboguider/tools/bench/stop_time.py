"""``coboguider bench --live`` (second table): STOP onset -> stop command accepted, and -> robot
at rest, per reaction on the emulated cell, against the robot link's status round trip."""

from __future__ import annotations

import dataclasses
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from coboguider.config import Reaction
from coboguider.core.latency import LatencySummary
from coboguider.core.stopping import PROGRAM_STOP_DECEL_RAD_S2
from coboguider.kinematics.robot_models import load_robot
from coboguider.live import LiveLoop
from coboguider.tools.demo import EmulatedCell, demo_config

STOP_BENCH_MODES: tuple[Reaction, ...] = ("safeguard_output", "pause", "slider")
"""Reactions timed by :func:`run_stop_bench` (those that leave the cell's program in charge)."""


def sweep_program(path: str | Path, q0: Sequence[float], amplitude_rad: float = 0.3, period_s: float = 8.0) -> Path:
    """A program (CSV ``t,q0..q5``) that sweeps the base joint +-``amplitude_rad`` around ``q0``
    (rad) at the constant speed ``4 amplitude / period`` (rad/s): a triangle, whose turns are
    no slow-down that could pass for a stop."""
    t = np.linspace(0.0, period_s, 5)
    q = np.tile(np.asarray(q0, dtype=float), (len(t), 1))
    q[:, 0] += amplitude_rad * np.array([0.0, 1.0, 0.0, -1.0, 0.0])
    np.savetxt(path, np.column_stack([t, q]), delimiter=",", header="t,q0,q1,q2,q3,q4,q5", comments="")
    return Path(path)


def _stop_run(mode: Reaction, episodes: int, host: str, inside_s: float = 1.5, outside_s: float = 2.5) -> dict:
    """``episodes`` STOP episodes of one reaction on the emulated cell (a hand entering the PSD
    above the moving elbow, then leaving); each episode's times and the link round trip."""
    q0 = (-0.019, -1.351, 1.867, -2.087, -1.571, -1.589)
    base = demo_config(host)
    config = dataclasses.replace(base, robot=dataclasses.replace(base.robot, reaction=mode, escalation=()))
    model, _, _ = load_robot(config.robot.model)
    data = model.createData()
    box: dict[str, LiveLoop] = {}
    done = threading.Event()
    period_s = inside_s + outside_s

    def hand(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        loop = box.get("loop")
        if loop is None or loop.robot is None or t_s < 3.0 or (t_s - 3.0) % period_s > inside_s:
            return np.array([-1.2, 1.0, 1.2]), np.zeros(3)
        pin.forwardKinematics(model, data, loop.robot.q)
        return data.oMi[3].translation + np.array([0.0, 0.0, 0.16]), np.zeros(3)

    with tempfile.TemporaryDirectory() as tmp:
        with EmulatedCell(f"{tmp}/rec", config, motion=hand, trajectory=sweep_program(f"{tmp}/sweep.csv", q0)) as em:
            box["loop"] = em.loop
            cell = em.cell
            threading.Timer(3.0 + episodes * period_s, cell.stop).start()
            round_trips: list[float] = []

            def ask() -> None:
                while not done.is_set():
                    t0 = time.monotonic()
                    cell.robot.status()
                    round_trips.append(time.monotonic() - t0)
                    time.sleep(0.05)

            asker = threading.Thread(target=ask, daemon=True)
            asker.start()
            cell.run(3.0 + episodes * period_s + 5.0)
            done.set()
            asker.join(1.0)
            timed = [e for e in cell.reactions.episodes if e.onset_t > em.t0 + 2.5]
    command = [e.command_t - e.onset_t for e in timed if e.command_t is not None]
    rest = [e.at_rest_t - e.onset_t for e in timed if e.command_t is not None and e.at_rest_t is not None]
    return {
        "command": LatencySummary.of(command).as_us(),
        "rest": LatencySummary.of(rest).as_us(),
        "unconfirmed": len(command) - len(rest),
        "episodes": len(command),
        "round_trip": LatencySummary.of(round_trips).as_us(),
    }


def run_stop_bench(episodes: int = 10, host: str = "127.0.0.1") -> str:
    """STOP onset (the monitor's first STOP assessment) -> stop command accepted by the
    controller, and -> robot at rest (the first robot sample below the rest speed), per reaction,
    on the emulated cell whose program sweeps the base at 0.15 rad/s. Baseline in the same run:
    a status request's round trip through the robot link (parent -> child -> reply)."""
    runs = {mode: _stop_run(mode, episodes, host) for mode in STOP_BENCH_MODES}
    ms = 1e-3
    lines = [
        f"STOP onset -> stop command accepted / -> robot at rest (emulated), {episodes} episodes per reaction; "
        "median / p99 ms (n)"
    ]
    for mode, r in runs.items():
        c, s, b = r["command"], r["rest"], r["round_trip"]
        lines.append(
            f"  {mode:18s} command {c['median_us'] * ms:6.1f} / {c['p99_us'] * ms:6.1f} ({c['n']})   "
            f"at rest {s['median_us'] * ms:6.0f} / {s['p99_us'] * ms:6.0f} ({s['n']}, "
            f"{r['unconfirmed']} unconfirmed)   link round trip {b['median_us'] * ms:.1f} / "
            f"{b['p99_us'] * ms:.1f} ms: command p99 {c['p99_us'] / b['p99_us']:.1f}x"
        )
    lines.append(
        "at rest includes the controller's own braking (emulated): a safety stop takes UR's stopping time "
        "for the cell's TCP speed limit and payload (UR10 CB3 manual 1.6.2, coboguider/core/stopping.py), "
        f"a pause {PROGRAM_STOP_DECEL_RAD_S2:g} rad/s^2, the slider to 1 % of the program's speed"
    )
    return "\n".join(lines)
