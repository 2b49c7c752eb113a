"""The mocap link as a safety channel (IEC 61784-3's communication errors; the table of
docs/mocap-protocol.md, one test per row, and the restarts): the emulated cell's live monitor
and a real sender emulator in a process of its own (two for insertion and masquerade), over
real UDP sockets (tests/mocap_channel.py).

Each test asserts by levels, counters and the samples' true ages, never by wall-clock bounds: no
step that is not STOP assessed a sample older than the stale limit, whatever the fault. The times
printed (error -> STOP) are the measurements of the docs' table."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from mocap_channel import NEAR, DelayingRelay, finished, monitored, sender
from support import wait_for

from coboguider.core.state import Level
from coboguider.io.mocap.keys import new_key_ring, write_key_file

DEADLINE_S = 60.0
"""How long a test waits for a condition that must come (polls: returns as soon as it holds)."""


def never_clear_when_stale(events, limit_s: float) -> None:
    """The rule: no step that is not STOP assessed a sample older than the stale limit."""
    bad = [e for e in events if e[1] != Level.STOP and e[3] > limit_s]
    assert not bad, bad[:3]


def stop_after_good(events) -> tuple[float, set[str]]:
    """(time from the arrival of the last sample a non-STOP step used to the first STOP after
    that step, s; the reasons of the STOPs after it): the error -> STOP time when every datagram
    after the error is refused."""
    last = max(i for i, e in enumerate(events) if e[1] != Level.STOP)
    stops = [e for e in events[last + 1 :] if e[1] == Level.STOP]
    return stops[0][0] - events[last][6], {e[2].split(":")[0] for e in stops}


def run(tmp_path, host: str, duration_s: float, *options: str, **mocap):
    """One sender (FAR hand, ``options``) straight to the monitor; (events, counters, stale limit)."""
    with monitored(tmp_path, host, **mocap) as (emulated, steps):
        config = emulated.config
        finished(sender(emulated.cell.receiver.address, host, config.mocap.key_file, duration_s, *options))
        assert wait_for(lambda: steps.events and steps.events[-1][1] == Level.STOP, DEADLINE_S)  # the end: silence
        counters = emulated.cell.receiver.counters()
    return steps.events, counters, config.safety.stale_limit_s


def test_corruption_every_datagram_from_1s_is_dropped_and_stop_follows(tmp_path):
    events, counters, limit = run(tmp_path, "127.0.0.81", 2.5, "--corrupt", "1", "--faults-from", "1.5")
    never_clear_when_stale(events, limit)
    assert counters["bad_mac"] > 1000 and counters["accepted"] > 1000, counters
    took, reasons = stop_after_good(events)
    assert "hand sample stale" in reasons, reasons  # (the robot's may come first on a busy machine)
    print(f"corruption: last good datagram -> STOP {took * 1e3:.1f} ms")


def test_unintended_repetition_a_frozen_bridge_is_stop(tmp_path):
    events, counters, limit = run(tmp_path, "127.0.0.82", 2.5, "--freeze", "1.5")
    never_clear_when_stale(events, limit)
    assert counters["duplicate"] > 1000, counters
    took, reasons = stop_after_good(events)
    assert "hand sample stale" in reasons, reasons  # (the robot's may come first on a busy machine)
    print(f"repetition (frozen bridge): last new datagram -> STOP {took * 1e3:.1f} ms")


def test_incorrect_sequence_the_older_of_each_swapped_pair_is_dropped(tmp_path):
    """Every datagram swapped with the next from 1.5 s: the late one of each pair is refused, the
    newer data carries on (at half the rate): the monitor stays CLEAR on fresh samples."""
    events, counters, limit = run(tmp_path, "127.0.0.83", 2.5, "--reorder", "1", "--faults-from", "1.5")
    never_clear_when_stale(events, limit)
    assert counters["replayed"] > 500, counters
    during = [e for e in events if e[1] == Level.CLEAR]
    assert len(during) > 100 and max(e[3] for e in during) <= limit
    print(
        f"incorrect sequence: {counters['replayed']} late datagrams dropped, CLEAR on samples at most "
        f"{max(e[3] for e in during) * 1e3:.1f} ms old"
    )


def test_loss_a_stall_is_stop_and_the_stream_comes_back(tmp_path):
    events, counters, limit = run(tmp_path, "127.0.0.84", 3.0, "--stall", "1.5", "1.0")
    never_clear_when_stale(events, limit)
    levels = [e[1] for e in events]
    first_stop = next(i for i, e in enumerate(events) if e[1] == Level.STOP and Level.CLEAR in levels[:i])
    assert Level.CLEAR in levels[first_stop:], "CLEAR again after the stall"
    took, reasons = stop_after_good(events[: first_stop + 1])
    assert reasons <= {"hand sample stale", "robot sample stale"}, reasons
    print(f"loss (1 s stall): last datagram -> STOP {took * 1e3:.1f} ms")


def through_relay(tmp_path, host: str, delay_s, duration_s: float):
    with monitored(tmp_path, host) as (emulated, steps):
        relay = DelayingRelay(emulated.cell.receiver.address, host, delay_s).start()
        try:
            finished(sender(relay.address, host, emulated.config.mocap.key_file, duration_s))
            assert wait_for(lambda: relay.idle, DEADLINE_S)
        finally:
            relay.stop()
        counters = emulated.cell.receiver.counters()
        config = emulated.config
    return steps.events, counters, relay, config


def test_delay_from_the_first_datagram_through_a_relay_is_stop_throughout(tmp_path):
    """0.3 s from the first datagram on: the clock tracking cannot see it (no datagram is faster),
    the challenge's round trip does: every sample is late, the monitor never leaves STOP."""
    events, counters, relay, config = through_relay(tmp_path, "127.0.0.85", lambda t: 0.3, 3.0)
    limit = config.safety.stale_limit_s
    assert counters["accepted"] > 1000 and counters["late"] == counters["accepted"], counters
    assert relay.challenges > 50
    assert len(events) > 100 and {e[1] for e in events} == {Level.STOP}
    hand = [e for e in events if np.isfinite(e[3])]
    assert hand and all(e[4] >= 0.3 and e[5] >= e[4] for e in hand)  # the bound is never below the truth
    assert any("hand sample stale" in e[2] for e in hand)
    never_clear_when_stale(events, limit)
    print(
        f"0.3 s constant delay: {len(events)} steps, all STOP; delay bound - true delay median "
        f"{np.median([e[5] - e[4] for e in hand]) * 1e3:.2f} ms"
    )


