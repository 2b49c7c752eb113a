"""Fault injection against the live stack: what the monitor does when its inputs go wrong.

One emulated cell (UR controller emulator process, RecyGlide emulator on a pty, the real
ur_rtde link in its child process, the real UDP receiver) is shared by the tests of this
module; each test streams the hand from its own MocapSender (a new source port; signed with the
cell's throw-away key, so the same (key, body) stream, continued by the shared monotonic clock), injects one fault, MEASURES the time from the fault to the safe
reaction and from the end of the fault to the recovery, and checks both against the bounds
derived in ``docs/faults.md``. Run with ``-s`` to see the measured numbers.

The fault starts right after the last good sample arrived, so the reaction time is measured
from that sample's arrival (``BodyState.t`` / ``RobotState.t``, local monotonic clock) to the
first STOP assessment (``Assessment.t``) or to the moment a poll saw the reaction (robot stop
sent, bracelet showing STOP, speed slider changed).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import socket
import struct
import subprocess
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest
from support import EMULATOR_COMMAND_S, ONE_HAND, datagrams_accounted, speed_fraction
from test_live import FAR, Q_STILL, Hand, Running, point_at_distance, static_trajectory, wait_for

from coboguider.core.state import BodyState, Level, RobotState
from coboguider.emulators.mocap_sender import Faults, MocapSender
from coboguider.io.mocap import MocapSample, encode_datagram
from coboguider.io.mocap.keys import SigningKey
from coboguider.io.robot.link_child import RECONNECT_RETRY_S
from coboguider.io.robot.probes import dashboard_command
from coboguider.io.traces import read_body_traces, read_robot_trace
from coboguider.live import LevelChange
from coboguider.tools.demo import EmulatedCell, demo_config

HOST = "127.0.0.81"  # the shared cell; the disk-full cell uses DISK_HOST
DISK_HOST = "127.0.0.82"
RATE_HZ = 1000.0
"""The test's mocap senders, Hz. They run in this process, beside the monitor loop, and share its GIL:
at the paper's 2 kHz they starved the loop into stale STOPs on a 2-core machine (docs/testing.md); the
receiver at 2 kHz is tested with a sender process in tests/test_mocap_receiver.py."""
MARGIN_S = 0.1
"""Scheduling allowance in every documented detection bound (docs/faults.md): a shared 2-core VM
running the whole stack."""
RECOVERY_MARGIN_S = 0.3
"""Allowance in the documented recovery bounds: one scheduling hiccup (a stale sample) restarts the
release hold."""
BLOCK_S = 2.0
"""How far past its documented bound a measured reaction may be before the test fails. The
documented bounds hold on an idle machine and are printed beside every measurement; on a busy
one (other processes keeping both cores busy) the emulators and the loop are scheduled late and
a stale-input STOP caused by that restarts a release hold, which adds tens to hundreds of
milliseconds. Going seconds past the bound takes a real fault: a reaction that waits for a
TCP or reply timeout, a reconnect backoff that does not stop growing, a blocking call on the
loop's path; a reaction that never comes fails on ``DEADLINE_S``."""
DEADLINE_S = 15.0
"""How long a test waits for a condition that must come (a poll; it returns as soon as it holds)."""
FAULT_AT_S = 3.0
"""When a stream's timed fault starts, s from the sender's start: after ``streaming`` has seen the
cell CLEAR on it, which took over 1 s in one CI run (a fault at 1.0 s then came before it: the
test counted the restart in its baseline and timed the STOP from a sample after the gap)."""
STREAM_DATAGRAMS = int(1.5 * RATE_HZ)
"""How many datagrams the fault-share tests send (1.5 s at ``RATE_HZ`` on an idle machine)."""

CONFIG = dataclasses.replace(demo_config(HOST), bodies=ONE_HAND)
"""The fault tests' cell: one tracker, the ``hand`` sphere centred on it (datagrams place it directly)."""
SAFETY = CONFIG.safety
TICK_S = 0.005  # LiveLoop's default tick
STALE_BOUND_S = SAFETY.stale_limit_s + TICK_S + MARGIN_S
"""Silent input -> STOP: the newest sample ages past the stale limit, seen at the next step."""
RELEASE_BOUND_S = SAFETY.release_hold_s + TICK_S + RECOVERY_MARGIN_S
"""Input back -> CLEAR: the level is released after ``release_hold_s`` of clear input."""
RESULTS: list[tuple[str, str, float, float]] = []


def record(fault: str, what: str, measured_s: float, bound_s: float, recovery: bool = False) -> None:
    """Print a reaction time against its documented bound. A reaction to the fault fails only past
    it by ``BLOCK_S``. A ``recovery`` (back to CLEAR, healthy, full speed) is printed only: it
    needs a quiet stretch (the release hold without one stale sample), which a machine that keeps
    starving the process for tens of milliseconds can put off for seconds (4.6 s once, in CI, the
    loop stalled for 0.1-0.26 s again and again); that it comes at all is what the test's poll
    (``DEADLINE_S``) asserts."""
    RESULTS.append((fault, what, measured_s, bound_s))
    late = "  LATE (busy machine?)" if measured_s > bound_s else ""
    print(f"\n  {fault:34s} {what:28s} {measured_s * 1e3:8.1f} ms  (bound {bound_s * 1e3:.0f} ms){late}")
    if not recovery:
        assert measured_s <= bound_s + BLOCK_S, (
            f"{fault}: {what} took {measured_s:.3f} s > {bound_s:.3f} s + {BLOCK_S} s"
        )


