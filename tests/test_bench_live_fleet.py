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
