"""Capsule body parts drawn as capsules, turned by the part's orientation: in one frame, in a
recording's playback (slerped between samples) and live in headless Chromium."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from coboguider.config import CellConfig
from coboguider.core.state import Assessment, BodyState, RobotState
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
from coboguider.monitor import Monitor
from coboguider.recording import assessment_block, assessment_header, read_recording
from coboguider.viewer.live_view import LiveViewer
from coboguider.viewer.playback import recording_config, recording_frames
from coboguider.viewer.scene import CellScene

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
Q0 = np.array([0.0, -1.2, 1.5, -0.3, 1.57, 0.0])
FOREARM = "coboguider/bodies/forearm"


def _parts(t: float, turn: Rotation) -> dict[str, BodyState]:
    """The default parts far from the robot, the forearm capsule turned by ``turn``."""
    return {
        "hand": BodyState("hand", t, np.array([1.4, -0.3, 0.6]), np.zeros(3)),
        "forearm": BodyState("forearm", t, np.array([1.2, -0.3, 0.6]), np.zeros(3), turn.as_quat()),
    }


def _step(monitor: Monitor, t: float, turn: Rotation) -> tuple[dict[str, BodyState], Assessment]:
    parts = _parts(t, turn)
    return parts, monitor.step(RobotState(t, Q0, np.zeros(6)), parts, t)


def test_a_capsule_is_drawn_turned_by_its_orientation_and_hidden_without_one():
    config = CellConfig()
    scene = CellScene(config)
    turn = Rotation.from_euler("xyz", [0.3, -0.8, 1.1])
    parts, a = _step(Monitor(config), 0.0, turn)
    positions = {n: b.position for n, b in parts.items()}
    props = scene.frame(Q0, positions, a, {n: b.orientation for n, b in parts.items() if b.orientation is not None})
    pose = props[(FOREARM, "transform")]
    np.testing.assert_allclose(pose[:3, :3], turn.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(pose[:3, 3], parts["forearm"].position)
    assert props[(FOREARM, "visible")] is True
    hand = props[("coboguider/bodies/hand", "transform")]
    assert np.array_equal(hand[:3, :3], np.eye(3))  # a sphere is not turned
    hidden = scene.frame(Q0, positions, a)  # the orientation unknown: the capsule is not drawn
    assert hidden[(FOREARM, "visible")] is False and (FOREARM, "transform") not in hidden
    assert hidden[("coboguider/bodies/hand", "visible")] is True


def test_the_witness_rod_starts_at_the_capsule_end_the_link_faces():
    """A capsule along z pointing at the robot from above: the deciding pair's rod starts at the
    segment's lower end and spans the distance plus the radius."""
    config = CellConfig()
    scene = CellScene(config)
    monitor = Monitor(config)
    forearm = config.bodies[1]
    centre = np.array([0.0, -0.3, 1.8])  # above the arm at Q0: the capsule's lower end faces it
    parts = {
        "hand": BodyState("hand", 0.0, np.array([1.6, 1.6, 0.6]), np.zeros(3)),
        "forearm": BodyState("forearm", 0.0, centre, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])),
    }
    a = monitor.step(RobotState(0.0, Q0, np.zeros(6)), parts, 0.0)
    assert a.inputs_ok and a.body == "forearm" and a.direction[2] > 0.5
    props = scene.frame(Q0, {n: b.position for n, b in parts.items()}, a, {"forearm": parts["forearm"].orientation})
    rod = props[("coboguider/witness", "transform")]
    lower_end = centre - [0.0, 0.0, forearm.length_m / 2]
    length = props[("coboguider/witness/length", "scale")][1]
    assert length == pytest.approx(a.distance + forearm.radius_m)
    np.testing.assert_allclose(rod[:3, 3] + rod[:3, 1] * length, lower_end, atol=1e-9)  # the rod ends there