def when(predicate, timeout_s: float = DEADLINE_S, poll_s: float = 0.001) -> float:
    """time.monotonic() at which predicate first held; fails the test on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return time.monotonic()
        time.sleep(poll_s)
    pytest.fail(f"condition not met within {timeout_s} s")


class Rig:
    """The shared emulated cell with its monitor loop running."""

    def __init__(self, emulated: EmulatedCell, run: Running, hand: Hand):
        self.emulated, self.run, self.hand = emulated, run, hand
        self.cell, self.loop = emulated.cell, emulated.loop
        self.receiver, self.bracelet, self.haptic = self.cell.receiver, emulated.bracelet, self.cell.haptic
        self.counters0, self.body_samples0 = self.receiver.counters(), 0
        """Receiver counters and loop body samples when the current stream started (``streaming``)."""

    @property
    def level(self) -> Level | None:
        return self.run.level

    def first_stop(self, timeout_s: float = DEADLINE_S, reason: str = "", after: float = 0.0) -> LevelChange:
        """The first STOP whose reason contains ``reason``, begun at ``after`` or later (a loaded
        machine can starve a source for > 50 ms at any time: such a STOP before the fault is not
        the fault's). Read from the loop's own log of level and reason changes, so a STOP shorter
        than this thread's polls (the GIL is shared with the loop and the sender) is not missed."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for change in list(self.loop.stats.changes):
                if change.level == Level.STOP and reason in change.reason.text and change.t >= after:
                    return change
            a = self.loop.last  # a STOP for this reason that began before ``after`` and still holds
            if a is not None and a.level == Level.STOP and reason in a.reason.text and a.t >= after:
                return LevelChange(a.t, a.level, a.reason)
            time.sleep(0.005)
        pytest.fail(f"no STOP with {reason!r} within {timeout_s} s")

    def settled(self, timeout_s: float = 10.0) -> tuple[dict, int]:
        """The receiver's counters and the loop's body-sample count once no datagram is in flight:
        the socket's receive queue is empty and neither has changed for 3 polls 20 ms apart."""
        deadline, last, same = time.monotonic() + timeout_s, None, 0
        while time.monotonic() < deadline:
            now = (self.receiver.counters(), self.loop.stats.body_samples)
            same = same + 1 if now == last and self.receiver.queued_bytes == 0 else 0
            if same >= 3:
                return now
            last = now
            time.sleep(0.02)
        pytest.fail(f"mocap receiver still busy after {timeout_s} s")

    def accounted(self, sender: MocapSender, timeout_s: float = 10.0) -> dict:
        """Stop ``sender``; the counter deltas since its stream started, once every datagram it
        sent is accepted, rejected with a reason or dropped by the kernel. Fails the test unless
        they add up to exactly what it sent."""
        sender.stop()
        counters, _ = self.settled(timeout_s)
        d = {k: counters[k] - self.counters0[k] for k in counters if counters[k] != self.counters0[k]}
        assert datagrams_accounted(d) == sender.sent, (sender.sent, d)
        return d

    def hand_t(self) -> float:
        return self.loop.bodies["hand"].t

    def slider(self) -> float:
        return speed_fraction(self.cell.robot)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    folder = tmp_path_factory.mktemp("faults")
    hand = Hand(FAR)
    with (
        EmulatedCell(
            folder / "rec", CONFIG, trajectory=static_trajectory(folder / "still.csv"), auto_resume=True
        ) as emulated,
        Running(emulated) as run,
    ):
        yield Rig(emulated, run, hand)
    print("\nfault                              measured                      time       bound")
    for fault, what, measured, bound in RESULTS:
        print(f"  {fault:34s} {what:28s} {measured * 1e3:8.1f} ms  (bound {bound * 1e3:.0f} ms)")


@pytest.fixture
def clean(rig):
    """Hand far away, everything healthy and CLEAR at the start of a test."""
    rig.hand.position, rig.hand.follow = FAR, None
    rig.bracelet.fault = None
    yield rig
    rig.hand.position, rig.hand.follow = FAR, None
    rig.bracelet.fault = None


@contextmanager
def streaming(rig: Rig, faults: Faults = Faults(), sender_class=MocapSender, **kwargs):
    """A mocap sender from the allowed host (a new port), signed with the cell's key (the same
    (key, body) stream, continued by the shared monotonic clock), for the test's duration; yields
    once the cell is CLEAR on it."""
    sender = sender_class(
        rig.receiver.address,
        motion=rig.hand,
        rate_hz=RATE_HZ,
        source=(HOST, 0),
        faults=faults,
        **{"key": rig.emulated.mocap_key, **kwargs},
    )
    rig.counters0, rig.body_samples0 = rig.settled()  # counting tests count from here (Rig.accounted)
    sender.t_start = time.monotonic()  # the faults' time origin (within a millisecond)
    sender.start()
    try:
        assert wait_for(lambda: rig.level == Level.CLEAR and rig.haptic.healthy, DEADLINE_S), rig.loop.last
        yield sender
    finally:
        sender.stop()


def counter_deltas(rig: Rig, before: dict) -> dict:
    now = rig.receiver.counters()
    return {k: now[k] - before[k] for k in now if now[k] != before[k]}


# ----------------------------------------------------------------------------- mocap


def test_mocap_stops_is_stop_and_a_new_sender_recovers(clean):
    rig = clean
    with streaming(rig) as sender:
        stops = rig.cell.reactions.stops_sent
        t_fault = time.monotonic()
        sender.stop()  # the bridge stops sending for good
        a = rig.first_stop(reason="hand sample stale", after=t_fault)
        last = rig.hand_t()
        assert "hand sample stale" in a.reason.text and a.reason.kind == "stale"
        record("mocap stops", "-> STOP (monitor)", a.t - last, STALE_BOUND_S)
        t = when(lambda: rig.cell.reactions.stops_sent > stops)
        record("mocap stops", "-> robot stop sent", t - last, STALE_BOUND_S + 0.05)
        t = when(lambda: rig.bracelet.state.mode == "STOP")
        record("mocap stops", "-> bracelet shows STOP", t - last, STALE_BOUND_S + 0.05)
    resumes = rig.cell.reactions.resumes_sent
    with streaming(rig, sender_class=MocapSender):  # a new bridge: waits for CLEAR itself
        pass
        assert wait_for(
            lambda: rig.cell.reactions.resumes_sent > resumes, DEADLINE_S
        )  # auto_resume restarted the program


def gap_stop_and_recovery(rig: Rig, sender, at_s: float, fault: str, recovery: str) -> None:
    """A gap in the hand stream from ``at_s`` (sender time): measure the STOP after the last
    sample before it, and the CLEAR after the first sample after it."""
    a = rig.first_stop(DEADLINE_S, "hand sample stale", sender.t_start + at_s)
    last = rig.hand_t()
    record(fault, "-> STOP", a.t - last, STALE_BOUND_S)
    t = when(lambda: rig.hand_t() > last)
    t_clear = when(lambda: rig.level == Level.CLEAR)
    record(fault, recovery, t_clear - t, RELEASE_BOUND_S, recovery=True)


def test_mocap_stall_is_stop_and_recovers_when_it_ends(clean):
    rig = clean
    with streaming(rig, Faults(stall_at_s=FAULT_AT_S, stall_for_s=0.4)) as sender:
        gap_stop_and_recovery(rig, sender, FAULT_AT_S, "mocap stall 0.4 s", "end -> CLEAR")


def test_mocap_burst_is_stop_then_every_held_sample_is_accepted(clean):
    rig = clean
    with streaming(rig, Faults(burst_at_s=FAULT_AT_S, burst_hold_s=0.3)) as sender:
        gap_stop_and_recovery(rig, sender, FAULT_AT_S, "mocap burst (0.3 s held)", "release -> CLEAR")
        d = rig.accounted(sender)
    # the held datagrams (the sender's slots in 0.3 s) arrive back to back: every datagram
    # accepted (none lost, none out of order, none dropped by the kernel)
    # (but the first, sent before the receiver knew the bridge to challenge it)
    assert d["accepted"] + d.get("unchallenged", 0) == sender.sent and sender.sent >= 0.3 * RATE_HZ
    assert d.get("lost", 0) == 0
    assert rig.loop.stats.body_samples - rig.body_samples0 == d["accepted"]  # all reached the monitor loop


def test_mocap_duplicates_and_reorders_are_dropped_without_a_false_stop(clean):
    rig = clean
    with streaming(rig, Faults(duplicate_prob=0.2, reorder_prob=0.2, seed=3)) as sender:
        stops = rig.loop.stats.levels["STOP"]
        # 1.5 s of the stream, counted in datagrams, not in wall-clock time: a starved sender sends
        # fewer in 1.5 s, and the counts below are shares of what it sent
        assert wait_for(lambda: sender.sent >= STREAM_DATAGRAMS, DEADLINE_S, 0.01), sender.sent
        sender.stop()
        stop_steps = rig.loop.stats.levels["STOP"] - stops
        d = rig.accounted(sender)  # every datagram: accepted + dropped with a reason + kernel-dropped
    print(
        f"\n  duplicates/reorders: {sender.sent} sent, counters {d}, STOP steps before the sender stopped: {stop_steps}"
    )
    # signed: the late half of a swapped pair is not newer than the one accepted: "replayed"
    assert d["duplicate"] > 100 and d["replayed"] > 100
    assert (
        d["accepted"] + d["duplicate"] + d["replayed"] + d.get("unchallenged", 0) + d.get("kernel_dropped", 0)
        == sender.sent
    )
    # a swapped pair loses the older sample (counted as lost when the newer one is accepted)
    assert 0 < d["lost"] <= d["replayed"]
    # the faults' share, not a rate: 20 % duplicates and 20 % swaps leave over 70 % accepted
    assert d["accepted"] > 0.7 * sender.sent


def test_mocap_corruption_is_dropped_and_all_corrupt_is_stop(clean):
    rig = clean
    rejections = (
        "bad_mac",
        "unknown_key",
        "unsigned",
        "bad_magic",
        "bad_version",
        "bad_flags",
        "truncated",
        "oversized",
        "bad_field",
        "unknown_body",
        "unchallenged",  # the first (sent before the receiver knew the bridge), whatever it says
    )
    with streaming(rig, Faults(corrupt_prob=0.3, seed=5)) as sender:
        stops = rig.loop.stats.levels["STOP"]
        # a share of what was sent (binomial: 30 % of 1500 is 450 +- 18), not of what a starved
        # sender managed in a fixed time
        assert wait_for(lambda: sender.sent >= STREAM_DATAGRAMS, DEADLINE_S, 0.01), sender.sent
        stop_steps = rig.loop.stats.levels["STOP"] - stops
        d = rig.accounted(sender)  # every datagram: accepted + dropped with a reason + kernel-dropped
    rejected = sum(d.get(k, 0) for k in rejections)
    print(f"\n  corrupt 30 %: {sender.sent} sent, {rejected} rejected {d}, STOP steps {stop_steps}")
    assert 0.2 * sender.sent < rejected < 0.4 * sender.sent
    # the tag catches every flipped bit: no corrupt datagram is accepted or dropped for another reason
    assert d["accepted"] + rejected + d.get("kernel_dropped", 0) == sender.sent and d["bad_mac"] > 0.1 * sender.sent
    with streaming(rig) as good:
        t_fault = time.monotonic()
        good.faults = Faults(corrupt_prob=1.0)  # from now on every datagram has a flipped bit
        good._rng.seed(1)
        a = rig.first_stop(reason="hand sample stale", after=t_fault)  # not an earlier test's STOP
        record("mocap all datagrams corrupt", "-> STOP", a.t - rig.hand_t(), STALE_BOUND_S)
        good.faults = Faults()
        t = when(lambda: rig.level == Level.CLEAR)
        assert t  # and it recovers by itself


def test_mocap_restart_is_stop_then_the_new_sequence_is_accepted(clean):
    rig = clean
    silence = 0.6  # longer than the receiver's restart_silence_s (0.5)
    with streaming(rig, Faults(restart_at_s=FAULT_AT_S, restart_silence_s=silence)) as sender:
        restarts = rig.receiver.counters()["restarts"]
        gap_stop_and_recovery(rig, sender, FAULT_AT_S, "mocap bridge restart (0.6 s)", "seq 0 -> CLEAR")
        assert rig.receiver.counters()["restarts"] == restarts + 1


def test_mocap_quick_restart_is_accepted_at_once(clean):
    """A signed bridge restarting after 0.1 s: new sequence numbers, its clock going on: its first
    new datagram is accepted (no restart silence to wait for); STOP only while it was silent."""
    rig = clean
    with streaming(rig, Faults(restart_at_s=FAULT_AT_S, restart_silence_s=0.1)) as sender:
        restarts = rig.receiver.counters()["restarts"]
        a = rig.first_stop(DEADLINE_S, "hand sample stale", sender.t_start + FAULT_AT_S)
        last = rig.hand_t()
        record("mocap quick restart (0.1 s)", "-> STOP", a.t - last, STALE_BOUND_S)
        t_back = when(lambda: rig.hand_t() > last)
        t_clear = when(lambda: rig.level == Level.CLEAR)
        record(
            "mocap quick restart (0.1 s)",
            "first new datagram -> CLEAR",
            t_clear - t_back,
            RELEASE_BOUND_S,
            recovery=True,
        )
        assert rig.receiver.counters()["restarts"] == restarts + 1
        d = rig.accounted(sender)
    # nothing dropped but by the kernel: the new sequence is not taken for a replay
    assert d["accepted"] + d.get("unchallenged", 0) + d.get("kernel_dropped", 0) == sender.sent, d


class JumpingClockSender(MocapSender):
    """A bridge whose clock jumps: every timestamp is shifted by ``offset_ns`` (settable)."""

    offset_ns = 0

    def _sample(self, now_ns, elapsed_s):
        return super()._sample(now_ns + self.offset_ns, elapsed_s)


def test_sender_clock_jumps(clean):
    """Forward: harmless (the clock tracking takes the new offset at once: no datagram looks
    late). Backward: the signed times are older than ones already accepted, which is what a
    replay looks like: dropped as ``replayed`` until a datagram echoes a challenge issued after
    the last accepted one arrived; that one was taken after all of them, so the stream is
    resynchronised (a reboot of the bridge's computer: see docs/mocap-protocol.md) and CLEAR
    comes back within about a challenge period. Back on time (0.5 s ahead of the resynchronised
    clock): forward again, harmless."""
    rig = clean
    jump_ns = 5 * 10**8
    with streaming(rig, sender_class=JumpingClockSender) as sender:
        stops, before = rig.loop.stats.levels["STOP"], rig.receiver.counters()
        sender.offset_ns = jump_ns  # +0.5 s
        time.sleep(0.5)
        d = counter_deltas(rig, before)
        print(f"\n  clock +0.5 s: {d}, STOP steps {rig.loop.stats.levels['STOP'] - stops} (scheduling only)")
        assert set(d) <= {"accepted", "kernel_dropped"}  # nothing rejected: every sample taken
        resyncs = rig.receiver.counters()["resyncs"]
        t0 = time.monotonic()
        sender.offset_ns = -jump_ns  # now 1 s behind where it was
        assert wait_for(lambda: rig.receiver.counters()["resyncs"] == resyncs + 1, DEADLINE_S)
        t = when(lambda: rig.level == Level.CLEAR and rig.receiver.counters()["resyncs"] == resyncs + 1)
        record("sender clock jumps back 1 s", "-> resynchronised, CLEAR", t - t0, RELEASE_BOUND_S, recovery=True)
        sender.offset_ns = 0  # back on time: forward of the resynchronised clock
        before = rig.receiver.counters()
        assert wait_for(lambda: counter_deltas(rig, before).get("accepted", 0) >= 300, DEADLINE_S, 0.01)
        # nothing rejected: every sample taken (the level at one instant is no proof: a busy
        # machine can starve the sender past the stale limit, a STOP for "hand sample stale")
        assert set(counter_deltas(rig, before)) <= {"accepted", "kernel_dropped"}, counter_deltas(rig, before)
        d = rig.accounted(sender)
    # Exactly: every datagram is accepted, or dropped because its time is not after the newest
    # accepted one (before the resynchronising challenge), or dropped by the kernel; one resync.
    assert d["accepted"] + d.get("replayed", 0) + d.get("unchallenged", 0) + d.get("kernel_dropped", 0) == sender.sent
    assert d["resyncs"] == 1 and d.get("time_not_increasing", 0) == 0


def test_samples_from_the_future_or_the_past_are_stop(clean):
    """A source whose monotonic clock is off (or a bug stamping samples): |age| beyond the stale
    limit is STOP at the first step, either sign."""
    rig = clean
    with streaming(rig) as sender:
        sender.stop()  # from now on the injectors below are the only hand source
        for offset in (+0.2, -0.2):
            with injecting(rig, "body", 0.0):
                assert wait_for(lambda: rig.level == Level.CLEAR, DEADLINE_S)
            t0 = time.monotonic()
            with injecting(rig, "body", offset):
                a = rig.first_stop(reason="hand sample stale: age", after=t0)
            age = float(a.reason.text.split("age ", 1)[1].split(" s", 1)[0])
            # the sample's offset, less the time from its stamping to the step (load makes that
            # longer, never shorter): ahead of the clock by more than the limit, or behind it
            if offset > 0:
                assert -offset - 1e-3 <= age < -SAFETY.stale_limit_s, a.reason.text
            else:
                assert age >= -offset - 1e-3, a.reason.text
            record(f"hand samples {offset * 1e3:+.0f} ms off", "-> STOP", a.t - t0, TICK_S + MARGIN_S)
        with injecting(rig, "body", 0.0):  # robot samples 0.2 s ahead while the emulator is silent
            assert wait_for(lambda: rig.level == Level.CLEAR, DEADLINE_S)
            dashboard_command(HOST, "emulator silence", EMULATOR_COMMAND_S)
            try:
                assert wait_for(lambda: rig.level == Level.STOP, DEADLINE_S)
                with injecting(rig, "robot", 0.2):
                    assert wait_for(
                        lambda: rig.loop.last.reason.text.startswith("robot sample stale: age -"), DEADLINE_S
                    ), rig.loop.last.reason.text
                    reason = rig.loop.last.reason.text
                    assert rig.level == Level.STOP
                    age = float(reason.split("age ")[1].split(" ")[0])
                    assert -0.2 - 1e-3 <= age < -SAFETY.stale_limit_s, reason  # 0.2 s ahead, less the delivery
            finally:
                dashboard_command(HOST, "emulator resume", EMULATOR_COMMAND_S)
            assert wait_for(lambda: rig.level == Level.CLEAR, DEADLINE_S)


@contextmanager
def injecting(rig: Rig, kind: str, offset_s: float):
    """A source feeding the loop's queue with samples stamped ``offset_s`` off the local clock:
    the hand (far away) at 1 kHz or the robot (standing still) at 500 Hz."""
    stop = threading.Event()

    def run():
        while not stop.is_set():
            t = time.monotonic() + offset_s
            if kind == "body":
                rig.loop.put(("body", BodyState("hand", t, np.array(FAR), np.zeros(3), None, True)))
            else:
                rig.loop.put(("robot", RobotState(t, Q_STILL.copy(), np.zeros(6))))
            time.sleep(0.001 if kind == "body" else 0.002)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def raw_udp(src: tuple[str, int], dst: tuple[str, int], payload: bytes) -> None:
    """Send one UDP datagram with a forged source address and port (raw socket, root)."""
    udp = struct.pack("!HHHH", src[1], dst[1], 8 + len(payload), 0) + payload  # checksum 0: none (IPv4)
    ip = struct.pack(
        "!BBHHHBBH4s4s",
        0x45,
        0,
        20 + len(udp),
        0,
        0,
        64,
        socket.IPPROTO_UDP,
        0,
        socket.inet_aton(src[0]),
        socket.inet_aton(dst[0]),
    )
    with socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW) as s:
        s.sendto(ip + udp, (dst[0], 0))


