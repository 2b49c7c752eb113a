"""The RecyGlide driver (:mod:`coboguider.io.haptic.driver`) on a real pty against the Python emulator
and the bracelet firmware's own protocol core."""

from __future__ import annotations

import logging
import statistics
import threading
import time

import numpy as np
import pytest
from bracelets import DEADLINE_S, EMULATOR_ONLY, WATCHDOG_S, renders
from support import wait_for

from coboguider.emulators.recyglide import STATE_LOST, STATE_OFF
from coboguider.io.haptic import RecyGlide
from coboguider.monitor.cues import CUE_OFF, CUE_STOP, HapticCue


@pytest.fixture
def driver(bracelet):
    glide = RecyGlide(str(bracelet.link), reopen_initial_s=0.02, reopen_max_s=0.1)
    assert wait_for(lambda: glide.healthy, DEADLINE_S), glide.last_error
    yield glide
    glide.close()


def cue_commands(bracelet) -> list:
    return [r.command for r in bracelet.received if r.command is not None and r.command.name != "H"]


def test_cues_arrive_in_order(bracelet, driver):
    sent = [HapticCue(0.1 * i, 0.05 * i, -0.9 + 0.3 * i, 0.1 + 0.1 * i) for i in range(1, 7)]
    for cue in sent:
        driver.send(cue)
        assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S), bracelet.state
    positions = [c.values[0] for c in cue_commands(bracelet) if c.name == "C"]
    assert positions == pytest.approx([cue.position for cue in sent])
    seqs = [r.command.seq for r in bracelet.received if r.command is not None]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_newest_cue_wins_a_burst(bracelet, driver):
    n = 300
    burst = [HapticCue(0.5, 0.5, -1.0 + 2.0 * i / (n - 1), 0.5) for i in range(n)]
    for cue in burst:
        driver.send(cue)
    assert wait_for(lambda: renders(bracelet, burst[-1]), DEADLINE_S), bracelet.state
    stats = driver.stats()
    assert stats.cues_sent == n
    assert stats.cues_superseded + stats.cues_written + stats.cues_unchanged == n
    assert stats.cues_superseded >= n // 2, stats
    positions = [c.values[0] for c in cue_commands(bracelet) if c.name == "C"]
    assert positions == sorted(positions) and positions[-1] == 1.0
    assert len(positions) < n


def test_stop_pattern_arrives_and_off_clears_it(bracelet, driver):
    driver.send(HapticCue(0.3, 0.0, 0.6, 0.3))
    assert wait_for(lambda: bracelet.state.mode == "CUE", DEADLINE_S)
    driver.send(CUE_STOP)
    assert wait_for(lambda: bracelet.state.mode == "STOP", DEADLINE_S)
    assert bracelet.state.wire() == "STOP 0.000 1.000 1.000 1.000"
    assert cue_commands(bracelet)[-1].name == "S"
    driver.send(CUE_OFF)
    assert wait_for(lambda: bracelet.state == STATE_OFF, DEADLINE_S)
    assert cue_commands(bracelet)[-1].name == "O"


def test_heartbeat_keeps_the_device_on(bracelet, driver):
    cue = HapticCue(0.4, 0.4, 0.0, 0.4)
    driver.send(cue)
    assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S)
    start = time.monotonic()
    time.sleep(3 * WATCHDOG_S)
    assert renders(bracelet, cue)
    assert not any(text.startswith("watchdog") for _, text in bracelet.events)
    times = [r.t for r in bracelet.received if r.t >= start and r.command is not None]
    heartbeats = [r for r in bracelet.received if r.t >= start and r.command and r.command.name == "H"]
    # Without heartbeats the device would be off after one period; with them it stayed on for
    # three (above), every gap shorter than its watchdog. How many came depends on how often the
    # driver's thread ran: at least one per period is what keeps the device on.
    assert len(heartbeats) >= 3 and max(np.diff(times)) < WATCHDOG_S
    assert driver.healthy


