"""Offline replay: agreement with the live monitor, determinism, real traces, gaps and bad files."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import HAND_CELL, REAL_TRACE

from coboguider.config import CellConfig
from coboguider.core.state import BodyState, Level, RobotState
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter, read_robot_trace
from coboguider.kinematics.compiled import core_path_line
from coboguider.monitor import Monitor
from coboguider.offline.replay import replay

Q0 = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "recording"


def joint_motion(t):
    """Shoulder-lift and elbow swinging: the arm sweeps up and down through the hand's place."""
    w = 2 * np.pi * 0.25
    q = Q0 + np.outer(np.sin(w * t), [0.0, 0.5, -0.4, 0.0, 0.0, 0.0])
    qd = np.outer(w * np.cos(w * t), [0.0, 0.5, -0.4, 0.0, 0.0, 0.0])
    return q, qd


def make_recording(folder: Path, duration_s=4.0, rate_hz=500.0, hand=(-0.5, -0.2, 1.0), gap=None) -> Path:
    """robot.csv + bodies.csv: a swinging arm and a hand at a fixed place (optionally a mocap gap)."""
    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(int(duration_s * rate_hz)) / rate_hz
    q, qd = joint_motion(t)
    with RobotTraceWriter(folder / "robot.csv") as w:
        for i in range(len(t)):
            w.write(t[i], q[i], qd[i])
    with BodyTraceWriter(folder / "bodies.csv") as w:
        for ti in t[::2]:
            if gap is None or not gap[0] <= ti <= gap[1]:
                w.write("hand", ti, hand, (0.0, 0.0, 0.0))
    return folder


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return make_recording(tmp_path_factory.mktemp("rec"))


