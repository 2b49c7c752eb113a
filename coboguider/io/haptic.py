"""RecyGlide haptic bracelet driver over serial (Bluetooth SPP) with pyserial.

Wire protocol: see ``docs/haptic-protocol.md``. Every frame is one ASCII line
``$<body>*<HH>\\n`` where ``HH`` is the XOR of the body's bytes in upper-case hex.

The driver never blocks its caller: :meth:`RecyGlide.send` stores the newest cue
and wakes a writer thread, which owns the port. That thread writes cues (newest
wins), heartbeats, reads replies, counts ERR replies and timeouts, re-sends the
cue whenever the device reports a different state (device watchdog fired,
reconnect), detects a lost port and reopens it with exponential backoff.
Times are seconds (``time.perf_counter``).
"""

from __future__ import annotations

import logging
import math
import os
import re
import select
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import serial

from coboguider.haptics import CUE_OFF, CUE_STOP, HapticCue

logger = logging.getLogger(__name__)

MAX_FRAME_BYTES = 64
"""Longest frame on the wire, ``$`` to ``\\n`` included."""
SEQ_MODULO = 65536
"""Sequence numbers run 0..65535 and wrap."""
_FRAME_RE = re.compile(rb"\$([ -)+-~]+)\*([0-9A-F]{2})")


class FrameError(ValueError):
    """A line that is not a valid frame; ``reason`` is the protocol's ERR token."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def checksum(body: str) -> str:
    """XOR of the body's ASCII bytes as two upper-case hex digits."""
    value = 0
    for byte in body.encode("ascii"):
        value ^= byte
    return f"{value:02X}"


def encode_frame(body: str) -> bytes:
    """``$<body>*<HH>\\n`` as bytes."""
    return f"${body}*{checksum(body)}\n".encode("ascii")


def decode_frame(line: bytes) -> str:
    """The body of one received line (without its ``\\n``).

    Raises:
        FrameError: ``length`` (longer than ``MAX_FRAME_BYTES``), ``framing``
            (not ``$<printable ASCII without $ and *>*<HH>``) or ``checksum``.
    """
    if len(line) + 1 > MAX_FRAME_BYTES:
        raise FrameError("length")
    match = _FRAME_RE.fullmatch(line)
    if match is None or b"$" in match.group(1):
        raise FrameError("framing")
    body = match.group(1).decode("ascii")
    if checksum(body) != match.group(2).decode("ascii"):
        raise FrameError("checksum")
    return body


def format_unit(value: float) -> str:
    """A protocol number: fixed three decimals, never ``-0.000``."""
    text = f"{value:.3f}"
    return "0.000" if text == "-0.000" else text


