"""The mocap receiver: a UDP socket whose datagrams become :class:`~coboguider.core.state.BodyState`.

:class:`MocapReceiver` is a :class:`~coboguider.io.mocap.intake.MocapIntake` (allow-list,
parsing, freshness, conflicts, base frame, velocity) fed from a UDP socket, by a thread of its own
or by the caller (:meth:`MocapReceiver.receive_pending`), which also sends the freshness
challenges from that socket to the bridges. Arrival times are local ``time.monotonic``: the
kernel's timestamp of the datagram's arrival where available.

Units: metres, seconds, m/s; quaternions are unit, Hamilton, ordered (x, y, z, w).
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from coboguider.config import ConfigError
from coboguider.io.mocap.intake import CHALLENGE_PERIOD_S, MocapIntake, ReceivedSample
from coboguider.io.mocap.kernel_socket import (
    STAMP_SPACE,
    enable_kernel_timestamps,
    kernel_arrival_s,
    monotonic_minus_wall_ns,
    socket_meminfo,
)
from coboguider.io.mocap.keys import KeyRing, load_key_file
from coboguider.io.mocap.transform import Transform
from coboguider.io.mocap.wire import DEFAULT_BODY_NAMES, DEFAULT_CELL_ID, DEFAULT_LIMITS, MocapFormat, ParseLimits

if TYPE_CHECKING:
    from coboguider.config import CellConfig

logger = logging.getLogger(__name__)

MAX_PENDING = 8192
"""Datagrams one :meth:`MocapReceiver.receive_pending` call handles at most by default (the rest
wait in the socket for the next call): a flood faster than the receiver cannot keep the caller's
loop from stepping the monitor. More than the socket's receive buffer holds (~4000 datagrams), so
a loop catching up after a stall still takes the whole backlog in one call."""


class MocapReceiver(MocapIntake):
    """UDP receiver for mocap datagrams (see ``docs/mocap-protocol.md``): a :class:`MocapIntake`
    fed from a socket, by a thread of its own (:meth:`start`) or by a caller that services the
    socket itself (:meth:`receive_pending`). Arrival times are the kernel's receive timestamps
    where available.

    Args:
        bind: local (host, port) to bind; port 0 picks a free port (see :attr:`address`).
        clock: local monotonic clock, s.
        allowed_sources, body_names, transform, limits, velocity_window_s, restart_silence_s,
        queue_size, on_sample, keys, allow_unsigned, conflict_silence_s, stream_format, cell_id,
        challenge_period_s, allow_unchallenged: as for :class:`MocapIntake` (``on_sample`` is
            called in the receiver thread).

    Raises:
        ValueError: neither ``keys`` nor ``allow_unsigned`` (the receiver would accept nothing).
    """

    def __init__(
        self,
        bind: tuple[str, int] = ("127.0.0.1", 50555),
        allowed_sources: Iterable[str | tuple[str, int]] = ("127.0.0.1",),
        body_names: Mapping[int, str] = DEFAULT_BODY_NAMES,
        transform: Transform | None = None,
        limits: ParseLimits = DEFAULT_LIMITS,
        velocity_window_s: float = 0.02,
        restart_silence_s: float = 0.5,
        queue_size: int | None = 20000,
        on_sample: Callable[[ReceivedSample], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        keys: KeyRing | None = None,
        allow_unsigned: bool = False,
        conflict_silence_s: float = 0.05,
        stream_format: MocapFormat | None = None,
        cell_id: int = DEFAULT_CELL_ID,
        challenge_period_s: float = CHALLENGE_PERIOD_S,
        allow_unchallenged: bool = False,
    ) -> None:
        super().__init__(
            allowed_sources=allowed_sources,
            body_names=body_names,
            transform=transform,
            limits=limits,
            velocity_window_s=velocity_window_s,
            restart_silence_s=restart_silence_s,
            queue_size=queue_size,
            on_sample=on_sample,
            keys=keys,
            allow_unsigned=allow_unsigned,
            conflict_silence_s=conflict_silence_s,
            stream_format=stream_format,
            cell_id=cell_id,
            challenge_period_s=challenge_period_s,
            allow_unchallenged=allow_unchallenged,
        )
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self._sock.bind(bind)
        self._sock.settimeout(min(0.05, challenge_period_s / 2))
        self._kernel_stamps = clock is time.monotonic and enable_kernel_timestamps(self._sock)
        self._last_arrival_s = -math.inf  # arrival of the newest datagram read, s (monotonic clock)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mocap-receiver", daemon=True)

    @classmethod
    def from_config(cls, cfg: CellConfig, **kwargs: Any) -> MocapReceiver:
        """A receiver set up from the cell configuration (``[mocap]`` and ``[[body]]`` tables;
        the key file is read here); ``kwargs`` are passed on (limits, queue_size, on_sample...).

        Raises:
            ConfigError: no key file and no ``allow_unsigned``, or a key file that cannot be used.
        """
        m = cfg.mocap
        if not m.key_file and not m.allow_unsigned:
            raise ConfigError(
                "mocap.key_file: not set; make a key with 'coboguider keygen PATH' and name it here "
                "(or set mocap.allow_unsigned = true to accept unsigned datagrams on purpose)"
            )
        keys = load_key_file(m.key_file) if m.key_file else None
        if m.allow_unsigned:
            logger.warning(
                "mocap receiver accepts UNSIGNED datagrams (mocap.allow_unsigned): any host that can "
                "send to %s:%d can move the tracked body parts",
                m.bind_host,
                m.bind_port,
            )
        if m.allow_unchallenged:
            logger.warning(
                "mocap receiver accepts UNCHALLENGED signed datagrams (mocap.allow_unchallenged): a delay "
                "present from their first datagram, or growing slowly, goes unnoticed"
            )
        return cls(
            bind=(m.bind_host, m.bind_port),
            allowed_sources=m.allowed_sources,
            body_names=cfg.trackers,  # tracker samples: the live loop places the parts
            transform=Transform.from_row_major(m.rotation, m.translation_m),
            keys=keys,
            allow_unsigned=m.allow_unsigned,
            conflict_silence_s=cfg.safety.stale_limit_s,
            cell_id=m.cell_id,
            challenge_period_s=m.challenge_period_s,
            allow_unchallenged=m.allow_unchallenged,
            **kwargs,
        )

    @property
    def address(self) -> tuple[str, int]:
        """The bound local (host, port)."""
        return self._sock.getsockname()

    def start(self) -> MocapReceiver:
        """Start the receiver thread."""
        self._thread.start()
        logger.info("mocap receiver listening on %s:%d", *self.address)
        return self

    def fileno(self) -> int:
        """The UDP socket's descriptor, for ``select`` by a caller that receives on its own
        thread with :meth:`receive_pending` instead of :meth:`start`."""
        return self._sock.fileno()

    def receive_pending(self, max_datagrams: int = MAX_PENDING) -> list[ReceivedSample]:
        """Receive and handle the datagrams already waiting (at most ``max_datagrams``, so a
        caller that steps the monitor between calls steps it however fast datagrams come),
        without blocking; the accepted samples in order. For a caller that services the socket
        itself: a receiver that was not
        :meth:`start`-ed (its socket is then switched to non-blocking).

        Arrival times (``BodyState.t``) are the kernel's receive timestamps (``SO_TIMESTAMPNS``,
        wall clock, moved onto ``time.monotonic`` with the offset read at this call), so the
        time a datagram waited in the socket for this caller counts as latency; with another
        ``clock`` or without kernel timestamps, the clock when the datagram is read. The
        challenges due are sent at the end."""
        if self._thread.is_alive():
            raise RuntimeError("receive_pending() on a receiver that runs its own thread")
        if self._sock.gettimeout() != 0.0:
            self._sock.setblocking(False)
        accepted: list[ReceivedSample] = []
        offset_ns = monotonic_minus_wall_ns() if self._kernel_stamps else 0
        for _ in range(max_datagrams):
            try:
                data, ancillary, _, source = self._sock.recvmsg(65535, STAMP_SPACE)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                logger.error("mocap receiver socket error: %s", exc)
                break
            now_s = self._clock()
            if self._kernel_stamps:
                # The stamps come in socket order; moving them off the wall clock must keep
                # them so even when that clock is stepped (NTP) between two calls.
                now_s = max(
                    kernel_arrival_s(ancillary, offset_ns, now_s), math.nextafter(self._last_arrival_s, math.inf)
                )
                self._last_arrival_s = now_s
            try:
                result = self.handle(data, source, now_s)
            except Exception:  # the caller must survive anything; count and log the bug
                self.count("internal_error")
                logger.exception("mocap receiver: unexpected error on a datagram from %s", source)
                continue
            if isinstance(result, ReceivedSample):
                accepted.append(result)
        self.send_challenges(self._clock())
        return accepted

    def send_challenges(self, now_s: float) -> None:
        """Send the freshness challenges due at ``now_s`` (s) from the receiving socket."""
        for datagram, address in self.challenges_due(now_s):
            try:
                self._sock.sendto(datagram, address)
            except OSError as exc:  # a full send buffer, an unreachable host: the next period tries again
                logger.debug("mocap challenge to %s:%d not sent: %s", address[0], address[1], exc)

    def stop(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._sock.close()

    def __enter__(self) -> MocapReceiver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def socket_counters(self) -> dict[str, int]:
        """``kernel_dropped``: the datagrams the kernel dropped at this socket (its receive buffer
        was full) before they could be read; none where Linux's ``SO_MEMINFO`` is not available."""
        meminfo = socket_meminfo(self._sock)
        return {} if meminfo is None else {"kernel_dropped": meminfo[1]}

    @property
    def queued_bytes(self) -> int:
        """Bytes of datagrams waiting in the socket's receive queue (0 where unknown)."""
        meminfo = socket_meminfo(self._sock)
        return 0 if meminfo is None else meminfo[0]

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, source = self._sock.recvfrom(65535)
            except TimeoutError:
                self.send_challenges(self._clock())
                continue
            except OSError as exc:
                if not self._stop.is_set():
                    logger.error("mocap receiver socket error, receiver stops: %s", exc)
                return
            now = self._clock()
            try:
                self.handle(data, source, now)
                self.send_challenges(now)
            except Exception:  # the thread must survive anything; count and log the bug
                self.count("internal_error")
                logger.exception("mocap receiver: unexpected error on a datagram from %s", source)
