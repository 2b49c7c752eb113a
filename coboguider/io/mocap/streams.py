"""The mocap receiver's bookkeeping per stream and per feed.

A *stream* is what freshness is checked on: (key id, body id) for signed datagrams, (source
address and port, body id) for unsigned ones. A *feed* is where accepted samples of a body part
come from: (key id or None for unsigned, source host, source port); two feeds of one body part
at once are a conflict. Times are the receiver's local monotonic clock, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from coboguider.io.mocap.velocity import AngularVelocityEstimator, VelocityEstimator

Feed = tuple["int | None", str, int]
"""Where accepted samples come from: (key id, None when unsigned; source host; source port)."""


@dataclass
class StreamState:
    """Sequence and velocity state of one stream.

    Attributes:
        velocity_window_s: window of the stream's velocity estimators (linear and angular), s.
        sequence: sequence number of the last accepted sample.
        sender_time_ns: sender time of the last accepted sample, ns.
        last_accept_s: local receive time of the last accepted sample, s (-inf: none yet).
        estimator: the stream's velocity filter (for samples sent without velocity).
        angular_estimator: the stream's angular velocity filter (every sample: none is sent).
    """

    velocity_window_s: float
    sequence: int = 0
    sender_time_ns: int = 0
    last_accept_s: float = -math.inf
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
    """The feeds of each body part and when each last had a sample accepted."""

    def __init__(self) -> None:
        self._feeds: dict[int, dict[Feed, float]] = {}  # body id -> feed -> last accept, s

    def record(self, body_id: int, feed: Feed, now_s: float, silence_s: float) -> str:
        """Record an accepted sample of ``body_id`` from ``feed`` at ``now_s``; "" or a text
        naming it and the other feeds of that body part that had a sample accepted less than
        ``silence_s`` ago (s)."""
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
