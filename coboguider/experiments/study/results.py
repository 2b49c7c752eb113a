"""What a study's analysis gives: one result per recording, the study's statistics."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coboguider.config import CellConfig
from coboguider.experiments.study.design import StudyError
from coboguider.offline.replay import Method
from coboguider.recording import Session


@dataclass(frozen=True)
class RecordingResult:
    """One analysed recording.

    Attributes:
        path: the recording folder.
        session: its labels.
        source: ``"summary.json"`` (reused) or ``"replayed"``.
        replay_dir: where its ``summary.json`` (and the replay's other outputs) are.
        duration_s: span of the monitor's time base, s.
        metrics: ``summary.json`` metrics per method (``whole_arm``, ``tcp_only``).
    """

    path: Path
    session: Session
    source: str
    replay_dir: Path
    duration_s: float
    metrics: Mapping[Method, Mapping[str, object]]

    def value(self, method: Method, metric: str) -> float:
        """A metric as a float (a missing minimum distance, no valid sample, is NaN)."""
        v = self.metrics[method][metric]
        if v is None:
            return math.nan
        if not isinstance(v, (int, float)):
            raise StudyError(f"{self.replay_dir / 'summary.json'}: metric {method}.{metric} is not a number: {v!r}")
        return float(v)


@dataclass(frozen=True)
class StudyResult:
    """Per-recording results and the statistics of a study.

    Attributes:
        recordings: one result per recording, in input order.
        statistics: design and, per ``"<method>.<metric>"``, the output of :func:`compare`
            (tested metrics) or the per-condition description (others).
        config: the configuration the recordings were assessed with.
    """

    recordings: tuple[RecordingResult, ...]
    statistics: dict
    config: CellConfig


def cell_means(results: Sequence[RecordingResult], method: Method, metric: str) -> dict[str, dict[str, float]]:
    """participant -> condition -> mean of the metric over that participant's recordings."""
    values: dict[str, dict[str, list[float]]] = {}
    for r in results:
        values.setdefault(r.session.participant, {}).setdefault(r.session.condition, []).append(r.value(method, metric))
    return {p: {c: float(np.mean(v)) for c, v in by.items()} for p, by in values.items()}