@pytest.mark.skipif(os.geteuid() != 0, reason="forging a source address needs a raw socket (root)")
def test_replayed_far_datagrams_from_the_real_source_are_dropped(clean):
    """An attacker who captured the stream replays "hand far away" datagrams with the real
    sender's own address and port: not newer than what was accepted, every one is dropped as
    replayed; one forged far ahead in time (without the key) is dropped as bad_mac and does not
    move the stream on; the monitor keeps seeing the real hand inside the PSD."""
    rig = clean
    with streaming(rig) as sender:
        rig.hand.position = point_at_distance(Q_STILL, 0.15)
        assert wait_for(lambda: rig.level == Level.STOP and "PSD" in rig.loop.last.reason.text, DEADLINE_S)
        seq_now = sender.sequence
        before = rig.receiver.counters()
        real = rig.receiver.latest()["hand"].position.copy()  # the hand stands still
        captured_ns, key = time.monotonic_ns() - 10**8, rig.emulated.mocap_key  # captured 0.1 s ago
        echo = rig.receiver.challenger.issue(captured_ns * 1e-9 - 0.001)  # the challenge they echoed then
        far = MocapSample(0, "", 0, captured_ns, FAR, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), True, echo=echo)
        for i in range(400):  # captured earlier: sequence numbers and times already seen
            raw_udp(
                sender.address,
                rig.receiver.address,
                encode_datagram(
                    dataclasses.replace(
                        far, sequence=(seq_now - 400 + i) % 2**32, sender_time_ns=captured_ns + i * 250_000
                    ),
                    key=key,
                ),
            )

        def replays_dropped() -> int:
            d = counter_deltas(rig, before)
            return d.get("replayed", 0) + d.get("duplicate", 0)

        assert wait_for(lambda: replays_dropped() >= 400, DEADLINE_S), counter_deltas(rig, before)
        # the monitor still sees the real hand (a starved robot emulator may make the reason
        # "robot sample stale" meanwhile: STOP either way)
        assert rig.level == Level.STOP and np.array_equal(rig.receiver.latest()["hand"].position, real)
        # forged *ahead* of the stream: without the key its tag does not verify, and it does not
        # move the stream's newest time on (the real hand's next samples are still accepted)
        guess = SigningKey(key.key_id, bytes(32))
        raw_udp(
            sender.address,
            rig.receiver.address,
            encode_datagram(dataclasses.replace(far, sequence=sender.sequence + 5000, sender_time_ns=2**62), key=guess),
        )
        levels = []
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            levels.append(rig.level)
            time.sleep(0.001)
        assert set(levels) == {Level.STOP}
        assert wait_for(lambda: "PSD" in rig.loop.last.reason.text, DEADLINE_S), (
            rig.loop.last.reason.text
        )  # the real hand
        assert wait_for(lambda: counter_deltas(rig, before).get("bad_mac", 0) == 1, DEADLINE_S)
        assert np.array_equal(rig.receiver.latest()["hand"].position, real)


