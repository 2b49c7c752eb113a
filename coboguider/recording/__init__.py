"""The recording format's one owner: a folder of CSV traces, the monitor's assessments and
``session.json``, written live by :class:`Recorder` and read by :func:`read_recording` (the
viewer, plots, the study, reaction time and replay all go through here).

- :mod:`coboguider.recording.layout`: file names, frames, ``assessment.csv``'s columns, the pairs;
- :mod:`coboguider.recording.session`: the one ``session.json`` schema, its reader and writer;
- :mod:`coboguider.recording.writer`: :class:`Recorder` and the rows of ``assessment.csv``;
- :mod:`coboguider.recording.reader`: reading a recording folder.
"""

from coboguider.recording.layout import (
    ASSESSMENT_FILE,
    BODIES_FILE,
    FRAME,
    LEGACY_FRAME,
    REASON_KIND_COLUMN,
    ROBOT_FILE,
    SCALAR_COLUMNS,
    SESSION_FILE,
    VALUE_DECIMALS,
    Pair,
    assessment_header,
    pair_axes,
    pair_columns,
    pairs_of,
    psd_columns,
    to_base,
    worker_columns,
)
from coboguider.recording.reader import (
    AssessmentTable,
    Recording,
    legacy_pairs,
    read_assessments,
    read_bodies,
    read_recording,
    recorded_pairs,
    traces_folder,
)
from coboguider.recording.session import Session, read_session, recording_frame, session_from_json, write_session
from coboguider.recording.writer import CodedCells, Recorder, assessment_block, assessment_numbers, assessment_rows

__all__ = [
    "ASSESSMENT_FILE",
    "BODIES_FILE",
    "FRAME",
    "LEGACY_FRAME",
    "REASON_KIND_COLUMN",
    "ROBOT_FILE",
    "SCALAR_COLUMNS",
    "SESSION_FILE",
    "VALUE_DECIMALS",
    "AssessmentTable",
    "Pair",
    "Recorder",
    "Recording",
    "Session",
    "assessment_block",
    "assessment_header",
    "assessment_numbers",
    "assessment_rows",
    "CodedCells",
    "legacy_pairs",
    "pair_axes",
    "pair_columns",
    "pairs_of",
    "psd_columns",
    "read_assessments",
    "read_bodies",
    "read_recording",
    "read_session",
    "recorded_pairs",
    "recording_frame",
    "session_from_json",
    "to_base",
    "traces_folder",
    "worker_columns",
    "write_session",
]
