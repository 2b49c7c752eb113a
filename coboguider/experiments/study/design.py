"""The study's design: its conditions, methods and metrics, and the labels a recording needs.

A study recording is a recording folder (:mod:`coboguider.recording`) whose ``session.json``
gives a participant and a condition (``{"participant": "P1", "condition": "V"}``; see
``docs/study.md``).
"""

from __future__ import annotations

from pathlib import Path

from coboguider.errors import UsageError
from coboguider.offline.replay import METHODS as REPLAY_METHODS
from coboguider.offline.replay import Method
from coboguider.recording import SESSION_FILE as SESSION_JSON
from coboguider.recording import Session, read_session
from coboguider.recording.session import LABELS

CONDITIONS = ("V", "VH")
"""Study conditions: V = visual feedback only (the reference), VH = visual + haptic."""
FEEDBACK = {"V": "visual", "VH": "haptic"}
"""Simulated feedback (:class:`coboguider.sim.SimConfig`) per condition."""
METHODS: tuple[Method, ...] = REPLAY_METHODS
"""Monitoring methods reported side by side (``summary.json`` ``metrics`` keys)."""
TESTED = ("time_in_pdd_s", "min_distance_m")
"""Metrics compared between conditions with the statistical tests."""
DESCRIBED = ("time_in_pdd_s", "min_distance_m", "psd_breaches", "time_warn_s", "time_stop_s", "missing_data_s")
"""Per-recording metrics in ``results.csv`` and in the per-condition description."""


class StudyError(UsageError):
    """Unusable study input; the message says which recording and what is missing."""


def read_labels(recording: Path) -> Session:
    """Read ``recording/session.json`` (:func:`coboguider.recording.read_session`) and check it
    labels a study recording: a participant and a known condition; :class:`StudyError` saying
    what is wrong."""
    path = Path(recording) / SESSION_JSON
    if not path.is_file():
        raise StudyError(
            f"{recording}: no {SESSION_JSON} (it must give the participant and the condition, "
            f'e.g. {{"participant": "P1", "condition": "V"}})'
        )
    try:
        session = read_session(recording)
    except UsageError as exc:
        raise StudyError(str(exc)) from None
    for key in LABELS:
        if not getattr(session, key):
            raise StudyError(f'{path}: no {key!r} (expected e.g. {{"participant": "P1", "condition": "V"}})')
    if session.condition not in CONDITIONS:
        raise StudyError(f"{path}: unknown condition {session.condition!r} (known: {', '.join(CONDITIONS)})")
    return session
