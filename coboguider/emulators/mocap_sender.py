"""Mocap sender emulator: streams a simulated tracked body part over UDP, like the Unity bridge.

It speaks the protocol of ``docs/mocap-protocol.md`` through :func:`coboguider.io.mocap.encode_datagram`,
at a fixed rate (2 kHz by default), from a function of time or a CSV body trace, signed with a key
of the cell's key file (unsigned only when asked), addressed to a cell, echoing the newest
freshness challenge the receiver sent it (like a version 3 bridge), and can inject faults (stop,
stall, burst, a constant or growing delay, duplicate, reorder, corrupt, restart, reboot, foreign
source address, challenges left unanswered).

Run::

    python -m coboguider.emulators.mocap_sender --to 127.0.0.1:50555 --key-file K [--rate 2000] [--csv F]

Positions are in the mocap frame, m; velocities m/s; orientations unit quaternions (x, y, z, w),
constant or turning (:func:`spinning`, rad/s); the timestamp is this process's
``time.monotonic_ns()`` when the sample is taken (after a reboot fault: counted from the reboot).
"""

from __future__ import annotations

import argparse
import collections
import logging
import math
import random
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coboguider.config import ConfigError
from coboguider.core.quaternions import quaternion_from_rotation_vector, quaternion_multiply
from coboguider.errors import UsageError
from coboguider.io.mocap import DEFAULT_CELL_ID, VERSION, MocapSample, encode_datagram
from coboguider.io.mocap.challenge import parse_challenge
from coboguider.io.mocap.keys import KeyRing, SigningKey, load_key_file

logger = logging.getLogger(__name__)

Motion = Callable[[float], "tuple[np.ndarray, np.ndarray | None] | None"]
"""Elapsed time, s -> (position m, velocity m/s or None), mocap frame; None once the motion has ended."""

Orientation = Callable[[float], np.ndarray]
"""Elapsed time, s -> the tracker's unit quaternion (x, y, z, w), mocap frame."""


def circle(center_m: Sequence[float] = (-0.6, 0.0, 0.3), radius_m: float = 0.2, frequency_hz: float = 0.5) -> Motion:
    """A hand moving on a horizontal circle, with its exact velocity."""
    c = np.asarray(center_m, dtype=float)
    w = 2.0 * math.pi * frequency_hz

    def motion(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        s, k = math.sin(w * t_s), math.cos(w * t_s)
        return c + radius_m * np.array([k, s, 0.0]), radius_m * w * np.array([-s, k, 0.0])

    return motion


def line(start_m: Sequence[float], velocity_m_s: Sequence[float]) -> Motion:
    """A hand moving at constant velocity from ``start_m``."""
    p0, v = np.asarray(start_m, dtype=float), np.asarray(velocity_m_s, dtype=float)
    return lambda t_s: (p0 + v * t_s, v.copy())


def spinning(
    angular_velocity_rad_s: Sequence[float], start_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
) -> Orientation:
    """A tracker turning at a constant angular velocity (rad/s, mocap frame) from ``start_xyzw``:
    ``q(t) = exp(ω t) * q(0)``."""
    w, q0 = np.asarray(angular_velocity_rad_s, dtype=float), np.asarray(start_xyzw, dtype=float)
    return lambda t_s: quaternion_multiply(quaternion_from_rotation_vector(w * t_s), q0)


def in_mocap_frame(
    motion: Motion, rotation: npt.ArrayLike, translation_m: npt.ArrayLike, noise_m: float = 0.0, seed: int = 0
) -> Motion:
    """``motion`` (given in ``base``) as an uncalibrated tracker sees it: in a mocap frame with
    ``base = rotation @ mocap + translation_m`` (the transform a calibration must find, hidden
    from it), with Gaussian noise of ``noise_m`` (m, per axis) on every position.

    Args:
        motion: positions (and velocities) in ``base``.
        rotation: rotation matrix mocap -> ``base``, (3, 3).
        translation_m: translation mocap -> ``base``, m.
        noise_m: standard deviation of the position noise, m.
        seed: seed of the noise.
    """
    r, t, rng = np.asarray(rotation, dtype=float), np.asarray(translation_m, dtype=float), np.random.default_rng(seed)

    def seen(t_s: float) -> tuple[np.ndarray, np.ndarray | None] | None:
        state = motion(t_s)
        if state is None:
            return None
        position, velocity = state
        noisy = r.T @ (np.asarray(position) - t) + rng.normal(0.0, noise_m, 3)
        return noisy, None if velocity is None else r.T @ np.asarray(velocity)

    return seen


class CsvTrace:
    """A body trace ``timestamp,x,y,z[,vx,vy,vz]`` (s, m, m/s; optional header line), linearly
    interpolated at the send times; time 0 of the stream is the trace's first timestamp."""

    def __init__(self, path: str | Path, loop: bool = False) -> None:
        rows = np.atleast_2d(np.genfromtxt(path, delimiter=",", comments="#", dtype=float))
        if np.isnan(rows[0]).all():  # header line
            rows = rows[1:]
        if rows.shape[1] not in (4, 7) or len(rows) < 2 or not np.all(np.isfinite(rows)):
            raise UsageError(f"{path}: expected >= 2 finite rows of timestamp,x,y,z[,vx,vy,vz]")
        if np.any(np.diff(rows[:, 0]) <= 0):
            raise UsageError(f"{path}: timestamps must increase")
        self.t_s = rows[:, 0] - rows[0, 0]
        self.columns = rows[:, 1:]
        self.duration_s = float(self.t_s[-1])
        self.loop = loop

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray | None] | None:
        if self.loop:
            t_s %= self.duration_s
        elif t_s > self.duration_s:
            return None
        row = np.array([np.interp(t_s, self.t_s, col) for col in self.columns.T])
        return row[:3], (row[3:] if len(row) == 6 else None)


