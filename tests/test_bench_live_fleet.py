"""``bench.live_fleet`` (the scenario of ``coboguider bench --live``): three workers of five parts
on one tracker each, a configuration the monitor accepts, and tracker motions that loop smoothly."""

import numpy as np

from coboguider.config import CellConfig, validate
from coboguider.emulators.mocap_sender import CsvTrace
from coboguider.tools.bench.live_fleet import ARM_PARTS, SWING_CENTRE_M, WORKERS, fleet_config, write_motion_csv


def test_three_workers_of_five_parts_on_one_tracker_each():
    config = fleet_config(CellConfig())
    validate(config)
    assert len(config.workers) == WORKERS == 3 and len(config.bodies) == WORKERS * len(ARM_PARTS) == 15
    for k, worker in enumerate(config.workers):
        parts = config.worker_parts(worker.name)
        assert len(parts) == 5 and {p.mocap_id for p in parts} == {k} and len({p.tracker for p in parts}) == 1
    assert len({p.name for p in config.bodies}) == 15


def test_motions_loop_without_a_jump_and_the_first_worker_swings(tmp_path):
    for k in range(WORKERS):
        trace = CsvTrace(write_motion_csv(tmp_path / f"t{k}.csv", k), loop=True)
        start, end = trace(0.0), trace(trace.duration_s)
        assert np.allclose(start[0], end[0], atol=1e-9) and np.allclose(start[1], end[1], atol=1e-9)
        positions = np.array([trace(t)[0] for t in np.linspace(0.0, trace.duration_s, 200)])
        spread = np.linalg.norm(np.ptp(positions, axis=0))
        if k == 0:  # towards the robot and back, about the swing's centre
            assert spread > 0.2 and np.allclose(positions.mean(axis=0), SWING_CENTRE_M, atol=0.01)
        else:  # a bystander, far from the first worker
            assert spread < 0.15 and np.linalg.norm(positions.mean(axis=0) - SWING_CENTRE_M) > 0.7


def _run(cue_p99_us: float, cues: int, not_recorded: int) -> dict:
    """What one layout's run returns, made up: every latency row, the counters, the recording's rows."""
    from coboguider.core.latency import LatencySummary

    latency = LatencySummary.of(np.linspace(100e-6, cue_p99_us * 1e-6, max(cues, 1))).as_us()
    paths = (
        "datagram arrival -> cue written by its step",
        "robot sample -> cue written by its step",
        "newest sample arrival -> step done (all steps)",
        "datagram sent (sender clock) -> step done",
        "newest sample -> written, every written cue",
        "baseline: driver send() -> written",
    )
    return {
        **{path: dict(latency) for path in paths},
        "accepted": 119_000,
        "taken": 119_000,
        "steps": 30_000,
        "newest_wins": 95_000,
        "superseded": 90_000,
        "robot_per_s": 480.0,
        "samples": 128_600,
        "run_s": 41.5,
        "load": (1.5, 2.0),
        "parts": 595_000,
        "recorded": {"body": 595_000 - not_recorded, "robot": 9_600, "assessment": 30_000},
        "not_recorded": not_recorded,
    }


def test_the_live_report_names_every_layout_the_folded_share_and_the_recorded_rows():
    from coboguider.tools.bench.live_latency import format_live_report

    runs = {
        "shared CPUs, signed": _run(4000.0, 300, 0),
        "monitor on CPU 1, polling, signed": _run(900.0, 1100, 0),
        "monitor on CPU 1, real-time, signed": _run(1200.0, 1050, 7),
        "shared CPUs, unsigned": _run(2000.0, 400, 0),
    }
    report = format_live_report(runs, 20.0)
    for name in runs:
        assert f"{name}: datagram arrival -> cue written p99" in report
    assert "folded into a newer sample of the same tracker or robot (70.0 %" in report
    assert report.count("recorded: 595000 body-part rows of 595000 placed") == 3
    assert "recorded: 594993 body-part rows of 595000 placed, 9600 robot rows, 30000 assessments" in report
    assert "7 rows not recorded" in report
    assert "(target <= 1000) over 1100 written cues (target >= 1000)" in report
    assert "until it wrote 1000 cues" in report and report.count("run 41.5 s; mocap accepted") == 4
