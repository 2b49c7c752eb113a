"""Why an assessment has its level: a :class:`Reason`, its kind (proximity, start-up, stale
input, bad input...) and its human-readable text.

Every producer of a reason (the level filter, the input checks and limits, the model check,
replay's missing-data steps) gives its kind with the text, and the kind travels with it: into
``Assessment.reason``, the ``reason_kind`` column of ``assessment.csv`` and ``events.csv``,
the viewer's shared block. Summaries split proximity STOPs from fail-safe STOPs by the kind
(:func:`is_fail_safe`), never by the wording, so a message can be reworded freely.

An ``assessment.csv`` written before the kind was recorded has no ``reason_kind`` column: its
rows read back with the kind ``"unrecorded"``, which is neither proximity nor fail-safe, and
the summaries count such STOPs apart (:func:`format_stop_onsets`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Literal, NamedTuple, get_args

ReasonKind = Literal[
    "clear", "proximity", "hold", "start_up", "stale", "bad_input", "model_check", "guard", "unrecorded"
]
"""The kind of a reason (the ``reason_kind`` cells of ``assessment.csv`` and ``events.csv``):

- ``clear``: nothing to explain (CLEAR);
- ``proximity``: a body part is inside a link's PSD or HPF;
- ``hold``: the level is held after the body left the boundary (hysteresis band, release hold);
- ``start_up``: no input assessed yet, or not yet valid for the release hold;
- ``stale``: a sample is late or missing, or the link carrying it is lost;
- ``bad_input``: a sample is malformed, out of range or conflicting;
- ``model_check``: the robot model does not match the controller;
- ``guard``: the heartbeat guard in the cell's program stopped the robot;
- ``unrecorded``: read from an ``assessment.csv`` made before the kind was recorded (no
  producer gives it).
"""

REASON_KINDS: tuple[ReasonKind, ...] = get_args(ReasonKind)
"""Every kind, in a fixed order (the viewer's shared block stores a kind as its index here)."""

UNRECORDED: ReasonKind = "unrecorded"
"""The kind of a reason read from a file that did not record it."""

PROXIMITY_KINDS: frozenset[ReasonKind] = frozenset(("proximity", "hold"))
"""Kinds of a STOP raised by a body inside a boundary (or held after it left)."""

FAIL_SAFE_KINDS: frozenset[ReasonKind] = frozenset(("start_up", "stale", "bad_input", "model_check", "guard"))
"""Kinds of a fail-safe STOP: the input (or its absence at start-up), not proximity."""

LABELS: dict[ReasonKind, str] = {
    "clear": "",
    "proximity": "proximity",
    "hold": "hysteresis hold",
    "start_up": "start-up",
    "stale": "stale",
    "bad_input": "bad input",
    "model_check": "model check",
    "guard": "heartbeat guard",
    "unrecorded": "kind unrecorded",
}
"""The short label of each kind shown to a user (viewer, summaries)."""


class Reason(NamedTuple):
    """A level's reason: its kind and its text (``str()`` gives the text).

    Attributes:
        kind: what kind of reason (:data:`ReasonKind`).
        text: short human-readable reason, e.g. ``"hand inside forearm_link PSD"``,
            ``"robot sample stale: age 0.080 s outside ±0.050 s"``.
    """

    kind: ReasonKind
    text: str

    def __str__(self) -> str:
        return self.text

    @property
    def key(self) -> str:
        """The text without its numbers: the part before the first ``:`` (``"robot sample stale"``)."""
        return self.text.split(":", 1)[0].strip()


STARTING = Reason("start_up", "starting: no input assessed yet")
"""The reason of a monitor that has assessed nothing yet (STOP)."""
CLEAR = Reason("clear", "clear")
"""The reason of a CLEAR level."""


def is_fail_safe(kind: ReasonKind) -> bool:
    """True when a STOP of this kind is a fail-safe STOP (input or start-up), not proximity."""
    return kind in FAIL_SAFE_KINDS


ReasonCounts = dict[tuple[ReasonKind, str], int]
"""STOPs counted by (kind, :attr:`Reason.key`)."""


def stop_onsets(stops: Sequence[bool], reasons: Sequence[Reason]) -> ReasonCounts:
    """How many times the level entered STOP, by (kind, :attr:`Reason.key`) of the reason at
    entry. ``stops``: whether each row's level is STOP; ``reasons``: each row's reason. A
    recording's first row counts as an entry when it is STOP (start-up)."""
    entries: list[Reason] = []
    previous = False
    for stop, reason in zip(stops, reasons):
        if stop and not previous:
            entries.append(reason)
        previous = bool(stop)
    return count_reasons(entries)


def count_reasons(reasons: Iterable[Reason]) -> ReasonCounts:
    """How many of ``reasons`` (e.g. one per STOP) fall under each (kind, :attr:`Reason.key`)."""
    counts: ReasonCounts = {}
    for reason in reasons:
        key = (reason.kind, reason.key)
        counts[key] = counts.get(key, 0) + 1
    return counts


def split_stops(counts: ReasonCounts) -> tuple[ReasonCounts, ReasonCounts, ReasonCounts]:
    """``counts`` (:func:`count_reasons`) split into (proximity, fail-safe, unrecorded) STOPs."""

    def of(kinds: frozenset[ReasonKind]) -> ReasonCounts:
        return {k: n for k, n in counts.items() if k[0] in kinds}

    return of(PROXIMITY_KINDS), of(FAIL_SAFE_KINDS), of(frozenset((UNRECORDED,)))


def format_stop_onsets(counts: ReasonCounts) -> str:
    """``"STOPs: 2 proximity (hand inside forearm_link PSD 2), 3 fail-safe (start-up 1: starting; ...)"``,
    then, when some were read from a file that did not record the kind, ``", 4 of kind unrecorded
    (...)"``."""
    proximity, fail_safe, unrecorded = split_stops(counts)

    def detail(part: ReasonCounts) -> str:
        return "; ".join(
            f"{LABELS[kind]} {n}: {text}" if kind in FAIL_SAFE_KINDS else f"{text} {n}"
            for (kind, text), n in sorted(part.items(), key=lambda kv: -kv[1])
        )

    out = f"STOPs: {sum(proximity.values())} proximity"
    if proximity:
        out += f" ({detail(proximity)})"
    out += f", {sum(fail_safe.values())} fail-safe"
    if fail_safe:
        out += f" ({detail(fail_safe)})"
    if unrecorded:
        out += (
            f", {sum(unrecorded.values())} of kind unrecorded (a file made before the reason's kind was "
            f"recorded: {detail(unrecorded)})"
        )
    return out
