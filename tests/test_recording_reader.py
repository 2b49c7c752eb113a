"""Reading a recording: the pairs come from session.json; older recordings without them still read,
and so do those without the per-pair PSD and per-worker level columns."""

import csv
import logging
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_viewer import make_recording

from coboguider.core.reasons import Reason, format_stop_onsets, stop_onsets
from coboguider.core.state import Level
from coboguider.errors import UsageError
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
from coboguider.recording import (
    Session,
    assessment_block,
    assessment_header,
    legacy_pairs,
    read_assessments,
    read_bodies,
    read_recording,
    traces_folder,
    write_session,
)
from coboguider.tools.demo import recorded_stops

BODIES, LINKS = ("hand", "head"), ("forearm_link", "gripper")
"""``gripper`` is no UR10 link: column names alone cannot tell its pairs."""


def write_assessments(folder, bodies=BODIES, links=LINKS, rows=3, workers=(("ana", "STOP"), ("ben", "CLEAR"))):
    """An ``assessment.csv`` of made-up numbers, each worker (name, level) with its level column."""
    folder.mkdir(parents=True, exist_ok=True)
    header = assessment_header(bodies, links, [w for w, _ in workers])
    lines = [",".join(header)]
    for k in range(rows):
        numbers = [f"{0.1 * (k + 1) + 0.01 * j:.6f}" for j in range(len(header) - 6 - len(workers))]
        lines.append(
            ",".join(
                [f"{k * 0.01!r}", "WARN", "ok", "proximity", bodies[0], links[0]] + numbers + [v for _, v in workers]
            )
        )
    (folder / "assessment.csv").write_text("\n".join(lines) + "\n")
    return folder / "assessment.csv"


def test_the_pairs_are_those_session_json_lists(tmp_path):
    path = write_assessments(tmp_path / "rec")
    write_session(tmp_path / "rec", Session(pairs=tuple((b, lk) for b in BODIES for lk in LINKS)))
    table = read_assessments(path)
    assert (table.body_names, table.link_names) == (BODIES, LINKS)
    assert table.distances.shape == (3, 2, 2)
    header = path.read_text().splitlines()[0].split(",")
    row = path.read_text().splitlines()[2].split(",")
    assert table.distances[1, 1, 1] == float(row[header.index("d_head_gripper_m")])
    assert table.d_ha_all[1, 0, 1] == float(row[header.index("d_ha_hand_gripper_m")])
    assert table.d_ps_all is not None and table.d_ps_all[1, 1, 0] == float(
        row[header.index("d_ps_head_forearm_link_m")]
    )
    assert table.worker_names == ("ana", "ben") and table.worker_level.tolist() == [[Level.STOP, Level.CLEAR]] * 3
    a = table.assessment(1)
    assert [(w.name, w.level) for w in a.workers] == [("ana", Level.STOP), ("ben", Level.CLEAR)]
    assert a.d_ps_all is not None and a.d_ps_all[1, 0] == table.d_ps_all[1, 1, 0]


def test_a_recording_made_before_the_per_pair_psd_and_the_worker_levels_still_reads(tmp_path):
    """Without ``d_ps_<body>_<link>_m`` and ``level_<worker>`` columns: no per-pair PSD, no workers."""
    path = write_assessments(tmp_path / "old", links=("forearm_link", "tcp"), workers=())
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, c in enumerate(header) if not c.startswith("d_ps_") or c == "d_ps_m"]
    path.write_text("\n".join(",".join(line.split(",")[i] for i in keep) for line in lines) + "\n")
    assert len(keep) == len(header) - 4
    table = read_assessments(path)
    assert (table.body_names, table.link_names) == (BODIES, ("forearm_link", "tcp"))
    assert table.d_ps_all is None and table.worker_names == () and table.worker_level.shape == (3, 0)
    a = table.assessment(0)
    assert a.d_ps_all is None and a.workers == () and a.d_ha_all.shape == (2, 2)


