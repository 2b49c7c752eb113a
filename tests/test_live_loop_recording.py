"""A polling live loop writes its recording on its own thread: after every step (what the step
queued, twice over) as well as in its idle polls, so that the recording keeps pace with samples
that never leave the loop an idle poll."""

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.state import BodyState, RobotState
from coboguider.io.traces import read_body_traces, read_robot_trace
from coboguider.live import LiveLoop
from coboguider.recording import Recorder
from coboguider.tools.bench.live_fleet import ARM_PARTS, fleet_config

Q = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])


class StopAtFirstStep:
    """A sink that ends the loop after its first step (no idle poll can follow that step)."""

    def __init__(self, loop: LiveLoop):
        self.loop, self.assessments = loop, 0

    def put_robot(self, state: RobotState) -> None: ...

    def put_body(self, state: BodyState) -> None: ...

    def put_assessment(self, assessment) -> None:
        self.assessments += 1
        self.loop.stop()


def test_a_polling_loop_writes_what_its_step_queued_without_an_idle_poll(tmp_path):
    """600 tracker samples of five parts each and 150 robot samples wait when the loop starts:
    its one step takes them all and queues 3000 part rows, 150 robot rows and an assessment; they
    are written before the loop polls again (but the assessment, if it is held for its block),
    and closing the recorder writes the rest."""
    config = fleet_config(CellConfig())
    recorder = Recorder(
        tmp_path / "rec",
        [b.name for b in config.bodies],
        list(config.robot.monitored_links),
        [w.name for w in config.workers],
        {},
    )
    loop = LiveLoop(config, sinks=[recorder], busy_poll=True, drain=recorder.drain)
    stopper = StopAtFirstStep(loop)
    loop.add_sink(stopper)
    orientation = np.array([0.0, 0.0, 0.0, 1.0])
    for i in range(600):
        t = 1.0 + 0.0005 * i
        if i % 4 == 0:
            loop.put(("robot", RobotState(t, Q, np.zeros(6))))
        loop.put(("body", BodyState("w1_forearm", t, np.array([-0.5, 0.5, 0.3]), np.zeros(3), orientation)))
    stats = loop.run(30.0)
    assert stopper.assessments == 1 and stats.steps == 1
    assert stats.body_samples == 600 and stats.part_samples == 600 * len(ARM_PARTS) and stats.robot_samples == 150
    held = recorder.queued  # the step's assessment, held for its block unless 20 ms passed meanwhile
    assert held in (0, 1)
    assert recorder.counts == {"robot": 150, "body": 600 * len(ARM_PARTS), "assessment": 1 - held}
    recorder.close()
    loop.close()
    assert recorder.counts == {"robot": 150, "body": 3000, "assessment": 1} and recorder.dropped == 0
    bodies = read_body_traces(tmp_path / "rec" / "bodies.csv")
    assert sorted(bodies) == sorted(f"w1_{p.name}" for p in ARM_PARTS)
    assert all(len(trace.t) == 600 for trace in bodies.values())
    assert len(read_robot_trace(tmp_path / "rec" / "robot.csv").t) == 150