def _capsule_recording(folder: Path, turns: Rotation, rate_hz: float = 50.0) -> Path:
    """A recording by the real Monitor: the parts far from the robot, the forearm turning."""
    folder.mkdir()
    monitor = Monitor(CellConfig())
    with (
        RobotTraceWriter(folder / "robot.csv") as robot,
        BodyTraceWriter(folder / "bodies.csv") as bodies,
        (folder / "assessment.csv").open("w") as f,
    ):
        f.write(",".join(assessment_header(monitor.body_names, monitor.link_names, monitor.worker_names)) + "\n")
        for i in range(len(turns)):
            t = i / rate_hz
            robot.write(t, Q0, np.zeros(6))
            parts, a = _step(monitor, t, turns[i])
            for part in parts.values():
                bodies.write_state(part)
            f.write(assessment_block([a]))
    return folder


def test_playback_turns_a_capsule_by_its_slerped_orientation(tmp_path):
    turns = Rotation.from_euler("z", np.linspace(0.0, 1.5, 40)[:, None]) * Rotation.from_euler("y", 0.7)
    recording = read_recording(_capsule_recording(tmp_path / "rec", turns))
    config = recording_config(recording, CellConfig())
    assert [b.shape for b in config.bodies] == ["sphere", "capsule"]
    scene = CellScene(config)
    times = np.linspace(0.0, 39 / 50.0, 97)
    frames = recording_frames(recording, scene, times)
    expected = Slerp(np.arange(40) / 50.0, turns)(times).as_matrix()
    for props, rotation in zip(frames, expected):
        np.testing.assert_allclose(props[(FOREARM, "transform")][:3, :3], rotation, atol=1e-9)
    assert not np.allclose(expected[0], expected[-1], atol=0.1)  # it did turn


def test_playback_of_a_capsule_without_recorded_orientations_draws_a_sphere(tmp_path):
    folder = _capsule_recording(tmp_path / "rec", Rotation.identity(5))
    text = (folder / "bodies.csv").read_text().splitlines()
    (folder / "bodies.csv").write_text("\n".join(",".join(row.split(",")[:8]) for row in text) + "\n")
    config = recording_config(read_recording(folder), CellConfig())
    assert [(b.name, b.shape) for b in config.bodies] == [("hand", "sphere"), ("forearm", "sphere")]


def test_live_view_draws_the_capsule_turned():
    pytest.importorskip("playwright")
    from playwright.sync_api import sync_playwright

    config = CellConfig()
    monitor = Monitor(config)
    viewer = LiveViewer(config, port=7331)
    url = viewer.start()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.goto(url, timeout=120_000)
            node = "viewer.scene_tree.find(['meshcat','coboguider','bodies','forearm']).object"
            for turn in (Rotation.from_euler("x", 0.9), Rotation.from_euler("yz", [-0.4, 2.0])):
                parts, a = _step(monitor, time.monotonic(), turn)
                want = turn.as_quat().ravel()
                deadline = time.monotonic() + 90.0
                got = None
                while time.monotonic() < deadline:
                    # the part samples themselves, with their orientations; published again each poll
                    # as the live loop does every step (a frame the viewer folds into a newer one is
                    # not lost for good)
                    viewer.publish(Q0, parts, a)
                    got = page.evaluate(
                        f"(() => {{ try {{ const o = {node}; return o.visible ? "
                        "[o.quaternion.x, o.quaternion.y, o.quaternion.z, o.quaternion.w] : null; }"
                        " catch (e) { return null; } })()"
                    )
                    if (
                        got is not None
                        and min(np.abs(np.subtract(got, want)).max(), np.abs(np.add(got, want)).max()) < 1e-6
                    ):
                        break
                    time.sleep(0.2)
                assert (
                    got is not None
                    and min(np.abs(np.subtract(got, want)).max(), np.abs(np.add(got, want)).max()) < 1e-6
                ), (got, want)
            browser.close()
    finally:
        viewer.close()
