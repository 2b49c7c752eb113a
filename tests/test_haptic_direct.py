"""The RecyGlide driver writes due cues from the caller's thread, on a real pty.

A raw pseudo-terminal stands in for the serial port: its master is the device side, read (or
deliberately not read) by the test, so what reached the wire, and when, is observed directly.
"""

from __future__ import annotations

import os
import select
import time

import pytest

from coboguider.haptics import CUE_OFF, CUE_STOP, HapticCue
from coboguider.io.haptic import RecyGlide, decode_frame
from support import raw_pty, wait_for


@pytest.fixture(name="raw_pty")
def raw_pty_fixture():
    with raw_pty() as pty:
        yield pty


def readable(fd: int) -> bool:
    return bool(select.select([fd], [], [], 0)[0])


def drain(fd: int) -> bytes:
    data = b""
    while readable(fd):
        try:
            data += os.read(fd, 65536)
        except BlockingIOError:
            break
    return data


def bodies(data: bytes) -> list[str]:
    """Every line on the wire as a frame body (raises on a torn or corrupt frame)."""
    *lines, rest = data.split(b"\n")
    assert rest == b"", f"torn frame at the end: {rest!r}"
    return [decode_frame(line) for line in lines]


def connected_driver(port: str, **kwargs) -> RecyGlide:
    driver = RecyGlide(port, heartbeat_s=10.0, **kwargs)
    assert wait_for(lambda: driver.connected, 5.0), driver.last_error
    return driver


def fill_until_partial(driver: RecyGlide) -> int:
    """Send mode changes (each due at once) until a write goes partial; how many were sent."""
    sent = 0
    while driver.stats().partial_writes == 0 and sent < 200_000:
        driver.send(CUE_STOP if sent % 2 else CUE_OFF)
        sent += 1
    assert driver.stats().partial_writes > 0, "the pty never filled up"
    return sent


def test_a_due_cue_is_on_the_wire_when_send_returns(raw_pty):
    master, port = raw_pty
    driver = connected_driver(port, min_interval_s=0.2, hold_grace_s=10.0)
    try:
        assert wait_for(lambda: readable(master), 1.0)  # the resync at connect
        time.sleep(0.05)
        drain(master)
        cue = HapticCue(0.4, 0.2, 0.1, 0.3)
        assert driver.send(cue)  # OFF -> CUE: due at once, written by this call
        assert readable(master), "send() returned True before the bytes were on the wire"
        assert [b.split(" ")[0] for b in bodies(drain(master))] == ["C", "V"]
        finer = HapticCue(0.5, 0.2, 0.1, 0.3)
        assert not driver.send(finer)  # same mode within min_interval_s: held back
        assert not readable(master)
        time.sleep(0.25)
        newest = HapticCue(0.6, 0.2, 0.1, 0.3)
        assert driver.send(newest)  # due now: the newest cue goes, by this call
        assert bodies(drain(master))[1].endswith("0.600 0.200")
        stats = driver.stats()
        assert stats.cues_superseded == 1 and stats.cues_written == 2 and stats.partial_writes == 0
    finally:
        driver.close()


def test_a_held_back_cue_is_written_by_the_port_thread_when_no_send_comes(raw_pty):
    master, port = raw_pty
    driver = connected_driver(port, min_interval_s=0.05, hold_grace_s=0.05)
    try:
        assert driver.send(HapticCue(0.4, 0.2, 0.1, 0.3))
        assert not driver.send(HapticCue(0.7, 0.2, 0.1, 0.3))
        assert wait_for(lambda: b"0.700" in drain(master), 1.0)
    finally:
        driver.close()


def test_partial_writes_never_tear_a_frame(raw_pty):
    """Nobody reads the device side until the kernel's buffer is full: writes go partial, the
    rest is kept and goes first; once the device reads again every byte forms whole frames."""
    master, port = raw_pty
    driver = connected_driver(port, write_timeout_s=30.0)
    try:
        sent = fill_until_partial(driver)
        stats = driver.stats()
        assert stats.cues_superseded > 0  # while the rest waits, cues stay pending (newest wins)
        wire = b""
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and (driver.stats().partial_writes == stats.partial_writes
                                               or not wire.endswith(b"\n")):
            wire += drain(master)
            driver.send(CUE_STOP if sent % 2 else CUE_OFF)  # the rest goes first, then new frames
            sent += 1
            time.sleep(0.001)
        time.sleep(0.05)
        wire += drain(master)
        frames = bodies(wire)
        seqs = [int(b.split(" ")[1]) for b in frames]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "a frame was lost or duplicated"
        assert driver.connected and driver.stats().port_losses == 0
    finally:
        driver.close()


def test_a_stalled_port_is_lost_and_reopened(raw_pty):
    master, port = raw_pty
    driver = connected_driver(port, write_timeout_s=0.05, reopen_initial_s=0.01)
    try:
        fill_until_partial(driver)
        assert wait_for(lambda: driver.stats().port_losses == 1, 1.0), driver.last_error
        assert "write stalled" in driver.last_error
        drain(master)
        assert wait_for(lambda: driver.stats().connects == 2, 2.0), driver.last_error
    finally:
        driver.close()
