"""What the viewer's text panel (HUD) shows at one instant, as plain data for the page's script.

The HUD shows the level word, the assessment's own reason text with the label of its kind
(:data:`coboguider.core.reasons.LABELS`: proximity, start-up, stale, bad input, hysteresis
hold, model check, heartbeat guard; "kind unrecorded" for a recording made before kinds
were), the threatening pair, the time, the pair's numbers and each worker's own level. Neither
the reason nor a level is recomputed here: they are the monitor's (a reason the monitor adds
later shows up as it is).
"""

from __future__ import annotations

import math

from coboguider.core.reasons import LABELS, PROXIMITY_KINDS, ReasonKind
from coboguider.core.state import LEVEL_NAMES, Assessment, Level


def _number(value: float) -> float | None:
    """A finite float, or None (JSON has no NaN)."""
    return float(value) if math.isfinite(value) else None


def hud_state(a: Assessment, t0_s: float, mocap_unsigned: bool = False) -> dict[str, object]:
    """The HUD's content for assessment ``a``; ``t`` is seconds since ``t0_s``.

    Keys: ``t`` (s), ``level`` (word), ``kind`` (the label of the reason's kind), ``reason`` (the
    assessment's text), ``body``, ``link``, ``d``, ``d_ps``, ``d_ha`` (m) and ``v_a`` (m/s),
    None where not finite, ``ok`` (inputs valid), ``mocap_unsigned`` (the monitor accepts
    unsigned mocap datagrams, ``[mocap] allow_unsigned``), ``workers`` (each worker's
    ``[name, level word]``, the assessment's :attr:`~coboguider.core.state.Assessment.workers`;
    empty when it has none, as a recording made before they were recorded). Bad input (no
    finite distance) shows STOP whatever the level, for the robot and every worker, and bad
    input for a kind that says nothing is wrong.
    """
    ok = bool(a.inputs_ok) and math.isfinite(a.distance)
    level = a.level if ok else Level.STOP
    kind: ReasonKind = a.reason.kind
    if not ok and (kind == "clear" or kind in PROXIMITY_KINDS):
        kind = "bad_input"
    return {
        "t": _number(a.t - t0_s),
        "level": LEVEL_NAMES[level],
        "kind": LABELS[kind],
        "reason": a.reason.text if a.reason.text else ("bad input" if not ok else ""),
        "body": a.body if ok else "",
        "link": a.link if ok else "",
        "d": _number(a.distance) if ok else None,
        "d_ps": _number(a.d_ps) if ok else None,
        "d_ha": _number(a.d_ha) if ok else None,
        "v_a": _number(a.v_approach) if ok else None,
        "ok": ok,
        "mocap_unsigned": mocap_unsigned,
        "workers": [[w.name, (w.level if ok else Level.STOP).name] for w in a.workers],
    }
