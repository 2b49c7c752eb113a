"""The live monitor end to end against protocol-level emulators.

Each test runs an emulated cell (coboguider.tools.demo.EmulatedCell): the UR controller emulator in
its own process on its own loopback address (the real ur_rtde client in the robot link's child
process talks to it), the RecyGlide emulator on a pseudo-terminal (pyserial), and a mocap
sender streaming a scripted hand over UDP at 2 kHz. The monitor loop runs in a thread.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import select
import socket
import threading
import time

import numpy as np
import pinocchio as pin
import pytest
from support import EMULATOR_COMMAND_S, ONE_HAND, speed_fraction, wait_for

from coboguider.config import CellConfig, LiveConfig
from coboguider.core.state import Level
from coboguider.io.mocap import MocapSample, Reason, encode_datagram
from coboguider.io.mocap.keys import new_key_ring
from coboguider.io.robot.probes import dashboard_command
from coboguider.kinematics.compiled import core_path_line
from coboguider.kinematics.distances import WholeArmQuery
from coboguider.kinematics.robot_models import load_robot
from coboguider.offline.replay import replay, replay_as_recorded
from coboguider.tools.demo import EmulatedCell, demo_config

Q_STILL = np.array([-0.019, -1.351, 1.867, -2.087, -1.571, -1.589])  # drop_up: TCP ~ (-0.75, -0.15, 0.35)
FAR = np.array([-1.2, 1.0, 1.2])
DEADLINE_S = 15.0
"""How long a test waits for a condition that must come (a poll: it returns as soon as it holds).
On a busy machine the emulators are scheduled late, and a stale-input STOP that causes restarts
the release hold: reactions come later, but they come."""
BLOCK_S = 2.0
"""How far past its documented bound a measured detection time may be: only a real block (a
detection that waits for a timeout or a backoff) goes seconds past it; a busy machine adds
tens of milliseconds. The measured times are printed."""
LOOKS = 20
"""How many times the polling-loop test looks at the loop's thread, at least."""


class Hand:
    """A mocap motion whose target can be moved while streaming (position m, zero velocity)."""

    def __init__(self, position=FAR):
        self.position = np.asarray(position, dtype=float)
        self.follow = None  # optional: a function returning the position

    def __call__(self, t_s):
        p = self.follow() if self.follow is not None else self.position
        return np.array(p, dtype=float), np.zeros(3)


def static_trajectory(path, q=Q_STILL):
    np.savetxt(path, np.array([np.r_[0.0, q], np.r_[1.0, q]]), delimiter=",", header="t,q0,q1,q2,q3,q4,q5")
    return path


def point_at_distance(q, target_m, direction=(0.0, 0.0, 1.0)):
    """A hand centre above the elbow of configuration q whose nearest-link distance is target_m."""
    model, _, _ = load_robot(CellConfig().robot.model)
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    elbow = data.oMi[model.getJointId("elbow_joint")].translation.copy()
    query = WholeArmQuery(CellConfig().robot, (0.05,))
    lo, hi = 0.0, 1.5
    for _ in range(50):
        mid = (lo + hi) / 2
        d = query.compute(q, np.zeros(6), (elbow + mid * np.asarray(direction))[None]).distance.min()
        lo, hi = (mid, hi) if d < target_m else (lo, mid)
    return elbow + lo * np.asarray(direction)


