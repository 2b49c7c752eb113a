"""Trace readers and writers: round trips, the real UR3e trace, every malformed case."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import REAL_TRACE, start_emulator, stop_emulator

from coboguider.core.state import BodyState, RobotState
from coboguider.io.traces import (
    BODY_TRACE_HEADER,
    ROBOT_TRACE_HEADER,
    TCP_POSE_COLUMNS,
    BodyTrace,
    BodyTraceWriter,
    RobotTrace,
    RobotTraceWriter,
    TraceError,
    derive_velocity,
    read_body_traces,
    read_robot_trace,
    resample,
)

REPO = Path(__file__).resolve().parents[1]


def _random_floats(rng: np.random.Generator, shape: tuple[int, ...], scale: float) -> np.ndarray:
    """Floats with full 53-bit mantissas, plus awkward values (tiny, negative zero)."""
    x = rng.uniform(-scale, scale, shape)
    x.flat[0] = -0.0
    x.flat[1] = 5e-324
    x.flat[2] = 1e-17
    return x


def _write_csv(path: Path, header: str, rows: list[str], end: str = "\n") -> Path:
    path.write_text(header + "\n" + "".join(r + end for r in rows))
    return path


def _plain_rows(n: int, with_qd: bool = True) -> list[str]:
    rows = []
    for i in range(n):
        t = 0.002 * i
        q = [0.1 * j + 0.01 * i for j in range(6)]
        qd = [0.5] * 6
        rows.append(",".join(f"{v!r}" for v in [t] + q + (qd if with_qd else [])))
    return rows


PLAIN_HEADER = "timestamp," + ",".join(f"q{i}" for i in range(6)) + "," + ",".join(f"qd{i}" for i in range(6))


# ---------------------------------------------------------------- round trips


def test_robot_writer_reader_round_trip_is_bit_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    n = 1000
    t = 1749046469.414291 + np.cumsum(rng.uniform(1e-5, 4e-3, n))
    q = _random_floats(rng, (n, 6), 2 * math.pi)
    qd = _random_floats(rng, (n, 6), 3.0)
    path = tmp_path / "robot.csv"
    with RobotTraceWriter(path, block_rows=64) as w:
        for i in range(n):
            if i % 2:
                w.write(t[i], q[i], qd[i])
            else:
                w.write_state(RobotState(t=float(t[i]), q=q[i], qd=qd[i]))
    assert path.read_text().splitlines()[0] == ",".join(ROBOT_TRACE_HEADER + TCP_POSE_COLUMNS)
    tr = read_robot_trace(path)
    assert tr.t.tobytes() == t.tobytes()
    assert tr.q.tobytes() == q.tobytes()
    assert tr.qd.tobytes() == qd.tobytes()
    assert tr.derived_velocity is False and tr.skipped == {} and tr.source == path


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(1e-9, 10.0), st.lists(st.floats(-6.28, 6.28), min_size=12, max_size=12)),
        min_size=1,
        max_size=30,
    )
)
def test_robot_round_trip_property(tmp_path_factory: pytest.TempPathFactory, samples) -> None:
    path = tmp_path_factory.mktemp("prop") / "r.csv"
    t = np.cumsum([s[0] for s in samples])
    x = np.array([s[1] for s in samples])
    with RobotTraceWriter(path, block_rows=4) as w:
        for ti, xi in zip(t, x):
            w.write(ti, xi[:6], xi[6:])
    tr = read_robot_trace(path, skip_bad_rows=True)
    keep = np.concatenate(([True], np.diff(t) > 0))  # cumsum of tiny steps can round to equal
    assert tr.t.tobytes() == t[keep].tobytes()
    assert tr.q.tobytes() == x[keep, :6].copy().tobytes()
    assert tr.qd.tobytes() == x[keep, 6:].copy().tobytes()


def test_body_writer_reader_round_trip_is_bit_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    n = 300
    t = 10.0 + np.cumsum(rng.uniform(1e-3, 1e-2, n))
    pos = {p: _random_floats(rng, (n, 3), 2.0) for p in ("hand", "elbow")}
    vel = {p: _random_floats(rng, (n, 3), 1.5) for p in ("hand", "elbow")}
    path = tmp_path / "bodies.csv"
    with BodyTraceWriter(path, block_rows=7) as w:
        for i in range(n):
            w.write("hand", t[i], pos["hand"][i], vel["hand"][i])
            w.write_state(BodyState(name="elbow", t=float(t[i]), position=pos["elbow"][i], velocity=vel["elbow"][i]))
    assert path.read_text().splitlines()[0] == ",".join(BODY_TRACE_HEADER)
    traces = read_body_traces(path)
    assert list(traces) == ["hand", "elbow"]
    for name, tr in traces.items():
        assert isinstance(tr, BodyTrace) and tr.name == name
        assert tr.t.tobytes() == t.tobytes()
        assert tr.position.tobytes() == pos[name].tobytes()
        assert tr.velocity.tobytes() == vel[name].tobytes()
        assert not tr.derived_velocity


def test_plain_format_round_trip(tmp_path: Path) -> None:
    rows = _plain_rows(50)
    tr = read_robot_trace(_write_csv(tmp_path / "p.csv", PLAIN_HEADER, rows))
    expected = np.array([[float(c) for c in r.split(",")] for r in rows])
    assert tr.t.tobytes() == expected[:, 0].copy().tobytes()
    assert tr.q.tobytes() == expected[:, 1:7].copy().tobytes()
    assert tr.qd.tobytes() == expected[:, 7:].copy().tobytes()


def test_ur_rtde_recorder_layout_with_extra_columns_and_fixed_6_decimals(tmp_path: Path) -> None:
    """The layout RTDEReceiveInterface::startFileRecording writes: variables expanded to
    name_0..name_k, std::fixed << setprecision(6), other variables interleaved, CRLF-free."""
    n = 40
    header = (
        ["timestamp"]
        + [f"target_q_{i}" for i in range(6)]
        + [f"actual_q_{i}" for i in range(6)]
        + [f"actual_qd_{i}" for i in range(6)]
        + ["robot_mode"]
        + [f"joint_mode_{i}" for i in range(6)]
    )
    rows = []
    for k in range(n):
        t = 1234.5 + 0.002 * k
        q = [math.sin(0.01 * k + j) for j in range(6)]
        qd = [0.01 * math.cos(0.01 * k + j) for j in range(6)]
        cells = (
            [f"{t:.6f}"]
            + [f"{v:.6f}" for v in q]
            + [f"{v:.6f}" for v in q]
            + [f"{v:.6f}" for v in qd]
            + ["7"]
            + ["253"] * 6
        )
        rows.append(",".join(cells))
    tr = read_robot_trace(_write_csv(tmp_path / "rtde.csv", ",".join(header), rows))
    cells = np.array([[float(c) for c in r.split(",")] for r in rows])
    np.testing.assert_array_equal(tr.t, cells[:, 0])
    np.testing.assert_array_equal(tr.q, cells[:, 7:13])
    np.testing.assert_array_equal(tr.qd, cells[:, 13:19])


def test_crlf_line_endings_read_like_lf(tmp_path: Path) -> None:
    rows = _plain_rows(10)
    a = read_robot_trace(_write_csv(tmp_path / "lf.csv", PLAIN_HEADER, rows))
    crlf = tmp_path / "crlf.csv"
    crlf.write_bytes((PLAIN_HEADER + "\r\n" + "".join(r + "\r\n" for r in rows)).encode())
    b = read_robot_trace(crlf)
    assert a.q.tobytes() == b.q.tobytes() and a.t.tobytes() == b.t.tobytes()


# ---------------------------------------------------------------- the real UR3e trace


def test_real_ur3e_trace_reads_with_its_own_velocities() -> None:
    tr = read_robot_trace(REAL_TRACE)
    assert tr.t.shape == (1860,) and tr.q.shape == (1860, 6) and tr.qd.shape == (1860, 6)
    assert tr.derived_velocity is False and tr.skipped == {}
    assert tr.t[0] == 1749046469.414291 and tr.t[-1] == 1749046473.092829
    np.testing.assert_allclose(tr.q[0], [5.23877, -1.50060, 1.45095, -4.12750, -5.11814, 5.15380], atol=1e-5)
    np.testing.assert_allclose(np.abs(tr.qd).max(axis=0), [0.321, 0.314, 0.177, 0.515, 0.294, 0.476], atol=2e-3)
    repeats = np.all(tr.q[1:] == tr.q[:-1], axis=1) & np.all(tr.qd[1:] == tr.qd[:-1], axis=1)
    assert repeats.sum() == 208  # exact repeats are data: kept


def test_real_ur3e_trace_uniform_retime() -> None:
    tr = read_robot_trace(REAL_TRACE, retime="uniform")
    period = np.diff(tr.t)
    assert period.mean() == pytest.approx(1.979e-3, abs=5e-7)
    assert np.ptp(period) < 1e-6  # uniform up to float64 resolution at 1.7e9 s
    assert tr.t[0] == 1749046469.414291 and tr.t[-1] == pytest.approx(1749046473.092829, abs=1e-6)
    at500 = read_robot_trace(REAL_TRACE, retime="uniform", rate_hz=500.0)
    assert at500.t[-1] - at500.t[0] == pytest.approx(1859 / 500.0, abs=1e-6)


def test_real_trace_derived_velocity_matches_recorded_on_uniform_time_base(tmp_path: Path) -> None:
    real = read_robot_trace(REAL_TRACE, retime="uniform")
    lines = REAL_TRACE.read_text().splitlines()
    only_q = tmp_path / "only_q.csv"
    only_q.write_text("\n".join(",".join(line.split(",")[:7]) for line in lines) + "\n")
    derived = read_robot_trace(only_q, retime="uniform")
    assert derived.derived_velocity is True
    np.testing.assert_array_equal(derived.q, real.q)
    peak = np.abs(real.qd).max()
    err = np.abs(derived.qd - real.qd)[25:-25]
    # measured: RMS 0.010 rad/s (2 % of peak), max 0.069 rad/s where the driver republished
    # stale rows (position staircase); the recorded qd is the driver's own estimate
    assert np.sqrt(np.mean(err**2)) < 0.03 * peak
    assert err.max() < 0.15 * peak


def test_reading_300k_rows_is_exact(tmp_path: Path) -> None:
    """A 10-minute 500 Hz trace reads back bit for bit. How fast it reads is ``coboguider bench
    --replay``'s job (samples/s against the C++ floor, same run), not a test's."""
    n = 300_000
    t = np.arange(n) / 500.0
    data = np.column_stack([t] + [np.sin(t + j) for j in range(6)] + [np.cos(t + j) for j in range(6)])
    path = tmp_path / "big.csv"
    np.savetxt(path, data, delimiter=",", fmt="%.17g", header=",".join(ROBOT_TRACE_HEADER), comments="")
    tr = read_robot_trace(path)
    assert tr.q.shape == (n, 6) and tr.q.tobytes() == data[:, 1:7].copy().tobytes()
    assert tr.qd.tobytes() == data[:, 7:13].copy().tobytes()
    assert tr.t.tobytes() == data[:, 0].copy().tobytes()


# ---------------------------------------------------------------- malformed files


def _expect(path: Path, line: int | None, column: str | None, reason: str, **kw) -> TraceError:
    with pytest.raises(TraceError) as info:
        read_robot_trace(path, **kw)
    err = info.value
    assert (err.path, err.line, err.column, err.reason) == (path, line, column, reason), str(err)
    assert str(path) in str(err)
    if line is not None:
        assert f"{path}:{line}" in str(err)
    if column is not None:
        assert f"'{column}'" in str(err)
    return err


def _bad(tmp_path: Path, index: int, row: str, n: int = 20) -> Path:
    rows = _plain_rows(n)
    rows[index] = row
    return _write_csv(tmp_path / "bad.csv", PLAIN_HEADER, rows)


def _replace_cell(row: str, col: int, value: str) -> str:
    cells = row.split(",")
    cells[col] = value
    return ",".join(cells)


def test_empty_file(tmp_path: Path) -> None:
    (tmp_path / "e.csv").write_text("")
    _expect(tmp_path / "e.csv", 1, None, "empty")


def test_header_only(tmp_path: Path) -> None:
    _expect(_write_csv(tmp_path / "h.csv", PLAIN_HEADER, []), 2, None, "empty")


def test_missing_position_column(tmp_path: Path) -> None:
    header = PLAIN_HEADER.replace(",q3,", ",qx,")
    err = _expect(_write_csv(tmp_path / "m.csv", header, _plain_rows(3)), 1, "q3", "missing_column")
    assert "q3" in str(err)


def test_missing_timestamp_column(tmp_path: Path) -> None:
    _expect(
        _write_csv(tmp_path / "m.csv", PLAIN_HEADER.replace("timestamp", "time"), _plain_rows(3)),
        1,
        "timestamp",
        "missing_column",
    )


def test_incomplete_velocity_columns(tmp_path: Path) -> None:
    header = PLAIN_HEADER.replace(",qd4", ",other")
    _expect(_write_csv(tmp_path / "v.csv", header, _plain_rows(3)), 1, "qd4", "missing_column")


def test_repeated_header_column(tmp_path: Path) -> None:
    header = PLAIN_HEADER.replace(",qd5", ",qd4")
    _expect(_write_csv(tmp_path / "d.csv", header, _plain_rows(3)), 1, "qd4", "bad_header")


def test_non_numeric_cell(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    path = _bad(tmp_path, 6, _replace_cell(rows[6], 3, "abc"))
    err = _expect(path, 8, "q2", "non_numeric")
    assert "'abc'" in str(err)


def test_nan_cell(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    _expect(_bad(tmp_path, 4, _replace_cell(rows[4], 9, "nan")), 6, "qd2", "non_finite")


def test_empty_cell(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    _expect(_bad(tmp_path, 2, _replace_cell(rows[2], 0, "")), 4, "timestamp", "non_numeric")


def test_wrong_field_count(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    _expect(_bad(tmp_path, 10, rows[10].rsplit(",", 1)[0]), 12, None, "wrong_field_count")


def test_unterminated_last_row(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    path = tmp_path / "torn.csv"
    path.write_text(PLAIN_HEADER + "\n" + "\n".join(rows))
    _expect(path, 21, None, "unterminated_row")
    tr = read_robot_trace(path, skip_bad_rows=True)
    assert len(tr.t) == 19 and tr.skipped == {"unterminated_row": 1}
    path.write_text(PLAIN_HEADER + "\n" + "\n".join(rows) + "\n\n  ")  # trailing blank lines
    assert len(read_robot_trace(path).t) == 20


def test_non_monotonic_timestamp(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    _expect(_bad(tmp_path, 9, _replace_cell(rows[9], 0, "0.001")), 11, "timestamp", "non_increasing_timestamp")


def test_same_sample_recorded_twice_is_dropped_and_counted(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    rows.insert(5, rows[4])
    rows.insert(5, rows[4])
    tr = read_robot_trace(_write_csv(tmp_path / "dup.csv", PLAIN_HEADER, rows))
    assert len(tr.t) == 20 and tr.skipped == {"repeated_sample": 2}
    np.testing.assert_array_equal(tr.t, np.arange(20) * 0.002)


def test_duplicate_timestamp_with_other_values(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    rows.insert(5, _replace_cell(rows[4], 3, "0.75"))
    path = _write_csv(tmp_path / "dup.csv", PLAIN_HEADER, rows)
    _expect(path, 7, "timestamp", "duplicate_timestamp")
    tr = read_robot_trace(path, skip_bad_rows=True)
    assert len(tr.t) == 20 and tr.skipped == {"duplicate_timestamp": 1}
    assert tr.q[4, 2] == float(rows[4].split(",")[3])  # the first row of the two is kept


def test_repeated_values_with_new_timestamp_are_kept(tmp_path: Path) -> None:
    rows = _plain_rows(20)
    rows[5] = _replace_cell(rows[4], 0, "0.0095")
    tr = read_robot_trace(_write_csv(tmp_path / "rep.csv", PLAIN_HEADER, rows))
    assert len(tr.t) == 20 and np.array_equal(tr.q[4], tr.q[5])


def test_degrees_detected(tmp_path: Path) -> None:
    rows = [_replace_cell(r, 2, repr(math.degrees(float(r.split(",")[2])))) for r in _plain_rows(30)]
    err = _expect(_write_csv(tmp_path / "deg.csv", PLAIN_HEADER, rows), 4, "q1", "wrong_unit", skip_bad_rows=True)
    assert "degrees" in str(err)


def test_degrees_detected_on_real_trace_converted(tmp_path: Path) -> None:
    lines = REAL_TRACE.read_text().splitlines()
    out = [lines[0]]
    for line in lines[1:]:
        c = line.split(",")
        out.append(",".join(c[:1] + [repr(math.degrees(float(v))) for v in c[1:7]] + c[7:]))
    path = tmp_path / "deg.csv"
    path.write_text("\n".join(out) + "\n")
    err = _expect(path, 2, "q1", "wrong_unit")
    assert "looks like degrees" in str(err)


def test_degrees_per_second_detected(tmp_path: Path) -> None:
    rows = [_replace_cell(r, 8, "28.6") for r in _plain_rows(30)]
    err = _expect(_write_csv(tmp_path / "dps.csv", PLAIN_HEADER, rows), 2, "qd1", "wrong_unit")
    assert "deg/s" in str(err)


def test_single_out_of_range_joint_is_a_bad_row(tmp_path: Path) -> None:
    rows = _plain_rows(30)
    path = _bad(tmp_path, 12, _replace_cell(rows[12], 4, "45.0"), n=30)
    _expect(path, 14, "q3", "out_of_range")
    tr = read_robot_trace(path, skip_bad_rows=True)
    assert len(tr.t) == 29 and tr.skipped == {"out_of_range": 1}


def test_not_a_robot_trace(tmp_path: Path) -> None:
    path = _write_csv(tmp_path / "body.csv", "timestamp,x,y,z", ["0,1,2,3"])
    err = _expect(path, 1, "actual_q_0", "missing_column")
    assert "actual_q_0" in str(err) and "q1" in str(err)


def test_unreadable_file(tmp_path: Path) -> None:
    _expect(tmp_path / "nope.csv", None, None, "unreadable")
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    _expect(binary, None, None, "unreadable")


def test_skip_bad_rows_counts_every_reason(tmp_path: Path) -> None:
    rows = _plain_rows(40)
    rows[3] = _replace_cell(rows[3], 1, "x")  # non_numeric
    rows[7] = _replace_cell(rows[7], 5, "inf")  # non_finite
    rows[11] = rows[11] + ",1"  # wrong_field_count
    rows[15] = _replace_cell(rows[15], 0, "0.0")  # non_increasing_timestamp
    rows[19] = _replace_cell(rows[18], 1, "0.5")  # duplicate_timestamp
    rows[23] = _replace_cell(rows[23], 6, "-99")  # out_of_range
    path = _write_csv(tmp_path / "many.csv", PLAIN_HEADER, rows)
    err = _expect(path, 5, "q0", "non_numeric")
    assert "6 bad row(s)" in str(err)
    tr = read_robot_trace(path, skip_bad_rows=True)
    assert tr.skipped == {
        "non_numeric": 1,
        "non_finite": 1,
        "wrong_field_count": 1,
        "non_increasing_timestamp": 1,
        "duplicate_timestamp": 1,
        "out_of_range": 1,
    }
    assert len(tr.t) == 34 and np.all(np.diff(tr.t) > 0) and np.all(np.isfinite(tr.q))
    kept = [r for i, r in enumerate(rows) if i not in (3, 7, 11, 15, 19, 23)]
    np.testing.assert_array_equal(tr.q, [[float(c) for c in r.split(",")[1:7]] for r in kept])


def test_uniform_retime_leaves_a_hole_for_a_skipped_row(tmp_path: Path) -> None:
    rows = _plain_rows(10)
    rows[4] = _replace_cell(rows[4], 2, "oops")
    tr = read_robot_trace(
        _write_csv(tmp_path / "hole.csv", PLAIN_HEADER, rows), retime="uniform", rate_hz=100.0, skip_bad_rows=True
    )
    np.testing.assert_allclose(tr.t, [0.0, 0.01, 0.02, 0.03, 0.05, 0.06, 0.07, 0.08, 0.09])


def test_bad_retime_argument(tmp_path: Path) -> None:
    path = _write_csv(tmp_path / "p.csv", PLAIN_HEADER, _plain_rows(5))
    with pytest.raises(ValueError, match="retime"):
        read_robot_trace(path, retime="bursty")
    with pytest.raises(ValueError, match="rate_hz"):
        read_robot_trace(path, retime="uniform", rate_hz=0.0)


# ---------------------------------------------------------------- body traces


BODY_HEADER = "timestamp,x,y,z"


def _body_rows(n: int, scale: float = 1.0, phase: float = 0.0) -> list[str]:
    t = np.arange(n) / 120.0
    return [f"{float(ti)!r},{scale * (0.5 + 0.1 * math.sin(ti + phase))!r},{scale * 0.2!r},{scale * 1.1!r}" for ti in t]


def test_body_files_per_part_and_mapping_derive_velocity(tmp_path: Path) -> None:
    hand = _write_csv(tmp_path / "hand.csv", BODY_HEADER, _body_rows(240))
    elbow = _write_csv(tmp_path / "e.csv", BODY_HEADER, _body_rows(240, phase=1.0))
    single = read_body_traces(hand)
    assert list(single) == ["hand"] and single["hand"].derived_velocity
    both = read_body_traces({"hand": hand, "elbow": elbow})
    assert set(both) == {"hand", "elbow"}
    t = both["elbow"].t
    np.testing.assert_allclose(both["elbow"].velocity[:, 0], 0.1 * np.cos(t + 1.0), atol=1e-4)
    np.testing.assert_allclose(both["elbow"].velocity[:, 1:], 0.0, atol=1e-9)


def test_mapping_to_a_file_with_part_column_takes_that_part(tmp_path: Path) -> None:
    path = tmp_path / "b.csv"
    with BodyTraceWriter(path) as w:
        for i in range(20):
            w.write("hand", i * 0.01, [i * 0.01, 0, 0], [1.0, 0, 0])
            w.write("elbow", i * 0.01, [0, i * 0.01, 0], [0, 1.0, 0])
    traces = read_body_traces({"hand": path})
    assert list(traces) == ["hand"] and traces["hand"].position[-1, 0] == pytest.approx(0.19)
    with pytest.raises(TraceError) as info:
        read_body_traces({"head": path})
    assert info.value.column == "part" and "no rows of part 'head'" in str(info.value)


def test_body_millimetres_detected(tmp_path: Path) -> None:
    path = _write_csv(tmp_path / "mm.csv", BODY_HEADER, _body_rows(50, scale=1000.0))
    with pytest.raises(TraceError) as info:
        read_body_traces(path, skip_bad_rows=True)
    err = info.value
    assert (err.line, err.column, err.reason) == (2, "x", "wrong_unit")
    assert "millimetres" in str(err) and f"{path}:2" in str(err)


def test_body_bad_rows_per_part_time_order(tmp_path: Path) -> None:
    header = "timestamp,part,x,y,z"
    rows = [
        "0.00,hand,0.1,0.2,0.3",
        "0.00,elbow,0.1,0.2,0.3",
        "0.01,hand,0.1,0.2,0.3",
        "0.01,elbow,0.1,0.2,0.3",
        "0.005,hand,0.1,0.2,0.3",
        "0.02,hand,0.1,0.2,0.3",
        "0.02,,0.1,0.2,0.3",
        "0.02,elbow,0.1,0.2,0.3",
    ]
    path = _write_csv(tmp_path / "parts.csv", header, rows)
    with pytest.raises(TraceError) as info:
        read_body_traces(path)
    assert (info.value.line, info.value.column, info.value.reason) == (6, "timestamp", "non_increasing_timestamp")
    traces = read_body_traces(path, skip_bad_rows=True)
    np.testing.assert_array_equal(traces["hand"].t, [0.0, 0.01, 0.02])
    np.testing.assert_array_equal(traces["elbow"].t, [0.0, 0.01, 0.02])
    assert traces["hand"].skipped == {"non_increasing_timestamp": 1, "missing_part": 1}


def test_body_single_row_without_velocity_is_refused(tmp_path: Path) -> None:
    with pytest.raises(TraceError) as info:
        read_body_traces(_write_csv(tmp_path / "one.csv", BODY_HEADER, ["0.0,1,2,3"]))
    assert info.value.reason == "too_short"


# ---------------------------------------------------------------- velocity derivation


def test_derive_velocity_recovers_sinusoid_derivative() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(2500) / 500.0
    w = 2 * math.pi * 0.8
    x = np.column_stack([0.5 * np.sin(w * t), 0.2 * np.cos(w * t)])
    exact = np.column_stack([0.5 * w * np.cos(w * t), -0.2 * w * np.sin(w * t)])
    clean = derive_velocity(t, x)
    assert np.abs(clean - exact).max() < 1e-4 * 0.5 * w
    noisy = derive_velocity(t, x + rng.normal(0, 1e-4, x.shape))  # ~encoder noise
    assert np.abs(noisy - exact).max() < 0.02 * 0.5 * w
    jittered = np.sort(t + rng.uniform(-2e-4, 2e-4, t.size))
    xj = np.column_stack([0.5 * np.sin(w * jittered), 0.2 * np.cos(w * jittered)])
    exact_j = np.column_stack([0.5 * w * np.cos(w * jittered), -0.2 * w * np.sin(w * jittered)])
    assert np.abs(derive_velocity(jittered, xj) - exact_j).max() < 0.01 * 0.5 * w


def test_derive_velocity_short_traces_fall_back_to_differences() -> None:
    t = np.array([0.0, 0.1, 0.2])
    v = derive_velocity(t, np.array([[0.0], [0.2], [0.4]]))
    np.testing.assert_allclose(v[:, 0], [2.0, 2.0, 2.0])
    with pytest.raises(ValueError):
        derive_velocity(t[:1], np.zeros((1, 1)))


def test_robot_trace_without_velocity_derives_and_flags(tmp_path: Path) -> None:
    t = np.arange(1000) / 500.0
    header = "timestamp," + ",".join(f"q{i}" for i in range(6))
    rows = [",".join(repr(float(v)) for v in [ti] + [0.3 * math.sin(2 * ti + j) for j in range(6)]) for ti in t]
    tr = read_robot_trace(_write_csv(tmp_path / "q.csv", header, rows))
    assert tr.derived_velocity is True
    exact = np.column_stack([0.6 * np.cos(2 * t + j) for j in range(6)])
    assert np.abs(tr.qd - exact).max() < 1e-5


# ---------------------------------------------------------------- resample


def test_resample_interpolates_and_masks_gaps_and_edges(tmp_path: Path) -> None:
    t = np.array([0.0, 0.01, 0.02, 0.10, 0.11])
    q = np.outer(t, np.arange(1, 7))
    trace = RobotTrace(t=t, q=q, qd=np.ones((5, 6)), source=tmp_path / "x.csv", derived_velocity=False)
    t_new = np.array([-0.005, 0.0, 0.005, 0.02, 0.03, 0.09, 0.10, 0.105, 0.11, 0.12])
    new, stale = resample(trace, t_new, stale_limit_s=0.05)
    assert isinstance(new, RobotTrace) and np.array_equal(new.t, t_new)
    np.testing.assert_allclose(new.q[1:-1], np.outer(t_new[1:-1], np.arange(1, 7)), atol=1e-15)
    # the last sample holds until it is older than the stale limit (0.12 is 10 ms after it)
    assert stale.tolist() == [True, False, False, False, True, True, False, False, False, False]
    _, tight = resample(trace, t_new, stale_limit_s=0.005)
    assert tight[-1] and not tight[-2]


def test_resample_body_trace(tmp_path: Path) -> None:
    path = _write_csv(
        tmp_path / "hand.csv", "timestamp,x,y,z,vx,vy,vz", ["0.0,0,0,0,1,0,0", "0.1,0.1,0,0,1,0,0", "0.2,0.2,0,0,1,0,0"]
    )
    hand = read_body_traces(path)["hand"]
    new, stale = resample(hand, np.array([0.05, 0.15, 0.25]))
    np.testing.assert_allclose(new.position[:, 0], [0.05, 0.15, 0.2])
    assert new.name == "hand" and stale.tolist() == [False, False, True]


# ---------------------------------------------------------------- writers: crash safety


def test_writer_refuses_to_overwrite_and_validates(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    with RobotTraceWriter(path) as w:
        with pytest.raises(ValueError):
            w.write(0.0, [0.0] * 5, [0.0] * 6)
    with pytest.raises(FileExistsError):
        RobotTraceWriter(path)
    with BodyTraceWriter(tmp_path / "b.csv") as b:
        for name in ("", "a,b", " hand", "x\n"):
            with pytest.raises(ValueError):
                b.write(name, 0.0, [0, 0, 0], [0, 0, 0])
    w.close()  # idempotent
    with pytest.raises(ValueError):
        w.write(1.0, [0.0] * 6, [0.0] * 6)


def test_writer_blocks_reach_disk_on_flush_only(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    w = RobotTraceWriter(path, block_rows=10, flush_interval_s=3600.0)
    for i in range(9):
        w.write(i * 0.002, [0.0] * 6, [0.0] * 6)
    assert len(path.read_text().splitlines()) == 1  # header only: 9 rows pending
    w.write(9 * 0.002, [0.0] * 6, [0.0] * 6)
    assert len(path.read_text().splitlines()) == 11
    w.write(0.1, [0.0] * 6, [0.0] * 6)
    w.flush()
    assert len(path.read_text().splitlines()) == 12
    w.close()


_KILLED_RECORDER = """
import sys, time
from coboguider.io.traces import RobotTraceWriter
w = RobotTraceWriter(sys.argv[1], block_rows=50, flush_interval_s=3600.0)
for i in range(1_000_000):
    w.write(i / 500.0, [0.001 * i] * 6, [0.5] * 6)
    if i == 120:
        print("ready", flush=True)
        time.sleep(60)
