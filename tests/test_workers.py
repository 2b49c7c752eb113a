"""Several workers: each worker's level comes from its own parts, each bracelet says its own
worker's level (real drivers on two emulated bracelets on ptys), and a part with no bracelet (a
head) still stops the robot."""

import threading
import time

import numpy as np
import pytest

from coboguider.config import BodyPart, CellConfig, ConfigError, Worker
from coboguider.core.state import BodyState, Level, RobotState
from coboguider.emulators.recyglide import RecyGlideEmulator
from coboguider.io.haptic import RecyGlide
from coboguider.live.loop import LiveLoop
from coboguider.monitor import Monitor

Q = np.array([0.0, -0.6, 0.9, -1.8, -1.57, 0.0])
DT = 0.002
DEADLINE_S = 10.0
"""How long a live test waits for a state that must come (a poll: a busy machine makes it slower, never red)."""
FAR = np.array([0.0, 1.2, 1.6])
"""A point about 1 m from every link at ``Q``."""


def two_workers(ana_port: str = "", ben_port: str = "") -> CellConfig:
    """Ana and Ben each wear a hand tracker and a bracelet; Carl's head has a tracker and no bracelet."""
    bodies = (
        BodyPart("ana_hand", 0.05, mocap_id=0, tracker="ana", worker="ana"),
        BodyPart("ben_hand", 0.05, mocap_id=1, tracker="ben", worker="ben"),
        BodyPart("carl_head", 0.12, mocap_id=2, tracker="carl", worker="carl"),
    )
    workers = (Worker("ana", ana_port), Worker("ben", ben_port), Worker("carl", ""))
    return CellConfig(bodies=bodies, workers=workers)


def point_at_distance(monitor: Monitor, radius_m: float, target_m: float) -> np.ndarray:
    """A centre straight above the arm's nearest link whose sphere of ``radius_m`` is ``target_m`` from it."""
    from coboguider.kinematics.distances import WholeArmQuery

    query = WholeArmQuery(monitor.config.robot, (radius_m,))
    lo, hi, base = 0.0, 1.5, np.array([0.0, 0.0, 0.0])
    for _ in range(60):
        mid = (lo + hi) / 2
        d = query.compute(Q, np.zeros(6), (base + (0.0, 0.0, mid))[None]).distance.min()
        lo, hi = (mid, hi) if d < target_m else (lo, mid)
    return base + (0.0, 0.0, lo)


def scene(t: float, ana, ben, carl, ana_velocity=(0.0, 0.0, 0.0)) -> dict[str, BodyState]:
    zero = np.zeros(3)
    return {
        "ana_hand": BodyState("ana_hand", t, np.asarray(ana), np.asarray(ana_velocity, dtype=float)),
        "ben_hand": BodyState("ben_hand", t, np.asarray(ben), zero),
        "carl_head": BodyState("carl_head", t, np.asarray(carl), zero),
    }


def settle(monitor: Monitor, steps: int, **where) -> object:
    a = None
    for i in range(steps):
        t = i * DT
        a = monitor.step(RobotState(t, Q, np.zeros(6)), scene(t, **where), t)
    return a


def test_each_worker_gets_the_level_of_its_own_parts():
    monitor = Monitor(two_workers())
    warn = point_at_distance(monitor, 0.05, 0.33)  # outside the PSD (0.25 m), inside a moving hand's HPF
    a = settle(monitor, 300, ana=warn, ben=FAR + (0.3, 0.0, 0.0), carl=FAR, ana_velocity=(0.0, 0.0, -0.5))
    levels = {w.name: w.level for w in a.workers}
    assert a.level == Level.WARN and a.body == "ana_hand"
    assert levels == {"ana": Level.WARN, "ben": Level.CLEAR, "carl": Level.CLEAR}
    ana = a.workers[0]
    assert ana.body == "ana_hand" and 0.0 < ana.intensity < 1.0


def test_a_head_alone_inside_a_psd_stops_the_robot():
    monitor = Monitor(two_workers())
    head = point_at_distance(monitor, 0.12, 0.10)
    a = settle(monitor, 300, ana=FAR + (0.3, 0.0, 0.0), ben=FAR + (-0.3, 0.0, 0.0), carl=head)
    levels = {w.name: w.level for w in a.workers}
    assert a.level == Level.STOP and a.body == "carl_head"
    assert levels == {"ana": Level.CLEAR, "ben": Level.CLEAR, "carl": Level.STOP}


def test_bad_input_stops_every_worker():
    monitor = Monitor(two_workers())
    t = 0.0
    bodies = scene(t, ana=FAR, ben=FAR, carl=FAR)
    del bodies["ben_hand"]
    a = monitor.step(RobotState(t, Q, np.zeros(6)), bodies, t)
    assert a.level == Level.STOP and {w.level for w in a.workers} == {Level.STOP}


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(workers=(Worker("ana", "/dev/a"), Worker("ben", "/dev/a"), Worker("carl", ""))), "share one bracelet"),
        (dict(workers=(Worker("ana"), Worker("ben", "/dev/b"))), "no [[worker]] named 'carl'"),
        (
            dict(workers=(Worker("ana", "/dev/a"), Worker("ben", "/dev/b"), Worker("carl", ""), Worker("dan", ""))),
            "no body part names it",
        ),
    ],
)
def test_the_configuration_refuses_inconsistent_workers(change, message):
    import dataclasses

    from coboguider.config import validate

    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        validate(dataclasses.replace(two_workers(), **change))