class Running:
    """The emulated cell's monitor loop on a thread."""

    def __init__(self, emulated: EmulatedCell):
        self.emulated = emulated
        self.thread = threading.Thread(target=emulated.cell.run, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.emulated.cell.stop()
        self.thread.join(timeout=10.0)

    @property
    def level(self):
        last = self.emulated.loop.last
        return None if last is None else last.level


def cell(host, robot=None, safety=None):
    """The demo configuration on ``host`` with some robot / safety settings changed, and one hand
    sphere centred on its tracker (the scenes place the hand's centre)."""
    config = dataclasses.replace(demo_config(host), bodies=ONE_HAND)
    return dataclasses.replace(
        config,
        robot=dataclasses.replace(config.robot, **(robot or {})),
        safety=dataclasses.replace(config.safety, **(safety or {})),
    )


@contextlib.contextmanager
def still_cell(tmp_path, host, hand, **changes):
    """An emulated cell whose robot holds still at Q_STILL, its loop running: (emulated, run)."""
    trajectory = static_trajectory(tmp_path / "still.csv")
    with EmulatedCell(tmp_path / "rec", cell(host, **changes), motion=hand, trajectory=trajectory) as emulated:
        with Running(emulated) as run:
            yield emulated, run


def test_psd_breach_stops_the_emulated_robot_and_the_bracelet_shows_stop(tmp_path):
    hand = Hand()
    config = cell("127.0.0.61")
    # auto_resume: a stale-input STOP of a busy machine before the breach stops the program; it
    # is resumed once CLEAR (the breach's STOP holds: the hand follows the elbow).
    with EmulatedCell(tmp_path / "rec", config, motion=hand, auto_resume=True) as emulated, Running(emulated) as run:
        loop = emulated.loop
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        assert wait_for(lambda: np.abs(loop.robot.qd).max() > 0.05, DEADLINE_S)  # the robot program is running
        model, _, _ = load_robot(CellConfig().robot.model)
        data = model.createData()

        def near_elbow():  # 10 cm above the moving elbow: inside the PSD
            pin.forwardKinematics(model, data, loop.robot.q)
            return data.oMi[3].translation + np.array([0.0, 0.0, 0.16])

        stops = emulated.cell.reactions.stops_sent
        hand.follow = near_elbow
        assert wait_for(lambda: run.level == Level.STOP and "PSD" in loop.last.reason.text, DEADLINE_S), loop.last
        assert loop.last.link in ("upper_arm_link", "forearm_link")
        assert wait_for(lambda: emulated.cell.reactions.stops_sent > stops, DEADLINE_S)
        assert wait_for(lambda: np.abs(loop.robot.qd).max() < 1e-3, DEADLINE_S)  # the emulated joints stopped
        assert wait_for(lambda: emulated.bracelet.state.mode == "STOP", DEADLINE_S)


def test_speed_slider_follows_the_level(tmp_path):
    hand = Hand()
    changes = {"robot": {"speed_scaling": True, "warn_speed_fraction": 0.3}, "safety": {"fixed_d_ha_m": 0.6}}
    with still_cell(tmp_path, "127.0.0.62", hand, **changes) as (emulated, run):
        robot = emulated.cell.robot
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        hand.position = point_at_distance(Q_STILL, 0.45)  # between PSD 0.25 m and HAD 0.6 m
        assert wait_for(lambda: run.level == Level.WARN, DEADLINE_S)
        assert wait_for(lambda: abs(speed_fraction(robot) - 0.3) < 1e-6, DEADLINE_S)
        assert wait_for(lambda: emulated.bracelet.state.mode == "CUE", DEADLINE_S)
        hand.position = FAR
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        assert wait_for(lambda: abs(speed_fraction(robot) - 1.0) < 1e-6, DEADLINE_S)
        assert wait_for(lambda: emulated.bracelet.state.mode == "OFF", DEADLINE_S)


def test_mocap_silence_and_imu_only_are_stop(tmp_path):
    hand = Hand()
    with still_cell(tmp_path, "127.0.0.63", hand) as (emulated, run):
        config = emulated.config
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        emulated.sender.optical = False  # the tracker lost its optical fix: IMU only
        t0 = time.monotonic()
        assert wait_for(lambda: run.level == Level.STOP and "IMU only" in emulated.loop.last.reason.text, DEADLINE_S)
        imu_detected = time.monotonic() - t0
        # documented bound: the limit + a loop tick + scheduling (0.2 s); fails only seconds past it
        assert imu_detected < config.safety.imu_only_limit_s + 0.2 + BLOCK_S, imu_detected
        emulated.sender.optical = True
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        emulated.sender.stop()  # the mocap goes silent
        t0 = time.monotonic()
        assert wait_for(
            lambda: run.level == Level.STOP and "hand sample stale" in emulated.loop.last.reason.text, DEADLINE_S
        )
        detected = time.monotonic() - t0
        # documented bound: stale limit + one loop tick + scheduling (0.2 s); fails only seconds past it
        assert detected < config.safety.stale_limit_s + 0.2 + BLOCK_S, detected
        print(
            f"IMU-only -> STOP {imu_detected * 1e3:.0f} ms (limit {config.safety.imu_only_limit_s * 1e3:.0f} ms); "
            f"mocap silent -> STOP {detected * 1e3:.0f} ms (stale limit {config.safety.stale_limit_s * 1e3:.0f} ms)"
        )
        assert wait_for(lambda: emulated.bracelet.state.mode == "STOP", DEADLINE_S)


def test_robot_link_lost_is_stop_and_comes_back(tmp_path):
    hand = Hand()
    with still_cell(tmp_path, "127.0.0.64", hand) as (emulated, run):
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)
        dashboard_command("127.0.0.64", "emulator silence", EMULATOR_COMMAND_S)  # TCP open, no data
        assert wait_for(
            lambda: run.level == Level.STOP and "robot sample stale" in emulated.loop.last.reason.text, DEADLINE_S
        )
        assert wait_for(lambda: emulated.bracelet.state.mode == "STOP", DEADLINE_S)  # the worker is alarmed
        steps = emulated.loop.stats.steps
        # the monitor keeps stepping on the hand samples alone (not frozen waiting for the robot)
        assert wait_for(lambda: emulated.loop.stats.steps > steps + 20, DEADLINE_S)
        assert "robot sample stale" in emulated.loop.last.reason.text  # still silent: every step is STOP
        dashboard_command("127.0.0.64", "emulator resume", EMULATOR_COMMAND_S)
        assert wait_for(lambda: run.level == Level.CLEAR, DEADLINE_S)


