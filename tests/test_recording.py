"""The live recorder: rows written by its thread, or by its owner (a polling loop)."""

import numpy as np


def test_recorder_without_a_thread_writes_what_its_owner_drains(tmp_path):
    """Recorder(thread=False) (a polling loop's): rows wait until drain(); close() writes the rest."""
    from coboguider.config import CellConfig
    from coboguider.io.recording import Recorder
    from coboguider.io.traces import read_body_traces, read_robot_trace
    from coboguider.monitor import Monitor
    from coboguider.state import BodyState, RobotState
    from coboguider.viewer.recording import read_assessments

    monitor = Monitor(CellConfig())
    recorder = Recorder(tmp_path / "rec", monitor.body_names, monitor.link_names, {}, thread=False)
    q = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    for i in range(100):
        t = 1.0 + 0.002 * i
        robot, hand = RobotState(t, q, np.zeros(6)), BodyState("hand", t, np.array([0.5, 0.2, 0.9]), np.zeros(3))
        recorder.put_robot(robot)
        recorder.put_body(hand)
        recorder.put_assessment(monitor.step(robot, {"hand": hand}, t))
    assert recorder.queued == 300 and recorder.counts == {"robot": 0, "body": 0, "assessment": 0}
    recorder.drain(8)
    assert recorder.queued == 292 and sum(recorder.counts.values()) == 8
    recorder.close()
    assert recorder.queued == 0 and recorder.counts == {"robot": 100, "body": 100, "assessment": 100}
    assert len(read_robot_trace(tmp_path / "rec" / "robot.csv").t) == 100
    assert len(read_body_traces(tmp_path / "rec" / "bodies.csv")["hand"].t) == 100
    assert len(read_assessments(tmp_path / "rec" / "assessment.csv").t) == 100
