"""The mocap receiver's bookkeeping per stream and per feed (coboguider.io.mocap.streams)."""

from __future__ import annotations

import math

from coboguider.io.mocap.streams import FeedConflicts, StreamState, feed_name


def test_feed_names():
    assert feed_name((1, "127.0.0.1", 40000)) == "key 1 from 127.0.0.1:40000"
    assert feed_name((None, "10.0.0.2", 7)) == "unsigned from 10.0.0.2:7"


def test_a_second_feed_is_a_conflict_until_one_is_silent():
    feeds = FeedConflicts()
    a, b = (1, "127.0.0.1", 40000), (1, "127.0.0.1", 40001)
    assert feeds.record(0, a, 0.000, silence_s=0.05) == ""
    assert feeds.record(0, a, 0.001, silence_s=0.05) == ""  # the same feed again: no conflict
    conflict = feeds.record(0, b, 0.011, silence_s=0.05)
    assert conflict == "key 1 from 127.0.0.1:40001 and key 1 from 127.0.0.1:40000 10 ms ago"
    assert feeds.record(3, b, 0.012, silence_s=0.05) == ""  # another body part: its own feeds
    assert feeds.record(0, a, 0.040, silence_s=0.05)  # b accepted 29 ms ago
    assert feeds.record(0, a, 0.062, silence_s=0.05) == ""  # b silent for 51 ms: forgotten


def test_a_feed_heard_live_without_an_accepted_sample_is_a_conflict_too():
    feeds = FeedConflicts()
    a, b = (1, "127.0.0.1", 40000), (1, "127.0.0.1", 40001)
    assert feeds.record(0, a, 0.000, silence_s=0.05) == ""
    feeds.heard(0, a, 0.001)  # the accepted feed itself (a network duplicate): nothing new
    assert feeds.record(0, a, 0.002, silence_s=0.05) == ""
    feeds.heard(0, b, 0.010)
    assert (
        feeds.record(0, a, 0.020, silence_s=0.05)
        == "key 1 from 127.0.0.1:40000 and key 1 from 127.0.0.1:40001 10 ms ago"
    )
    assert feeds.record(0, a, 0.061, silence_s=0.05) == ""  # b not heard for 51 ms


def test_a_new_stream_has_accepted_nothing_and_no_velocity_yet():
    stream = StreamState(0.02)
    assert (stream.sequence, stream.sender_time_ns, stream.last_accept_s) == (0, 0, -math.inf)
    assert stream.estimator.window_s == 0.02
    assert stream.estimator.update(0.0, [0.0, 0.0, 0.0]) is None


def test_a_stream_restarts_both_velocity_estimates_together():
    stream = StreamState(0.02)
    assert stream.angular_estimator.window_s == 0.02
    q = [0.0, 0.0, 0.0, 1.0]
    assert stream.estimator.update(0.0, [0.0, 0.0, 0.0]) is None and stream.angular_estimator.update(0.0, q) is None
    assert stream.estimator.update(1e-3, [1e-3, 0.0, 0.0]) is not None
    assert stream.angular_estimator.update(1e-3, q) is not None
    stream.reset_estimators()
    assert stream.estimator.update(2e-3, [2e-3, 0.0, 0.0]) is None and stream.angular_estimator.update(2e-3, q) is None