def test_an_unknown_worker_level_is_shown_as_stop(tmp_path, caplog):
    path = write_assessments(tmp_path / "rec", workers=(("ana", "AMBER"), ("ben", "WARN")))
    with caplog.at_level(logging.WARNING, logger="coboguider.recording.reader"):
        table = read_assessments(path)
    assert table.worker_level.tolist() == [[Level.STOP, Level.WARN]] * 3 and "unknown level 'AMBER'" in caplog.text


def test_pairs_given_by_the_caller_win(tmp_path):
    path = write_assessments(tmp_path / "rec")
    table = read_assessments(path, pairs=[(b, lk) for b in BODIES for lk in LINKS])
    assert table.link_names == LINKS


def test_an_old_recording_without_pairs_has_them_from_its_column_names(tmp_path):
    """Before the pairs were written (and in a replay's output): known link names end the columns."""
    path = write_assessments(tmp_path / "old", links=("forearm_link", "tcp"))
    (tmp_path / "old" / "session.json").write_text('{"kind": "cell", "config": {}}')
    table = read_assessments(path)
    assert (table.body_names, table.link_names) == (BODIES, ("forearm_link", "tcp"))
    assert legacy_pairs(assessment_header(BODIES, ("forearm_link", "tcp"), ("ana",))) == (
        BODIES,
        ("forearm_link", "tcp"),
    )
    bare = write_assessments(tmp_path / "bare", links=("forearm_link", "tcp"))  # no session.json at all
    assert read_assessments(bare).link_names == ("forearm_link", "tcp")


def test_pairs_that_do_not_fit_the_columns_fall_back_to_the_names(tmp_path, caplog):
    """A replay written over a live recording's assessment.csv (other links): the columns win."""
    path = write_assessments(tmp_path / "rec", bodies=("hand",), links=("tcp",))
    write_session(tmp_path / "rec", Session(pairs=(("hand", "forearm_link"),)))
    with caplog.at_level(logging.WARNING, logger="coboguider.recording.reader"):
        table = read_assessments(path)
    assert table.link_names == ("tcp",) and "not those of the pairs" in caplog.text


def test_an_unreadable_session_json_does_not_hide_the_assessments(tmp_path, caplog):
    path = write_assessments(tmp_path / "rec", bodies=("hand",), links=("tcp",))
    (tmp_path / "rec" / "session.json").write_text("{not json")
    with caplog.at_level(logging.WARNING, logger="coboguider.recording.reader"):
        assert len(read_assessments(path)) == 3
    assert "not valid JSON" in caplog.text


def test_missing_pair_columns_are_an_error(tmp_path):
    path = write_assessments(tmp_path / "rec", bodies=("hand",), links=("tcp",))
    text = path.read_text().replace("d_ha_hand_tcp_m", "other")
    path.write_text(text)
    with pytest.raises(UsageError, match="missing per-pair column 'd_ha_hand_tcp_m'"):
        read_assessments(path, pairs=[("hand", "tcp")])


def test_a_replay_inside_a_recording_finds_the_traces_in_its_parent(tmp_path):
    rec = tmp_path / "rec"
    rec.mkdir()
    with RobotTraceWriter(rec / "robot.csv") as robot, BodyTraceWriter(rec / "bodies.csv") as bodies:
        for k in range(4):
            robot.write(0.01 * k, np.zeros(6), np.zeros(6))
            bodies.write("hand", 0.01 * k, np.array([1.0, 0.0, 0.5]), np.zeros(3))
    write_assessments(rec / "replay", bodies=("hand",), links=("tcp",))
    assert traces_folder(rec / "replay") == rec
    read = read_recording(rec / "replay")
    assert read.path == rec / "replay" and len(read.robot.t) == 4 and len(read.assessments) == 3
    assert list(read_bodies(rec)) == ["hand"] and read.bodies["hand"].position[0, 0] == 1.0
    with pytest.raises(UsageError, match="no robot.csv and bodies.csv"):
        traces_folder(tmp_path / "nowhere")


@pytest.fixture(scope="module")
def monitor_recording(tmp_path_factory):
    """A recording the real Monitor made (see ``test_viewer.make_recording``): CLEAR, WARN, STOP, CLEAR."""
    return make_recording(tmp_path_factory.mktemp("rec") / "session")


