"""``bench.replay_throughput`` (``coboguider bench --replay``): the simulated trace it replays,
and one row per run and trace length with the ratios of the same run."""

from coboguider.io.traces import open_robot_trace
from coboguider.tools.bench.replay_throughput import run_replay_bench, write_long_trace


def test_long_trace_has_the_asked_duration_and_rate(tmp_path):
    write_long_trace(tmp_path, 0.5, rate_hz=100.0)
    t = [row for chunk in open_robot_trace(tmp_path / "robot.csv").chunks() for row in chunk[0]]
    assert len(t) == 50 and t[1] - t[0] == 0.01
    assert (tmp_path / "bodies.csv").read_text().count(",hand,") == 50


def test_report_has_a_row_per_run_and_length_and_the_ratios():
    lines = run_replay_bench((0.01, 0.02), repeats=2).splitlines()
    assert lines[0].startswith("pair geometry and decision: ")  # which path ran
    compiled = "compiled path" in lines[0]
    rows = [line.split() for line in lines[2 : lines.index("")]]  # after the path and the header
    runs = 4 if compiled else 3  # the compiled core's blocks are a second floor
    assert [r[0] for r in rows] == ["0.01"] * runs + ["0.02"] * runs
    assert [int(r[-5]) for r in rows] == [300] * runs + [600] * runs  # samples of 0.6 s and 1.2 s at 500 Hz
    assert all(float(r[-4]) >= float(r[-3]) > 0 for r in rows)  # the best of the repeats, then their median
    ratios = lines[lines.index("") + 1 :]
    assert any(line.startswith("whole-arm replay / pin + coal from Python (0.02 min):") for line in ratios)
    assert compiled == any(line.startswith("whole-arm replay / compiled core floor (0.02 min):") for line in ratios)
    assert lines[-2].startswith("target:") and lines[-1].startswith("samples/s: per CPU second")