@dataclass(frozen=True)
class Faults:
    """Faults to inject; times are from the start of the stream, s.

    Attributes:
        stop_after_s: stop sending for good at this time.
        stall_at_s, stall_for_s: send nothing during [stall_at_s, stall_at_s + stall_for_s);
            the sequence then continues where it was.
        burst_at_s, burst_hold_s: hold the samples of [burst_at_s, burst_at_s + burst_hold_s)
            and send them back-to-back at the end of that window.
        restart_at_s, restart_silence_s: go silent for ``restart_silence_s``, then restart the
            sequence at 0 (same socket and port; the clock goes on), like a restarted bridge.
        reboot: at that restart the clock starts again too (from 1 ms), like a rebooted bridge PC.
        delay_s: hold every datagram this long before sending it, from the first one, s (a
            congested link, a buffering switch).
        ramp_at_s, ramp_for_s, ramp_to_s: from ``ramp_at_s`` the hold grows linearly by
            ``ramp_to_s`` over ``ramp_for_s``, then stays (s; added to ``delay_s``).
        answer_challenges: echo the receiver's challenges (False: a bridge that does not).
        freeze_at_s: from then on, send the last datagram again and again instead of new ones (a
            bridge stuck repeating itself).
        faults_from_s: the random faults below (and the corruption) start then, s.
        duplicate_prob: probability that a datagram is sent twice.
        reorder_prob: probability that a datagram is swapped with the next one.
        corrupt_prob: probability that one random bit of a datagram is flipped.
        seed: seed of the fault random generator.
    """

    stop_after_s: float | None = None
    stall_at_s: float | None = None
    stall_for_s: float = 0.0
    burst_at_s: float | None = None
    burst_hold_s: float = 0.0
    restart_at_s: float | None = None
    restart_silence_s: float = 1.0
    reboot: bool = False
    delay_s: float = 0.0
    ramp_at_s: float = math.inf
    ramp_for_s: float = 1.0
    ramp_to_s: float = 0.0
    answer_challenges: bool = True
    freeze_at_s: float = math.inf
    faults_from_s: float = 0.0
    duplicate_prob: float = 0.0
    reorder_prob: float = 0.0
    corrupt_prob: float = 0.0
    seed: int = 0


