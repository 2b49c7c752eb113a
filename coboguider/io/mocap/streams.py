"""The mocap receiver's bookkeeping per stream and per feed.

A *stream* is what freshness is checked on: (key id, body id) for signed datagrams, (source
address and port, body id) for unsigned ones. A *feed* is where accepted samples of a body part
come from: (key id or None for unsigned, source host, source port); two feeds of one body part
at once are a conflict. :class:`ClockBounds` is what a stream's datagrams tell about its sender's
clock, and so about how late each datagram is. Times are the receiver's local monotonic clock, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from coboguider.io.mocap.velocity import AngularVelocityEstimator, VelocityEstimator

Feed = tuple["int | None", str, int]
"""Where accepted samples come from: (key id, None when unsigned; source host; source port)."""

MAX_CLOCK_DRIFT = 1e-3
"""Largest rate, s/s, at which a sender's clock may run apart from the receiver's: 1000 ppm,
crystal tolerances (tens of ppm) and the 500 ppm Linux lets NTP slew ``CLOCK_MONOTONIC`` by."""


@dataclass
class ClockBounds:
    """The offset ``theta = local clock - sender clock`` (s) of one stream, bounded from both
    sides, and with it how late each datagram is on arrival.

    A datagram taken at sender time ``s`` and arriving at local time ``A`` was ``A - s - theta``
    on its way, which is never negative: ``theta <= A - s``, so the smallest ``A - s`` seen
    bounds ``theta`` from above (the clock tracking of a stream). A datagram echoing a challenge
    issued at ``T`` was taken after ``T``: ``theta >= T - s`` bounds it from below. Between two
    datagrams ``dt`` apart the offset moves by at most ``drift * dt``, so both bounds widen by
    that. A datagram's delay on arrival is then at least ``A - s - upper_s`` (stale for sure
    when that exceeds the stale limit: delay growing faster than ``drift``) and at most
    ``A - s - lower_s`` (the bound that proves freshness; infinite until a challenge is echoed).

    Attributes:
        drift: largest relative rate of the two clocks, s/s.
        lower_s, upper_s: the bounds of ``theta``, s.
        arrival_s: arrival of the newest datagram taken into account, s.
    """

    drift: float = MAX_CLOCK_DRIFT
    lower_s: float = -math.inf
    upper_s: float = math.inf
    arrival_s: float = -math.inf

    def update(self, arrival_s: float, sender_s: float, issued_s: float | None) -> tuple[float, float]:
        """Take a datagram taken at ``sender_s`` (sender clock), arriving at ``arrival_s``,
        echoing a challenge issued at ``issued_s`` (None: none); its (least, most) delay, s."""
        if math.isfinite(self.arrival_s):
            slack = self.drift * max(arrival_s - self.arrival_s, 0.0)
            self.lower_s, self.upper_s = self.lower_s - slack, self.upper_s + slack
        offset = arrival_s - sender_s
        self.upper_s = min(self.upper_s, offset)
        if issued_s is not None:
            self.lower_s = max(self.lower_s, issued_s - sender_s)
        self.arrival_s = arrival_s
        return max(offset - self.upper_s, 0.0), max(offset - self.lower_s, 0.0)


@dataclass
class StreamState:
    """Sequence and velocity state of one stream.

    Attributes:
        velocity_window_s: window of the stream's velocity estimators (linear and angular), s.
        sequence: sequence number of the last accepted sample.
        sender_time_ns: sender time of the last accepted sample, ns.
        last_accept_s: local receive time of the last accepted sample, s (-inf: none yet).
        echo_order: order of the challenge nonce the last accepted sample echoed (0: none).
        clock: the bounds of the sender's clock (reset when it starts again).
        estimator: the stream's velocity filter (for samples sent without velocity).
        angular_estimator: the stream's angular velocity filter (every sample: none is sent).
    """

    velocity_window_s: float
    sequence: int = 0
    sender_time_ns: int = 0
    last_accept_s: float = -math.inf
    echo_order: int = 0
    clock: ClockBounds = field(default_factory=ClockBounds)
    estimator: VelocityEstimator = field(init=False)
    angular_estimator: AngularVelocityEstimator = field(init=False)

    def __post_init__(self) -> None:
        self.estimator = VelocityEstimator(self.velocity_window_s)
        self.angular_estimator = AngularVelocityEstimator(self.velocity_window_s)

    def reset_estimators(self) -> None:
        """Start both velocity estimates afresh (a sender restart, a gap longer than the window)."""
        self.estimator.reset()
        self.angular_estimator.reset()


def feed_name(feed: Feed) -> str:
    """A feed for a log line: ``key 1 from 127.0.0.1:40000`` or ``unsigned from ...``."""
    key_id, host, port = feed
    return f"{'unsigned' if key_id is None else f'key {key_id}'} from {host}:{port}"


class FeedConflicts:
    """The feeds of each body part and when each was last heard live: a sample accepted
    (:meth:`record`), or an authentic datagram that answers the current challenges but lost the
    stream's order to another feed's (:meth:`heard`)."""

    def __init__(self) -> None:
        self._feeds: dict[int, dict[Feed, float]] = {}  # body id -> feed -> last heard live, s

    def heard(self, body_id: int, feed: Feed, now_s: float) -> None:
        """Note that ``feed`` is live for ``body_id`` at ``now_s`` (s) although its datagram was
        not accepted: a second bridge whose clock is behind the accepted one's has every datagram
        refused as not newer, and is a conflict all the same (the next sample accepted from
        another feed names it)."""
        self._feeds.setdefault(body_id, {})[feed] = now_s

    def record(self, body_id: int, feed: Feed, now_s: float, silence_s: float) -> str:
        """Record an accepted sample of ``body_id`` from ``feed`` at ``now_s``; "" or a text
        naming it and the other feeds of that body part heard live less than ``silence_s`` ago
        (s)."""
        feeds = self._feeds.setdefault(body_id, {})
        for other, last_s in list(feeds.items()):
            if now_s - last_s >= silence_s:
                del feeds[other]
        feeds.pop(feed, None)
        others = [f"{feed_name(other)} {(now_s - last_s) * 1e3:.0f} ms ago" for other, last_s in feeds.items()]
        feeds[feed] = now_s
        if not others:
            return ""
        return f"{feed_name(feed)} and {', '.join(others)}"