def test_unsigned_stream_from_another_port_of_an_allowed_host_is_dropped(clean):
    """A stream without the key from another port of the allowed host (which a source address
    check alone would take): every datagram is ``unsigned``, the real hand inside the PSD keeps
    the STOP."""
    rig = clean
    with streaming(rig):
        rig.hand.position = point_at_distance(Q_STILL, 0.15)
        assert wait_for(lambda: rig.level == Level.STOP and "PSD" in rig.loop.last.reason.text, DEADLINE_S)
        real = rig.receiver.latest()["hand"].position.copy()  # the hand stands still
        before = rig.receiver.counters()
        spoof = MocapSender(
            rig.receiver.address, motion=lambda t: (FAR, np.zeros(3)), rate_hz=RATE_HZ, source=(HOST, 0)
        ).start()
        try:
            levels = []
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                levels.append(rig.level)
                time.sleep(0.001)
        finally:
            spoof.stop()
        assert set(levels) == {Level.STOP}
        assert wait_for(
            lambda: (
                counter_deltas(rig, before).get("unsigned", 0) + counter_deltas(rig, before).get("kernel_dropped", 0)
                >= spoof.sent
            ),
            DEADLINE_S,
        ), counter_deltas(rig, before)
        assert np.array_equal(rig.receiver.latest()["hand"].position, real)
        assert counter_deltas(rig, before).get("conflicting", 0) == 0


