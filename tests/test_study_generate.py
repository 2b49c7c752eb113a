"""A simulated study: labels, feedback and seeds per recording; never overwritten."""

import json

import pytest

from coboguider.experiments import study
from coboguider.experiments.study import StudyError, generate_study


def test_generate_study_labels_and_feedback(tmp_path):
    paths = generate_study(tmp_path / "g", participants=1, seed=3, duration_s=1.0)
    assert [p.name for p in paths] == ["P1_V", "P1_VH"]
    for p, condition, feedback in zip(paths, ("V", "VH"), ("visual", "haptic")):
        session = study.read_labels(p)
        assert (session.participant, session.condition) == ("P1", condition)
        assert session.extra["feedback"] == feedback and session.extra["sim_seed"] == 3001
        truth = json.loads((p / "truth.json").read_text())
        assert truth["sim_config"]["feedback"] == feedback and truth["seed"] == 3001
        assert truth["sim_config"]["robot_rate_hz"] == 125.0
    with pytest.raises(StudyError, match="a recording exists already"):
        generate_study(tmp_path / "g", participants=1, seed=3, duration_s=1.0)
    with pytest.raises(StudyError, match="at least 1"):
        generate_study(tmp_path / "h", participants=0)
