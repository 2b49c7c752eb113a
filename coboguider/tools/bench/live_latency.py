"""``coboguider bench --live``: the live loop's latencies on the emulated cell (mocap datagram
arrival -> haptic command written) with three workers of five parts each, each worker's tracker
at 2 kHz from a sender process of its own (:mod:`~coboguider.tools.bench.live_fleet`), in two CPU
layouts, signed and unsigned, against the bracelet driver's own send() -> written time measured
in the same run. Each layout runs until it has written :data:`MIN_CUES` cues (and at least the
asked duration; at most :data:`MAX_RUN_S`), so that a p99 is over enough cues to mean one."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from coboguider.config import LiveConfig
from coboguider.core.latency import LatencySummary
from coboguider.core.processes import die_with_parent, terminate
from coboguider.tools.bench.live_fleet import ARM_PARTS, WORKERS, fleet_config, write_motion_csv
from coboguider.tools.demo import EmulatedCell, demo_config

if TYPE_CHECKING:
    from coboguider.live import Cell

MIN_CUES = 1000
"""Cues a layout's run writes at least (issue target: a p99 over 1 000 written cues): the cue rate
depends on the layout and the machine's load (255-520 per 20 s measured in the real-time layout)."""
MAX_RUN_S = 180.0
"""The longest a layout runs, s, whatever it has written by then (the report gives the count)."""


def _stop_when_measured(cell: Cell, duration_s: float, done: threading.Event) -> None:
    """Stop ``cell`` (an open :class:`~coboguider.live.Cell`) once it has run ``duration_s`` (s) and
    written :data:`MIN_CUES` cues, or has run :data:`MAX_RUN_S`; return early when ``done`` is set."""
    start, written = time.monotonic(), cell.loop.stats.written_latencies_s["body"]
    while not done.wait(0.1):
        ran_s = time.monotonic() - start
        if ran_s >= MAX_RUN_S or (ran_s >= duration_s and len(written) >= MIN_CUES):
            cell.stop()
            return


