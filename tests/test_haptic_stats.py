"""What the bracelet driver counts and measures (:mod:`coboguider.io.haptic.stats`)."""

import math

import pytest

from coboguider.io.haptic.stats import COUNTERS, DriverRecord


def test_record_keeps_the_newest_samples_and_summarises_them():
    record = DriverRecord(samples=3)
    for latency_s in (0.5, 0.001, 0.002, 0.003):  # the first one falls out
        record.write_latency.append(latency_s)
    record.counts["cues_sent"] += 4
    stats = record.stats()
    assert stats.cues_sent == 4 and stats.cues_written == 0
    assert stats.write_latency.n == 3
    assert stats.write_latency.median_s == pytest.approx(0.002)
    assert stats.write_latency.max_s == pytest.approx(0.003)
    assert stats.round_trip.n == 0 and math.isnan(stats.round_trip.median_s)


def test_copy_is_independent_of_the_running_record():
    record = DriverRecord(samples=10)
    record.round_trip.append(0.004)
    record.counts["ok_replies"] = 1
    snapshot = record.copy()
    record.round_trip.append(0.008)
    record.counts["ok_replies"] = 2
    stats = snapshot.stats()
    assert stats.ok_replies == 1 and stats.round_trip.n == 1
    assert set(COUNTERS) == set(record.counts)
