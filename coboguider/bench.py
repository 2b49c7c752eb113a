"""``coboguider bench``: the monitor's cost per step, with the baselines measured in the same run.

All variants run on the same random samples (configurations, joint velocities, hand
positions and velocities in the UR10's workspace). Prints median and p99 per step in µs and
the ratios to the baselines: the paper's TCP-only step, the bare ``pin.computeDistances``
call (the C++ floor) and pybullet's distance-only query (when pybullet is installed).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from coboguider.config import BodyPart, CellConfig, RobotConfig, ToolShape
from coboguider.kinematics.distances import WholeArmQuery
from coboguider.latency import LatencySummary
from coboguider.monitor import Monitor
from coboguider.state import BodyState, RobotState

BENCH_TOOL = ToolShape("cylinder", (0.04, 0.15), (0.0, 0.0, 0.075))
"""A gripper-sized tool, so the whole-arm case monitors 7 links + tool."""


@dataclass(frozen=True)
class Timing:
    """Per-call timings of one variant, µs."""

    name: str
    median_us: float
    p99_us: float


def time_calls(name: str, call: Callable[[int], object], n: int, repeats: int = 3) -> Timing:
    """Time ``call(i)`` for i in range(n), ``repeats`` times; keep the fastest round's stats (µs)."""
    best = None
    for _ in range(repeats):
        samples = np.empty(n)
        clock = time.perf_counter_ns
        for i in range(n):
            t0 = clock()
            call(i)
            samples[i] = clock() - t0
        summary = LatencySummary.of(samples * 1e-9)
        stats = (summary.median_s * 1e6, summary.p99_s * 1e6)
        best = stats if best is None or stats[0] < best[0] else best
    return Timing(name, *best)


def _samples(n: int, n_bodies: int, seed: int):
    """Random joint states and body parts in the workspace, every body outside every link."""
    rng = np.random.default_rng(seed)
    probe = WholeArmQuery(RobotConfig(tool=BENCH_TOOL), (0.05,) * n_bodies)
    q, qd, centres = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, n_bodies, 3))
    i = 0
    while i < n:
        q[i] = rng.uniform(-np.pi, np.pi, 6)
        centres[i] = rng.uniform([-1.2, -1.2, -0.2], [1.2, 1.2, 1.4], (n_bodies, 3))
        if probe.compute(q[i], np.zeros(6), centres[i]).distance.min() > 0.0:
            i += 1
    qd[:] = rng.uniform(-1.0, 1.0, (n, 6))
    velocities = rng.uniform(-0.5, 0.5, (n, n_bodies, 3))
    return q, qd, centres, velocities


def run_bench(n: int = 5000, seed: int = 0) -> list[Timing]:
    """Time every variant on the same ``n`` random samples (monitor logging muted)."""
    logging.getLogger("coboguider.monitor").setLevel(logging.ERROR)
    q, qd, centres, velocities = _samples(n, 4, seed)
    robot = [RobotState(0.0, q[i], qd[i]) for i in range(n)]
    names = ("hand", "forearm", "elbow", "head")
    bodies = [
        {b: BodyState(b, 0.0, centres[i, k], velocities[i, k]) for k, b in enumerate(names)} for i in range(n)
    ]
    one = CellConfig(robot=RobotConfig(tool=BENCH_TOOL))
    four = CellConfig(robot=RobotConfig(tool=BENCH_TOOL), bodies=tuple(BodyPart(b, 0.05, k) for k, b in enumerate(names)))
    tcp, whole, whole4 = Monitor(one.with_robot(tcp_only=True)), Monitor(one), Monitor(four)
    geo = whole.query
    timings = [
        time_calls("TCP-only step (paper)", lambda i: tcp.step(robot[i], bodies[i], 0.0), n),
        time_calls("whole-arm step, 1 body", lambda i: whole.step(robot[i], bodies[i], 0.0), n),
        time_calls("whole-arm step, 4 bodies", lambda i: whole4.step(robot[i], bodies[i], 0.0), n),
        time_calls("pin.computeDistances only", lambda i: pin.computeDistances(geo.geom_model, geo.geom_data), n),
    ]
    try:
        from coboguider.kinematics.pybullet_reference import PybulletReference
    except ImportError:
        return timings
    reference = PybulletReference(0.05)

    def pybullet_query(i: int) -> None:
        reference.set_state(q[i], centres[i, 0])
        reference.closest()

    timings.append(time_calls("pybullet getClosestPoints", pybullet_query, n))
    reference.close()
    return timings