"""


def test_killed_recorder_loses_at_most_the_unflushed_block(tmp_path: Path) -> None:
    path = tmp_path / "killed.csv"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_RECORDER, str(path)], stdout=subprocess.PIPE, env=env, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
    tr = read_robot_trace(path)
    assert len(tr.t) == 100  # rows 0..99 flushed in two blocks; 100..120 lost
    np.testing.assert_array_equal(tr.t, np.arange(100) / 500.0)


# ---------------------------------------------------------------- ur_rtde's own recorder


EMULATOR_HOST = "127.0.0.83"  # own loopback address: RTDE's port 30004 is fixed

_UR_RTDE_RECORDING = """
import sys, time, rtde_receive
names = ["timestamp", "actual_q", "actual_qd"]
r = rtde_receive.RTDEReceiveInterface(sys.argv[1], 500.0, names)
r.startFileRecording(sys.argv[2], names)
# record 0.6 s of controller time and at least 150 rows: a starved recorder thread writes fewer
# rows in a fixed wall-clock time (35 in 0.6 s once, at load 15)
t0, deadline = r.getTimestamp(), time.monotonic() + 20.0
def rows():
    with open(sys.argv[2]) as f:
        return sum(1 for _ in f) - 1
while time.monotonic() < deadline and (r.getTimestamp() - t0 < 0.6 or rows() < 150):
    time.sleep(0.05)