def _clip(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def commands_for(cue: HapticCue) -> tuple[str, ...]:
    """Command bodies (without sequence numbers) that render ``cue``.

    A malformed cue (not a HapticCue, or a non-numeric or non-finite value)
    renders the STOP pattern (fail safe). Values are clipped to their protocol ranges.
    """
    try:
        left, right, position, force = (float(v) for v in (cue.left, cue.right, cue.position, cue.force))
        stop = bool(cue.stop)
    except (AttributeError, TypeError, ValueError):
        logger.error("malformed haptic cue %r: rendering the STOP pattern", cue)
        return ("S",)
    if stop or not all(math.isfinite(v) for v in (left, right, position, force)):
        if not stop:
            logger.error("non-finite haptic cue %r: rendering the STOP pattern", cue)
        return ("S",)
    left_, right_, force_ = (format_unit(_clip(v, 0.0, 1.0)) for v in (left, right, force))
    if left_ == right_ == force_ == "0.000":
        return ("O",)
    return (f"C {format_unit(_clip(position, -1.0, 1.0))} {force_}", f"V {left_} {right_}")


def expected_state(commands: tuple[str, ...]) -> str:
    """The device state (as in its ``OK`` replies) after ``commands`` from ``commands_for``."""
    if commands == ("S",):
        return "STOP 0.000 1.000 1.000 1.000"
    if commands == ("O",):
        return "OFF 0.000 0.000 0.000 0.000"
    _, position, force = commands[0].split(" ")
    _, left, right = commands[1].split(" ")
    return f"CUE {position} {force} {left} {right}"


@dataclass(frozen=True)
class LatencyStats:
    """Summary of latency samples, s."""

    n: int
    median_s: float
    p99_s: float
    max_s: float

    @staticmethod
    def of(samples) -> LatencyStats:
        values = np.asarray(list(samples), dtype=float)
        if values.size == 0:
            return LatencyStats(0, float("nan"), float("nan"), float("nan"))
        return LatencyStats(
            int(values.size),
            float(np.median(values)),
            float(np.percentile(values, 99)),
            float(values.max()),
        )


@dataclass(frozen=True)
class RecyGlideStats:
    """Counters and latencies of a :class:`RecyGlide` driver.

    Attributes:
        cues_sent: calls to ``send``.
        cues_superseded: cues replaced by a newer one before being written.
        cues_unchanged: cues taken by the writer but equal on the wire to the last one.
        cues_written: cues written to the port.
        frames_written: all frames written (cues, heartbeats, re-sends).
        ok_replies, err_replies, bad_replies: replies received (bad: not a valid frame).
        timeouts: frames with no reply within ``reply_timeout_s``.
        resends: times the current cue was written again (reconnect, device state differs).
        device_watchdog_events: ``EVT WATCHDOG`` lines from the device.
        connects: successful port opens; ``port_losses``: lost ports.
        write_latency: ``send()`` -> bytes written to the port, s.
        origin_latency: the ``origin_s`` given to ``send()`` (e.g. a mocap datagram's arrival)
            -> bytes written, s, for every written cue.
        onset_latency: the same for cues that change the device mode (off / cue / STOP):
            these are written at once, never held back by ``min_interval_s``.
        round_trip: frame written -> its reply read, s.
    """

    cues_sent: int
    cues_superseded: int
    cues_unchanged: int
    cues_written: int
    frames_written: int
    ok_replies: int
    err_replies: int
    bad_replies: int
    timeouts: int
    resends: int
    device_watchdog_events: int
    connects: int
    port_losses: int
    write_latency: LatencyStats
    origin_latency: LatencyStats
    onset_latency: LatencyStats
    round_trip: LatencyStats


def device_mode(commands: tuple[str, ...]) -> str:
    """The device mode commands from :func:`commands_for` put the bracelet in: STOP, OFF or CUE."""
    return expected_state(commands).split(" ", 1)[0]


class RecyGlide:
    """Non-blocking RecyGlide driver; the port is opened in the background.

    Args:
        port: serial device path (``/dev/rfcomm0``, a pty or its symlink).
        baudrate: serial baud rate.
        heartbeat_s: a heartbeat ``H`` is written when nothing was written for this long.
        reply_timeout_s: a frame without a reply after this long counts as a timeout.
        stale_s: ``healthy`` turns False when no ``OK`` came for this long.
        min_interval_s: cues are written at most this often (STOP cues always at once).
        reopen_initial_s, reopen_max_s: backoff between reopen attempts (doubling).
        write_timeout_s: pyserial write timeout; a write that stalls longer loses the port.
        samples: how many latency samples are kept for the statistics.
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 115200,
        *,
        heartbeat_s: float = 0.1,
        reply_timeout_s: float = 0.2,
        stale_s: float = 0.3,
        min_interval_s: float = 0.01,
        reopen_initial_s: float = 0.05,
        reopen_max_s: float = 1.0,
        write_timeout_s: float = 0.1,
        samples: int = 10000,
    ):
        self.port = port
        self.baudrate = baudrate
        self.heartbeat_s = heartbeat_s
        self.reply_timeout_s = reply_timeout_s
        self.stale_s = stale_s
        self.min_interval_s = min_interval_s
        self.reopen_initial_s = reopen_initial_s
        self.reopen_max_s = reopen_max_s
        self.write_timeout_s = write_timeout_s
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._pending_cue: HapticCue | None = None
        self._pending_t = 0.0
        self._pending_origin = 0.0
        self._written_mode = "OFF"
        self._connected = False
        self._last_ok_t: float | None = None
        self._last_error = "not connected yet"
        self._counts = dict.fromkeys(
            (
                "cues_sent cues_superseded cues_unchanged cues_written frames_written ok_replies "
                "err_replies bad_replies timeouts resends device_watchdog_events connects port_losses"
            ).split(),
            0,
        )
        self._write_latency: deque[float] = deque(maxlen=samples)
        self._origin_latency: deque[float] = deque(maxlen=samples)
        self._onset_latency: deque[float] = deque(maxlen=samples)
        self._round_trip: deque[float] = deque(maxlen=samples)
        # Writer-thread state (touched only by the thread).
        self._commands: tuple[str, ...] = commands_for(CUE_OFF)
        self._written: tuple[str, ...] | None = None
        self._resync = True
        self._next_cue_t = 0.0
        self._last_write_t = 0.0
        self._seq = 0
        self._in_flight: dict[int, tuple[float, str]] = {}
        self._silent = False
        self._thread = threading.Thread(target=self._run, name=f"RecyGlide({port})", daemon=True)
        self._thread.start()

    # ----------------------------------------------------------------- caller side
    def send(self, cue: HapticCue, origin_s: float | None = None) -> None:
        """Ask for ``cue``; returns at once. A cue not yet written is superseded.

        Args:
            cue: what to render. Anything that is not a HapticCue is logged and replaced by
                the STOP pattern.
            origin_s: when the input behind this cue arrived (``time.perf_counter()`` /
                ``time.monotonic()``, the same clock on Linux), for :attr:`RecyGlideStats.origin_latency`.
        """
        now = time.perf_counter()
        if not isinstance(cue, HapticCue):
            logger.error("send(%r): not a HapticCue, rendering the STOP pattern", cue)
            cue = CUE_STOP
        with self._lock:
            self._counts["cues_sent"] += 1
            if self._pending_cue is not None:
                self._counts["cues_superseded"] += 1
            self._pending_cue = cue
            self._pending_t = now
            self._pending_origin = now if origin_s is None else origin_s
        self._wake()

    @property
    def connected(self) -> bool:
        """True while the port is open."""
        return self._connected

    @property
    def healthy(self) -> bool:
        """True while the port is open and the device answered ``OK`` within ``stale_s``."""
        with self._lock:
            last_ok = self._last_ok_t
            connected = self._connected
        return connected and last_ok is not None and time.perf_counter() - last_ok <= self.stale_s

    @property
    def last_error(self) -> str:
        """Why the driver last failed (open, lost port, ERR, timeout, device watchdog)."""
        with self._lock:
            return self._last_error

    def stats(self) -> RecyGlideStats:
        """A snapshot of counters and latency statistics."""
        with self._lock:
            counts = dict(self._counts)
            write_latency = list(self._write_latency)
            origin_latency = list(self._origin_latency)
            onset_latency = list(self._onset_latency)
            round_trip = list(self._round_trip)
        return RecyGlideStats(
            **counts,
            write_latency=LatencyStats.of(write_latency),
            origin_latency=LatencyStats.of(origin_latency),
            onset_latency=LatencyStats.of(onset_latency),
            round_trip=LatencyStats.of(round_trip),
        )

    def close(self) -> None:
        """Turn the bracelet off (best effort), close the port and stop the thread. Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._wake()
        self._thread.join(timeout=2.0)
        os.close(self._wake_r)
        os.close(self._wake_w)

    def __enter__(self) -> RecyGlide:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _wake(self) -> None:
        if self._stop.is_set() and not self._thread.is_alive():
            return  # closed: the pipe's fds may belong to someone else by now
        try:
            os.write(self._wake_w, b"w")
        except (BlockingIOError, OSError):
            pass  # pipe full (a wake-up is already pending) or closed

    # ----------------------------------------------------------------- writer thread
    def _count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counts[name] += n

    def _fail(self, reason: str, level: int = logging.WARNING) -> None:
        with self._lock:
            self._last_error = reason
        logger.log(level, "RecyGlide %s: %s", self.port, reason)

    def _run(self) -> None:
        backoff = self.reopen_initial_s
        while not self._stop.is_set():
            try:
                port = serial.Serial(self.port, self.baudrate, timeout=0, write_timeout=self.write_timeout_s)
            except (serial.SerialException, OSError) as exc:
                self._fail(f"cannot open port: {exc}; retry in {backoff:.2f} s")
                self._stop.wait(backoff)
                backoff = min(2.0 * backoff, self.reopen_max_s)
                continue
            backoff = self.reopen_initial_s
            try:
                self._serve(port)
            except (serial.SerialException, OSError) as exc:
                self._count("port_losses")
                self._fail(f"port lost: {exc!r}")
            except Exception as exc:  # a bug must not silently end the writer thread
                self._count("port_losses")
                logger.exception("RecyGlide %s: writer failed; reopening the port", self.port)
                self._fail(f"writer failed: {exc!r}", logging.DEBUG)
                self._stop.wait(backoff)
            finally:
                with self._lock:
                    self._connected = False
                    self._last_ok_t = None
                port.close()

    def _serve(self, port: serial.Serial) -> None:
        port.reset_input_buffer()
        self._in_flight.clear()
        self._written = None
        self._resync = True
        with self._lock:
            self._connected = True
            self._counts["connects"] += 1
        logger.info("RecyGlide %s: port open", self.port)
        buffer = bytearray()
        while not self._stop.is_set():
            now = time.perf_counter()
            self._write_due(port, now)
            self._expire(now)
            timeout = max(0.0, min(self._last_write_t + self.heartbeat_s - now, 0.05))
            with self._lock:
                if self._pending_cue is not None and not self._pending_cue.stop:
                    timeout = max(0.0, min(timeout, self._next_cue_t - now))
            ready, _, _ = select.select([port.fileno(), self._wake_r], [], [], timeout)
            if self._wake_r in ready:
                try:
                    os.read(self._wake_r, 4096)
                except BlockingIOError:
                    pass
            if port.fileno() in ready:
                buffer = self._read_available(port, buffer)
        self._write(port, ("O",))  # leave the bracelet off; wait (bounded) for its reply
        deadline = time.perf_counter() + self.reply_timeout_s
        while self._in_flight and time.perf_counter() < deadline:
            if select.select([port.fileno()], [], [], deadline - time.perf_counter())[0]:
                buffer = self._read_available(port, buffer)
            self._expire(time.perf_counter())

    def _write_due(self, port: serial.Serial, now: float) -> None:
        with self._lock:
            cue, sent_t, origin = self._pending_cue, self._pending_t, self._pending_origin
        commands = None if cue is None else commands_for(cue)
        mode = None if commands is None else device_mode(commands)
        # A change of mode (warning starts, STOP, off) goes at once; finer updates of a
        # running cue at most every min_interval_s.
        take = commands is not None and (mode != self._written_mode or now >= self._next_cue_t)
        if take:
            with self._lock:
                if self._pending_cue is cue:
                    self._pending_cue = None
            self._commands = commands
            if self._commands == self._written and not self._resync:
                self._count("cues_unchanged")
            else:
                self._write_cue(port)
                with self._lock:
                    self._counts["cues_written"] += 1
                    self._write_latency.append(self._last_write_t - sent_t)
                    self._origin_latency.append(self._last_write_t - origin)
                    if mode != self._written_mode:
                        self._onset_latency.append(self._last_write_t - origin)
                self._written_mode = mode
        elif self._resync:
            self._count("resends")
            self._write_cue(port)
        if now - self._last_write_t >= self.heartbeat_s:
            self._write(port, ("H",))

    def _write_cue(self, port: serial.Serial) -> None:
        self._write(port, self._commands)
        self._written = self._commands
        self._resync = False
        self._next_cue_t = self._last_write_t + self.min_interval_s

    def _write(self, port: serial.Serial, commands: tuple[str, ...]) -> None:
        frames = bytearray()
        seqs = []
        for command in commands:
            name, _, args = command.partition(" ")
            seqs.append((self._seq, name))
            frames += encode_frame(f"{name} {self._seq}" + (f" {args}" if args else ""))
            self._seq = (self._seq + 1) % SEQ_MODULO
        port.write(frames)
        self._last_write_t = time.perf_counter()
        for seq, name in seqs:
            self._in_flight[seq] = (self._last_write_t, name)
        self._count("frames_written", len(commands))

    def _expire(self, now: float) -> None:
        expired = [seq for seq, (t, _) in self._in_flight.items() if now - t > self.reply_timeout_s]
        for seq in expired:
            _, name = self._in_flight.pop(seq)
            self._count("timeouts")
            # One warning per silence (until the next OK), the rest at debug level.
            level = logging.DEBUG if self._silent else logging.WARNING
            self._silent = True
            self._fail(f"no reply to {name} {seq} within {self.reply_timeout_s:.3f} s", level)

    def _read_available(self, port: serial.Serial, buffer: bytearray) -> bytearray:
        """Read what the port has, handle complete lines, return the incomplete rest."""
        waiting = port.in_waiting  # bare OSError (EIO) when the device side is gone
        buffer += port.read(waiting or 1)
        *lines, rest = bytes(buffer).split(b"\n")
        for line in lines:
            self._handle_reply(line)
        if len(rest) >= MAX_FRAME_BYTES:
            self._count("bad_replies")
            self._fail(f"reply longer than {MAX_FRAME_BYTES} bytes without newline: discarded")
            return bytearray()
        return bytearray(rest)

    def _handle_reply(self, line: bytes) -> None:
        now = time.perf_counter()
        try:
            fields = decode_frame(line).split(" ")
        except FrameError as exc:
            self._count("bad_replies")
            self._fail(f"bad reply {line!r}: {exc.reason}")
            return
        if fields == ["EVT", "WATCHDOG"]:
            self._count("device_watchdog_events")
            self._fail("device watchdog fired: bracelet turned itself off; re-sending cue")
            self._resync = True
            return
        if len(fields) < 3 or fields[0] not in ("OK", "ERR"):
            self._count("bad_replies")
            self._fail(f"unexpected reply {line!r}")
            return
        sent = self._in_flight.pop(int(fields[1]), None) if fields[1].isdigit() else None
        if sent is not None:
            with self._lock:
                self._round_trip.append(now - sent[0])
        if fields[0] == "ERR":
            self._count("err_replies")
            self._fail(f"device answered ERR {' '.join(fields[1:])}")
            return
        with self._lock:
            self._counts["ok_replies"] += 1
            self._last_ok_t = now
        if self._silent:
            logger.info("RecyGlide %s: device answers again", self.port)
            self._silent = False
        cue_in_flight = any(name != "H" for _, name in self._in_flight.values())
        state = " ".join(fields[2:])
        wanted = expected_state(self._commands)
        if not cue_in_flight and state != wanted:
            logger.info("RecyGlide %s: device state %r, wanted %r: re-sending", self.port, state, wanted)
            self._resync = True