def _live_run(
    duration_s: float, host: str, dedicated_cpu: int | None, signed: bool = True, polling: bool = True
) -> dict:
    """One run of the emulated cell with the :func:`~coboguider.tools.bench.live_fleet.fleet_config`
    workers, one 2 kHz mocap sender process per worker's tracker; the loop's and the driver's
    latency statistics and the recording's row counts, over at least ``duration_s`` (s) and
    :data:`MIN_CUES` written cues (at most :data:`MAX_RUN_S`). ``dedicated_cpu``: the monitor's threads on
    that CPU, everything else (emulators, senders, robot link child) on the other CPUs, with a
    polling loop (``polling``) or a sleeping one at the default real-time priority. ``signed``:
    the senders sign with a throw-away key (else unsigned datagrams, ``allow_unsigned``)."""
    config = fleet_config(demo_config(host))
    if not signed:
        config = dataclasses.replace(config, mocap=dataclasses.replace(config.mocap, allow_unsigned=True))
    affinity, load_before = os.sched_getaffinity(0), os.getloadavg()[0]
    if dedicated_cpu is not None:
        rt_priority = 0 if polling else LiveConfig().rt_priority  # a polling loop must not run real-time
        live = LiveConfig(cpus=(dedicated_cpu,), busy_poll=polling, rt_priority=rt_priority)
        config = dataclasses.replace(config, live=live)
        os.sched_setaffinity(0, affinity - {dedicated_cpu})  # the processes started from here on
    try:
        with tempfile.TemporaryDirectory() as tmp:
            with EmulatedCell(f"{tmp}/rec", config, bracelet_process=True) as emulated:
                cell = emulated.cell
                senders = [
                    subprocess.Popen(
                        [
                            sys.executable,
                            "-m",
                            "coboguider.emulators.mocap_sender",
                            "--to",
                            "{}:{}".format(*cell.receiver.address),
                            "--from",
                            host,
                            "--rate",
                            "2000",
                            "--body",
                            str(k),
                            "--csv",
                            str(write_motion_csv(Path(tmp) / f"tracker{k}.csv", k)),
                            "--loop",
                            "--duration",
                            str(MAX_RUN_S + 1.0),
                            *(["--key-file", emulated.config.mocap.key_file] if signed else ["--unsigned"]),
                        ],
                        stdout=subprocess.PIPE,
                        stderr=subprocess.DEVNULL,
                        text=True,
                        preexec_fn=die_with_parent,
                    )
                    for k in range(WORKERS)
                ]
                done = threading.Event()
                watch = threading.Thread(target=_stop_when_measured, args=(cell, duration_s, done), daemon=True)
                started = time.monotonic()
                watch.start()
                stats = cell.run(MAX_RUN_S + 2.0)
                run_s = time.monotonic() - started
                done.set()
                watch.join()
                for sender in senders:  # behind their 2 kHz on a loaded machine: the run is over all the same
                    terminate(sender)
                haptic, counters = cell.haptic.stats(), cell.receiver.counters()
    finally:
        os.sched_setaffinity(0, affinity)
    recorder = cell.recorder  # closed with the cell: its counts are final
    return {
        "datagram arrival -> cue written by its step": LatencySummary.of(stats.written_latencies_s["body"]).as_us(),
        "robot sample -> cue written by its step": LatencySummary.of(stats.written_latencies_s["robot"]).as_us(),
        "newest sample arrival -> step done (all steps)": LatencySummary.of(stats.latencies_s).as_us(),
        "datagram sent (sender clock) -> step done": LatencySummary.of(stats.sent_latencies_s).as_us(),
        **{
            name: lat.as_us()
            for name, lat in (
                ("newest sample -> written, every written cue", haptic.origin_latency),
                ("baseline: driver send() -> written", haptic.write_latency),
            )
        },
        "accepted": counters.get("accepted", 0),
        "taken": stats.body_samples,
        "steps": stats.steps,
        "newest_wins": stats.skipped_newest_wins,
        "superseded": stats.superseded,
        "run_s": run_s,
        "robot_per_s": stats.robot_samples / run_s,
        "samples": stats.body_samples + stats.robot_samples,
        "load": (load_before, os.getloadavg()[0]),
        "parts": stats.part_samples,
        "recorded": recorder.counts,
        "not_recorded": recorder.dropped,
    }


def run_live_bench(duration_s: float = 20.0, host: str = "127.0.0.1") -> str:
    """Latency of the live loop on the emulated cell: mocap datagram arrival (the kernel's
    receive timestamp) -> haptic command written to the serial port, with three workers of five
    parts each (:mod:`~coboguider.tools.bench.live_fleet`), each worker's tracker at 2 kHz from a
    sender process of its own (like one Unity bridge per tracker; the bracelet emulator in its own
    process too), the robot streaming at 500 Hz; the first worker swings through the warning band,
    so that its bracelet gets a cue at most every ``min_interval_s``. Layouts of the same machine: every process on any CPU,
    and the monitor on a CPU of its own with a polling loop (``[live] cpus, busy_poll``; the
    emulated hardware on the others), when there are two CPUs or more, and the monitor on that
    CPU at real-time priority sleeping in ``select`` (on a machine shared with other programs, the
    nearest to a core of its own: the kernel runs it ahead of them); the shared layout also
    with unsigned datagrams (what signing costs end to end). Baselines in the same run: the
    bracelet driver's own send() -> written time (the serial path without the monitor), and the
    unsigned run."""
    cpus = sorted(os.sched_getaffinity(0))
    layouts: dict[str, tuple[int | None, bool]] = {"shared CPUs": (None, True)}
    if len(cpus) >= 2:
        layouts[f"monitor on CPU {cpus[-1]}, polling"] = (cpus[-1], True)
        layouts[f"monitor on CPU {cpus[-1]}, real-time"] = (cpus[-1], False)
    runs = {
        f"{name}, signed": _live_run(duration_s, host, cpu, polling=polling) for name, (cpu, polling) in layouts.items()
    }
    runs["shared CPUs, unsigned"] = _live_run(duration_s, host, None, signed=False)
    return format_live_report(runs, duration_s)