r.stopFileRecording()
r.disconnect()
"""


@pytest.fixture()
def ur_emulator():
    """The project's UR controller emulator, in its own process, on EMULATOR_HOST."""
    proc = start_emulator(EMULATOR_HOST)
    try:
        yield EMULATOR_HOST
    finally:
        stop_emulator(proc)


def test_real_ur_rtde_recorder_file_reads_back(tmp_path: Path, ur_emulator: str) -> None:
    """RTDEReceiveInterface.startFileRecording against the controller emulator: its header is
    the one RobotTraceWriter writes, and the reader takes its 6-decimal rows as they are."""
    path = tmp_path / "ur_rtde.csv"
    subprocess.run([sys.executable, "-c", _UR_RTDE_RECORDING, ur_emulator, str(path)], check=True, timeout=30)
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(ROBOT_TRACE_HEADER)
    # its recorder thread is not synced to the receive thread and reads each variable under its own
    # lock: rows repeat, and a torn row pairs a timestamp with the next sample's values
    tr = read_robot_trace(path, skip_bad_rows=True)
    assert set(tr.skipped) <= {"repeated_sample", "duplicate_timestamp"}
    assert len(tr.t) + sum(tr.skipped.values()) == len(lines) - 1 > 100
    steps = np.diff(tr.t)
    assert steps.min() > 0.0019 and np.allclose(steps / 0.002, np.round(steps / 0.002), atol=1e-3)
    assert not tr.derived_velocity and np.abs(tr.qd).max() > 0.1  # the emulated arm moves
    # the recorded speeds are the derivative of the recorded angles, but near a torn row (more of
    # them on a busy machine) the two part: the bulk agrees, each joint at its 95th percentile
    error = np.abs(derive_velocity(tr.t, tr.q) - tr.qd)
    assert np.all(np.quantile(error, 0.95, axis=0) < 0.02), np.quantile(error, 0.95, axis=0)