@EMULATOR_ONLY
def test_silent_device_times_out_and_driver_restores_the_cue(bracelet, driver, caplog):
    cue = HapticCue(0.0, 0.7, -0.5, 0.7)
    driver.send(cue)
    assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S)
    bracelet.fault = "deaf"
    with caplog.at_level(logging.WARNING, logger="coboguider.io.haptic"):
        assert wait_for(lambda: not driver.healthy, DEADLINE_S)
        assert wait_for(lambda: bracelet.state == STATE_LOST, DEADLINE_S)  # device-side: "monitor lost"
        assert wait_for(lambda: driver.stats().timeouts >= 3, DEADLINE_S)
    assert "no reply" in driver.last_error
    assert caplog.text.count("no reply") == 1, "one warning per silence, not one per heartbeat"
    bracelet.fault = None
    assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S), "driver did not re-send the cue"
    assert wait_for(lambda: driver.healthy, DEADLINE_S)
    assert driver.stats().resends >= 2  # once at connect, once after the device went off


@EMULATOR_ONLY
def test_err_replies_are_counted_and_make_the_driver_unhealthy(bracelet, driver, caplog):
    bracelet.fault = "err"
    with caplog.at_level(logging.WARNING, logger="coboguider.io.haptic"):
        assert wait_for(lambda: driver.stats().err_replies >= 2, DEADLINE_S)
        assert wait_for(lambda: not driver.healthy, DEADLINE_S)
    assert "device answered ERR" in caplog.text and "busy" in caplog.text
    bracelet.fault = None
    assert wait_for(lambda: driver.healthy, DEADLINE_S)


def test_device_disappears_and_returns(bracelet, driver):
    driver.send(HapticCue(0.2, 0.2, 0.0, 0.2))
    assert wait_for(lambda: bracelet.state.mode == "CUE", DEADLINE_S)
    bracelet.disappear()
    gone = time.perf_counter()
    assert wait_for(lambda: not driver.healthy, DEADLINE_S)
    unhealthy_after_s = time.perf_counter() - gone
    assert not driver.connected
    sent_before = driver.stats().cues_sent
    durations, results = [], []

    def send_while_gone():
        for i in range(2000):
            t0 = time.perf_counter()
            results.append(driver.send(HapticCue(0.9, 0.1, i / 2000.0, 0.9)))
            durations.append(time.perf_counter() - t0)

    # send() while the device is gone must not block: proved structurally, the 2000 calls all
    # return while the device is still gone (it comes back only after this thread has ended,
    # so a send() that waited for the port could not return). The deadline is seconds, about a
    # thousand times what the calls take, so only a real block misses it, never a busy machine.
    sender = threading.Thread(target=send_while_gone, daemon=True)
    sender.start()
    sender.join(timeout=10.0)
    assert not sender.is_alive(), "send() blocked while the device was gone"
    assert results == [False] * 2000  # none written: the port is gone
    last = HapticCue(0.9, 0.1, 0.75, 0.9)
    driver.send(last)
    stats = driver.stats()
    assert stats.cues_sent - sent_before == 2001
    assert wait_for(lambda: "cannot open port" in driver.last_error, DEADLINE_S)  # at least one failed reopen attempt
    bracelet.reappear()
    back = time.perf_counter()
    assert wait_for(lambda: driver.healthy, DEADLINE_S), driver.last_error
    reconnect_s = time.perf_counter() - back
    assert wait_for(lambda: renders(bracelet, last), DEADLINE_S), bracelet.state  # the newest cue, held meanwhile
    stats = driver.stats()
    assert stats.connects == 2 and stats.port_losses == 1
    print(
        f"\nunhealthy {unhealthy_after_s * 1e3:.2f} ms after the device vanished; "
        f"healthy {reconnect_s * 1e3:.1f} ms after it returned; send() while gone: "
        f"median {statistics.median(durations) * 1e6:.1f} us, max {max(durations) * 1e6:.1f} us"
    )


@pytest.mark.parametrize("bad", [None, HapticCue(left="loud"), HapticCue(0.5, float("nan"), 0.0, 0.5)])
def test_malformed_cue_renders_the_stop_pattern(bracelet, driver, bad, caplog):
    with caplog.at_level(logging.ERROR, logger="coboguider.io.haptic"):
        driver.send(bad)
        assert wait_for(lambda: bracelet.state.mode == "STOP", DEADLINE_S)
    assert "STOP pattern" in caplog.text
    good = HapticCue(0.1, 0.2, 0.3, 0.4)
    driver.send(good)  # the writer thread survived
    assert wait_for(lambda: renders(bracelet, good), DEADLINE_S)