def test_a_second_bridge_is_stop_until_one_has_been_silent_for_the_stale_limit(clean):
    """Two valid streams for the hand (a forgotten second bridge with the cell's key, on another
    port): STOP with the reason from its first accepted datagram, whatever either says (here both
    say "far away"); once it stops, CLEAR after the stale limit and the release hold."""
    rig = clean
    with streaming(rig):
        before = rig.receiver.counters()
        t_start = time.monotonic()
        # 200 Hz: any rate is a conflict (a sample every 5 ms, well inside the stale limit); a second
        # 2 kHz sender thread in this process starved the monitor's robot reader of the GIL, so the
        # STOP's reason was the robot's stale sample, not the conflict under test.
        second = MocapSender(
            rig.receiver.address,
            motion=lambda t: (FAR, np.zeros(3)),
            rate_hz=200.0,
            source=(HOST, 0),
            key=rig.emulated.mocap_key,
        ).start()
        try:
            a = rig.first_stop(DEADLINE_S, "conflicting mocap streams for hand", t_start)
            record("second bridge starts", "-> STOP (conflict)", a.t - t_start, TICK_S + MARGIN_S)
            assert f"{HOST}:{second.address[1]}" in a.reason.text and a.reason.kind == "bad_input", a.reason
            levels = []
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                levels.append(rig.level)
                time.sleep(0.001)
            assert set(levels) == {Level.STOP}  # as long as both send
        finally:
            second.stop()
        t_silent = time.monotonic()
        t = when(lambda: rig.level == Level.CLEAR)
        record("second bridge stops", "-> CLEAR", t - t_silent, SAFETY.stale_limit_s + RELEASE_BOUND_S, recovery=True)
        assert counter_deltas(rig, before)["conflicting"] > 0


