"""The live recorder: rows written when its owner (the live loop) drains it."""

import time

import numpy as np


def test_recorder_without_a_thread_writes_what_its_owner_drains(tmp_path):
    """Rows wait until drain(); close() writes the rest."""
    from coboguider.config import CellConfig
    from coboguider.core.state import BodyState, RobotState
    from coboguider.io.traces import read_body_traces, read_robot_trace
    from coboguider.monitor import Monitor
    from coboguider.recording import Recorder, read_assessments
    from coboguider.recording.writer import ASSESSMENT_BLOCK_ROWS, DRAIN_INTERVAL_S

    monitor = Monitor(CellConfig().with_parts(("hand",)))
    recorder = Recorder(tmp_path / "rec", monitor.body_names, monitor.link_names, monitor.worker_names, {})
    q = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    steps = []
    for i in range(100):
        t = 1.0 + 0.002 * i
        robot, hand = RobotState(t, q, np.zeros(6)), BodyState("hand", t, np.array([0.5, 0.2, 0.9]), np.zeros(3))
        recorder.put_robot(robot)
        recorder.put_body(hand)
        steps.append(monitor.step(robot, {"hand": hand}, t))
        recorder.put_assessment(steps[-1])
    assert recorder.queued == 300 and recorder.counts == {"robot": 0, "body": 0, "assessment": 0}
    recorder.drain(8)  # robot, body, assessment x 3 minus one: the 2 assessments are held for their block
    assert recorder.queued == 294 and recorder.counts == {"robot": 3, "body": 3, "assessment": 0}
    time.sleep(DRAIN_INTERVAL_S)
    recorder.drain(0)  # held long enough: written though no row was taken
    assert recorder.queued == 292 and recorder.counts == {"robot": 3, "body": 3, "assessment": 2}
    block = ASSESSMENT_BLOCK_ROWS
    recorder.drain(3 * block)  # as many of each: the assessments' block is full, written at once
    assert recorder.counts == {"robot": 3 + block, "body": 3 + block, "assessment": 2 + block}
    assert recorder.queued == 292 - 3 * block
    recorder.close()
    assert recorder.queued == 0 and recorder.counts == {"robot": 100, "body": 100, "assessment": 100}
    assert len(read_robot_trace(tmp_path / "rec" / "robot.csv").t) == 100
    assert len(read_body_traces(tmp_path / "rec" / "bodies.csv")["hand"].t) == 100
    table = read_assessments(tmp_path / "rec" / "assessment.csv")
    assert len(table.t) == 100 and table.worker_names == monitor.worker_names == ("worker",)
    assert table.worker_level[:, 0].tolist() == [int(a.workers[0].level) for a in steps]
    assert steps[-1].inputs_ok and steps[-1].d_ps_all is not None
    assert table.d_ps_all is not None and np.array_equal(table.d_ps_all[-1], np.round(steps[-1].d_ps_all, 6))


def test_recorder_writes_the_pairs_and_the_frame_into_session_json(tmp_path):
    """The pair list is written, not left to be parsed back from column names; the metadata stays."""
    import json

    from coboguider.recording import Recorder, read_assessments, read_session

    recorder = Recorder(
        tmp_path / "rec",
        ["hand", "head"],
        ["forearm_link", "gripper"],
        ["worker"],
        {"kind": "cell", "config": {"safety": {"psd_m": 0.25}}, "started_unix_s": 12.5},
    )
    recorder.close()
    raw = json.loads((tmp_path / "rec" / "session.json").read_text())
    assert raw["frame"] == "base" and raw["kind"] == "cell" and raw["started_unix_s"] == 12.5
    assert raw["pairs"] == [
        ["hand", "forearm_link"],
        ["hand", "gripper"],
        ["head", "forearm_link"],
        ["head", "gripper"],
    ]
    session = read_session(tmp_path / "rec")
    assert session.frame == "base" and session.config == {"safety": {"psd_m": 0.25}}
    assert session.pairs == (
        ("hand", "forearm_link"),
        ("hand", "gripper"),
        ("head", "forearm_link"),
        ("head", "gripper"),
    )
    header = (tmp_path / "rec" / "assessment.csv").read_text().splitlines()[0].split(",")
    assert header[-3:] == ["d_ps_head_forearm_link_m", "d_ps_head_gripper_m", "level_worker"]
    with open(tmp_path / "rec" / "assessment.csv", "a") as f:  # one row, so that it reads
        f.write(",".join(["1.0", "CLEAR", "ok", "hand", "gripper"] + ["0.5"] * (len(header) - 6) + ["WARN"]) + "\n")
    table = read_assessments(tmp_path / "rec" / "assessment.csv")
    assert table.body_names == ("hand", "head") and table.link_names == ("forearm_link", "gripper")


