"""The mocap intake: every datagram's way from bytes to an accepted body state, without a socket.

:class:`MocapIntake` enforces the source allow-list, parses and authenticates
(:func:`~coboguider.io.mocap.wire.parse_datagram`), checks per-stream freshness (no replays, the
echoed challenge, each datagram's delay bounded through the sender's clock) and one feed per body part, moves the sample to the robot base frame, estimates the velocity when
none was sent and the angular velocity from the orientations, and hands out :class:`ReceivedSample` both newest-wins (:meth:`MocapIntake.latest`)
and every accepted sample in order (:attr:`MocapIntake.samples`, ``on_sample``).

Units: metres, seconds, m/s, rad/s; quaternions are unit, Hamilton, ordered (x, y, z, w).
"""

from __future__ import annotations

import functools
import logging
import math
import queue
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from coboguider.core.state import BodyState
from coboguider.errors import UsageError
from coboguider.io.mocap.challenge import Challenger
from coboguider.io.mocap.keys import KeyRing
from coboguider.io.mocap.rate_limited_log import RateLimitedLog
from coboguider.io.mocap.streams import MAX_CLOCK_DRIFT, ClockBounds, FeedConflicts, StreamState
from coboguider.io.mocap.transform import Transform
from coboguider.io.mocap.wire import (
    DEFAULT_BODY_NAMES,
    DEFAULT_CELL_ID,
    DEFAULT_LIMITS,
    MocapFormat,
    MocapSample,
    ParseLimits,
    Reason,
    Rejection,
    parse_datagram,
)

logger = logging.getLogger(__name__)

MAX_STREAMS = 256
"""Unsigned (source, body) streams kept before silent ones are forgotten."""
CHALLENGE_PERIOD_S = 0.01
"""Time between two freshness challenges to each bridge, s (``[mocap] challenge_period_s``)."""


@dataclass(frozen=True)
class ReceivedSample:
    """One accepted datagram as handed to the consumer queue / callback.

    Attributes:
        state: the body state, robot base frame, ``t`` = when the sample was taken at the
            earliest, local ``time.monotonic()``, s: its arrival less its delay on the way.
        sample: the decoded datagram as sent (mocap frame, sender clock).
        source: sender (host, port).
        velocity_source: ``"sent"``, ``"estimated"``, or ``"none"`` (first sample of a stream
            without sent velocity: ``state.velocity`` is zero and :meth:`MocapIntake.latest`
            is not updated with it).
        arrival_s: when the datagram arrived, local ``time.monotonic()``, s.
        delay_s: how long it was on its way at most (challenged), or at least (no challenge:
            version 1 and 2), s; ``state.t = arrival_s - delay_s``.
    """

    state: BodyState
    sample: MocapSample
    source: tuple[str, int]
    velocity_source: str
    arrival_s: float = math.nan
    delay_s: float = 0.0


