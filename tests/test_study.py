"""Study analysis: statistics against the libraries, known recordings, labels, bad input, generation."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from statsmodels.stats.anova import AnovaRM

from coboguider import study
from coboguider.config import CellConfig
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
from coboguider.kinematics.distances import TcpQuery, WholeArmQuery
from coboguider.recording import Session, write_session
from coboguider.study import (StudyError, analyze, change, compare, format_change, format_report, generate_study,
                              write_outputs)

CONFIG = CellConfig()
Q_HOME = np.array([-0.373, -2.013, 2.168, -1.725, -1.571, -1.944])
"""A static arm, TCP at about (0.45, 0, 0.5) m, tool pointing down."""
RATE_HZ = 100.0
FAR_M = np.array([3.0, 3.0, 0.5])
"""A hand place more than 3.8 m from every link."""


def tcp_position() -> np.ndarray:
    return TcpQuery(CONFIG.robot, (0.05,))._tcp_state(Q_HOME, np.zeros(6))[0]


def hand_below_tcp(tcp_distance_m: float) -> np.ndarray:
    """Hand centre straight below the TCP, ``tcp_distance_m`` from it less the 5 cm radius."""
    return tcp_position() - np.array([0.0, 0.0, tcp_distance_m + 0.05])


def whole_arm_distance(centre: np.ndarray) -> float:
    return float(WholeArmQuery(CONFIG.robot, (0.05,)).compute(Q_HOME, np.zeros(6), centre[None]).distance.min())


def make_recording(folder: Path, participant: str, condition: str, visits, duration_s: float = 6.0) -> Path:
    """Static arm; hand far away except during ``visits`` = [(t0_s, t1_s, tcp_distance_m)], where
    it rests below the TCP (samples with t0 <= t < t1). Both traces at 100 Hz, velocities zero."""
    folder.mkdir(parents=True)
    n = int(round(duration_s * RATE_HZ)) + 1
    with RobotTraceWriter(folder / "robot.csv") as robot, BodyTraceWriter(folder / "bodies.csv") as body:
        for k in range(n):
            t = k / RATE_HZ
            robot.write(t, Q_HOME, np.zeros(6))
            place = next((hand_below_tcp(d) for t0, t1, d in visits if t0 <= t < t1 - 1e-9), FAR_M)
            body.write("hand", t, place, np.zeros(3))
    write_session(folder, Session(participant, condition))
    return folder


# --------------------------------------------------------------------------- statistics


CELLS = {"P1": {"V": 22.0, "VH": 6.0}, "P2": {"V": 30.5, "VH": 4.0}, "P3": {"V": 12.0, "VH": 7.5},
         "P4": {"V": 25.0, "VH": 3.0}, "P5": {"V": 24.0, "VH": 7.4}}


def test_compare_agrees_with_scipy_and_statsmodels():
    out = compare(CELLS)
    v = [CELLS[p]["V"] for p in sorted(CELLS)]
    vh = [CELLS[p]["VH"] for p in sorted(CELLS)]
    f, p = stats.f_oneway(v, vh)
    assert out["oneway_anova"]["F"] == pytest.approx(f, rel=1e-12)
    assert out["oneway_anova"]["p"] == pytest.approx(p, rel=1e-12)
    assert (out["oneway_anova"]["df_between"], out["oneway_anova"]["df_within"]) == (1, 8)
    frame = pd.DataFrame([{"s": s, "c": c, "y": CELLS[s][c]} for s in CELLS for c in ("V", "VH")])
    row = AnovaRM(frame, "y", "s", within=["c"]).fit().anova_table.iloc[0]
    assert out["rm_anova"]["F"] == pytest.approx(row["F Value"], rel=1e-12)
    assert out["rm_anova"]["p"] == pytest.approx(row["Pr > F"], rel=1e-12)
    assert (out["rm_anova"]["df_num"], out["rm_anova"]["df_den"]) == (1, 4)
    t, p_t = stats.ttest_rel(vh, v)
    assert out["paired_t"] == {"t": pytest.approx(t), "df": 4, "p": pytest.approx(p_t),
                               "library": "scipy.stats.ttest_rel"}
    diff = np.subtract(vh, v)
    assert out["cohens_dz"] == pytest.approx(diff.mean() / diff.std(ddof=1))
    assert out["mean_difference"] == pytest.approx(diff.mean())
    assert out["per_condition"]["V"]["mean"] == pytest.approx(np.mean(v))
    assert out["per_condition"]["VH"]["sd"] == pytest.approx(np.std(vh, ddof=1))


def test_compare_by_hand_formulas():
    """Independent of the libraries: one-way F = SSB / (SSW / (n - 2)); with two levels the
    repeated-measures F is the square of the paired t and has the same p."""
    out = compare(CELLS)
    v = np.array([CELLS[p]["V"] for p in sorted(CELLS)])
    vh = np.array([CELLS[p]["VH"] for p in sorted(CELLS)])
    grand = np.concatenate([v, vh]).mean()
    ssb = 5 * ((v.mean() - grand) ** 2 + (vh.mean() - grand) ** 2)
    ssw = ((v - v.mean()) ** 2).sum() + ((vh - vh.mean()) ** 2).sum()
    assert out["oneway_anova"]["F"] == pytest.approx(ssb / (ssw / 8), rel=1e-12)
    d = vh - v
    t = d.mean() / (d.std(ddof=1) / math.sqrt(5))
    assert out["rm_anova"]["F"] == pytest.approx(t * t, rel=1e-9)
    assert out["rm_anova"]["p"] == pytest.approx(out["paired_t"]["p"], rel=1e-9)
    assert out["paired_t"]["t"] == pytest.approx(t, rel=1e-12)


def test_paper_percentages_are_ratio_and_change():
    time = change(22.69, 5.57)
    assert time.inverse_ratio == pytest.approx(4.0736, abs=1e-4)  # the paper's "407 %"
    assert time.ratio == pytest.approx(0.24548, abs=1e-5)
    assert time.percent == pytest.approx(-75.45, abs=0.01)  # a 75 % reduction
    text = format_change(time, "s")
    assert text == "22.69 s -> 5.57 s: VH/V = 0.245 (V/VH = 4.07), change -75.5 %"
    distance = change(0.1997, 0.2877)
    assert distance.percent == pytest.approx(44.07, abs=0.01)  # the paper's "44 %"
    assert format_change(distance, "m", 4) == "0.1997 m -> 0.2877 m: VH/V = 1.44 (V/VH = 0.694), change +44.1 %"
    assert math.isnan(change(0.0, 1.0).ratio) and math.isnan(change(1.0, 0.0).inverse_ratio)


def test_incomplete_design_reports_the_missing_participant():
    cells = {p: dict(by) for p, by in CELLS.items()}
    del cells["P3"]["VH"]
    out = compare(cells)
    assert "participant P3 has no VH recording" in out["within_subject"]["error"]
    assert "rm_anova" not in out and "paired_t" not in out
    assert (out["oneway_anova"]["df_between"], out["oneway_anova"]["df_within"]) == (1, 7)


# --------------------------------------------------------------------------- known recordings


@pytest.fixture(scope="module")
def known_study(tmp_path_factory):
    """2 participants x 2 conditions with known visits below the TCP."""
    root = tmp_path_factory.mktemp("study")
    visits = {
        ("P1", "V"): [(1.0, 2.0, 0.30), (3.0, 3.5, 0.20)],
        ("P1", "VH"): [(1.0, 1.5, 0.30)],
        ("P2", "V"): [(0.5, 2.5, 0.30)],
        ("P2", "VH"): [(2.0, 2.25, 0.30)],
    }
    paths = [make_recording(root / f"{p}_{c}", p, c, v) for (p, c), v in visits.items()]
    return root, paths, visits


def test_known_recordings_give_known_times_and_distances(known_study):
    _, paths, visits = known_study
    result = analyze(paths, CONFIG)
    near_30, near_20 = whole_arm_distance(hand_below_tcp(0.30)), whole_arm_distance(hand_below_tcp(0.20))
    assert near_30 < 0.4 and near_20 < 0.25 < near_30  # both visits inside the PDD, only the 0.20 one in the PSD
    for r in result.recordings:
        v = visits[(r.session.participant, r.session.condition)]
        inside = sum(t1 - t0 for t0, t1, _ in v)
        closest = min(d for _, _, d in v)
        breaches = sum(d < 0.25 for _, _, d in v)
        assert r.source == "replayed"
        assert r.value("tcp_only", "time_in_pdd_s") == pytest.approx(inside, abs=1e-9)
        assert r.value("whole_arm", "time_in_pdd_s") == pytest.approx(inside, abs=1e-9)
        assert r.value("tcp_only", "min_distance_m") == pytest.approx(closest, abs=1e-9)
        assert r.value("whole_arm", "min_distance_m") == pytest.approx(near_20 if closest < 0.3 else near_30, abs=1e-9)
        assert r.value("tcp_only", "psd_breaches") == breaches == r.value("whole_arm", "psd_breaches")
        assert r.value("whole_arm", "missing_data_s") == 0.0
    s = result.statistics
    assert s["design"]["complete"] and s["design"]["participants"] == ["P1", "P2"]
    pdd = s["tcp_only.time_in_pdd_s"]["per_condition"]
    assert pdd["V"]["mean"] == pytest.approx((1.5 + 2.0) / 2) and pdd["VH"]["mean"] == pytest.approx((0.5 + 0.25) / 2)
    assert s["tcp_only.time_in_pdd_s"]["change"]["inverse_ratio"] == pytest.approx(1.75 / 0.375)
    assert s["tcp_only.min_distance_m"]["per_condition"]["V"]["mean"] == pytest.approx(0.25)
    assert s["tcp_only.psd_breaches"]["per_condition"]["V"]["mean"] == pytest.approx(0.5)
    assert s["tcp_only.time_in_pdd_s"]["rm_anova"]["df_den"] == 1
    assert s["tcp_only.time_in_pdd_s"]["oneway_anova"]["df_within"] == 2


def test_outputs_results_statistics_and_figures(known_study, tmp_path):
    _, paths, visits = known_study
    analyze(paths, CONFIG)
    result = analyze(paths, CONFIG)
    assert all(r.source == "summary.json" for r in result.recordings)  # replayed by the call before
    written = write_outputs(result, tmp_path / "out")
    assert {p.name for p in written} == {"results.csv", "statistics.json", "report.txt", "distance_V.png",
                                         "distance_VH.png", "conditions.png"}
    for p in written:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    with open(tmp_path / "out" / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["participant"], r["condition"]) for r in rows] == list(visits)
    assert float(rows[0]["tcp_only_time_in_pdd_s"]) == pytest.approx(1.5, abs=1e-9)
    assert float(rows[0]["tcp_only_min_distance_m"]) == pytest.approx(0.20, abs=1e-9)
    assert float(rows[0]["duration_s"]) == pytest.approx(6.0)
    assert "whole_arm_min_distance_upper_arm_link_m" in rows[0]
    saved = json.loads((tmp_path / "out" / "statistics.json").read_text())
    assert saved["tcp_only.time_in_pdd_s"]["per_condition"]["V"]["mean"] == pytest.approx(1.75)
    report = (tmp_path / "out" / "report.txt").read_text()
    assert "repeated-measures ANOVA: F(1,1)" in report and "one-way ANOVA (the paper's): F(1,2)" in report
    assert report.strip() == format_report(result)


def test_distance_traces_follow_the_visits(known_study):
    _, paths, _ = known_study
    t, whole, tcp = study.distance_traces(paths[0], CONFIG)
    assert len(t) == 601
    assert tcp[np.searchsorted(t, 1.5)] == pytest.approx(0.30, abs=1e-9)
    assert tcp[np.searchsorted(t, 3.2)] == pytest.approx(0.20, abs=1e-9)
    assert np.nanmin(tcp) == pytest.approx(0.20, abs=1e-9)
    assert whole[np.searchsorted(t, 3.2)] == pytest.approx(whole_arm_distance(hand_below_tcp(0.20)), abs=1e-9)
    assert whole[0] == pytest.approx(whole_arm_distance(FAR_M), abs=1e-9) and not np.isnan(whole).any()


def test_summary_is_reused_only_when_it_matches(tmp_path):
    rec = make_recording(tmp_path / "r", "P1", "V", [(1.0, 2.0, 0.30)], duration_s=3.0)
    first = study.analyze_recording(rec, CONFIG)
    assert first.source == "replayed"
    assert study.analyze_recording(rec, CONFIG).source == "summary.json"
    other = CONFIG.with_safety(pdd_m=0.35)
    again = study.analyze_recording(rec, other)
    assert again.source == "replayed" and again.value("tcp_only", "time_in_pdd_s") == pytest.approx(1.0, abs=1e-9)
    summary = json.loads((rec / "summary.json").read_text())
    assert study.summary_mismatch(summary, rec, CONFIG, Session("P1", "V")).startswith(
        "it was made with other parameters (safety)")
    assert study.summary_mismatch(summary, rec, other, Session("P1", "V", mocap_frame=True)).startswith(
        "it was made with option mocap_frame=False")
    with open(rec / "bodies.csv", "a") as f:
        f.write(f"3.01,hand,{FAR_M[0]},{FAR_M[1]},{FAR_M[2]},0.0,0.0,0.0\n")
    assert study.summary_mismatch(summary, rec, other, Session("P1", "V")) == "the hand input changed since (or is not bodies.csv)"
    assert study.analyze_recording(rec, other).source == "replayed"
    assert study.analyze_recording(rec, other, force_replay=True).source == "replayed"


# --------------------------------------------------------------------------- bad input


def _session(folder: Path, data) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "session.json").write_text(data if isinstance(data, str) else json.dumps(data))
    return folder


@pytest.mark.parametrize("data, message", [
    (None, "no session.json (it must give the participant and the condition"),
    ({"participant": "P1"}, "no 'condition'"),
    ({"condition": "V"}, "no 'participant'"),
    ({"participant": "P1", "condition": "H"}, "unknown condition 'H' (known: V, VH)"),
    ({"participant": "", "condition": "V"}, "'participant' must be a non-empty string"),
    ({"participant": "P1", "condition": "V", "mocap_frame": "yes"}, "'mocap_frame' must be true or false"),
    ("{not json", "not valid JSON"),
    ("[1, 2]", "expected a JSON object"),
])
def test_bad_session_files(tmp_path, data, message):
    rec = tmp_path / "rec"
    if data is None:
        rec.mkdir()
    else:
        _session(rec, data)
    with pytest.raises(StudyError, match="^" + str(rec).replace("\\", "\\\\")) as exc:
        study.read_labels(rec)
    assert message in str(exc.value)


def test_bad_recordings(tmp_path, known_study):
    _, paths, _ = known_study
    with pytest.raises(StudyError, match="no recordings given"):
        analyze([], CONFIG)
    with pytest.raises(StudyError, match="not a recording folder"):
        analyze([tmp_path / "absent"], CONFIG)
    with pytest.raises(StudyError, match="no robot.csv"):
        analyze([_session(tmp_path / "a", {"participant": "P1", "condition": "V"})], CONFIG)
    empty = _session(tmp_path / "e", {"participant": "P1", "condition": "V"})
    (empty / "robot.csv").write_text("")
    (empty / "bodies.csv").write_text("")
    with pytest.raises(StudyError, match=r"e: cannot replay: .*robot\.csv"):
        analyze([empty], CONFIG)
    with pytest.raises(StudyError, match="no recording of condition VH"):
        analyze([p for p in paths if p.name.endswith("_V")], CONFIG)
    with pytest.raises(StudyError, match="given twice"):
        analyze([paths[0], paths[0]], CONFIG)


def test_no_valid_sample_is_an_error(tmp_path):
    rec = make_recording(tmp_path / "r", "P1", "V", [], duration_s=1.0)
    with open(rec / "bodies.csv", "w") as f:  # the hand trace ends before the robot's starts
        f.write("timestamp,part,x,y,z,vx,vy,vz\n-2.0,hand,3,3,0.5,0,0,0\n-1.0,hand,3,3,0.5,0,0,0\n")
    with pytest.raises(StudyError, match="no valid sample"):
        study.analyze_recording(rec, CONFIG)


def test_unbalanced_design_is_reported(known_study, caplog):
    _, paths, _ = known_study
    result = analyze(paths[:3], CONFIG)  # P2 has no VH recording
    assert result.statistics["design"]["incomplete"] == ["participant P2 has no VH recording"]
    assert "participant P2 has no VH recording" in caplog.text
    report = format_report(result)
    assert "warning: participant P2 has no VH recording" in report
    assert "within-subject tests not computed: participant P2 has no VH recording" in report


def test_command_line(known_study, tmp_path, capsys):
    _, paths, _ = known_study
    assert study.main(["analyze", *map(str, paths), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "time inside PDD: V 1.75 +- 0.35 s (n=2)" in out and (tmp_path / "o" / "statistics.json").is_file()
    assert study.main(["analyze", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("coboguider: error:") and "not a recording folder" in err and "Traceback" not in err


# --------------------------------------------------------------------------- generation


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


def test_live_assessment_log_is_never_replaced(tmp_path):
    """A live recording's own assessment.csv (no summary.json beside it) stays; the replay goes to replay/."""
    rec = make_recording(tmp_path / "live", "P1", "VH", [(1.0, 2.0, 0.30)], duration_s=3.0)
    (rec / "session.json").write_text(json.dumps({"participant": "P1", "condition": "VH", "started": "now",
                                                  "config": {"safety": {"psd_m": 0.25}}, "frame": "base"}))
    (rec / "assessment.csv").write_text("t_s,level\n0.0,CLEAR\n")
    result = study.analyze_recording(rec, CONFIG)
    assert result.replay_dir == rec / "replay" and (rec / "replay" / "summary.json").is_file()
    assert (rec / "assessment.csv").read_text() == "t_s,level\n0.0,CLEAR\n"
    assert result.session.extra["started"] == "now"
    assert result.value("tcp_only", "time_in_pdd_s") == pytest.approx(1.0, abs=1e-9)
    assert study.analyze_recording(rec, CONFIG).source == "summary.json"


def test_add_parser_wires_study_subcommands():
    import argparse

    parser = argparse.ArgumentParser(prog="coboguider")
    study.add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["study", "analyze", "a", "b", "--out", "o"])
    assert args.func is study.main_analyze and args.recordings == ["a", "b"] and args.out == "o"
    args = parser.parse_args(["study", "generate", "--out", "g", "--participants", "3", "--seed", "2"])
    assert args.func is study.main_generate and (args.participants, args.seed, args.duration) == (3, 2, 30.0)