def test_bracelet_gone_slows_the_robot_and_it_is_reopened(tmp_path):
    hand = Hand()
    with still_cell(tmp_path, "127.0.0.65", hand, robot={"warn_speed_fraction": 0.2}) as (emulated, run):
        robot, haptic = emulated.cell.robot, emulated.cell.haptic
        assert wait_for(lambda: run.level == Level.CLEAR and haptic.healthy, DEADLINE_S)
        emulated.bracelet.disappear()
        assert wait_for(lambda: not haptic.healthy, DEADLINE_S)
        assert wait_for(lambda: abs(speed_fraction(robot) - 0.2) < 1e-6, DEADLINE_S)
        emulated.bracelet.reappear()
        assert wait_for(lambda: haptic.healthy, DEADLINE_S)
        assert wait_for(lambda: abs(speed_fraction(robot) - 1.0) < 1e-6, DEADLINE_S)


def test_bad_and_spoofed_datagrams_never_reach_the_monitor(tmp_path):
    hand = Hand(point_at_distance(Q_STILL, 0.15))  # really inside the PSD
    with still_cell(tmp_path, "127.0.0.66", hand) as (emulated, run):
        config = emulated.config
        target = emulated.cell.receiver.address
        # the challenge the captured datagrams echo; the stream echoes newer ones by the time they
        # are played back (200 datagrams later: 0.4 s at the emulated 500 Hz, 40 challenge periods), as a capture
        # played back later than one period would (a quicker playback from another port is a
        # conflict: a second source of the stream's datagrams, tests/test_mocap_intake.py)
        echo = emulated.cell.receiver.challenger.issue(time.monotonic())
        accepted = emulated.cell.receiver.counters()["accepted"]
        assert wait_for(lambda: emulated.cell.receiver.counters()["accepted"] >= accepted + 200, DEADLINE_S)
        assert wait_for(lambda: run.level == Level.STOP and "PSD" in emulated.loop.last.reason.text, DEADLINE_S)
        real = emulated.cell.receiver.latest()["hand"].position.copy()  # the hand stands still
        before = emulated.cell.receiver.counters()
        spoof = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        spoof.bind(("127.0.0.2", 0))  # not on the allow-list
        garbage = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        far = MocapSample(
            0, "", 10**9, time.monotonic_ns(), FAR, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), True, echo=echo
        )
        forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        forger.bind((config.mocap.allowed_sources[0], 0))  # an allowed address, without the key
        wrong_key, real_key = new_key_ring(emulated.mocap_key.key_id).signing_key(), emulated.mocap_key
        for i in range(500):
            spoof.sendto(encode_datagram(dataclasses.replace(far, sequence=10**9 + i), key=real_key), target)
            garbage.sendto(b"\x00" * (i % 90), target)
            garbage.sendto(encode_datagram(far, key=real_key)[:-3], target)  # truncated
            forger.sendto(
                encode_datagram(dataclasses.replace(far, sequence=i, sender_time_ns=2**62 + i), key=wrong_key), target
            )
            forger.sendto(encode_datagram(dataclasses.replace(far, sequence=i), key=None), target)  # unsigned
            forger.sendto(
                encode_datagram(
                    dataclasses.replace(far, sequence=i, sender_time_ns=i + 1),  # old
                    key=real_key,
                ),
                target,
            )
        for sock in (spoof, garbage, forger):
            sock.close()

        def dropped() -> dict:
            now = emulated.cell.receiver.counters()
            return {
                k: now[k] - before[k] for k in (*(r.value for r in Reason), "kernel_dropped") if now[k] != before[k]
            }

        # every one of the 3000 is dropped with a reason or by the kernel
        assert wait_for(lambda: sum(dropped().values()) >= 3000, DEADLINE_S), dropped()
        d = dropped()
        for reason in ("source_not_allowed", "bad_mac", "unsigned", "replayed"):  # forged, unsigned, captured
            assert d.get(reason, 0) + d.get("kernel_dropped", 0) >= 500, d
        assert emulated.cell.receiver.counters()["conflicting"] == before["conflicting"]
        assert run.level == Level.STOP and np.array_equal(emulated.cell.receiver.latest()["hand"].position, real)