# ---------------------------------------------------------------- streaming (long traces)


def _long_plain_trace(path: Path, n: int, with_qd: bool = True, bad: dict[int, str] | None = None) -> Path:
    """A plain robot trace of n rows (several read blocks long); ``bad`` replaces rows by index."""
    t = np.arange(n) * 0.002
    q = 0.3 * np.sin(np.outer(t, np.arange(1, 7)) * 0.7)
    qd = 0.3 * 0.7 * np.arange(1, 7) * np.cos(np.outer(t, np.arange(1, 7)) * 0.7)
    t, q, qd = t.tolist(), q.tolist(), qd.tolist()
    rows = [",".join(map(repr, [t[i], *q[i], *(qd[i] if with_qd else [])])) for i in range(n)]
    for i, row in (bad or {}).items():
        rows[i] = row
    header = PLAIN_HEADER if with_qd else "timestamp," + ",".join(f"q{i}" for i in range(6))
    return _write_csv(path, header, rows)


def test_long_trace_errors_name_lines_past_the_first_read_block(tmp_path: Path) -> None:
    n = 30_000  # ~6 MB: the reader goes through it in 1 MiB blocks
    path = _long_plain_trace(
        tmp_path / "long.csv", n, bad={20_000: "40.0,nan,0,0,0,0,0,0,0,0,0,0,0", 25_000: "50.0,0,0"}
    )
    assert path.stat().st_size > 4 * 2**20
    with pytest.raises(TraceError) as info:
        read_robot_trace(path)
    assert (info.value.line, info.value.column, info.value.reason) == (20_002, "q0", "non_finite")
    trace = read_robot_trace(path, skip_bad_rows=True)
    assert trace.skipped == {"non_finite": 1, "wrong_field_count": 1} and len(trace.t) == n - 2
    assert np.all(np.diff(trace.t) > 0) and trace.t[-1] == (n - 1) * 0.002