def _inside(t: float, start: float, length: float) -> bool:
    return start <= t < start + length


def hold_s(faults: Faults, t_s: float) -> float:
    """How long a datagram taken at ``t_s`` (s from the start) is held before it is sent, s."""
    ramp = min(max((t_s - faults.ramp_at_s) / faults.ramp_for_s, 0.0), 1.0) if faults.ramp_to_s else 0.0
    return faults.delay_s + ramp * faults.ramp_to_s


class MocapSender:
    """Streams one body part over UDP at ``rate_hz``.

    Args:
        to: receiver (host, port).
        motion: position (and velocity) as a function of elapsed time, mocap frame.
        rate_hz: datagrams per second.
        fmt: ``"binary"`` or ``"json"``.
        body_id: body-part id on the wire.
        source: local (host, port) to send from; another loopback address (127.0.0.2) emulates
            a foreign sender.
        send_velocity: include the motion's velocity (when it has one).
        optical: the tracking-quality flag to send.
        seq_start: first sequence number (wraps at 2**32).
        duration_s: stop after this time (None: until the motion ends or :meth:`stop`).
        faults: faults to inject.
        orientation_xyzw: the tracker orientation to send: a constant, or a function of elapsed
            time (:data:`Orientation`, e.g. :func:`spinning`).
        key: the key to sign with (None: unsigned version 1 datagrams, which a receiver takes
            only with ``allow_unsigned``); it also checks the receiver's challenges.
        cell_id: the cell the datagrams are addressed to.
        version: 3 (addressed, echoing the challenges) or 2 (a bridge from before them).
    """

    def __init__(
        self,
        to: tuple[str, int],
        motion: Motion | None = None,
        rate_hz: float = 2000.0,
        fmt: str = "binary",
        body_id: int = 0,
        source: tuple[str, int] = ("127.0.0.1", 0),
        send_velocity: bool = True,
        optical: bool = True,
        seq_start: int = 0,
        duration_s: float | None = None,
        faults: Faults = Faults(),
        orientation_xyzw: Sequence[float] | Orientation = (0.0, 0.0, 0.0, 1.0),
        key: SigningKey | None = None,
        cell_id: int = DEFAULT_CELL_ID,
        version: int = VERSION,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError("rate_hz must be > 0")
        self.to = to
        self.motion = motion or circle()
        self.period_s = 1.0 / rate_hz
        self.fmt = fmt
        self.body_id = body_id
        self.send_velocity = send_velocity
        self.optical = optical
        self.sequence = seq_start % 2**32
        self.duration_s = math.inf if duration_s is None else duration_s
        self.faults = faults
        self.orientation = (
            orientation_xyzw if callable(orientation_xyzw) else spinning((0.0, 0.0, 0.0), orientation_xyzw)
        )
        self.key = key
        self.cell_id, self.version = cell_id, version
        self._ring = None if key is None else KeyRing({key.key_id: key.secret})
        self.echo = 0
        """The newest challenge nonce received (0: none yet), echoed in every datagram."""
        self.challenges = 0
        """Valid challenges received so far."""
        self._clock_offset_ns = 0  # sender clock = monotonic + this (a reboot starts it again)
        self._faults_on = True  # the random faults apply to this slot (from faults_from_s)
        self.sent = 0
        """Datagrams handed to the socket so far (duplicates included)."""
        self.generated = 0
        """Distinct samples generated so far."""
        self._rng = random.Random(faults.seed)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(source)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def address(self) -> tuple[str, int]:
        """The local (host, port) datagrams are sent from."""
        return self._sock.getsockname()

    def start(self) -> MocapSender:
        """Run :meth:`run` in a thread."""
        self._thread = threading.Thread(target=self.run, name="mocap-sender", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop sending (from another thread) and wait for the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for a started sender to finish on its own."""
        if self._thread is not None:
            self._thread.join(timeout_s)

    def is_alive(self) -> bool:
        """True while a started sender is still sending."""
        return self._thread is not None and self._thread.is_alive()

    def run(self) -> int:
        """Send until the duration, the motion or a stop fault ends the stream; return datagrams sent."""
        f = self.faults
        start_ns = time.monotonic_ns()
        k = 0  # slot index: slot k is due at k * period after start
        held: list[bytes] = []  # burst hold
        swapped: bytes | None = None  # reorder hold
        delayed: collections.deque[tuple[float, list[bytes]]] = collections.deque()  # (send at, datagrams)
        restarted = False
        frozen: bytes | None = None  # the datagram a frozen bridge repeats
        try:
            while not self._stop.is_set():
                due_s = k * self.period_s
                if due_s >= self.duration_s or (f.stop_after_s is not None and due_s >= f.stop_after_s):
                    break
                if f.stall_at_s is not None and _inside(due_s, f.stall_at_s, f.stall_for_s):
                    k = math.ceil((f.stall_at_s + f.stall_for_s) / self.period_s)
                    continue
                if not restarted and f.restart_at_s is not None and _inside(due_s, f.restart_at_s, f.restart_silence_s):
                    k = math.ceil((f.restart_at_s + f.restart_silence_s) / self.period_s)
                    self.sequence, restarted = 0, True
                    if f.reboot:
                        self._wait_until(start_ns, k * self.period_s)
                        self._clock_offset_ns = 1_000_000 - time.monotonic_ns()
                    continue
                self._wait_until(start_ns, due_s)
                self._poll_challenges()
                now_ns = time.monotonic_ns()
                self._faults_on = due_s >= f.faults_from_s
                data = self._sample(now_ns + self._clock_offset_ns, (now_ns - start_ns) * 1e-9)
                if data is None:
                    break
                if due_s >= f.freeze_at_s:
                    frozen = frozen or data
                    data = frozen
                out = [data, data] if self._faults_on and self._rng.random() < f.duplicate_prob else [data]
                if swapped is not None:
                    out, swapped = out + [swapped], None
                elif self._faults_on and self._rng.random() < f.reorder_prob:
                    out, swapped = out[1:], out[0]
                if f.burst_at_s is not None and _inside(due_s, f.burst_at_s, f.burst_hold_s):
                    held += out
                else:
                    delayed.append((due_s + hold_s(f, due_s), held + out))
                    held = []
                elapsed_s = (time.monotonic_ns() - start_ns) * 1e-9
                while delayed and delayed[0][0] <= elapsed_s:
                    self._send(delayed.popleft()[1])
                k += 1
            for _, datagrams in delayed:
                self._send(datagrams)
            self._send(held + ([swapped] if swapped is not None else []))
        finally:
            self._sock.close()
        logger.info("mocap sender stopped: %d datagrams sent, %d samples", self.sent, self.generated)
        return self.sent

    def _wait_until(self, start_ns: int, due_s: float) -> None:
        delay = due_s - (time.monotonic_ns() - start_ns) * 1e-9
        if delay > 0.01:
            self._stop.wait(delay)  # long waits (stalls) stay interruptible by stop()
        elif delay > 0:
            time.sleep(delay)

    def _poll_challenges(self) -> None:
        """Take the challenges waiting on the socket: the newest valid one is echoed from now on."""
        while True:
            try:
                data = self._sock.recv(128, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. an ICMP error from an earlier send: nothing to read
                return
            nonce = None if self._ring is None else parse_challenge(data, self._ring, self.cell_id)
            if nonce is not None:
                self.challenges += 1
                if self.faults.answer_challenges:
                    self.echo = nonce

    def _sample(self, now_ns: int, elapsed_s: float) -> bytes | None:
        state = self.motion(elapsed_s)
        if state is None:
            return None
        position, velocity = state
        sample = MocapSample(
            self.body_id,
            "",
            self.sequence,
            now_ns,
            position,
            self.orientation(elapsed_s),
            velocity if self.send_velocity else None,
            self.optical,
            cell_id=self.cell_id,
            echo=self.echo,
        )
        self.sequence = (self.sequence + 1) % 2**32
        self.generated += 1
        data = encode_datagram(sample, self.fmt, self.key, None if self.key is None else self.version)
        if self._faults_on and self._rng.random() < self.faults.corrupt_prob:
            buf = bytearray(data)
            buf[self._rng.randrange(len(buf))] ^= 1 << self._rng.randrange(8)
            data = bytes(buf)
        return data

    def _send(self, datagrams: list[bytes]) -> None:
        for d in datagrams:
            try:
                self._sock.sendto(d, self.to)
                self.sent += 1
            except OSError as exc:  # e.g. ECONNREFUSED from an earlier ICMP: keep streaming, like UDP does
                logger.debug("mocap sender: sendto failed: %s", exc)


def _address(text: str, default_port: int = 0) -> tuple[str, int]:
    host, _, port = text.partition(":")
    return host, int(port) if port else default_port


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; prints the number of datagrams sent on exit."""
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    ap.add_argument("--to", default="127.0.0.1:50555", help="receiver HOST:PORT")
    ap.add_argument("--from", dest="source", default="127.0.0.1", help="local HOST[:PORT] to send from")
    ap.add_argument(
        "--key-file", type=Path, help="key file to sign with (coboguider keygen); required unless --unsigned"
    )
    ap.add_argument("--key-id", type=int, help="id of the key to sign with (default: the file's first key)")
    ap.add_argument("--unsigned", action="store_true", help="send unsigned version 1 datagrams (no key)")
    ap.add_argument("--rate", type=float, default=2000.0, help="datagrams per second, Hz")
    ap.add_argument("--format", choices=("binary", "json"), default="binary")
    ap.add_argument("--body", type=int, default=0, help="body-part id")
    ap.add_argument("--csv", type=Path, help="body trace timestamp,x,y,z[,vx,vy,vz] (default: a circle)")
    ap.add_argument("--loop", action="store_true", help="replay the CSV trace forever")
    ap.add_argument(
        "--line",
        type=float,
        nargs=6,
        metavar=("X", "Y", "Z", "VX", "VY", "VZ"),
        help="constant-velocity motion from (X,Y,Z) m at (VX,VY,VZ) m/s instead of a circle",
    )
    ap.add_argument(
        "--spin",
        type=float,
        nargs=3,
        metavar=("WX", "WY", "WZ"),
        default=(0.0, 0.0, 0.0),
        help="turn the tracker at this angular velocity, rad/s, mocap frame",
    )
    ap.add_argument("--no-velocity", action="store_true", help="omit the velocity field")
    ap.add_argument("--imu-only", action="store_true", help="send the IMU-only tracking flag")
    ap.add_argument("--seq-start", type=int, default=0, help="first sequence number")
    ap.add_argument("--duration", type=float, help="stop after this many seconds")
    ap.add_argument("--stop-after", type=float, help="fault: stop sending at this time, s")
    ap.add_argument("--stall", type=float, nargs=2, metavar=("AT", "FOR"), help="fault: silent for FOR s from AT s")
    ap.add_argument(
        "--burst",
        type=float,
        nargs=2,
        metavar=("AT", "HOLD"),
        help="fault: hold samples for HOLD s from AT s, then send them at once",
    )
    ap.add_argument(
        "--restart",
        type=float,
        nargs=2,
        metavar=("AT", "SILENCE"),
        help="fault: at AT s go silent for SILENCE s, then restart the sequence at 0",
    )
    ap.add_argument(
        "--reboot",
        type=float,
        nargs=2,
        metavar=("AT", "SILENCE"),
        help="fault: at AT s go silent for SILENCE s, then restart the sequence at 0 and the clock from 1 ms",
    )
    ap.add_argument("--delay", type=float, default=0.0, help="fault: hold every datagram this long, from the first, s")
    ap.add_argument(
        "--delay-ramp",
        type=float,
        nargs=3,
        metavar=("AT", "FOR", "TO"),
        help="fault: from AT s the hold grows linearly by TO s over FOR s, then stays",
    )
    ap.add_argument("--no-echo", action="store_true", help="fault: do not answer the receiver's challenges")
    ap.add_argument("--cell", type=int, default=DEFAULT_CELL_ID, help="cell id the datagrams are addressed to")
    ap.add_argument(
        "--version", type=int, choices=(2, 3), default=VERSION, help="signed datagram version (2: no cell, no echo)"
    )
    ap.add_argument("--freeze", type=float, default=math.inf, help="fault: from this time, s, repeat the last datagram")
    ap.add_argument(
        "--faults-from", type=float, default=0.0, help="the random faults (duplicate, reorder, corrupt) start then, s"
    )
    ap.add_argument("--duplicate", type=float, default=0.0, help="fault: probability of a duplicate")
    ap.add_argument("--reorder", type=float, default=0.0, help="fault: probability of a swap with the next")
    ap.add_argument("--corrupt", type=float, default=0.0, help="fault: probability of a flipped bit")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fault generator")
    ap.add_argument(
        "--hidden-transform",
        type=float,
        nargs=6,
        metavar=("ROLL", "PITCH", "YAW", "X", "Y", "Z"),
        help="report the motion (given in base) in a mocap frame with base = R @ mocap + t "
        "(R from roll, pitch, yaw in deg; t in m): what a calibration must find",
    )
    ap.add_argument("--noise", type=float, default=0.0, help="position noise (standard deviation per axis), m")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if (args.key_file is None) == (not args.unsigned):
        ap.error("give one of --key-file (signed datagrams) or --unsigned")
    try:
        key = None if args.unsigned else load_key_file(args.key_file).signing_key(args.key_id)
    except ConfigError as exc:
        ap.error(str(exc))
    motion: Motion
    if args.csv is not None:
        motion = CsvTrace(args.csv, loop=args.loop)
    elif args.line is not None:
        motion = line(args.line[:3], args.line[3:])
    else:
        motion = circle()
    if args.hidden_transform is not None or args.noise > 0.0:
        from scipy.spatial.transform import Rotation  # only here: scipy takes seconds to import

        transform = args.hidden_transform or (0.0,) * 6
        rotation = Rotation.from_euler("xyz", transform[:3], degrees=True).as_matrix()
        motion = in_mocap_frame(motion, rotation, transform[3:], args.noise, args.seed)
    faults = Faults(
        stop_after_s=args.stop_after,
        stall_at_s=args.stall[0] if args.stall else None,
        stall_for_s=args.stall[1] if args.stall else 0.0,
        burst_at_s=args.burst[0] if args.burst else None,
        burst_hold_s=args.burst[1] if args.burst else 0.0,
        restart_at_s=(args.restart or args.reboot or (None,))[0],
        restart_silence_s=(args.restart or args.reboot or (0.0, 1.0))[1],
        reboot=args.reboot is not None,
        delay_s=args.delay,
        ramp_at_s=args.delay_ramp[0] if args.delay_ramp else math.inf,
        ramp_for_s=args.delay_ramp[1] if args.delay_ramp else 1.0,
        ramp_to_s=args.delay_ramp[2] if args.delay_ramp else 0.0,
        answer_challenges=not args.no_echo,
        freeze_at_s=args.freeze,
        faults_from_s=args.faults_from,
        duplicate_prob=args.duplicate,
        reorder_prob=args.reorder,
        corrupt_prob=args.corrupt,
        seed=args.seed,
    )
    sender = MocapSender(
        _address(args.to, 50555),
        motion,
        args.rate,
        args.format,
        args.body,
        _address(args.source),
        not args.no_velocity,
        not args.imu_only,
        args.seq_start,
        args.duration,
        faults,
        spinning(args.spin),
        key,
        args.cell,
        args.version,
    )
    try:
        sender.run()
    except KeyboardInterrupt:
        pass
    print(f"sent {sender.sent} datagrams, {sender.generated} samples, {sender.challenges} challenges", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