def test_live_recording_keeps_every_sample_and_replays(tmp_path):
    hand = Hand(point_at_distance(Q_STILL, 0.4))
    config = cell("127.0.0.67")
    trajectory = static_trajectory(tmp_path / "still.csv")
    with EmulatedCell(tmp_path / "rec", config, motion=hand, trajectory=trajectory) as emulated:
        stats = emulated.cell.run(3.0)
        recorder = emulated.cell.recorder
    assert recorder.dropped == 0
    assert recorder.counts["robot"] == stats.robot_samples > 0  # every sample that arrived is recorded
    assert recorder.counts["body"] == stats.body_samples > 0
    assert recorder.counts["assessment"] == stats.steps
    counters = emulated.cell.receiver.counters()  # signed by default (a throw-away key), nothing rejected
    rejected = {k: counters[k] for k in (*(r.value for r in Reason), "conflicting") if counters[k]}
    assert set(rejected) <= {"unchallenged"} and counters["unchallenged"] < 100, counters  # before the first challenge
    session = json.loads((tmp_path / "rec" / "session.json").read_text())
    assert session["mocap_authentication"] == "signed datagrams only (key ids 1, cell 1), challenged"
    assert session["compute_path"] == core_path_line()  # which path the step took
    exact = replay_as_recorded(tmp_path / "rec", emulated.config, tmp_path / "exact")
    assert exact["steps"] == stats.steps and exact["samples_not_found"] == 0
    assert exact["level_mismatches"] == 0 and exact["max_distance_difference_m"] < 1e-6  # 6-decimal cells
    # the recorded actual_TCP_pose goes through the model check again: a wrong model stops every step
    wrong = dataclasses.replace(
        emulated.config, robot=dataclasses.replace(emulated.config.robot, model="ur10", frequency_hz=125.0)
    )
    mismatch = replay_as_recorded(tmp_path / "rec", wrong, tmp_path / "wrong")
    with open(tmp_path / "wrong" / "assessment.csv") as f:
        reasons = [row["reason"] for row in csv.DictReader(f)]
    with open(tmp_path / "rec" / "assessment.csv") as f:  # the live steps that assessed a distance
        assessed = [i for i, row in enumerate(csv.DictReader(f)) if math.isfinite(float(row["distance_m"] or "nan"))]
    assert mismatch["level_mismatches"] > 0 and len(reasons) == stats.steps and assessed
    # every step whose inputs were good live (a loaded machine makes some stale) now stops on the model
    assert all(reasons[i].startswith("robot model disagrees with the controller by ") for i in assessed)
    summary = replay(tmp_path / "rec" / "robot.csv", tmp_path / "rec" / "bodies.csv", config, tmp_path / "replay")
    whole = summary["metrics"]["whole_arm"]
    assert whole["min_distance_m"] == pytest.approx(0.4, abs=0.002)
    assert summary["time_base"]["samples"] == pytest.approx(stats.robot_samples, rel=0.01)