def test_wrong_unit_is_decided_on_the_whole_file(tmp_path: Path) -> None:
    """Degrees in the last 30 % of a long file: the share counts over every block, not one."""
    n = 30_000
    bad = {i: ",".join(map(repr, [i * 0.002, 90.0, 0, 0, 0, 0, 0] + [0.0] * 6)) for i in range(21_000, n)}
    with pytest.raises(TraceError) as info:
        read_robot_trace(_long_plain_trace(tmp_path / "deg.csv", n, bad=bad), skip_bad_rows=True)
    assert (info.value.reason, info.value.line, info.value.column) == ("wrong_unit", 21_002, "q0")
    few = {i: bad[i] for i in range(21_000, 22_000)}  # 3 %: single bad rows
    trace = read_robot_trace(_long_plain_trace(tmp_path / "few.csv", n, bad=few), skip_bad_rows=True)
    assert trace.skipped == {"out_of_range": 1000}


def test_chunks_and_resampler_give_the_whole_trace_results(tmp_path: Path) -> None:
    from coboguider.io.traces import Resampler, open_robot_trace

    n = 5000
    rows = _long_plain_trace(tmp_path / "r.csv", n).read_text().splitlines()
    del rows[2001:2101]  # a 0.2 s hole: stale inside it
    path = tmp_path / "hole.csv"
    path.write_text("\n".join(rows) + "\n")
    source = open_robot_trace(path)
    whole = source.read()
    chunked = [np.concatenate(c) for c in zip(*source.chunks(rows=333))]
    for got, want in zip(chunked, (whole.t, whole.q, whole.qd)):
        assert np.array_equal(got, want)
    grid = np.linspace(-0.01, whole.t[-1] + 0.2, 7919)  # starts before, ends after the trace
    expected, stale = resample(whole, grid, stale_limit_s=0.05)
    at = Resampler(open_robot_trace(path), 0.05, rows=257)
    parts = [at.at(grid[a : a + 500]) for a in range(0, len(grid), 500)]
    q, qd, gap = (np.concatenate(p) for p in zip(*((p.position, p.velocity, p.stale) for p in parts)))
    assert np.array_equal(q, expected.q) and np.array_equal(qd, expected.qd) and np.array_equal(gap, stale)
    assert gap[0] and gap[-1] and gap[np.searchsorted(grid, 4.1)] and not gap[np.searchsorted(grid, 1.0)]