def _reference_rows(t, levels, reasons, bodies, links, numbers, sample_times, worker_levels) -> str:
    """``assessment.csv`` lines as one f-string a row (the format the block writer must give)."""
    from coboguider.core.state import LEVEL_NAMES
    from coboguider.io.csv_text import fixed_point_text, quoted, text_lines

    def cells(values: np.ndarray) -> list[str]:  # fixed-point cells (tests/test_csv_text.py: "%.6f")
        return text_lines([fixed_point_text(values)]).split("\n")[:-1]

    head, pairs = cells(numbers[:, :8]), cells(numbers[:, 8:])
    lines = []
    for i in range(len(t)):
        used = ",".join("" if v != v else repr(v) for v in sample_times[i].tolist())
        workers = "".join("," + LEVEL_NAMES[v] for v in worker_levels[i].tolist())
        reason = f"{quoted(reasons[i].text)},{reasons[i].kind}"
        lines.append(
            f"{float(t[i])!r},{levels[i]},{reason},{bodies[i]},{links[i]},{head[i]},{used},{pairs[i]}{workers}\n"
        )
    return "".join(lines)


def test_the_block_writer_writes_the_rows_one_f_string_a_row_writes():
    """assessment_rows (whole columns at once) against the row format written out row by row:
    NaN cells, large values, times of other samples or none, free text that needs quoting or is
    not ASCII, several workers."""
    from coboguider.core.reasons import Reason
    from coboguider.core.state import LEVEL_NAMES
    from coboguider.recording import CodedCells, assessment_rows

    rng = np.random.default_rng(7)
    reasons = [
        Reason("clear", "clear"),
        Reason("proximity", "hand inside forearm_link PSD"),
        Reason("stale", "robot sample stale: age 0.070 s outside ±0.050 s"),
        Reason("bad_input", 'a "quoted", comma\nand a line break'),
    ]
    for _ in range(60):
        n, n_pairs, n_used, n_workers = (int(rng.integers(a, b)) for a, b in ((1, 300), (0, 12), (0, 4), (0, 4)))
        t = 1000.0 + np.cumsum(rng.uniform(0.0, 0.01, n))
        numbers = rng.normal(size=(n, 8 + 3 * n_pairs)) * rng.choice([1e-7, 1.0, 40.0, 3e9], size=(n, 8 + 3 * n_pairs))
        numbers[rng.random(numbers.shape) < 0.1] = np.nan
        sample_times = np.empty((n, n_used))
        for k in range(n_used):  # the step's own time, an earlier sample's, or another column's (one tracker's parts)
            pick = rng.random()
            earlier = t - rng.uniform(0, 0.01, n)
            sample_times[:, k] = t if pick < 0.4 else sample_times[:, k - 1] if pick < 0.7 and k else earlier
        sample_times[rng.random(sample_times.shape) < 0.05] = np.nan
        level, body, link = rng.integers(0, 3, n).astype(np.int8), rng.integers(0, 3, n), rng.integers(0, 2, n)
        bodies, links = ("", "hand", "äxe"), ("", "forearm_link")
        block = (
            t,
            [LEVEL_NAMES[k] for k in level],
            [reasons[k] for k in rng.integers(0, len(reasons), n)],
            [bodies[k] for k in body],
            [links[k] for k in link],
            numbers,
            sample_times,
            rng.integers(0, 3, (n, n_workers)),
        )
        expected = _reference_rows(*block)
        assert assessment_rows(*block) == expected
        coded = (CodedCells(level, LEVEL_NAMES), CodedCells(body, bodies), CodedCells(link, links))
        assert assessment_rows(t, coded[0], block[2], coded[1], coded[2], *block[5:]) == expected  # the same by codes
    assert assessment_rows(np.empty(0), [], [], [], [], np.empty((0, 8)), np.empty((0, 1)), np.empty((0, 1))) == ""