def read_assessment(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_replay_matches_the_live_monitor_sample_by_sample(recording, tmp_path):
    config = HAND_CELL
    replay(recording / "robot.csv", recording / "bodies.csv", config, tmp_path)
    rows = read_assessment(tmp_path / "assessment.csv")
    robot = read_robot_trace(recording / "robot.csv")
    monitor = Monitor(config)
    hand = np.array([-0.5, -0.2, 1.0])
    levels = set()
    for i, row in enumerate(rows):
        t = float(row["t_s"])
        assert t == pytest.approx(robot.t[i], abs=1e-6)
        a = monitor.step(RobotState(t, robot.q[i], robot.qd[i]), {"hand": BodyState("hand", t, hand, np.zeros(3))}, t)
        assert row["level"] == a.level.name, (i, row, a)
        assert float(row["distance_m"]) == pytest.approx(a.distance, abs=1e-6), (
            i,
            row["link"],
            a.link,
            row["level"],
            a.level,
        )
        assert float(row["d_ha_m"]) == pytest.approx(a.d_ha, abs=1e-6)
        assert float(row["v_approach_m_s"]) == pytest.approx(a.v_approach, abs=1e-6)
        assert float(row["intensity"]) == pytest.approx(a.intensity, abs=1e-6)
        assert row["link"] == a.link
        levels.add(a.level)
    assert levels == {Level.CLEAR, Level.WARN, Level.STOP}  # the recording exercises every level


def test_implausible_inputs_are_stop_in_replay_as_live_with_the_same_reason(tmp_path):
    """A body 6 m away is read (the trace reader's unit check allows 10 m) but fails the live
    monitor's input check (5 m): it is STOP in replay too, for the same reason, as is a joint
    beyond the model's range; replay and live agree on every sample."""
    rate, n = 500.0, 1500
    t = np.arange(n) / rate
    q, qd = joint_motion(t)
    q[500:600, 3] = 6.3  # 2 pi + 0.017 rad: read as radians, beyond the model's range + 0.01 rad
    hand = np.tile([-0.5, -0.2, 1.0], (n, 1))
    hand[1000:1100] = [6.0, 0.0, 0.5]  # a tracking error far outside the cell
    with RobotTraceWriter(tmp_path / "robot.csv") as w:
        for i in range(n):
            w.write(t[i], q[i], qd[i])
    with BodyTraceWriter(tmp_path / "bodies.csv") as w:
        for i in range(n):
            w.write("hand", t[i], hand[i], (0.0, 0.0, 0.0))
    config = HAND_CELL
    replay(tmp_path / "robot.csv", tmp_path / "bodies.csv", config, tmp_path / "out", baseline=False)
    rows = read_assessment(tmp_path / "out" / "assessment.csv")
    monitor = Monitor(config)
    for i, row in enumerate(rows):
        a = monitor.step(RobotState(t[i], q[i], qd[i]), {"hand": BodyState("hand", t[i], hand[i], np.zeros(3))}, t[i])
        assert (row["level"], row["reason"], row["reason_kind"]) == (a.level.name, a.reason.text, a.reason.kind), (
            i,
            row,
            a,
        )
    assert rows[550]["level"] == "STOP" and rows[550]["reason"].startswith("robot joint wrist_1_joint at 6.300 rad")
    assert rows[1050]["level"] == "STOP" and rows[1050]["reason"].startswith("hand state not finite or out of range")
    assert rows[550]["reason_kind"] == rows[1050]["reason_kind"] == "bad_input"


def test_a_replay_of_the_example_is_the_one_from_before_the_kinds_plus_new_columns(tmp_path):
    """Byte for byte, in the columns the old file kept in tests/data has (written by the replay
    before ``reason_kind``, the per-pair ``d_ps`` and the per-worker levels existed), its rows are
    this replay's rows; the new columns are only added."""
    replay(EXAMPLE / "robot.csv", EXAMPLE / "bodies.csv", CellConfig(), tmp_path, plot=False)
    old = (Path(__file__).parent / "data" / "assessment_before_reason_kind.csv").read_text().splitlines()
    new = (tmp_path / "assessment.csv").read_text().splitlines()
    header = new[0].split(",")
    assert "," not in "".join(line.split(",")[2] for line in new)  # no reason needs quotes here
    kept = [header.index(name) for name in old[0].split(",")]
    assert header.index("reason_kind") == 3 and kept == sorted(kept)
    cut = [",".join(cells[j] for j in kept) for cells in (line.split(",") for line in new)]
    assert old[0] == cut[0] and [cut[i] for i in (*range(1, 29), *range(506, 562))] == old[1:]
    kinds = {(cells[2], cells[3]) for cells in (line.split(",") for line in new[1:])}
    assert {text for text, kind in kinds if kind == "start_up"} == {"starting: no input assessed yet"}
    assert {kind for text, kind in kinds if text.startswith("held ")} == {"hold"}


def test_replay_is_byte_identical(recording, tmp_path):
    for name in ("a", "b"):
        replay(recording / "robot.csv", recording / "bodies.csv", HAND_CELL, tmp_path / name)
    for f in ("assessment.csv", "events.csv", "summary.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_summary_has_both_methods_and_every_parameter(recording, tmp_path):
    summary = replay(recording / "robot.csv", recording / "bodies.csv", HAND_CELL, tmp_path)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["compute_path"] == core_path_line()  # which path computed the geometry
    assert on_disk["parameters"]["safety"]["psd_m"] == 0.25
    assert on_disk["parameters"]["safety"]["reaction_time_s"] == 0.3243
    whole, tcp = summary["metrics"]["whole_arm"], summary["metrics"]["tcp_only"]
    assert whole["min_distance_m"] < tcp["min_distance_m"]
    assert whole["min_distance_m"] == pytest.approx(min(whole["min_distance_per_link_m"].values()))
    rows = read_assessment(tmp_path / "assessment.csv")
    dt = summary["time_base"]["period_s"]
    assert whole["time_stop_s"] == pytest.approx(dt * sum(r["level"] == "STOP" for r in rows))
    assert whole["time_in_pdd_s"] == pytest.approx(dt * sum(float(r["distance_m"]) < 0.4 for r in rows), abs=2 * dt)
    events = list(csv.DictReader(open(tmp_path / "events.csv")))
    breaches = [e for e in events if e["method"] == "whole_arm" and e["kind"] == "PSD_BREACH"]
    assert len(breaches) == whole["psd_breaches"] > 0
    assert all(float(e["min_distance_m"]) < 0.25 for e in breaches)
    assert events and all(e["reason"] for e in events), [e for e in events if not e["reason"]]
    # The start-up STOP says so where nothing is near (the TCP-only view); where the hand is
    # inside a link's PSD from the first sample, the proximity reason is the one reported.
    first_stop = {
        m: next(e for e in events if e["kind"] == "STOP" and e["method"] == m) for m in ("whole_arm", "tcp_only")
    }
    assert first_stop["tcp_only"]["reason"].startswith("starting")
    assert float(first_stop["whole_arm"]["min_distance_m"]) < 0.25 and "PSD" in first_stop["whole_arm"]["reason"]
    assert first_stop["tcp_only"]["reason_kind"] == "start_up" and first_stop["whole_arm"]["reason_kind"] == "proximity"
    assert all("PSD" in e["reason"] and e["reason_kind"] == "proximity" for e in breaches)


def test_mocap_gap_is_missing_data_and_stop(tmp_path):
    rec = make_recording(tmp_path / "rec", hand=(-0.9, 0.6, 0.9), gap=(2.0, 2.3))
    summary = replay(rec / "robot.csv", rec / "bodies.csv", HAND_CELL, tmp_path / "out")
    events = list(csv.DictReader(open(tmp_path / "out" / "events.csv")))
    missing = [e for e in events if e["kind"] == "MISSING_DATA" and e["method"] == "whole_arm"]
    assert len(missing) == 1 and "hand data missing" in missing[0]["reason"] and missing[0]["reason_kind"] == "stale"
    assert (
        summary["stops"]["whole_arm"]["by_reason"]["stale: hand data missing (gap > 0.050 s or outside its trace)"] == 1
    )
    assert float(missing[0]["t_start_s"]) == pytest.approx(2.0, abs=0.01)
    assert float(missing[0]["t_end_s"]) == pytest.approx(2.3, abs=0.01)
    rows = read_assessment(tmp_path / "out" / "assessment.csv")
    inside = [r for r in rows if 2.01 < float(r["t_s"]) < 2.29]
    assert inside and all(r["level"] == "STOP" and r["distance_m"] == "" for r in inside)
    assert summary["metrics"]["whole_arm"]["missing_data_s"] == pytest.approx(0.3, abs=0.01)


def test_real_ur3e_trace_replays(tmp_path):
    robot = read_robot_trace(REAL_TRACE, retime="uniform", rate_hz=500.0)
    with BodyTraceWriter(tmp_path / "hand.csv") as w:
        for t in np.arange(robot.t[0], robot.t[-1] + 0.005, 0.004):
            w.write("hand", t, (0.6, 0.1, 0.4), (0.0, 0.0, 0.0))
    summary = replay(REAL_TRACE, tmp_path / "hand.csv", HAND_CELL, tmp_path / "out", retime="uniform", rate_hz=500.0)
    assert summary["time_base"]["samples"] == 1860
    assert summary["inputs"]["robot"]["derived_velocity"] is False
    assert summary["metrics"]["whole_arm"]["missing_data_s"] == 0.0
    # recorded (bursty) timestamps: the 41.5 ms bursts stay under the 50 ms stale limit
    recorded = replay(REAL_TRACE, tmp_path / "hand.csv", HAND_CELL, tmp_path / "rec")
    assert recorded["metrics"]["whole_arm"]["missing_data_s"] == 0.0


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "coboguider.cli", *args], capture_output=True, text=True, timeout=120)