def test_derived_velocities_do_not_change_at_chunk_borders(tmp_path: Path) -> None:
    from coboguider.io.traces import open_robot_trace

    path = _long_plain_trace(tmp_path / "q.csv", 6000, with_qd=False)
    source = open_robot_trace(path)
    assert source.derived_velocity
    whole = derive_velocity(*(np.concatenate(c) for c in zip(*((t, q) for t, q, _ in source.chunks(rows=6000)))))
    for rows in (101, 1000, 4096):
        chunked = np.concatenate([v for _, _, v in source.chunks(rows=rows)])
        np.testing.assert_allclose(chunked, whole, rtol=0, atol=1e-12)
    exact = 0.3 * 0.7 * np.arange(1, 7) * np.cos(np.outer(np.arange(6000) * 0.002, np.arange(1, 7)) * 0.7)
    assert np.abs(whole - exact).max() < 1e-3


def test_header_without_line_end_is_an_empty_trace(tmp_path: Path) -> None:
    path = tmp_path / "h.csv"
    path.write_bytes(b"\xef\xbb\xbftimestamp,q0,q1,q2,q3,q4,q5")  # found by the fuzzer: used to raise IndexError
    with pytest.raises(TraceError) as info:
        read_robot_trace(path)
    assert (info.value.reason, info.value.line) == ("empty", 2)


