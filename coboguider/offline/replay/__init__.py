"""Recorded traces through the live monitor's decision: replay, metrics, as-recorded re-runs.

- :mod:`.inputs`: the traces on the monitor's time base, checked as the live monitor checks;
- :mod:`.method`: one method (whole-arm or TCP-only): geometry, then decision, episodes, metrics;
- :mod:`.run`: :func:`replay`, the outputs (``assessment.csv``, ``events.csv``, ``summary.json``);
- :mod:`.as_recorded`: :func:`replay_as_recorded`, a live recording's steps re-run exactly.
"""

from coboguider.offline.replay.as_recorded import replay_as_recorded
from coboguider.offline.replay.inputs import (
    CHUNK,
    GridChunk,
    check_orientations,
    monitor_inputs,
    on_time_base,
    open_inputs,
    time_base,
    traced_parts,
)
from coboguider.offline.replay.method import (
    EVENT_KINDS,
    AssessedBlock,
    BlockGeometry,
    Episode,
    EventKind,
    MethodGeometry,
    MethodMetrics,
    MethodRun,
)
from coboguider.offline.replay.run import frame_note, replay
from coboguider.offline.replay.summary import METHODS, InputFile, Method, ReplaySummary

__all__ = [
    "CHUNK",
    "EVENT_KINDS",
    "METHODS",
    "AssessedBlock",
    "BlockGeometry",
    "Episode",
    "EventKind",
    "InputFile",
    "Method",
    "GridChunk",
    "MethodGeometry",
    "MethodMetrics",
    "MethodRun",
    "ReplaySummary",
    "check_orientations",
    "frame_note",
    "monitor_inputs",
    "on_time_base",
    "open_inputs",
    "replay",
    "replay_as_recorded",
    "time_base",
    "traced_parts",
]