def test_cli_replay_and_bad_files(recording, tmp_path):
    ok = run_cli(
        "replay",
        str(recording / "robot.csv"),
        "--body",
        str(recording / "bodies.csv"),
        "--out",
        str(tmp_path / "o"),
        "--quiet",
    )
    assert ok.returncode == 0, ok.stderr
    assert "whole arm" in ok.stdout and "TCP only" in ok.stdout
    bad = tmp_path / "bad.csv"
    text = (recording / "robot.csv").read_text().splitlines()
    text[5] = text[5].replace(text[5].split(",")[3], "abc", 1)
    bad.write_text("\n".join(text) + "\n")
    result = run_cli(
        "replay", str(bad), "--body", str(recording / "bodies.csv"), "--out", str(tmp_path / "x"), "--quiet"
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "bad.csv:6" in result.stderr and "actual_q_2" in result.stderr
    skipped = run_cli(
        "replay",
        str(bad),
        "--body",
        str(recording / "bodies.csv"),
        "--out",
        str(tmp_path / "y"),
        "--quiet",
        "--skip-bad-rows",
    )
    assert skipped.returncode == 0 and "skipped rows" in skipped.stdout
    missing = run_cli(
        "replay",
        str(recording / "robot.csv"),
        "--body",
        f"elbow={recording / 'bodies.csv'}",
        "--out",
        str(tmp_path / "z"),
    )
    assert missing.returncode == 2 and "Traceback" not in missing.stderr


def test_simulated_recording_reproduces_the_injected_shelf_reach(tmp_path):
    """The simulator's shelf reach brings the hand to the forearm, far from the TCP: the replay
    finds it (WARN/STOP onsets inside the reach, nearest link the one injected) and the paper's
    TCP-only method misses it."""
    from coboguider.sim import SimConfig, simulate

    config = HAND_CELL
    simulate(config, SimConfig(duration_s=7.0, robot_rate_hz=250.0, mocap_rate_hz=250.0, seed=1), tmp_path / "sim")
    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    shelf = next(e for e in truth["events"] if e["kind"] == "shelf")
    replay(tmp_path / "sim" / "robot.csv", tmp_path / "sim" / "bodies.csv", config, tmp_path / "out")
    events = list(csv.DictReader(open(tmp_path / "out" / "events.csv")))

    def onsets(method):
        return [
            e
            for e in events
            if e["method"] == method
            and e["kind"] in ("WARN", "STOP")
            and shelf["t_start_s"] <= float(e["t_start_s"]) <= shelf["t_end_s"]
        ]

    whole = onsets("whole_arm")
    assert whole, events
    assert whole[0]["link"] in ("forearm_link", "upper_arm_link", shelf["expected_nearest_link"])
    first_warning = float(whole[0]["t_start_s"])
    stimuli = [s["t_s"] for s in truth["stimuli"] if shelf["t_start_s"] <= s["t_s"] <= shelf["t_end_s"]]
    assert stimuli and abs(first_warning - stimuli[0]) < 0.01  # the stimulus the simulated worker felt
    assert not onsets("tcp_only")


def test_a_replay_written_inside_a_recording_is_viewable(recording, tmp_path):
    import shutil

    from coboguider.recording import read_recording

    rec = tmp_path / "rec"
    shutil.copytree(recording, rec)
    replay(rec / "robot.csv", rec / "bodies.csv", HAND_CELL, rec / "replay")
    loaded = read_recording(rec / "replay")  # assessment from the replay, traces from the recording
    assert len(loaded.assessments) == len(loaded.robot.t) and "hand" in loaded.bodies
    with pytest.raises(ValueError, match="no robot.csv"):
        read_recording(tmp_path / "elsewhere")


def test_long_replay_plot_keeps_every_close_call_and_stop(recording, tmp_path):
    """distance.png of a replay is drawn from buckets kept while streaming: a bucket shows its
    closest distance and highest level, so the plot never hides a STOP."""
    from PIL import Image

    from coboguider.offline.report.plots import SeriesEnvelope
    from coboguider.viewer import LEVEL_RGB

    envelope = SeriesEnvelope(0.0, 0.01, 10, ("hand",), points=4)  # 3 steps per bucket
    envelope.add(np.array([0.5, 0.2, np.nan, 0.9]), np.array([0, 2, 2, 0]), np.array([[0.1], [0.3], [0.2], [0.0]]))
    envelope.add(np.array([0.6, 0.7, 0.4, 0.8, 0.3, 1.0]), np.zeros(6, dtype=int), np.full((6, 1), 0.05))
    series = envelope.series()
    assert np.allclose(series.t, [0.0, 0.03, 0.06, 0.09]) and np.allclose(series.nearest, [0.2, 0.6, 0.3, 1.0])
    assert series.level.tolist() == [2, 0, 0, 0] and np.allclose(series.speeds["hand"][1], [0.3, 0.05, 0.05, 0.05])

    summary = replay(recording / "robot.csv", recording / "bodies.csv", HAND_CELL, tmp_path, plot=True)
    image = np.asarray(Image.open(tmp_path / "distance.png").convert("RGB"), dtype=int)
    assert image.shape == (600, 1000, 3)
    assert summary["metrics"]["whole_arm"]["stop_onsets"] > 0
    red = np.all(np.abs(image - LEVEL_RGB[Level.STOP]) <= 3, axis=2)
    assert red.sum() > 100  # the STOP episodes show in the level band


def test_an_old_recording_in_base_link_replays_converted_to_base(tmp_path):
    old = make_recording(tmp_path / "old", duration_s=1.0, hand=(0.5, 0.2, 1.0))  # base_link: (-0.5, -0.2, 1) in base
    (old / "session.json").write_text(json.dumps({"kind": "cell", "config": {}}))  # a live recording without "frame"
    new = make_recording(tmp_path / "new", duration_s=1.0, hand=(-0.5, -0.2, 1.0))
    (new / "session.json").write_text(json.dumps({"kind": "cell", "frame": "base"}))
    config = HAND_CELL
    old_summary = replay(old / "robot.csv", old / "bodies.csv", config, tmp_path / "old-out", baseline=False)
    new_summary = replay(new / "robot.csv", new / "bodies.csv", config, tmp_path / "new-out", baseline=False)
    assert (
        old_summary["frame"].startswith("base_link (an old recording") and "converted to base" in old_summary["frame"]
    )
    assert new_summary["frame"] == "base"
    assert old_summary["metrics"] == new_summary["metrics"]
    assert (tmp_path / "old-out" / "assessment.csv").read_text() == (
        tmp_path / "new-out" / "assessment.csv"
    ).read_text()