def test_blocks_of_plain_numbers_read_from_their_bytes_as_line_by_line(tmp_path: Path) -> None:
    """A block of whole lines of plain numbers is parsed straight from its bytes; any other block
    (here every one: CR LF line ends) line by line, with its checks. Both give the same samples,
    bit for bit, the same skipped rows and the same first error, wherever the bad rows are."""
    n = 30_000
    bad = {5: "0.01,x,0,0,0,0,0,0,0,0,0,0,0", 20_000: "", 25_000: "50.0,0,0", 27_000: "54.0,9,0,0,0,0,0,0,0,0,0,0,0"}
    lf = _long_plain_trace(tmp_path / "lf.csv", n, bad=bad)
    crlf = tmp_path / "crlf.csv"
    crlf.write_bytes(lf.read_bytes().replace(b"\n", b"\r\n"))
    errors = []
    for path in (lf, crlf):
        with pytest.raises(TraceError) as info:
            read_robot_trace(path)
        assert (info.value.line, info.value.column, info.value.reason) == (7, "q0", "non_numeric")
        errors.append(str(info.value).replace(str(path), "FILE"))
    assert errors[0] == errors[1]
    a, b = (read_robot_trace(p, skip_bad_rows=True) for p in (lf, crlf))
    assert a.skipped == b.skipped == {"non_numeric": 1, "wrong_field_count": 1, "out_of_range": 1}
    assert len(a.t) == n - 4 and all(np.array_equal(x, y) for x, y in ((a.t, b.t), (a.q, b.q), (a.qd, b.qd)))
    clean = read_robot_trace(_long_plain_trace(tmp_path / "clean.csv", n))
    assert np.array_equal(np.delete(clean.q, [5, 20_000, 25_000, 27_000], axis=0), a.q)
    t = (np.arange(n) * 0.004).tolist()
    rows = [
        f"{ti!r},{('hand', 'forearm')[i % 2]},{0.5 + 0.1 * math.sin(ti)!r},0.2,{ti * 1e-3!r}" for i, ti in enumerate(t)
    ]
    body_lf = _write_csv(tmp_path / "b.csv", "timestamp,part,x,y,z", rows)
    body_crlf = tmp_path / "b_crlf.csv"
    body_crlf.write_bytes(body_lf.read_bytes().replace(b"\n", b"\r\n"))
    x, y = read_body_traces(body_lf), read_body_traces(body_crlf)
    assert sorted(x) == sorted(y) == ["forearm", "hand"]
    assert all(np.array_equal(x[k].position, y[k].position) and np.array_equal(x[k].t, y[k].t) for k in x)