# ----------------------------------------------------------------------------- robot link


@pytest.mark.parametrize("fault", ["silence", "drop"])
def test_robot_link_silent_or_dropped_is_stop_and_recovers(clean, fault):
    """``silence``: RTDE stays connected, nothing is sent; ``drop``: the sockets close. Either is
    STOP once the newest robot sample is older than the stale limit; after ``resume`` a silent
    link streams again at once, a dropped one once the link child has reconnected."""
    rig = clean
    name = {"silence": "robot link silent (TCP open)", "drop": "robot link dropped"}[fault]
    before = rig.cell.robot.stats()
    with streaming(rig):
        t_fault = time.monotonic()
        dashboard_command(HOST, f"emulator {fault}", EMULATOR_COMMAND_S)
        try:
            a = rig.first_stop(reason="robot sample stale", after=t_fault)
            last = rig.loop.robot.t
            record(name, "-> STOP", a.t - last, STALE_BOUND_S)
            t = when(lambda: rig.bracelet.state.mode == "STOP")
            record(name, "-> bracelet shows STOP", t - last, STALE_BOUND_S + 0.05)
            time.sleep(1.0)
        finally:
            dashboard_command(HOST, "emulator resume", EMULATOR_COMMAND_S)
        t_resume = time.monotonic()
        t = when(lambda: rig.level == Level.CLEAR)
        # a dropped link: the child retries with a backoff of at most RECONNECT_RETRY_S[1], and
        # ur_rtde's reconnect (receive, IO, control: the script upload) takes ~1 s here
        reconnect_s = RECONNECT_RETRY_S[1] + 1.5 if fault == "drop" else 0.0
        record(name, "resume -> CLEAR", t - t_resume, reconnect_s + RELEASE_BOUND_S, recovery=True)
    if fault == "drop":  # the child reconnected, or ended (an interface it had to abandon kept its
        # connection, and the controller would keep that connection's input fields) and a new one connected
        after = rig.cell.robot.stats()
        assert after.reconnects + after.respawns > before.reconnects + before.respawns


