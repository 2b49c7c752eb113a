"""A reason carries its kind (coboguider.core.reasons): the STOP counts split proximity from
fail-safe by the kind, never by the wording, and count apart what a file did not record."""

from typing import get_args

import pytest

from coboguider.core.reasons import (
    FAIL_SAFE_KINDS,
    LABELS,
    PROXIMITY_KINDS,
    REASON_KINDS,
    Reason,
    ReasonKind,
    count_reasons,
    format_stop_onsets,
    is_fail_safe,
    split_stops,
    stop_onsets,
)


def test_every_kind_is_proximity_fail_safe_or_neither_and_has_a_label():
    assert REASON_KINDS == get_args(ReasonKind) and set(LABELS) == set(REASON_KINDS)
    assert not PROXIMITY_KINDS & FAIL_SAFE_KINDS
    assert set(REASON_KINDS) - PROXIMITY_KINDS - FAIL_SAFE_KINDS == {"clear", "unrecorded"}
    assert [k for k in REASON_KINDS if is_fail_safe(k)] == ["start_up", "stale", "bad_input", "model_check", "guard"]


def test_a_reason_is_its_text_and_its_key_drops_the_numbers():
    why = Reason("stale", "robot sample stale: age 0.081 s outside ±0.050 s")
    assert str(why) == f"{why}" == why.text and why.key == "robot sample stale"
    assert Reason("clear", "clear").key == "clear"


def test_stops_are_counted_by_kind_proximity_apart_from_fail_safe():
    S, C = True, False
    stops = [S, S, C, C, S, S, C, S, S, C, S, C, S]
    reasons = [Reason("start_up", "starting: no input assessed yet")] * 2 + [
        Reason("clear", "clear"),
        Reason("proximity", "hand inside forearm_link HPF"),
        Reason("proximity", "hand inside forearm_link PSD"),
        Reason("hold", "held STOP: hand left forearm_link PSD; ..."),
        Reason("clear", "clear"),
        Reason("stale", "robot sample stale: age 0.081 s outside ±0.050 s"),
        Reason("stale", "robot sample stale: age 0.120 s outside ±0.050 s"),
        Reason("clear", "clear"),
        Reason("stale", "robot sample stale: age 0.060 s outside ±0.050 s"),
        Reason("clear", "clear"),
        Reason("guard", "heartbeat guard tripped: the cell's program stopped the robot"),
    ]
    counts = stop_onsets(stops, reasons)
    assert sum(counts.values()) == 5
    assert format_stop_onsets(counts) == (
        "STOPs: 1 proximity (hand inside forearm_link PSD 1), 4 fail-safe "
        "(stale 2: robot sample stale; start-up 1: starting; heartbeat guard 1: heartbeat guard tripped)"
    )


@pytest.mark.parametrize("kind", REASON_KINDS)
def test_the_split_follows_the_kind_whatever_the_text_says(kind):
    """A fail-safe text worded like proximity is fail-safe, and the other way round."""
    counts = count_reasons([Reason(kind, "hand inside forearm_link PSD"), Reason(kind, "robot sample stale")])
    proximity, fail_safe, unrecorded = split_stops(counts)
    assert sum(proximity.values()) == (2 if kind in PROXIMITY_KINDS else 0)
    assert sum(fail_safe.values()) == (2 if is_fail_safe(kind) else 0)
    assert sum(unrecorded.values()) == (2 if kind == "unrecorded" else 0)


def test_stops_read_without_a_kind_are_counted_apart_and_said_so():
    counts = count_reasons([Reason("unrecorded", "starting: no input assessed yet"), Reason("proximity", "x PSD")])
    assert format_stop_onsets(counts) == (
        "STOPs: 1 proximity (x PSD 1), 0 fail-safe, 1 of kind unrecorded (a file made before the reason's "
        "kind was recorded: starting 1)"
    )