def format_live_report(runs: dict[str, dict], duration_s: float) -> str:
    """The report of :func:`run_live_bench` from its runs (layout name -> what :func:`_live_run`
    returned; the names ``"shared CPUs, signed"`` and ``"shared CPUs, unsigned"`` among them)."""
    names = list(runs)
    parts = WORKERS * len(ARM_PARTS)
    lines = [
        f"live loop on the emulated cell, each layout for at least {duration_s:.0f} s and until it wrote {MIN_CUES} "
        f"cues (at most {MAX_RUN_S:.0f} s): {WORKERS} workers x {len(ARM_PARTS)} parts "
        f"({parts} parts), each worker's tracker at 2 kHz from a sender process of its own "
        f"({WORKERS * 2000} datagrams/s), robot 500 Hz; median / p99 µs (n)"
    ]
    lines.append(f"{'path':48s}" + "".join(f" {name:>30s}" for name in names))
    paths = [k for k, v in runs[names[0]].items() if isinstance(v, dict) and "median_us" in v]
    for path in paths:
        cells = [f"{r[path]['median_us']:.0f} / {r[path]['p99_us']:.0f} ({r[path]['n']})" for r in runs.values()]
        lines.append(f"{path:48s}" + "".join(f" {c:>30s}" for c in cells))
    lines.append("")
    for name, r in runs.items():
        target, driver = r["datagram arrival -> cue written by its step"], r["baseline: driver send() -> written"]
        lines += [
            f"{name}: datagram arrival -> cue written p99 {target['p99_us']:.0f} µs (target <= 1000) over "
            f"{target['n']} written cues (target >= 1000), {target['p99_us'] / driver['p99_us']:.2f}x the driver-only "
            f"p99; all steps p99 {r['newest sample arrival -> step done (all steps)']['p99_us']:.0f} µs",
            f"  run {r['run_s']:.1f} s; mocap accepted {r['accepted']} ({r['accepted'] / r['run_s']:.0f}/s of "
            f"{WORKERS * 2000}), taken and recorded by the loop {r['taken']} "
            f"({100.0 * r['taken'] / max(r['accepted'], 1):.1f} %); steps {r['steps']} for {r['samples']} samples: "
            f"{r['newest_wins']} taken in a step with others, {r['superseded']} of them folded into a newer sample "
            f"of the same tracker or robot ({100.0 * r['superseded'] / max(r['samples'], 1):.1f} %: not assessed "
            f"on their own); robot {r['robot_per_s']:.0f} samples/s of 500; load average {r['load'][0]:.1f} before, "
            f"{r['load'][1]:.1f} after ({os.cpu_count()} CPUs)",
            f"  recorded: {r['recorded']['body']} body-part rows of {r['parts']} placed, {r['recorded']['robot']} "
            f"robot rows, {r['recorded']['assessment']} assessments of {r['steps']} steps; {r['not_recorded']} rows "
            "not recorded",
        ]
    signed, unsigned = runs["shared CPUs, signed"], runs["shared CPUs, unsigned"]
    for path in ("datagram arrival -> cue written by its step", "newest sample arrival -> step done (all steps)"):
        lines.append(
            f"signed / unsigned (shared CPUs), {path}: median "
            f"{signed[path]['median_us'] / unsigned[path]['median_us']:.2f}x, "
            f"p99 {signed[path]['p99_us'] / unsigned[path]['p99_us']:.2f}x"
        )
    lines.append(
        "cue updates are rate-limited to one per min_interval_s (10 ms, serial bandwidth) by design; a cue is "
        "written when the first worker's level or graded intensity changes"
    )
    return "\n".join(lines)