# ----------------------------------------------------------------------------- bracelet

SLOW = CONFIG.robot.warn_speed_fraction
HAPTIC_STALE_S = 0.3  # RecyGlide(stale_s) default: healthy turns False without an OK for this long
SLIDER_S = 0.05  # reactions thread + speed slider through the link child + next RTDE package


def test_bracelet_disappears_slows_the_robot_and_returns(clean):
    rig = clean
    with streaming(rig):
        assert wait_for(lambda: abs(rig.slider() - 1.0) < 1e-6, DEADLINE_S)
        t0 = time.monotonic()
        rig.bracelet.disappear()
        t = when(lambda: not rig.haptic.healthy)
        record("bracelet disappears", "-> unhealthy", t - t0, HAPTIC_STALE_S + MARGIN_S)
        t = when(lambda: abs(rig.slider() - SLOW) < 1e-6)
        record("bracelet disappears", "-> robot slowed", t - t0, HAPTIC_STALE_S + SLIDER_S + MARGIN_S)
        time.sleep(1.0)  # long enough for the reopen backoff to reach its maximum
        t0 = time.monotonic()
        rig.bracelet.reappear()
        t = when(lambda: rig.haptic.healthy)
        reopen_max = rig.haptic.reopen_max_s
        record("bracelet disappears", "reappear -> healthy", t - t0, reopen_max + MARGIN_S, recovery=True)
        t = when(lambda: abs(rig.slider() - 1.0) < 1e-6)
        record("bracelet disappears", "reappear -> full speed", t - t0, reopen_max + SLIDER_S + MARGIN_S, recovery=True)