def format_report(timings: list[Timing]) -> str:
    """A table of the timings and the ratios the targets are stated in."""
    by = {t.name: t for t in timings}
    lines = [f"{'variant':32s} {'median µs':>10s} {'p99 µs':>10s}"]
    lines += [f"{t.name:32s} {t.median_us:10.2f} {t.p99_us:10.2f}" for t in timings]
    whole, tcp = by["whole-arm step, 1 body"], by["TCP-only step (paper)"]
    lines.append("")
    lines.append(f"whole-arm / TCP-only (median):           {whole.median_us / tcp.median_us:6.2f}x")
    lines.append(
        f"whole-arm / bare computeDistances:       {whole.median_us / by['pin.computeDistances only'].median_us:6.2f}x"
    )
    lines.append(
        f"4 bodies / 1 body (target <= 3x):         {by['whole-arm step, 4 bodies'].median_us / whole.median_us:6.2f}x"
    )
    if "pybullet getClosestPoints" in by:
        ratio = whole.median_us / by["pybullet getClosestPoints"].median_us
        lines.append(f"whole-arm step / pybullet distances only: {ratio:6.2f}x (target <= 0.5x)")
    lines.append(f"whole-arm step targets: median <= 25 µs ({whole.median_us:.1f}), p99 <= 80 µs ({whole.p99_us:.1f})")
    return "\n".join(lines)


