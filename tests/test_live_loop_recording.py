"""The live loop writes its recording on its own thread, after every step (at most
``live.STEP_ROWS`` rows) as well as while it would wait for its inputs, so that the recording keeps
pace with samples that never leave the loop an idle poll, and a step that takes a backlog does
not also write all of its rows."""

import threading

import numpy as np
from support import wait_for

from coboguider.config import CellConfig
from coboguider.core.state import BodyState, RobotState
from coboguider.io.traces import read_body_traces, read_robot_trace
from coboguider.live import LiveLoop
from coboguider.live.loop import STEP_ROWS
from coboguider.recording import Recorder
from coboguider.recording.writer import ASSESSMENT_BLOCK_ROWS
from coboguider.tools.bench.live_fleet import ARM_PARTS, fleet_config

Q = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
ORIENTATION = np.array([0.0, 0.0, 0.0, 1.0])


def fleet_recorder(tmp_path, config: CellConfig) -> Recorder:
    """A recorder of the fleet scenario's parts, links and workers in ``tmp_path/rec``."""
    return Recorder(
        tmp_path / "rec",
        [b.name for b in config.bodies],
        list(config.robot.monitored_links),
        [w.name for w in config.workers],
        {},
    )


def tracker_sample(t: float) -> BodyState:
    return BodyState("w1_forearm", t, np.array([-0.5, 0.5, 0.3]), np.zeros(3), ORIENTATION)


class FeedEveryStep:
    """A sink that hands the loop one more tracker sample at every step (so the loop is never
    left an idle poll), notes the rows written after each step before it, and ends the run after
    ``steps`` steps."""

    def __init__(self, loop: LiveLoop, recorder: Recorder, steps: int):
        self.loop, self.recorder, self.steps = loop, recorder, steps
        self.written: list[int] = []  # rows written before each step's assessment was handed over

    def put_robot(self, state: RobotState) -> None: ...

    def put_body(self, state: BodyState) -> None: ...

    def put_assessment(self, assessment) -> None:
        self.written.append(sum(self.recorder.counts.values()))
        if len(self.written) == self.steps:
            self.loop.stop()
        else:
            self.loop.put(("body", tracker_sample(2.0 + 0.0005 * len(self.written))))


def test_a_polling_loop_writes_a_backlog_over_its_next_steps_without_an_idle_poll(tmp_path):
    """600 tracker samples of five parts each and 150 robot samples wait when the loop starts:
    its first step takes them all and queues 3000 part rows, 150 robot rows and an assessment, and
    writes STEP_ROWS of them (the assessment is held for its block); each later step (one new
    tracker sample each: 5 part rows and an assessment) writes STEP_ROWS more, with no idle poll
    between, until the backlog is written; closing the recorder writes the held assessments."""
    config = fleet_config(CellConfig())
    recorder = fleet_recorder(tmp_path, config)
    loop = LiveLoop(config, sinks=[recorder], busy_poll=True, drain=recorder.drain)
    backlog = 600 * len(ARM_PARTS) + 150 + 1
    steps = backlog // (STEP_ROWS - len(ARM_PARTS) - 1) + 2  # enough for the backlog and the steps' own rows
    feeder = FeedEveryStep(loop, recorder, steps)
    loop.add_sink(feeder)
    for i in range(600):
        t = 1.0 + 0.0005 * i
        if i % 4 == 0:
            loop.put(("robot", RobotState(t, Q, np.zeros(6))))
        loop.put(("body", tracker_sample(t)))
    stats = loop.run(60.0)
    assert stats.steps == steps and stats.robot_samples == 150
    assert stats.body_samples == 600 + steps - 1 and stats.part_samples == stats.body_samples * len(ARM_PARTS)
    assert feeder.written[0] == 0  # nothing before the first step
    assert feeder.written[1] == STEP_ROWS - 1  # its share, but the assessment held for its block
    # then every step writes STEP_ROWS (rows it queued included) while the backlog lasts
    assert all(b - a >= STEP_ROWS - ASSESSMENT_BLOCK_ROWS for a, b in zip(feeder.written[1:-2], feeder.written[2:-1]))
    # the last step's rows are written too, and only assessments held for their block are left
    assert recorder.counts["robot"] == 150 and recorder.counts["body"] == stats.part_samples
    assert recorder.queued == steps - recorder.counts["assessment"] <= ASSESSMENT_BLOCK_ROWS
    recorder.close()
    loop.close()
    assert recorder.counts == {"robot": 150, "body": stats.part_samples, "assessment": steps} and recorder.dropped == 0
    bodies = read_body_traces(tmp_path / "rec" / "bodies.csv")
    assert sorted(bodies) == sorted(f"w1_{p.name}" for p in ARM_PARTS)
    assert all(len(trace.t) == stats.body_samples for trace in bodies.values())
    assert len(read_robot_trace(tmp_path / "rec" / "robot.csv").t) == 150


class StopAtStep:
    """A sink that ends the run at its ``steps``-th step."""

    def __init__(self, loop: LiveLoop, steps: int):
        self.loop, self.steps, self.seen = loop, steps, 0

    def put_robot(self, state: RobotState) -> None: ...

    def put_body(self, state: BodyState) -> None: ...

    def put_assessment(self, assessment) -> None:
        self.seen += 1
        if self.seen == self.steps:
            self.loop.stop()


def test_a_sleeping_loop_writes_a_backlog_while_it_waits_and_then_sleeps(tmp_path):
    """The first step takes 600 waiting tracker samples (3000 part rows) and writes STEP_ROWS of
    them; the loop (sleeping in ``select``, its tick a minute) writes the rest while it waits for
    its next input, with no step in between; a sample then wakes it for its second step."""
    config = fleet_config(CellConfig())
    recorder = fleet_recorder(tmp_path, config)
    loop = LiveLoop(config, sinks=[recorder], tick_s=60.0, drain=recorder.drain)
    stopper = StopAtStep(loop, 2)
    loop.add_sink(stopper)
    for i in range(600):
        loop.put(("body", tracker_sample(1.0 + 0.0005 * i)))
    parts = 600 * len(ARM_PARTS)
    run = threading.Thread(target=loop.run, args=(120.0,))
    run.start()
    try:
        assert wait_for(lambda: recorder.counts["body"] == parts, 60.0, 0.01), recorder.counts
        assert loop.stats.steps == 1 and recorder.queued in (0, 1)  # no step wrote them (the assessment: held 20 ms)
        loop.put(("body", tracker_sample(2.0)))
        run.join(60.0)
        assert not run.is_alive() and loop.stats.steps == 2
    finally:
        loop.stop()
        loop.put(("body", tracker_sample(3.0)))  # wakes it, should it still wait
        run.join(60.0)
    recorder.close()
    loop.close()
    assert recorder.counts == {"robot": 0, "body": parts + len(ARM_PARTS), "assessment": 2} and recorder.dropped == 0