def test_a_bad_body_row_is_left_out_of_its_block_and_counted_the_others_written(tmp_path, caplog):
    """The recorder writes body rows in blocks: a sample it cannot write (a part name with a comma,
    a position of 2 values) is dropped alone, counted in ``dropped`` and logged once; the rows
    before and after it in the same block reach the file."""
    from coboguider.core.state import BodyState
    from coboguider.io.traces import read_body_traces
    from coboguider.recording import Recorder

    recorder = Recorder(tmp_path / "rec", ["hand"], ["forearm_link"], ["worker"], {})
    good = [BodyState("hand", 1.0 + 0.001 * i, np.array([0.5, 0.1 * i, 0.9]), np.zeros(3)) for i in range(6)]
    bad = [BodyState("ha,nd", 1.0021, np.zeros(3), np.zeros(3)), BodyState("hand", 1.0031, np.zeros(2), np.zeros(3))]
    for state in good[:3] + bad[:1] + good[3:4] + bad[1:] + good[4:]:
        recorder.put_body(state)
    with caplog.at_level("ERROR", logger="coboguider.recording.writer"):
        recorder.drain()
        recorder.close()
    assert recorder.counts["body"] == 6 and recorder.dropped == 2 and recorder.queued == 0
    assert sum("recording to" in r.getMessage() for r in caplog.records) == 1
    assert "ha,nd" in recorder.error or "position" in recorder.error
    hand = read_body_traces(tmp_path / "rec" / "bodies.csv")["hand"]
    assert hand.t.tolist() == [s.t for s in good]
    assert np.array_equal(hand.position, np.array([s.position for s in good]))


def test_the_numbers_of_a_block_are_each_assessments_cells_in_header_order():
    """assessment_numbers_block fills the block from the assessments' arrays: exactly the cells
    listed one by one (the pair's values, direction, then distances, d_ha and d_ps per pair; an
    unknown d_ps_all as NaN), for steps with good and with bad inputs."""
    import dataclasses

    from coboguider.config import CellConfig
    from coboguider.core.state import BodyState, RobotState
    from coboguider.monitor import Monitor
    from coboguider.recording.writer import assessment_numbers, assessment_numbers_block

    monitor = Monitor(CellConfig().with_parts(("hand",)))
    q = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    steps = []
    for i in range(12):
        t = 1.0 + 0.002 * i
        bodies = {"hand": BodyState("hand", t, np.array([0.5, 0.2 + 0.01 * i, 0.9]), np.array([0.0, -0.3, 0.0]))}
        robot = RobotState(t - (1.0 if i % 4 == 3 else 0.0), q, np.zeros(6))  # every 4th: a stale robot sample
        steps.append(monitor.step(robot, bodies, t))
    steps = [dataclasses.replace(a, d_ps_all=None) if i % 3 == 1 else a for i, a in enumerate(steps)]  # unknown d_ps
    assert any(not a.inputs_ok for a in steps) and any(a.inputs_ok for a in steps)

    def cells(a) -> list[float]:
        d_ps = [np.nan] * a.distances.size if a.d_ps_all is None else list(np.ravel(a.d_ps_all))
        head = [a.distance, a.d_ps, a.d_ha, a.v_approach, a.intensity, *a.direction]
        return head + list(a.distances.ravel()) + list(a.d_ha_all.ravel()) + d_ps

    block = assessment_numbers_block(steps)
    expected = np.array([cells(a) for a in steps], dtype=np.float64)
    assert block.shape == expected.shape == (12, 8 + 3 * len(monitor.body_names) * len(monitor.link_names))
    assert np.array_equal(block, expected, equal_nan=True)
    assert np.array_equal(assessment_numbers(steps[0]), expected[0], equal_nan=True)
