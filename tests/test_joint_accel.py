"""The joint accelerations the HPF's robot side takes, differenced from successive robot samples."""

import numpy as np

from coboguider.core.state import RobotState
from coboguider.monitor.joint_accel import JointAccel


def _sample(t: float, qd: list[float]) -> RobotState:
    return RobotState(t, np.zeros(6), np.array(qd, dtype=float))


def test_successive_samples_are_differenced():
    accel = JointAccel(max_gap_s=0.05)
    assert not accel.update(_sample(1.0, [0.0] * 6)).any()  # one sample: nothing to difference
    np.testing.assert_allclose(accel.update(_sample(1.002, [0.004, 0, 0, 0, -0.002, 0])), [2, 0, 0, 0, -1, 0])
    # the same sample again (the monitor steps on a body datagram too) keeps its value
    np.testing.assert_allclose(accel.update(_sample(1.002, [0.004, 0, 0, 0, -0.002, 0])), [2, 0, 0, 0, -1, 0])


def test_a_gap_a_clock_going_back_or_a_bad_sample_gives_zeros():
    accel = JointAccel(max_gap_s=0.05)
    accel.update(_sample(1.0, [0.0] * 6))
    assert not accel.update(_sample(1.1, [1.0] * 6)).any()  # 0.1 s apart: beyond the stale limit
    assert accel.update(_sample(1.102, [1.002] * 6)).any()
    assert not accel.update(_sample(1.0, [0.0] * 6)).any()  # older than the last
    for bad in (None, _sample(1.2, [np.nan] * 6), RobotState(1.2, np.zeros(6), np.zeros(5))):
        assert not accel.update(bad).any()
    assert not accel.update(_sample(1.202, [3.0] * 6)).any()  # the bad one broke the chain
