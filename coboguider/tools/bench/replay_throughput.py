"""``coboguider bench --replay``: replay throughput and peak memory on simulated traces, each
run in a fresh process, against the C++ floor (the Pinocchio + coal calls alone) of the same run.

Throughput per core is samples per CPU second of the run's process (``time.process_time``: all
its threads), which a machine shared with other work slows less than it slows the wall clock;
the wall-clock rate is printed beside it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_REPLAY_RUN = """
import json, resource, sys, time
import numpy as np
from coboguider.config import CellConfig
from coboguider.kinematics.robot_models import load_robot
from coboguider.offline.replay import replay
load_robot(CellConfig().robot.model)  # start-up (imports, the robot model) is not counted
folder, mode = sys.argv[1], sys.argv[2]
t0, c0 = time.perf_counter(), time.process_time()
if mode == "floor":  # the C++ calls of the whole-arm query alone, on the same joint trace
    import pinocchio as pin
    from coboguider.io.traces import open_robot_trace
    from coboguider.kinematics.distances import WholeArmQuery
    query = WholeArmQuery(CellConfig().robot, (0.05,))
    centre = np.array([[-0.5, -0.2, 1.0]])
    q = np.concatenate([c[1] for c in open_robot_trace(folder + "/robot.csv").chunks()])
    t0, c0 = time.perf_counter(), time.process_time()
    for row in q:
        query.place_and_query(row, centre)
    samples = len(q)
elif mode == "core_floor":  # the compiled core's blocks alone, on the same joint trace
    from coboguider.io.traces import open_robot_trace
    from coboguider.kinematics.distances import WholeArmQuery
    query = WholeArmQuery(CellConfig().robot, (0.05,), compiled=True)
    chunks = [(c[1], c[2]) for c in open_robot_trace(folder + "/robot.csv").chunks()]
    t0, c0 = time.perf_counter(), time.process_time()
    for q, qd in chunks:
        query.compute_batch(q, qd, np.broadcast_to([[-0.5, -0.2, 1.0]], (len(q), 1, 3)))
    samples = sum(len(q) for q, _ in chunks)
else:
    s = replay(folder + "/robot.csv", folder + "/bodies.csv", CellConfig(), folder + "/out-" + mode,
               baseline=mode == "baseline")
    samples = s["time_base"]["samples"]
dt, cpu = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({"samples": samples, "seconds": dt, "cpu_seconds": cpu,
                  "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

_REPLAY_MODES = {
    "whole-arm": "whole_arm",
    "+ TCP-only baseline (default)": "baseline",
    "floor: pin + coal calls from Python": "floor",
    "C++ floor: the compiled core's blocks": "core_floor",
}
"""Rows of the replay benchmark: label -> mode of :data:`_REPLAY_RUN`."""


def write_long_trace(folder: str | Path, duration_s: float, rate_hz: float = 500.0) -> None:
    """A simulated part-supply recording (open loop) of ``duration_s`` (s) at ``rate_hz`` (Hz)."""
    from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
    from coboguider.sim import HandModel, RobotProgram

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    program = RobotProgram()
    hand = HandModel(program, seed=0, feedback="none")
    with RobotTraceWriter(folder / "robot.csv") as robot, BodyTraceWriter(folder / "bodies.csv") as bodies:
        for t in (np.arange(int(duration_s * rate_hz)) / rate_hz).tolist():
            q, qd = program.state(t)
            robot.write(t, q, qd)
            hand.follow_program(t, t)
            p, v = hand.state(t)
            bodies.write("hand", t, p, v)


def run_replay_bench(minutes: tuple[float, ...] = (1.0, 10.0), repeats: int = 3) -> str:
    """Replay throughput (samples per CPU second of the run's process: per core; the wall-clock
    rate beside it) and peak memory on simulated traces of several lengths (whole-arm, 1 body
    part), each run in a fresh process ``repeats`` times (the best and the median printed, the
    ratios of the best), with baselines from the same run: the TCP-only method replayed beside it
    (what ``coboguider replay`` does by default) and the floors, the Pinocchio + coal calls of the whole-arm query alone from Python
    and the compiled core's blocks, on the same joint trace (nothing read, assessed or written)."""
    from coboguider.kinematics.compiled import CORE, core_path_line

    modes = {label: mode for label, mode in _REPLAY_MODES.items() if mode != "core_floor" or CORE is not None}
    lines = [
        core_path_line(),
        f"{'trace':>8s}  {'run':38s} {'samples':>8s} {'samples/s':>10s} {'median':>8s} {'peak RSS MB':>12s}"
        f" {'wall samples/s':>15s}",
    ]
    load_before = os.getloadavg()[0]
    best: dict[tuple[float, str], dict[str, float]] = {}
    rates: dict[tuple[float, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for m in minutes:
            folder = f"{tmp}/{m:g}min"
            write_long_trace(folder, m * 60.0)
            for label, mode in modes.items():
                for _ in range(repeats):
                    out = subprocess.run(
                        [sys.executable, "-c", _REPLAY_RUN, folder, mode], capture_output=True, text=True, check=True
                    )
                    r = json.loads(out.stdout.strip().splitlines()[-1])
                    r["rate"] = r["samples"] / r["cpu_seconds"]
                    r["wall_rate"] = r["samples"] / r["seconds"]
                    rates.setdefault((m, mode), []).append(r["rate"])
                    if (m, mode) not in best or r["rate"] > best[m, mode]["rate"]:
                        best[m, mode] = r
                r = best[m, mode]
                lines.append(
                    f"{m:>4g} min  {label:38s} {r['samples']:>8d} {r['rate']:>10.0f}"
                    f" {float(np.median(rates[m, mode])):>8.0f} {r['max_rss_mb']:>12.0f} {r['wall_rate']:>15.0f}"
                )
    longest, shortest = max(minutes), min(minutes)
    whole, floor, both = (best[longest, mode] for mode in ("whole_arm", "floor", "baseline"))
    lines.append("")
    if (longest, "core_floor") in best:
        core = best[longest, "core_floor"]
        lines.append(f"whole-arm replay / compiled core floor ({longest:g} min): {whole['rate'] / core['rate']:.2f}x")
    lines += [
        f"whole-arm replay / pin + coal from Python ({longest:g} min): {whole['rate'] / floor['rate']:.2f}x",
        f"with the TCP-only baseline / without:            {both['rate'] / whole['rate']:.2f}x",
        f"peak RSS {longest:g} min / {shortest:g} min (whole-arm):          "
        f"{whole['max_rss_mb'] / best[shortest, 'whole_arm']['max_rss_mb']:.2f}x",
        "target: whole-arm, 1 body part >= 200,000 samples/s per core; memory flat with trace length",
        f"samples/s: per CPU second of the run's process (best of {repeats}; median: of the {repeats}); load average "
        f"{load_before:.1f} before, {os.getloadavg()[0]:.1f} after, {os.cpu_count()} CPUs",
    ]
    return "\n".join(lines)