def test_a_delay_growing_to_1_5_s_through_a_relay_is_stop_once_past_the_stale_limit(tmp_path):
    """0 for 1.5 s, then growing to 1.5 s over 3 s: CLEAR while fresh, STOP once the samples are
    older than the stale limit, and never CLEAR again."""
    ramp = lambda t: min(max(t - 1.5, 0.0) / 3.0, 1.0) * 1.5  # noqa: E731
    events, counters, relay, config = through_relay(tmp_path, "127.0.0.86", ramp, 5.0)
    limit, period = config.safety.stale_limit_s, config.mocap.challenge_period_s
    never_clear_when_stale(events, limit)
    assert any(e[1] == Level.CLEAR for e in events), "never CLEAR with fresh data"
    hand = [e for e in events if np.isfinite(e[3])]
    assert all(e[5] >= e[4] for e in hand)
    assert counters["late"] > 1000
    last_clear = max(i for i, e in enumerate(events) if e[1] != Level.STOP)
    after = events[last_clear + 1 :]
    assert after and all(e[1] == Level.STOP for e in after)
    passed = next(r + h for r, h in relay.held if h > limit)  # the first datagram held past the limit leaves
    print(
        f"growing delay: last non-STOP step on a sample {events[last_clear][3] * 1e3:.1f} ms old "
        f"(on the way {events[last_clear][4] * 1e3:.1f} ms); delay passing the {limit * 1e3:.0f} ms limit -> "
        f"STOP {(after[0][0] - passed) * 1e3:.1f} ms (the bound: limit + challenge period {(limit + period) * 1e3:.0f} ms)"
    )