def test_the_cells_own_threads_run_above_its_loop_while_it_runs(tmp_path):
    """At the cell's real-time priority (the default ``[live] rt_priority``), while the loop runs,
    the threads the cell started (the robot link's receiver, the bracelet's port thread, the
    reactions; and the log writer; no recorder thread: the loop writes the recording) run one
    priority above the loop, so none waits for the loop to block; the other threads of the
    process (here the test's emulators: the mocap bridge, the bracelet's device) stay at the
    loop's priority. Before and after the run all share the cell's priority. Without the
    capability to run real-time, nothing changes."""
    import os

    def policies() -> dict[int, tuple[int, int]]:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
        return {t: (os.sched_getscheduler(t), os.sched_getparam(t).sched_priority) for t in tids}

    hand = Hand(point_at_distance(Q_STILL, 0.4))
    with still_cell(tmp_path, "127.0.0.69", hand) as (emulated, run):
        assert wait_for(lambda: emulated.cell.loop.stats.steps > 10, DEADLINE_S, 0.01)
        during, loop = policies(), run.thread.native_id
        threads = {t.native_id: t.name for t in threading.enumerate()}
        own = {t.native_id: t.name for t in emulated.cell.threads}
    after = policies()
    cell_scheduling = during[loop]
    assert "recorder" not in threads.values() and len(during) >= 4, threads
    assert {"robot-reactions", "robot-link-rx"} <= set(own.values()), own
    assert any(name.startswith("RecyGlide(") for name in own.values()), own
    senders = [t for t, name in threads.items() if name == "mocap-sender"]
    assert len(senders) == 1 and senders[0] in during and senders[0] not in own, threads
    log_writer = {t for t, name in threads.items() if name.endswith("(_monitor)")}  # logging's QueueListener
    assert len(log_writer) == 1, threads
    if cell_scheduling[0] == os.SCHED_FIFO:
        p = emulated.config.live.rt_priority
        assert cell_scheduling[1] == p > 0
        helpers = set(own) | log_writer
        assert {during[t] for t in helpers} == {(os.SCHED_FIFO, p + 1)}, during
        assert {during[t] for t in during if t not in helpers} == {(os.SCHED_FIFO, p)}, (during, threads)
        assert set(after.values()) == {(os.SCHED_OTHER, 0)}  # the cell has ended: normal scheduling again
    else:  # no CAP_SYS_NICE: the cell warned and runs at normal priority, its threads too
        assert set(during.values()) == set(after.values()) == {(os.SCHED_OTHER, 0)}, during
    assert emulated.cell.recorder.dropped == 0 and emulated.cell.recorder.counts["body"] > 0