def test_each_bracelet_renders_its_own_workers_cue(tmp_path):
    """The live loop with two real bracelet drivers on two emulated bracelets: Ana's says WARN,
    Ben's is off; then Carl's head (no bracelet) inside a PSD: the robot's level is STOP while
    both bracelets stay off."""
    ana_device, ben_device = RecyGlideEmulator(tmp_path / "ana"), RecyGlideEmulator(tmp_path / "ben")
    ana_device.start()
    ben_device.start()
    config = two_workers(str(tmp_path / "ana"), str(tmp_path / "ben"))
    drivers = {"ana": RecyGlide(str(tmp_path / "ana")), "ben": RecyGlide(str(tmp_path / "ben"))}
    loop = LiveLoop(config, bracelets=drivers)
    warn = point_at_distance(loop.monitor, 0.05, 0.33)
    head_in_psd = point_at_distance(loop.monitor, 0.12, 0.10)
    where = {"ana": warn, "ben": FAR + (0.3, 0.0, 0.0), "carl": FAR}
    stop = threading.Event()

    def feed():  # the robot and the three trackers at 200 Hz, stamped on the loop's clock
        while not stop.is_set():
            t = time.monotonic()
            loop.put(("robot", RobotState(t, Q, np.zeros(6))))
            for name, position in list(where.items()):
                velocity = (0.0, 0.0, -0.5) if name == "ana" else (0.0, 0.0, 0.0)
                loop.put(("body", BodyState(name, t, np.asarray(position), np.asarray(velocity))))
            time.sleep(0.005)

    threads = [threading.Thread(target=feed, daemon=True), threading.Thread(target=loop.run, daemon=True)]
    try:
        for thread in threads:
            thread.start()

        def until(condition) -> bool:
            end = time.monotonic() + DEADLINE_S
            while time.monotonic() < end:
                if condition():
                    return True
                time.sleep(0.01)
            return False

        assert until(
            lambda: (
                ana_device.state.mode == "CUE"
                and ben_device.state.mode == "OFF"
                and loop.last is not None
                and loop.last.level == Level.WARN
            )
        ), (loop.last, ana_device.state)
        assert ana_device.state.left > 0.0 or ana_device.state.right > 0.0
        where["carl"] = head_in_psd
        assert until(
            lambda: loop.last is not None and loop.last.level == Level.STOP and loop.last.body == "carl_head"
        ), loop.last
        where["ana"] = FAR + (-0.3, 0.0, 0.0)
        assert until(
            lambda: (
                ana_device.state.mode == "OFF"
                and ben_device.state.mode == "OFF"
                and loop.last is not None
                and loop.last.level == Level.STOP
                and loop.last.body == "carl_head"
            )
        ), (loop.last, ana_device.state)
    finally:
        stop.set()
        loop.stop()
        for thread in threads:
            thread.join(5.0)
        for driver in drivers.values():
            driver.close()
        loop.close()
        ana_device.stop()
        ben_device.stop()


def test_a_recording_of_three_workers_replays_as_the_live_monitor_assessed_it(tmp_path):
    """The recorded part samples of three workers (the real trace writers) replay with the live
    monitor's level at every sample: Ana's hand passes through her HPF, then Carl's head alone
    goes inside a PSD."""
    from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
    from coboguider.offline.replay import replay
    from coboguider.recording import read_assessments

    config = two_workers()
    monitor = Monitor(config)
    warn = point_at_distance(monitor, 0.05, 0.33)
    head = point_at_distance(monitor, 0.12, 0.10)
    rate, n = 100.0, 300
    live = []
    with RobotTraceWriter(tmp_path / "robot.csv") as robot, BodyTraceWriter(tmp_path / "bodies.csv") as bodies:
        for i in range(n):
            t = i / rate
            ana = warn if 80 <= i < 150 else FAR + (0.3, 0.0, 0.0)
            carl = head if i >= 220 else FAR
            where = scene(t, ana=ana, ben=FAR + (-0.3, 0.0, 0.0), carl=carl, ana_velocity=(0.0, 0.0, -0.5))
            robot.write(t, Q, np.zeros(6))
            for state in where.values():
                bodies.write_state(state)
            live.append(monitor.step(RobotState(t, Q, np.zeros(6)), where, t))
    replay(tmp_path / "robot.csv", tmp_path / "bodies.csv", config, tmp_path / "out", baseline=False)
    table = read_assessments(tmp_path / "out" / "assessment.csv")
    assert table.body_names == ("ana_hand", "ben_hand", "carl_head")
    assert [Level(v) for v in table.level] == [a.level for a in live]
    # each worker's own level, a column per worker: the live monitor's, step by step
    assert table.worker_names == ("ana", "ben", "carl")
    assert table.worker_level.tolist() == [[int(w.level) for w in a.workers] for a in live]
    assert {Level(v) for v in table.worker_level[:, 0]} == {Level.STOP, Level.WARN, Level.CLEAR}
    assert (table.worker_level[:, 1] != table.level).any()  # ben's is not the robot's
    assert {a.level for a in live} == {Level.STOP, Level.WARN, Level.CLEAR}
    assert live[-1].body == "carl_head" and live[-1].level == Level.STOP