def test_a_held_then_released_burst_and_a_growing_delay_in_the_sender_are_stop(tmp_path):
    """The sender's own faults: 0.3 s of samples held and sent at once, then a hold growing to 0.5 s.
    Before the burst (by the samples' own send times: the steps before the sender's first datagram
    are STOP for want of data, however long its start takes) the monitor is CLEAR on fresh samples."""
    burst_at_s = 1.5
    events, counters, limit = run(
        tmp_path, "127.0.0.87", 3.7, "--burst", str(burst_at_s), "0.3", "--delay-ramp", "2.5", "0.5", "0.5"
    )
    never_clear_when_stale(events, limit)
    assert counters["late"] > 500, counters
    sampled = [e for e in events if np.isfinite(e[4])]
    sent_s = np.array([e[6] - e[4] for e in sampled])  # arrival - on the way
    before_burst = [e[1] for e, sent in zip(sampled, sent_s - sent_s.min()) if sent < burst_at_s]
    assert Level.CLEAR in before_burst
    print(f"burst + growing hold in the sender: {counters['late']} late datagrams, none CLEAR")


def test_insertion_a_second_bridge_on_the_stream_is_stop(tmp_path):
    """Another bridge with the cell's key sends the same body part (its datagrams interleave with
    the real ones): conflicting streams, STOP, and CLEAR again once it is gone."""
    host = "127.0.0.88"
    with monitored(tmp_path, host) as (emulated, steps):
        key_file, to = emulated.config.mocap.key_file, emulated.cell.receiver.address
        real = sender(to, host, key_file, 4.0)
        assert wait_for(lambda: steps.events and steps.events[-1][1] == Level.CLEAR, DEADLINE_S)
        finished(sender(to, host, key_file, 1.0, at=NEAR))
        finished(real)
        counters = emulated.cell.receiver.counters()
        limit = emulated.config.safety.stale_limit_s
    never_clear_when_stale(steps.events, limit)
    assert counters["conflicting"] > 100, counters
    stops = [e for e in steps.events if "conflicting mocap streams" in e[2]]
    assert stops and all(e[1] == Level.STOP for e in stops)
    assert Level.CLEAR in [e[1] for e in steps.events if e[0] > stops[-1][0]]
    # the conflict is on the sample itself: STOP at the step that takes it
    print(f"insertion: conflicting sample arrival -> STOP {(stops[0][0] - stops[0][6]) * 1e3:.1f} ms")


def test_masquerade_and_addressing_foreign_datagrams_never_count(tmp_path):
    """While the real bridge streams a far hand: a hand at the tool from another address with the
    cell's key (masquerade by source), from the cell's address with another key (masquerade by
    key), and with the cell's key for another cell (addressing). None of them counts: CLEAR."""
    host = "127.0.0.89"
    other_key = tmp_path / "other.key"
    write_key_file(other_key, new_key_ring(1))
    with monitored(tmp_path, host) as (emulated, steps):
        key_file, to = emulated.config.mocap.key_file, emulated.cell.receiver.address
        real = sender(to, host, key_file, 4.0)
        assert wait_for(lambda: steps.events and steps.events[-1][1] == Level.CLEAR, DEADLINE_S)
        start = len(steps.events)
        foreign = [  # at 500 Hz each: four senders at 2 kHz would swamp two cores
            sender(to, "127.0.0.90", key_file, 1.0, "--rate", "500", at=NEAR),
            sender(to, host, str(other_key), 1.0, "--rate", "500", at=NEAR),
            sender(to, host, key_file, 1.0, "--cell", "2", "--rate", "500", at=NEAR),
        ]
        for proc in foreign:
            finished(proc)
        during = steps.events[start:]
        finished(real)
        counters = emulated.cell.receiver.counters()
    assert min(counters[k] for k in ("source_not_allowed", "bad_mac", "wrong_cell")) > 250, counters
    print(
        f"masquerade / addressing: {counters['source_not_allowed']} from another address, {counters['bad_mac']} "
        f"with another key, {counters['wrong_cell']} for another cell dropped; {len(during)} steps meanwhile"
    )
    never_clear_when_stale(during, emulated.config.safety.stale_limit_s)
    # CLEAR on the real hand; a STOP there may only be samples coming late on a busy machine
    assert len(during) > 100 and Level.CLEAR in {e[1] for e in during}
    assert all("sample stale" in e[2] for e in during if e[1] != Level.CLEAR), {e[2] for e in during}