@pytest.mark.parametrize("fault", ["deaf", "err"])
def test_bracelet_deaf_or_refusing_slows_the_robot(clean, fault):
    rig = clean
    with streaming(rig):
        assert wait_for(lambda: abs(rig.slider() - 1.0) < 1e-6, DEADLINE_S)
        t0 = time.monotonic()
        rig.bracelet.fault = fault
        t = when(lambda: not rig.haptic.healthy)
        record(f"bracelet {fault}", "-> unhealthy", t - t0, HAPTIC_STALE_S + MARGIN_S)
        t = when(lambda: abs(rig.slider() - SLOW) < 1e-6)
        record(f"bracelet {fault}", "-> robot slowed", t - t0, HAPTIC_STALE_S + SLIDER_S + MARGIN_S)
        t0 = time.monotonic()
        rig.bracelet.fault = None
        t = when(lambda: rig.haptic.healthy)
        record(f"bracelet {fault}", "cleared -> healthy", t - t0, rig.haptic.heartbeat_s + MARGIN_S, recovery=True)
        t = when(lambda: abs(rig.slider() - 1.0) < 1e-6)
        record(
            f"bracelet {fault}",
            "cleared -> full speed",
            t - t0,
            rig.haptic.heartbeat_s + SLIDER_S + MARGIN_S,
            recovery=True,
        )


# ----------------------------------------------------------------------------- disk full


@pytest.fixture
def small_disk(tmp_path):
    """An 800 kB tmpfs: the recording fills it 1.5-2.5 s into the test's 4 s run, late enough that
    each file has had a few of its 0.5 s blocks written whatever the order in which its sources
    start (at 200 kB the disk was full before a late-starting hand had its first block: 56 rows)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=800k", "tmpfs", str(mount)], check=True)
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small tmpfs needs root")
def test_disk_full_while_recording(tmp_path, small_disk, caplog):
    """The monitor goes on taking every sample, the loss is counted and logged, and what was
    written before the disk filled reads back."""
    hand = Hand(point_at_distance(Q_STILL, 0.4))
    config = dataclasses.replace(demo_config(DISK_HOST), bodies=ONE_HAND)
    caplog.set_level(logging.ERROR, logger="coboguider.recording.writer")
    with EmulatedCell(
        small_disk / "rec", config, motion=hand, trajectory=static_trajectory(tmp_path / "s.csv"), auto_resume=False
    ) as emulated:
        cell = emulated.cell
        stats = cell.run(4.0)
        recorder = cell.recorder
        steps, body_samples = stats.steps, stats.body_samples
        latencies = np.array(stats.latencies_s[len(stats.latencies_s) // 2 :])  # the second half: disk full
        counters = cell.receiver.counters()
    print(
        f"\n  disk full: {steps} steps in 4 s, {body_samples} hand samples, recorder counts {recorder.counts}, "
        f"dropped {recorder.dropped}; latency p99 while full {np.percentile(latencies, 99) * 1e6:.0f} µs"
    )
    # The monitor kept taking every sample: each one the receiver accepted reached the loop and
    # none overflowed the socket's buffer; and it kept stepping while the disk was full.
    assert body_samples == counters["accepted"] > 0 and counters["kernel_dropped"] == 0
    assert len(latencies) > 0 and steps > 0
    # A recorder that waited on the full disk in the loop's thread would hold every sample for
    # its wait (retries, a blocking flush: a second or more), so the typical step of the second
    # half would be that late; a busy machine delays single steps (p99 3-7 ms measured on the
    # shared 2-core VM, docs/faults.md; one of 0.59 s seen while another suite ran), not most.
    assert np.median(latencies) < 0.5
    assert recorder.dropped > 0 and recorder.error
    assert any("failed" in r.getMessage() for r in caplog.records)
    robot = read_robot_trace(small_disk / "rec" / "robot.csv", skip_bad_rows=True)
    hand_trace = read_body_traces(small_disk / "rec" / "bodies.csv", skip_bad_rows=True)["hand"]
    print(
        f"  readable after the disk filled: robot {len(robot.t)} rows, hand {len(hand_trace.t)} rows, "
        f"skipped {robot.skipped} {hand_trace.skipped}"
    )
    assert len(robot.t) > 10 and len(hand_trace.t) > 100
    # every row handed to the recorder is either in its file (complete) or counted as dropped
    complete = {
        name: complete_rows(small_disk / "rec" / name) for name in ("robot.csv", "bodies.csv", "assessment.csv")
    }
    assert complete["robot.csv"] == len(robot.t) and complete["bodies.csv"] == len(hand_trace.t)
    assert sum(complete.values()) + recorder.dropped == sum(recorder.counts.values())
    assert recorder.counts["robot"] == stats.robot_samples and recorder.counts["body"] == stats.body_samples


def complete_rows(path) -> int:
    """Data rows ended by a line break with as many cells as the header (a torn row is not)."""
    import csv

    lines = open(path, newline="").read().split("\n")[:-1]  # the piece after the last break is torn
    rows = list(csv.reader(lines))
    return sum(1 for row in rows[1:] if len(row) == len(rows[0]))