def test_close_turns_the_bracelet_off(bracelet):
    glide = RecyGlide(str(bracelet.link))
    glide.send(HapticCue(0.5, 0.5, 0.0, 0.5))
    assert wait_for(lambda: bracelet.state.mode == "CUE", DEADLINE_S)
    glide.close()  # waits (bounded) for the device to confirm "O"
    assert bracelet.state == STATE_OFF
    assert cue_commands(bracelet)[-1].name == "O"
    n = len(bracelet.received)
    glide.close()
    glide.send(CUE_STOP)  # after close: ignored, no exception, nothing written
    time.sleep(0.05)
    assert len(bracelet.received) == n and not glide.connected


def test_round_trip_numbers(bracelet, driver):
    n = 300
    end_to_end = []
    written_by_send = []
    for i in range(n):
        cue = HapticCue(0.5, 0.5, -1.0 + 2.0 * i / (n - 1), (i % 10) / 10 + 0.05)
        t0 = time.perf_counter()
        written_by_send.append(driver.send(cue))
        assert wait_for(lambda: renders(bracelet, cue), DEADLINE_S, poll_s=2e-5)
        end_to_end.append(time.perf_counter() - t0)
        time.sleep(driver.min_interval_s)
    stats = driver.stats()
    # every frame written (each cue and its heartbeats) is answered, or on a machine busy for
    # longer than reply_timeout_s counted as a timeout (its late reply then has no round trip)
    assert stats.write_latency.n >= n and stats.round_trip.n + stats.timeouts >= 2 * n
    assert stats.err_replies == 0 and stats.bad_replies == 0
    # Every cue was written, none held back and superseded; cues due at once (min_interval_s
    # passed) are written by send() itself, in the caller's thread, before it returns (no
    # hand-over). The rare exception is load, not design: a cue that meets the rest of a partial
    # write, or a re-send the port thread just made, is finished by the port thread.
    assert stats.cues_written == n and stats.cues_superseded == 0
    assert sum(written_by_send) > 0.9 * n, ([i for i, w in enumerate(written_by_send) if not w], stats)
    # (The latencies are printed; sub-millisecond medians on an idle 2-core VM.)
    print(
        f"\nsend->written median {stats.write_latency.median_s * 1e6:.0f} us, "
        f"p99 {stats.write_latency.p99_s * 1e6:.0f} us; "
        f"written->reply median {stats.round_trip.median_s * 1e6:.0f} us, "
        f"p99 {stats.round_trip.p99_s * 1e6:.0f} us; "
        f"send->device state median {statistics.median(end_to_end) * 1e6:.0f} us, "
        f"p99 {np.percentile(end_to_end, 99) * 1e6:.0f} us"
    )


def test_mode_changes_go_at_once_finer_updates_are_rate_limited(bracelet):
    # "At once" is told from "after min_interval_s" by a margin a busy machine cannot eat: the
    # interval is 30 s, a mode change must show within DEADLINE_S (10 s; the test does not wait
    # for the interval, so it costs no time).
    glide = RecyGlide(str(bracelet.link), min_interval_s=30.0)
    try:
        assert wait_for(lambda: glide.healthy, DEADLINE_S), glide.last_error
        first, finer = HapticCue(0.3, 0.3, 0.0, 0.3), HapticCue(0.6, 0.6, 0.0, 0.6)
        origin = time.perf_counter()
        glide.send(first, origin_s=origin)  # OFF -> CUE: a warning starts
        assert wait_for(lambda: renders(bracelet, first), DEADLINE_S)
        glide.send(finer)  # same mode, finer intensity: waits for min_interval_s
        assert not wait_for(lambda: renders(bracelet, finer), 0.3)
        glide.send(CUE_STOP)  # CUE -> STOP: at once
        assert wait_for(lambda: bracelet.state.mode == "STOP", DEADLINE_S)
        stats = glide.stats()
        assert stats.onset_latency.n == 2 and stats.onset_latency.max_s < DEADLINE_S
        assert stats.origin_latency.n == 2 and stats.origin_latency.median_s >= 0.0
    finally:
        glide.close()