def test_a_bridge_that_does_not_answer_is_refused_from_the_start(tmp_path, caplog):
    """Version 3 without echo, and version 2: never accepted (STOP: no sample), with the error
    line saying why, before anything was CLEAR."""
    for host, options in (("127.0.0.91", ("--no-echo",)), ("127.0.0.92", ("--version", "2"))):
        events, counters, _ = run(tmp_path / host, host, 1.5, *options)
        assert counters["accepted"] == 0 and counters["unchallenged"] > 1000, counters
        assert {e[1] for e in events} == {Level.STOP}
        reasons = {e[2] for e in events}
        assert any("no sample of body part 'hand'" in r for r in reasons)
        assert all("no sample of body part 'hand'" in r or "robot sample stale" in r for r in reasons), reasons
    assert "does not answer the freshness challenges" in caplog.text
    assert "sends version 2 datagrams" in caplog.text


def test_a_rebooted_bridge_is_resynchronised(tmp_path):
    """At 1.5 s its clock starts again (from 1 ms) after 0.3 s of silence: the first datagram echoing a
    challenge issued after the last accepted one resynchronises the stream; CLEAR again."""
    events, counters, limit = run(tmp_path, "127.0.0.93", 3.0, "--reboot", "1.5", "0.3")
    before = [e for e in events if 0 <= e[4] < 1.0]  # samples on the old clock (the monitor's own)
    after = [e for e in events if e[4] > 1.0]  # on the new one, started long after ours: ages unknown
    never_clear_when_stale(before, limit)
    assert counters["resyncs"] == 1 and counters["replayed"] == 0 and counters["accepted"] > 3000, counters
    assert Level.CLEAR in {e[1] for e in before}
    assert after and Level.CLEAR in {e[1] for e in after}
    assert all(e[5] <= limit for e in after if e[1] == Level.CLEAR)  # the receiver's bound of each


REPLAY = """
import socket, sys, time
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind((sys.argv[1], 0))
data = open(sys.argv[3], "rb").read()
while data:
    n = int.from_bytes(data[:2], "little")
    sock.sendto(data[2 : 2 + n], (sys.argv[1], int(sys.argv[2])))
    data = data[2 + n :]
    time.sleep(0.0005)
"""


def test_after_a_monitor_restart_an_old_capture_is_refused_before_the_first_live_datagram(tmp_path):
    """A stream captured in one run of the monitor, played back to the next run before the
    bridge has sent anything: every datagram echoes the old run's nonces (unknown_echo), nothing
    is accepted; the live bridge then is."""
    host = "127.0.0.94"
    with monitored(tmp_path / "first", host) as (emulated, steps):
        relay = DelayingRelay(emulated.cell.receiver.address, host, capture=True).start()
        finished(sender(relay.address, host, emulated.config.mocap.key_file, 1.0))
        assert wait_for(lambda: relay.idle, DEADLINE_S)
        relay.stop()
        key_file = emulated.config.mocap.key_file
        assert emulated.cell.receiver.counters()["accepted"] > 1000
    capture = tmp_path / "capture.bin"
    capture.write_bytes(b"".join(len(d).to_bytes(2, "little") + d for d in relay.captured))
    with monitored(tmp_path / "second", host, key_file=key_file) as (emulated, steps):
        to = emulated.cell.receiver.address
        subprocess.run([sys.executable, "-c", REPLAY, host, str(to[1]), str(capture)], check=True, timeout=60)
        counters = emulated.cell.receiver.counters
        refused = ("unknown_echo", "unchallenged", "accepted")
        assert wait_for(lambda: sum(counters()[k] for k in refused) >= len(relay.captured), DEADLINE_S)
        replayed = counters()
        # those taken before the first run's first challenge echo none; all the others an old nonce
        assert replayed["accepted"] == 0 and replayed["unknown_echo"] > 1000, replayed
        assert {e[1] for e in steps.events} == {Level.STOP}
        finished(sender(to, host, key_file, 2.0))
        assert Level.CLEAR in {e[1] for e in steps.events}