def blocked_in_select(tid: int) -> bool | None:
    """Whether thread ``tid`` of this process sleeps in a ``select`` right now (state S in the
    select or pselect6 system call, ``/proc/<pid>/task/<tid>/syscall``); None if it is gone.

    A thread waiting for the GIL sleeps too, but in ``futex``, and a ``select`` with a zero
    timeout never sleeps: only a loop that waits for its input is ever seen here."""
    import os
    import platform

    select_calls = {"x86_64": {"23", "270"}, "aarch64": {"72"}}[platform.machine()]
    task = f"/proc/{os.getpid()}/task/{tid}"
    try:
        with open(f"{task}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        with open(f"{task}/syscall") as f:
            call = f.read().split()[0]
    except (OSError, IndexError):
        return None
    return state == "S" and call in select_calls


def test_monitor_on_a_cpu_of_its_own_with_a_polling_loop(tmp_path):
    """``[live] cpus, busy_poll``: while the loop runs every thread of the monitor process is on
    that CPU (children started before stay where they were), the loop polls (it is never seen
    asleep in a ``select``) without missing a sample, and afterwards the threads are back where
    they were.

    Sampled, not counted: a count of the loop's voluntary context switches (a sleeping loop
    switches once per wait) failed on a busy machine, where a loop that sleeps between samples
    was always behind and hardly ever slept."""
    import os

    cpus = sorted(os.sched_getaffinity(0))
    mine = cpus[-1]
    config = dataclasses.replace(cell("127.0.0.68"), live=LiveConfig(cpus=(mine,), busy_poll=True, rt_priority=0))
    hand = Hand(point_at_distance(Q_STILL, 0.4))
    loop_tid = threading.get_native_id()  # cell.run steps the loop in this thread
    seen: dict = {"looks": 0, "asleep in select": 0}
    running = threading.Event()

    def look() -> None:
        """Looks at the loop for 1.5 s and at least LOOKS times, then ends its run. (Was: 0.5 s
        after the run was called, then until its 2 s were up: a starved machine had not started
        stepping, so the threads were not on their CPU yet, or left no time for one look.)"""
        try:
            assert wait_for(lambda: emulated.cell.loop.stats.steps > 10, DEADLINE_S, 0.01)  # on its CPU now
            seen["threads"] = {int(t): os.sched_getaffinity(int(t)) for t in os.listdir(f"/proc/{os.getpid()}/task")}
            seen["robot link child"] = os.sched_getaffinity(emulated.cell.robot.stats().child_pid)
            start = time.monotonic()
            while running.is_set() and (
                time.monotonic() - start < 1.5 or (seen["looks"] < LOOKS and time.monotonic() - start < DEADLINE_S)
            ):
                asleep = blocked_in_select(loop_tid)
                if asleep is not None and running.is_set():
                    seen["looks"] += 1
                    seen["asleep in select"] += asleep
                time.sleep(0.002)
        finally:
            emulated.cell.stop()

    # the probe itself: a thread waiting in select for input that never comes is seen there
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as idle:
        idle.bind(("127.0.0.1", 0))
        ids: list[int] = []
        waiter = threading.Thread(
            target=lambda: (ids.append(threading.get_native_id()), select.select([idle], [], [], 2 * DEADLINE_S))
        )
        waiter.start()
        assert wait_for(lambda: bool(ids) and blocked_in_select(ids[0]) is True, DEADLINE_S)
        idle.sendto(b"wake", idle.getsockname())  # the input comes: it wakes
        waiter.join()

    others = set(cpus) - {mine} or {mine}
    os.sched_setaffinity(0, others)  # the emulators and the robot link child start there
    try:
        with EmulatedCell(
            tmp_path / "rec", config, motion=hand, trajectory=static_trajectory(tmp_path / "still.csv")
        ) as emulated:
            watcher = threading.Thread(target=look)
            running.set()
            watcher.start()
            stats = emulated.cell.run(3 * DEADLINE_S)  # until the watcher has looked (it stops the run)
            running.clear()
            watcher.join()
            recorder = emulated.cell.recorder
            after = os.sched_getaffinity(0)
    finally:
        os.sched_setaffinity(0, set(cpus))
    assert all(mask == {mine} for mask in seen["threads"].values()), seen["threads"]
    assert seen["robot link child"] == others and after == others  # put back after the run
    print(
        f"\n  the polling loop looked at {seen['looks']} times while it ran: asleep in a select {seen['asleep in select']}"
    )
    assert seen["looks"] >= LOOKS and seen["asleep in select"] == 0, seen  # it polled
    # the loop stepped and recorded every sample (how many depends on the machine's load: not asserted)
    assert stats.steps > 0 and recorder.dropped == 0 and recorder.counts["body"] == stats.body_samples > 0


def test_demo_command_ctrl_c_stops_cleanly_and_leaves_nothing(tmp_path):
    import signal
    import subprocess
    import sys

    out = tmp_path / "demo"
    proc = subprocess.Popen(
        [sys.executable, "-m", "coboguider.cli", "demo", "--duration", "60", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # a poll: returns once the demo is recording; a loaded machine takes longer to start the
        # cell in a new process (imports, emulator, RTDE handshake), a hung start never gets there
        running = wait_for(
            lambda: (
                proc.poll() is not None
                or ((out / "assessment.csv").exists() and (out / "assessment.csv").stat().st_size > 100_000)
            ),
            120.0,
        )
        assert running and proc.poll() is None, (
            proc.communicate(timeout=30) if proc.poll() is not None else "no recording"
        )
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "robot stopped" in stdout and "whole arm" in stdout and "Traceback" not in stderr
    assert "STOPs: " in stdout and " fail-safe" in stdout, stdout  # proximity and fail-safe STOPs apart
    leftovers = []
    for pid in filter(str.isdigit, __import__("os").listdir("/proc")):
        try:
            cmdline = open(f"/proc/{pid}/cmdline", "rb").read().decode(errors="replace")
        except OSError:
            continue
        if str(out) in cmdline:
            leftovers.append(cmdline)
    assert not leftovers
    assert (out / "robot.csv").stat().st_size > 0 and (out / "replay" / "summary.json").exists()
    assert (out / "replay" / "distance.png").exists()