def test_recording_layout_and_round_trip(monitor_recording):
    header = next(csv.reader((monitor_recording / "assessment.csv").open()))
    assert header[:14] == [
        "t_s",
        "level",
        "reason",
        "reason_kind",
        "body",
        "link",
        "distance_m",
        "d_ps_m",
        "d_ha_m",
        "v_approach_m_s",
        "intensity",
        "dir_x",
        "dir_y",
        "dir_z",
    ]
    assert header[14:16] == ["robot_t_s", "t_hand_s"]
    assert header[16] == "d_hand_base_link_m" and header[16 + 7] == "d_ha_hand_base_link_m"
    table = read_assessments(monitor_recording / "assessment.csv")
    assert table.body_names == ("hand",) and table.link_names[3] == "forearm_link"
    first_clear = int(np.flatnonzero(table.level == Level.CLEAR)[0])
    assert {Level(v) for v in table.level[first_clear:]} == {Level.CLEAR, Level.WARN, Level.STOP}
    for i in range(len(table)):  # the scalar columns describe the named pair, bit for bit
        j = table.link_names.index(table.link[i])
        assert table.distance[i] == table.distances[i, 0, j] and table.d_ha[i] == table.d_ha_all[i, 0, j]


def test_malformed_assessment_rows_are_shown_as_stop(tmp_path, monitor_recording):
    lines = (monitor_recording / "assessment.csv").read_text().splitlines()
    cells = lines[5].split(",")
    cells[1] = "GREEN"
    cells[3] = "greenish"
    cells[6] = "abc"
    bad = tmp_path / "assessment.csv"
    bad.write_text("\n".join([lines[0], ",".join(cells), lines[6][:40]]) + "\n")
    table = read_assessments(bad)
    assert list(table.level) == [Level.STOP, Level.STOP]
    assert math.isnan(table.distance[0]) and not table.assessment(0).inputs_ok
    assert table.reason[0] == Reason("unrecorded", cells[2])  # an unknown kind is not guessed


def test_the_reasons_come_back_with_their_kinds(tmp_path, monitor_recording):
    table = read_assessments(monitor_recording / "assessment.csv")
    assert {r.kind for r in table.reason} == {"start_up", "clear", "proximity", "hold"}
    assert all(r.kind == "start_up" for r, level in zip(table.reason[:5], table.level[:5]))
    again = tmp_path / "again.csv"
    rows = assessment_block([table.assessment(i) for i in range(len(table))])
    header = assessment_header(table.body_names, table.link_names, table.worker_names)
    again.write_text(",".join(header) + "\n" + rows)
    assert read_assessments(again).reason == table.reason


OLD_ASSESSMENT = Path(__file__).parent / "data" / "assessment_before_reason_kind.csv"
"""A real ``assessment.csv`` from before the ``reason_kind`` column: the header and rows 1-28 and
506-561 of what ``replay`` wrote for ``examples/recording`` with the default configuration at
commit a24cce4 (a start-up STOP, its release, a WARN, a proximity STOP held and released)."""


def test_an_assessment_file_from_before_the_kinds_reads_with_kind_unrecorded(tmp_path, caplog):
    folder = tmp_path / "old"
    folder.mkdir()
    shutil.copy(OLD_ASSESSMENT, folder / "assessment.csv")
    with caplog.at_level(logging.WARNING):
        table = read_assessments(folder / "assessment.csv")
    assert not caplog.records  # an old file is not malformed
    assert len(table) == 84 and table.body_names == ("hand", "forearm")
    assert {r.kind for r in table.reason} == {"unrecorded"}
    assert table.reason[0].text == "starting: no input assessed yet" and table.level[0] == Level.STOP
    stops = stop_onsets((table.level == Level.STOP).tolist(), table.reason)
    assert format_stop_onsets(stops) == (
        "STOPs: 0 proximity, 0 fail-safe, 2 of kind unrecorded (a file made before the reason's kind was "
        "recorded: starting 1; hand inside forearm_link PSD 1)"
    )
    assert recorded_stops(folder) == format_stop_onsets(stops)  # the demo's summary of a recording