class MocapIntake:
    """Every mocap datagram's way from bytes to an accepted body state, without a socket
    (:class:`~coboguider.io.mocap.receiver.MocapReceiver` feeds it from one; :meth:`handle` alone
    replays a capture). See ``docs/mocap-protocol.md``.

    Every datagram goes through: source allow-list -> :func:`parse_datagram` (tag checked with
    ``keys``) -> freshness of its stream -> transform to the base frame -> velocity (sent, else
    :class:`~coboguider.io.mocap.velocity.VelocityEstimator`) and angular velocity (from the
    base-frame orientations, :class:`~coboguider.io.mocap.velocity.AngularVelocityEstimator`, the
    same window; None until two samples are in it) -> conflict check -> consumers. Each drop is
    counted by reason.

    Signed datagrams: a stream is what the key vouches for, (key id, body id), wherever the
    datagrams come from. A version 3 datagram must be addressed to this cell (else
    ``wrong_cell``) and echo a challenge nonce this receiver issued (:mod:`~coboguider.io.mocap.challenge`;
    none yet: ``unchallenged``, another run's or too old: ``unknown_echo``), no older than the
    one the stream's last accepted datagram echoed (else ``replayed``). A datagram is fresh only if its
    signed sender time ``t_ns`` is later than that of every datagram accepted on its stream
    since the receiver started: an identical one is ``duplicate``, any other not newer one
    ``replayed`` (a capture played back from any address or port, or a datagram the network
    delayed past a newer one), unless it echoes a challenge issued after the stream's last
    accepted datagram arrived: then it was taken after all of them and the bridge's clock started
    again (a reboot): the stream is resynchronised (``resyncs``). A sequence number that goes
    back while ``t_ns`` goes on is a bridge restart (counted in ``restarts``, the velocity
    estimates start afresh), accepted at once. Version 2 datagrams (no cell, no echo) are
    ``unchallenged`` unless ``allow_unchallenged``.

    Delay: each stream's :class:`~coboguider.io.mocap.streams.ClockBounds` bound every
    datagram's time on the way; the state's ``t`` is the arrival less that delay (at most, when
    challenged; at least, from the clock tracking alone, otherwise), so the monitor's stale
    limit applies to the sample's age, not to its arrival. Datagrams later than
    ``conflict_silence_s`` (the stale limit) are counted as ``late`` and logged.

    Unsigned datagrams (``allow_unsigned``), one stream per (source address and port, body): a
    sequence number that is not newer than the last accepted one of its stream (serial-number
    arithmetic, so 2**32 - 1 -> 0 is newer) is dropped as ``duplicate`` / ``out_of_order``,
    unless the stream has accepted nothing for ``restart_silence_s``: then it is taken as a
    sender restart, the stream state is reset and ``restarts`` is counted. The same holds for a
    newer sequence number whose sender time is not newer (``time_not_increasing``): after
    ``restart_silence_s`` without an accepted sample, the sender's clock is taken as reset.

    Conflicting streams: every accepted sample comes from a feed, (key id or unsigned, source
    address, source port). When another feed of the same body part was heard live less than
    ``conflict_silence_s`` before, the sample's :attr:`BodyState.conflict` names both (the
    monitor then says STOP) and ``conflicting`` is counted: a second bridge, or an old stream
    still arriving after a bridge restarted from a new port. A feed is live when a sample of it
    is accepted, and also when an authentic datagram of it echoes a challenge no older than the
    stream's and is refused only as not newer (``replayed`` / ``duplicate``): a second bridge
    whose clock is behind the first's (another PC: any offset) never has a datagram accepted,
    and is a conflict all the same. It clears once one of them has been silent (not heard live)
    for ``conflict_silence_s``.

    Args:
        allowed_sources: accepted senders: a host string (any port) or a (host, port) pair.
        body_names: body-part id -> name; datagrams with other ids are rejected.
        transform: mocap frame -> robot base frame.
        limits: plausibility limits passed to :func:`parse_datagram`.
        velocity_window_s: window of the velocity estimators (linear and angular), s.
        restart_silence_s: silence after which an older sequence number of an unsigned stream
            means a restart, s.
        keys: the keys signed datagrams are checked with (see :mod:`coboguider.io.mocap.keys`).
        allow_unsigned: also accept unsigned (version 1) datagrams; on purpose only: anybody
            who can send to the port can then move the tracked body parts.
        conflict_silence_s: how long a feed must have been silent before another feed of the
            same body part is no conflict, s (the monitor's stale limit).
        queue_size: capacity of :attr:`samples` (None: no queue); when full, new samples are
            dropped and counted as ``queue_overflow``.
        on_sample: called in the thread that calls :meth:`handle` with every accepted
            :class:`ReceivedSample` in order; must be quick; exceptions are logged and counted (``callback_error``).
        stream_format: decodes and validates one datagram (default: CoboGuider's datagrams,
            :func:`parse_datagram` with ``keys``, ``allow_unsigned`` and ``cell_id``). A sample it
            gives without a ``key_id`` is unsigned: accepted only with ``allow_unsigned``.
        cell_id: this cell's id (uint32): version 3 datagrams name it, challenges carry it.
        challenge_period_s: time between two freshness challenges to each bridge, s.
        allow_unchallenged: also accept signed datagrams whose freshness no challenge proves
            (version 2, or echoing none yet): their delay is bounded by the clock tracking alone,
            which misses a delay that is there from the first datagram or grows slower than ``clock_drift``.
        clock_drift: largest relative rate of a sender's clock against the local one, s/s.

    Raises:
        ValueError: neither ``keys`` nor ``allow_unsigned`` (nothing would be accepted).
    """

    def __init__(
        self,
        allowed_sources: Iterable[str | tuple[str, int]] = ("127.0.0.1",),
        body_names: Mapping[int, str] = DEFAULT_BODY_NAMES,
        transform: Transform | None = None,
        limits: ParseLimits = DEFAULT_LIMITS,
        velocity_window_s: float = 0.02,
        restart_silence_s: float = 0.5,
        queue_size: int | None = 20000,
        on_sample: Callable[[ReceivedSample], None] | None = None,
        keys: KeyRing | None = None,
        allow_unsigned: bool = False,
        conflict_silence_s: float = 0.05,
        stream_format: MocapFormat | None = None,
        cell_id: int = DEFAULT_CELL_ID,
        challenge_period_s: float = CHALLENGE_PERIOD_S,
        allow_unchallenged: bool = False,
        clock_drift: float = MAX_CLOCK_DRIFT,
    ) -> None:
        if keys is None and not allow_unsigned:
            raise UsageError("MocapReceiver needs keys (a key file) or allow_unsigned=True")
        self.keys = keys
        self.allow_unsigned = allow_unsigned
        self.conflict_silence_s = conflict_silence_s
        sources = list(allowed_sources)
        self._allowed_hosts = {s for s in sources if isinstance(s, str)}
        self._allowed_pairs = {(s[0], int(s[1])) for s in sources if not isinstance(s, str)}
        if not sources:
            logger.warning("mocap receiver: empty allow-list, every datagram will be dropped")
        self.body_names = dict(body_names)
        self.transform = transform or Transform.identity()
        self.limits = limits
        self.velocity_window_s = velocity_window_s
        self.restart_silence_s = restart_silence_s
        self.samples: queue.Queue[ReceivedSample] | None = queue.Queue(queue_size) if queue_size else None
        self.on_sample = on_sample
        self.stream_format = stream_format or functools.partial(
            parse_datagram, keys=keys, allow_unsigned=allow_unsigned, cell_id=cell_id
        )
        self.cell_id, self.allow_unchallenged, self.clock_drift = cell_id, allow_unchallenged, clock_drift
        self.challenger = Challenger(keys, cell_id, challenge_period_s)
        self._refused: set[tuple[str, int]] = set()  # version 2 sources whose refusal was logged
        self._lock = threading.Lock()
        self._latest: dict[str, BodyState] = {}
        self._streams: dict[tuple[tuple[str, int], int], StreamState] = {}  # unsigned: (source, body id)
        self._signed_streams: dict[tuple[int, int], StreamState] = {}  # (key id, body id)
        self._feeds = FeedConflicts()
        self._counters: dict[str, int] = dict.fromkeys(
            [
                "accepted",
                "restarts",
                "resyncs",
                "lost",
                "late",
                "conflicting",
                "queue_overflow",
                "callback_error",
                "internal_error",
                "kernel_dropped",
            ]
            + [r.value for r in Reason],
            0,
        )
        self._log = RateLimitedLog(log=logger)

    @property
    def authentication(self) -> str:
        """What the receiver accepts, for summaries and recordings: ``"signed (key ids 1, 2)"``,
        or a text starting with ``UNSIGNED`` when ``allow_unsigned`` is on."""
        ids = "none" if self.keys is None else ", ".join(map(str, self.keys.key_ids))
        unchallenged = "; UNCHALLENGED signed datagrams accepted (mocap.allow_unchallenged)"
        extra = unchallenged if self.allow_unchallenged else ""
        if self.allow_unsigned:
            return f"UNSIGNED datagrams accepted (mocap.allow_unsigned; signed too, key ids {ids}){extra}"
        return f"signed datagrams only (key ids {ids}, cell {self.cell_id}){extra or ', challenged'}"

    def latest(self) -> dict[str, BodyState]:
        """Newest accepted state per body-part name (base frame, ``t`` = local receive time, s)."""
        with self._lock:
            return dict(self._latest)

    def counters(self) -> dict[str, int]:
        """Snapshot of the counters: ``accepted``, one per :class:`Reason` value, ``restarts``,
        ``lost`` (sequence numbers skipped), ``conflicting`` (accepted samples that conflict with
        another stream), ``queue_overflow``, ``callback_error``, ``internal_error``,
        ``kernel_dropped`` (datagrams the kernel dropped before the receiver could read them: the
        socket's receive buffer was full; 0 without a socket). Every datagram that reached the
        socket is ``accepted``, counted under one :class:`Reason`, ``internal_error`` or
        ``kernel_dropped``."""
        from_socket = self.socket_counters()
        with self._lock:
            self._counters.update(from_socket)
            return dict(self._counters)

    def socket_counters(self) -> dict[str, int]:
        """Counters read from the socket that feeds the intake, merged into :meth:`counters`
        (none without one; :class:`~coboguider.io.mocap.receiver.MocapReceiver`: ``kernel_dropped``)."""
        return {}

    def handle(self, data: bytes, source: tuple[str, int], now_s: float) -> ReceivedSample | Rejection:
        """Process one datagram received at local time ``now_s`` from ``source`` (the thread's
        per-datagram step; also usable without a socket, e.g. to replay a capture)."""
        if source[0] not in self._allowed_hosts and (source[0], source[1]) not in self._allowed_pairs:
            return self._reject(Rejection(Reason.SOURCE_NOT_ALLOWED, "not in allow-list"), source, now_s)
        parsed = self.stream_format(data, self.body_names, self.limits)
        if not isinstance(parsed, Rejection) and parsed.key_id is None and not self.allow_unsigned:
            parsed = Rejection(Reason.UNSIGNED, "an unsigned sample and allow_unsigned is off")
        if isinstance(parsed, Rejection):
            return self._reject(parsed, source, now_s)
        issued_s = None
        if parsed.key_id is not None:  # bounded: key ids x configured bodies, never forgotten
            echo = self._echo(parsed, source, now_s)
            if isinstance(echo, Rejection):
                return self._reject(echo, source, now_s)
            issued_s = echo
            stream = self._signed_streams.get((parsed.key_id, parsed.body_id))
            if stream is None:
                stream = self._signed_streams[(parsed.key_id, parsed.body_id)] = self._new_stream()
            elif (stale := self._freshness(stream, parsed, source, now_s, issued_s)) is not None:
                return self._reject(stale, source, now_s)
            if issued_s is not None:
                stream.echo_order = Challenger.order(parsed.echo)
        else:
            key = ((source[0], source[1]), parsed.body_id)
            stream = self._streams.get(key)
            if stream is None:
                if len(self._streams) >= MAX_STREAMS:  # e.g. an allowed host sending from ever new ports
                    self._streams = {
                        k: v for k, v in self._streams.items() if now_s - v.last_accept_s < self.restart_silence_s
                    }
                stream = self._streams[key] = self._new_stream()
            elif (order := self._order(stream, parsed, source, now_s)) is not None:
                return self._reject(order, source, now_s)
        stream.sequence, stream.sender_time_ns, stream.last_accept_s = parsed.sequence, parsed.sender_time_ns, now_s
        least_s, most_s = stream.clock.update(now_s, parsed.sender_time_s, issued_s)
        delay_s = max(least_s, most_s) if issued_s is not None else least_s
        if delay_s > self.conflict_silence_s:
            self._late(parsed, source, now_s, least_s, most_s if issued_s is not None else math.inf)
        position = self.transform.point(parsed.position_m)
        if parsed.velocity_m_s is not None:
            velocity, how = self.transform.vector(parsed.velocity_m_s), "sent"
        else:
            v = stream.estimator.update(parsed.sender_time_s, position)
            velocity, how = (np.zeros(3), "none") if v is None else (v, "estimated")
        orientation = self.transform.orientation(parsed.orientation_xyzw)
        angular_velocity = stream.angular_estimator.update(parsed.sender_time_s, orientation)
        conflict = self._conflict(parsed, source, now_s)
        state = BodyState(
            parsed.body_name,
            now_s - delay_s,
            position,
            velocity,
            orientation,
            parsed.optical,
            conflict,
            angular_velocity,
        )
        received = ReceivedSample(state, parsed, (source[0], source[1]), how, now_s, delay_s)
        with self._lock:
            self._counters["accepted"] += 1
            if conflict:
                self._counters["conflicting"] += 1
            if how != "none":
                self._latest[parsed.body_name] = state
        self._deliver(received, now_s)
        return received

    def challenges_due(self, now_s: float) -> list[tuple[bytes, tuple[str, int]]]:
        """The freshness challenges to send at ``now_s``: (datagram, bridge address) pairs."""
        return self.challenger.due(now_s)

    def _new_stream(self) -> StreamState:
        return StreamState(self.velocity_window_s, clock=ClockBounds(self.clock_drift))

    def _echo(self, s: MocapSample, source: tuple[str, int], now_s: float) -> float | None | Rejection:
        """When the challenge a signed sample echoes was issued, s (None: it echoes none and
        ``allow_unchallenged`` takes it), or why it is refused."""
        host, port = source[0], source[1]
        if s.cell_id is None:
            if self.allow_unchallenged:
                return None
            if len(self._refused) < 64 and (host, port) not in self._refused:
                self._refused.add((host, port))
                logger.error(
                    "mocap bridge at %s:%d sends version 2 datagrams (no cell id, no challenge echo): "
                    "it predates the freshness challenges and is refused; update it "
                    "(docs/mocap-protocol.md, Freshness), or set mocap.allow_unchallenged = true on purpose",
                    host,
                    port,
                )
            return Rejection(Reason.UNCHALLENGED, "version 2 datagram: no challenge echo, freshness unproven")
        issued_s = self.challenger.issued_at(s.echo) if s.echo else None
        target = self.challenger.heard((s.key_id or 0, host, port), now_s, issued_s is not None)
        if s.echo == 0:
            if self.allow_unchallenged:
                return None
            sent = 0 if target is None else target.sent
            if target is not None and Challenger.unanswered(target, now_s) and not target.refused:
                target.refused = True
                logger.error(
                    "mocap bridge at %s:%d (key %d, body %s) does not answer the freshness challenges: "
                    "%d sent, its datagrams still echo none (or are held back for more than 1 s); "
                    "they are refused. Check that the bridge "
                    "receives UDP from this host on the port it sends from, and that it is a version 3 "
                    "bridge (docs/mocap-protocol.md, Freshness)",
                    host,
                    port,
                    s.key_id,
                    s.body_name,
                    sent,
                )
            return Rejection(Reason.UNCHALLENGED, f"echoes no challenge yet ({sent} sent to {host}:{port})")
        if issued_s is None:
            return Rejection(
                Reason.UNKNOWN_ECHO,
                f"echo {s.echo:016x} was not issued by this receiver's run (an earlier run's capture?) "
                "or is older than the nonces kept",
            )
        return issued_s

    def _late(self, s: MocapSample, source: tuple[str, int], now_s: float, least_s: float, most_s: float) -> None:
        self.count("late")
        self._log.warning(
            "late",
            now_s,
            "mocap datagrams late: key %s body %s from %s:%d at least %.3f s, at most %.3f s on the way "
            "(stale limit %.3f s): the monitor stops",
            s.key_id,
            s.body_name,
            source[0],
            source[1],
            least_s,
            most_s,
            self.conflict_silence_s,
        )

    def _freshness(
        self, stream: StreamState, s: MocapSample, source: tuple[str, int], now_s: float, issued_s: float | None
    ) -> Rejection | None:
        """Check a signed sample's echo and sender time against its (key, body) stream; restarts,
        clock resynchronisation, gaps."""
        if issued_s is not None and Challenger.order(s.echo) < stream.echo_order:
            return Rejection(
                Reason.REPLAYED,
                f"key {s.key_id} body {s.body_name} seq {s.sequence}: echoes an older challenge than the "
                "last accepted datagram",
            )
        if s.sender_time_ns <= stream.sender_time_ns:
            duplicate = (s.sender_time_ns, s.sequence) == (stream.sender_time_ns, stream.sequence)
            if not duplicate and issued_s is not None and issued_s > stream.last_accept_s:
                logger.warning(
                    "mocap bridge clock started again (key %d body %s, from %s:%d): t_ns %d after %d, but it "
                    "echoes a challenge issued after the last accepted datagram: resynchronised",
                    s.key_id,
                    s.body_name,
                    source[0],
                    source[1],
                    s.sender_time_ns,
                    stream.sender_time_ns,
                )
                stream.clock = ClockBounds(self.clock_drift)
                stream.reset_estimators()
                self.count("resyncs")
                return None
            if issued_s is not None:  # answers the current challenges: a live feed, if not the accepted one
                self._feeds.heard(s.body_id, (s.key_id, source[0], source[1]), now_s)
            reason = Reason.DUPLICATE if duplicate else Reason.REPLAYED
            return Rejection(
                reason,
                f"key {s.key_id} body {s.body_name} seq {s.sequence}: t_ns {s.sender_time_ns} "
                f"not after {stream.sender_time_ns} (seq {stream.sequence}) accepted",
            )
        diff = (s.sequence - stream.sequence) % 2**32
        if diff == 0 or diff >= 2**31:
            # rate-limited: two bridges interleaving on one stream look like a restart per datagram
            self._log.warning(
                "restarts",
                now_s,
                "mocap bridge restarted (key %d body %s, from %s:%d): seq %d after %d, its clock went on by %.3f s",
                s.key_id,
                s.body_name,
                source[0],
                source[1],
                s.sequence,
                stream.sequence,
                (s.sender_time_ns - stream.sender_time_ns) * 1e-9,
            )
            stream.reset_estimators()
            self.count("restarts")
        elif diff > 1:
            self.count("lost", diff - 1)
        if (s.sender_time_ns - stream.sender_time_ns) * 1e-9 > self.velocity_window_s:
            stream.reset_estimators()
        return None

    def _conflict(self, s: MocapSample, source: tuple[str, int], now_s: float) -> str:
        """Record the sample's feed; "" or a text naming it and the other feeds of its body part
        that had a sample accepted less than ``conflict_silence_s`` ago."""
        conflict = self._feeds.record(s.body_id, (s.key_id, source[0], source[1]), now_s, self.conflict_silence_s)
        if conflict:
            self._log.warning("conflicting", now_s, "mocap: two streams for body %s: %s", s.body_name, conflict)
        return conflict

    def _order(self, stream: StreamState, s: MocapSample, source: tuple[str, int], now_s: float) -> Rejection | None:
        """Check sequence and sender-time order against the stream; handle restarts and gaps."""
        diff = (s.sequence - stream.sequence) % 2**32
        if diff == 0 or diff >= 2**31:
            if now_s - stream.last_accept_s < self.restart_silence_s:
                reason = Reason.DUPLICATE if diff == 0 else Reason.OUT_OF_ORDER
                return Rejection(reason, f"body {s.body_name} seq {s.sequence} after {stream.sequence}")
            logger.warning(
                "mocap sender %s:%d body %s restarted: seq %d after %d, %.3f s silent",
                source[0],
                source[1],
                s.body_name,
                s.sequence,
                stream.sequence,
                now_s - stream.last_accept_s,
            )
            stream.reset_estimators()
            self.count("restarts")
            return None
        if s.sender_time_ns <= stream.sender_time_ns:
            if now_s - stream.last_accept_s < self.restart_silence_s:
                return Rejection(
                    Reason.TIME_NOT_INCREASING,
                    f"body {s.body_name} seq {s.sequence}: t_ns {s.sender_time_ns} <= {stream.sender_time_ns}",
                )
            # The sender's clock went back (reset, jump) and stayed so: without this the stream
            # would be dropped for good, a STOP that never clears.
            logger.warning(
                "mocap sender %s:%d body %s: clock went back %.3f s and nothing accepted for %.3f s: "
                "taken as a restart",
                source[0],
                source[1],
                s.body_name,
                (stream.sender_time_ns - s.sender_time_ns) * 1e-9,
                now_s - stream.last_accept_s,
            )
            stream.clock = ClockBounds(self.clock_drift)
            stream.reset_estimators()
            self.count("restarts")
            return None
        if diff > 1:
            self.count("lost", diff - 1)
        if (s.sender_time_ns - stream.sender_time_ns) * 1e-9 > self.velocity_window_s:
            stream.reset_estimators()
        return None

    def _deliver(self, received: ReceivedSample, now_s: float) -> None:
        if self.samples is not None:
            try:
                self.samples.put_nowait(received)
            except queue.Full:
                self.count("queue_overflow")
                self._log.warning("queue_overflow", now_s, "mocap sample queue full, sample dropped")
        if self.on_sample is not None:
            try:
                self.on_sample(received)
            except Exception:
                self.count("callback_error")
                logger.exception("mocap on_sample callback failed")

    def _reject(self, rejection: Rejection, source: tuple[str, int], now_s: float) -> Rejection:
        self.count(rejection.reason.value)
        self._log.warning(
            rejection.reason.value,
            now_s,
            "mocap datagram from %s:%d dropped: %s (%s)",
            source[0],
            source[1],
            rejection.reason.value,
            rejection.detail,
        )
        return rejection

    def count(self, key: str, n: int = 1) -> None:
        """Add ``n`` to counter ``key`` (thread-safe)."""
        with self._lock:
            self._counters[key] += n