_REPLAY_RUN = """
import json, resource, sys, time
import numpy as np
from coboguider.config import CellConfig
from coboguider.kinematics.robot_models import load_robot
from coboguider.replay import replay
load_robot(CellConfig().robot.model)  # start-up (imports, the robot model) is not counted
folder, mode = sys.argv[1], sys.argv[2]
t0 = time.perf_counter()
if mode == "floor":  # the C++ calls of the whole-arm query alone, on the same joint trace
    import pinocchio as pin
    from coboguider.io.traces import open_robot_trace
    from coboguider.kinematics.distances import WholeArmQuery
    query = WholeArmQuery(CellConfig().robot, (0.05,))
    centre = np.array([[-0.5, -0.2, 1.0]])
    q = np.concatenate([c[1] for c in open_robot_trace(folder + "/robot.csv").chunks()])
    t0 = time.perf_counter()
    for row in q:
        query._place_and_query(row, centre)
    samples = len(q)
else:
    s = replay(folder + "/robot.csv", folder + "/bodies.csv", CellConfig(), folder + "/out-" + mode,
               baseline=mode == "baseline")
    samples = s["time_base"]["samples"]
dt = time.perf_counter() - t0
print(json.dumps({"samples": samples, "seconds": dt,
                  "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

_REPLAY_MODES = {
    "whole-arm": "whole_arm",
    "+ TCP-only baseline (default)": "baseline",
    "C++ floor: pin + coal calls only": "floor",
}
"""Rows of the replay benchmark: label -> mode of :data:`_REPLAY_RUN`."""


def write_long_trace(folder, duration_s: float, rate_hz: float = 500.0) -> None:
    """A simulated part-supply recording (open loop) of ``duration_s`` at ``rate_hz``."""
    from pathlib import Path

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
    """Replay throughput (samples/s, one process = one core) and peak memory on simulated traces
    of several lengths (whole-arm, 1 body part), each run in a fresh process ``repeats`` times
    (best kept), with two baselines from the same run: the TCP-only method replayed beside it
    (what ``coboguider replay`` does by default) and the floor, the Pinocchio + coal calls of
    the whole-arm query alone on the same joint trace (nothing read, assessed or written)."""
    import json
    import subprocess
    import sys
    import tempfile

    lines = [f"{'trace':>8s}  {'run':34s} {'samples':>8s} {'samples/s':>10s} {'peak RSS MB':>12s}"]
    best: dict[tuple[float, str], dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for m in minutes:
            folder = f"{tmp}/{m:g}min"
            write_long_trace(folder, m * 60.0)
            for label, mode in _REPLAY_MODES.items():
                for _ in range(repeats):
                    out = subprocess.run([sys.executable, "-c", _REPLAY_RUN, folder, mode],
                                         capture_output=True, text=True, check=True)
                    r = json.loads(out.stdout.strip().splitlines()[-1])
                    r["rate"] = r["samples"] / r["seconds"]
                    if (m, mode) not in best or r["rate"] > best[m, mode]["rate"]:
                        best[m, mode] = r
                r = best[m, mode]
                lines.append(f"{m:>4g} min  {label:34s} {r['samples']:>8d} {r['rate']:>10.0f} {r['max_rss_mb']:>12.0f}")
    longest, shortest = max(minutes), min(minutes)
    whole, floor, both = (best[longest, mode] for mode in ("whole_arm", "floor", "baseline"))
    lines += [
        "",
        f"whole-arm replay / C++ floor ({longest:g} min):        {whole['rate'] / floor['rate']:.2f}x",
        f"with the TCP-only baseline / without:            {both['rate'] / whole['rate']:.2f}x",
        f"peak RSS {longest:g} min / {shortest:g} min (whole-arm):          "
        f"{whole['max_rss_mb'] / best[shortest, 'whole_arm']['max_rss_mb']:.2f}x",
        "target: whole-arm, 1 body part >= 50,000 samples/s per core; memory flat with trace length",
    ]
    return "\n".join(lines)


def _live_run(duration_s: float, host: str, dedicated_cpu: int | None, signed: bool = True) -> dict:
    """One run of the emulated cell with a 2 kHz mocap sender; the loop's and the driver's
    latency statistics. ``dedicated_cpu``: the monitor's threads on that CPU with a polling loop,
    everything else (emulators, sender, robot link child) on the other CPUs. ``signed``: the
    sender signs with a throw-away key (else unsigned datagrams, ``allow_unsigned``)."""
    import dataclasses
    import os
    import subprocess
    import sys
    import tempfile
    import threading

    from coboguider.config import LiveConfig
    from coboguider.demo import EmulatedCell, demo_config
    from coboguider.processes import die_with_parent

    config = demo_config(host)
    if not signed:
        config = dataclasses.replace(config, mocap=dataclasses.replace(config.mocap, allow_unsigned=True))
    affinity = os.sched_getaffinity(0)
    if dedicated_cpu is not None:
        config = dataclasses.replace(config, live=LiveConfig(cpus=(dedicated_cpu,), busy_poll=True, rt_priority=0))
        os.sched_setaffinity(0, affinity - {dedicated_cpu})  # the processes started from here on
    try:
        with tempfile.TemporaryDirectory() as tmp:
            with EmulatedCell(f"{tmp}/rec", config, bracelet_process=True) as emulated:
                cell = emulated.cell
                sender = subprocess.Popen(
                    [sys.executable, "-m", "coboguider.emulators.mocap_sender", "--to",
                     "%s:%d" % cell.receiver.address, "--from", host, "--rate", "2000",
                     "--duration", str(duration_s + 1.0),
                     *(["--key-file", emulated.config.mocap.key_file] if signed else ["--unsigned"])],
                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, preexec_fn=die_with_parent)
                stop = threading.Timer(duration_s, cell.stop)
                stop.start()
                stats = cell.run(duration_s + 2.0)
                stop.cancel()
                sender.wait(timeout=60)  # a loaded machine starts the sender process late
                haptic, counters = cell.haptic.stats(), cell.receiver.counters()
    finally:
        os.sched_setaffinity(0, affinity)
    return {
        "datagram arrival -> cue written by its step": LatencySummary.of(stats.written_latencies_s["body"]).as_us(),
        "robot sample -> cue written by its step": LatencySummary.of(stats.written_latencies_s["robot"]).as_us(),
        "newest sample arrival -> step done (all steps)": LatencySummary.of(stats.latencies_s).as_us(),
        "datagram sent (sender clock) -> step done": LatencySummary.of(stats.sent_latencies_s).as_us(),
        **{name: lat.as_us() for name, lat in (("newest sample -> written, every written cue", haptic.origin_latency),
                                               ("baseline: driver send() -> written", haptic.write_latency))},
        "accepted": counters.get("accepted", 0), "taken": stats.body_samples, "steps": stats.steps,
        "newest_wins": stats.skipped_newest_wins, "robot_per_s": stats.robot_samples / duration_s,
        "samples": stats.body_samples + stats.robot_samples,
    }


def run_live_bench(duration_s: float = 20.0, host: str = "127.0.0.1") -> str:
    """Latency of the live loop on the emulated cell: mocap datagram arrival (the kernel's
    receive timestamp) -> haptic command written to the serial port, at 2 kHz mocap (a separate
    sender process, like the Unity bridge; the bracelet emulator in its own process too) with
    the robot streaming at 500 Hz. Two layouts of the same machine: every process on any CPU,
    and the monitor on a CPU of its own with a polling loop (``[live] cpus, busy_poll``; the
    emulated hardware on the others), when there are two CPUs or more; the shared layout also
    with unsigned datagrams (what signing costs end to end). Baselines in the same run: the
    bracelet driver's own send() -> written time (the serial path without the monitor), and the
    unsigned run."""
    import os

    cpus = sorted(os.sched_getaffinity(0))
    layouts = {"shared CPUs": None}
    if len(cpus) >= 2:
        layouts[f"monitor on CPU {cpus[-1]}, polling"] = cpus[-1]
    runs = {f"{name}, signed": _live_run(duration_s, host, cpu) for name, cpu in layouts.items()}
    runs["shared CPUs, unsigned"] = _live_run(duration_s, host, None, signed=False)
    names = list(runs)
    lines = [f"live loop on the emulated cell, {duration_s:.0f} s per layout, mocap 2 kHz from another process, "
             "robot 500 Hz; median / p99 µs (n)"]
    lines.append(f"{'path':48s}" + "".join(f" {name:>30s}" for name in names))
    paths = [k for k, v in runs[names[0]].items() if isinstance(v, dict)]
    for path in paths:
        cells = [f"{r[path]['median_us']:.0f} / {r[path]['p99_us']:.0f} ({r[path]['n']})" for r in runs.values()]
        lines.append(f"{path:48s}" + "".join(f" {c:>30s}" for c in cells))
    lines.append("")
    for name, r in runs.items():
        target, driver = r["datagram arrival -> cue written by its step"], r["baseline: driver send() -> written"]
        lines += [
            f"{name}: datagram arrival -> cue written p99 {target['p99_us']:.0f} µs (target <= 1000), "
            f"{target['p99_us'] / driver['p99_us']:.2f}x the driver-only p99; all steps p99 "
            f"{r['newest sample arrival -> step done (all steps)']['p99_us']:.0f} µs",
            f"  mocap accepted {r['accepted']}, taken and recorded by the loop {r['taken']} "
            f"({100.0 * r['taken'] / max(r['accepted'], 1):.1f} %); steps {r['steps']}, newest-wins: "
            f"{r['newest_wins']} samples assessed only through a newer one "
            f"({100.0 * r['newest_wins'] / max(r['samples'], 1):.1f} %); robot {r['robot_per_s']:.0f} samples/s of 500",
        ]
    signed, unsigned = runs["shared CPUs, signed"], runs["shared CPUs, unsigned"]
    for path in ("datagram arrival -> cue written by its step", "newest sample arrival -> step done (all steps)"):
        lines.append(f"signed / unsigned (shared CPUs), {path}: median "
                     f"{signed[path]['median_us'] / unsigned[path]['median_us']:.2f}x, "
                     f"p99 {signed[path]['p99_us'] / unsigned[path]['p99_us']:.2f}x")
    lines.append("finer cue updates are rate-limited to one per 10 ms by design (serial bandwidth): few cues are "
                 "written, so their p99 is near their maximum; run longer (--duration) for a steadier tail")
    return "\n".join(lines)


STOP_BENCH_MODES = ("safeguard_output", "pause", "slider")
"""Reactions timed by :func:`run_stop_bench` (those that leave the cell's program in charge)."""


def sweep_program(path, q0, amplitude_rad: float = 0.3, period_s: float = 8.0):
    """A program (CSV ``t,q0..q5``) that sweeps the base joint +-``amplitude_rad`` around ``q0``
    (rad) at the constant speed ``4 amplitude / period`` (rad/s): a triangle, whose turns are
    no slow-down that could pass for a stop."""
    import numpy as np

    t = np.linspace(0.0, period_s, 5)
    q = np.tile(np.asarray(q0, dtype=float), (len(t), 1))
    q[:, 0] += amplitude_rad * np.array([0.0, 1.0, 0.0, -1.0, 0.0])
    np.savetxt(path, np.column_stack([t, q]), delimiter=",", header="t,q0,q1,q2,q3,q4,q5", comments="")
    return path


def _stop_run(mode: str, episodes: int, host: str, inside_s: float = 1.5, outside_s: float = 2.5) -> dict:
    """``episodes`` STOP episodes of one reaction on the emulated cell (a hand entering the PSD
    above the moving elbow, then leaving); each episode's times and the link round trip."""
    import dataclasses
    import tempfile
    import threading
    import time

    import numpy as np
    import pinocchio as pin

    from coboguider.demo import EmulatedCell, demo_config
    from coboguider.kinematics.robot_models import load_robot

    q0 = (-0.019, -1.351, 1.867, -2.087, -1.571, -1.589)
    base = demo_config(host)
    config = dataclasses.replace(base, robot=dataclasses.replace(base.robot, reaction=mode, escalation=()))
    model, _, _ = load_robot(config.robot.model)
    data = model.createData()
    box: dict = {}
    period_s = inside_s + outside_s

    def hand(t_s: float):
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
            round_trips = []

            def ask():
                while not box.get("done"):
                    t0 = time.monotonic()
                    cell.robot.status()
                    round_trips.append(time.monotonic() - t0)
                    time.sleep(0.05)

            asker = threading.Thread(target=ask, daemon=True)
            asker.start()
            cell.run(3.0 + episodes * period_s + 5.0)
            box["done"] = True
            asker.join(1.0)
            timed = [e for e in cell.reactions.episodes if e.onset_t > em.t0 + 2.5 and e.command_t is not None]
    command = [e.command_t - e.onset_t for e in timed]
    rest = [e.at_rest_t - e.onset_t for e in timed if e.at_rest_t is not None]
    return {"command": LatencySummary.of(command).as_us(), "rest": LatencySummary.of(rest).as_us(),
            "unconfirmed": len(timed) - len(rest), "episodes": len(timed),
            "round_trip": LatencySummary.of(round_trips).as_us()}


def run_stop_bench(episodes: int = 10, host: str = "127.0.0.1") -> str:
    """STOP onset (the monitor's first STOP assessment) -> stop command accepted by the
    controller, and -> robot at rest (the first robot sample below the rest speed), per reaction,
    on the emulated cell whose program sweeps the base at 0.15 rad/s. Baseline in the same run:
    a status request's round trip through the robot link (parent -> child -> reply)."""
    runs = {mode: _stop_run(mode, episodes, host) for mode in STOP_BENCH_MODES}
    ms = 1e-3
    lines = [f"STOP onset -> stop command accepted / -> robot at rest (emulated), {episodes} episodes per reaction; "
             "median / p99 ms (n)"]
    for mode, r in runs.items():
        c, s, b = r["command"], r["rest"], r["round_trip"]
        lines.append(f"  {mode:18s} command {c['median_us'] * ms:6.1f} / {c['p99_us'] * ms:6.1f} ({c['n']})   "
                     f"at rest {s['median_us'] * ms:6.0f} / {s['p99_us'] * ms:6.0f} ({s['n']}, "
                     f"{r['unconfirmed']} unconfirmed)   link round trip {b['median_us'] * ms:.1f} / "
                     f"{b['p99_us'] * ms:.1f} ms: command p99 {c['p99_us'] / b['p99_us']:.1f}x")
    lines.append("at rest includes the controller's own ramp: safety stop 8 rad/s^2, pause 4 rad/s^2, "
                 "slider 1 % of the program's speed (emulated; a real UR10's stopping time depends on speed, "
                 "extension and payload)")
    return "\n".join(lines)
