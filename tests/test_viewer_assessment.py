"""The viewer shows what the monitor decided, never its own recomputation: each pair's PSD and level
from the assessment (live) or the recording's ``assessment.csv`` (playback), and each worker's own
level in the HUD. Checked in real headless Chromium (Debian ``chromium`` driven by Playwright).

The cell is in ``psd_mode = "iso"`` with the robot at rest: each pair's ``S_p`` is about 0.75 m
(ISO 13855's K = 1.6 m/s over the stopping time), three times the constant ``psd_m`` (0.25 m).
Ana's hand is 0.13 m from the forearm (STOP, the deciding pair); Ben's is about 0.3 m from it:
inside its ``S_p`` (the monitor: STOP), outside ``psd_m`` (a recomputation from ``psd_m``: WARN).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path

import numpy as np
import pytest
from test_viewer import (
    _ONLY,
    _RESTORE,
    ARTIFACTS,
    VIEWPORT,
    _browser,
    _closest_level,
    _colour_near,
    _field_tint,
    _hand_pixel,
    _rendered,
    _wait_for,
    _wait_for_scene,
)

from coboguider.config import BodyPart, CellConfig, Worker
from coboguider.core.state import Assessment, BodyState, Level, RobotState
from coboguider.monitor import Monitor
from coboguider.recording import Recorder, read_recording
from coboguider.viewer.hud import hud_state
from coboguider.viewer.live_view import LiveViewer
from coboguider.viewer.playback import export_html, recording_config, recording_frames
from coboguider.viewer.scene import CellScene

Q0 = np.array([0.0, -1.2, 1.5, -0.3, 1.57, 0.0])
RATE_HZ = 50.0
STEPS = 110
"""2.2 s: both far (the start-up STOP released), both near (0.6-1.4 s), Ana near and Ben far."""
ANA, BEN = np.array([-0.5, -0.2, 0.9]), np.array([-1.0, 0.3, 0.6])
ANA_FAR, BEN_FAR = np.array([-1.6, -0.2, 1.6]), np.array([-1.8, 0.6, 0.6])
OTHER_LINK = "wrist_1_link"
"""A link that is not the deciding pair's, within both hands' S_p and outside both hands' psd_m."""

_base = CellConfig(
    bodies=(
        BodyPart("ana_hand", 0.05, mocap_id=0, tracker="ana", worker="ana"),
        BodyPart("ben_hand", 0.05, mocap_id=1, tracker="ben", worker="ben"),
    ),
    workers=(Worker("ana"), Worker("ben")),
)
ISO_CELL = dataclasses.replace(_base, safety=dataclasses.replace(_base.safety, psd_mode="iso"))


def _where(i: int) -> tuple[np.ndarray, np.ndarray]:
    t = i / RATE_HZ
    return (ANA_FAR, BEN_FAR) if t < 0.6 else (ANA, BEN) if t < 1.4 else (ANA, BEN_FAR)


def _parts(t: float, ana: np.ndarray, ben: np.ndarray) -> dict[str, BodyState]:
    return {
        "ana_hand": BodyState("ana_hand", t, ana, np.zeros(3)),
        "ben_hand": BodyState("ben_hand", t, ben, np.zeros(3)),
    }


def _step(monitor: Monitor, i: int) -> tuple[dict[str, BodyState], Assessment]:
    t = i / RATE_HZ
    parts = _parts(t, *_where(i))
    return parts, monitor.step(RobotState(t, Q0, np.zeros(6)), parts, t)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """The real Monitor's steps, written by the live recorder (session.json with the pairs)."""
    folder = tmp_path_factory.mktemp("iso") / "session"
    monitor = Monitor(ISO_CELL)
    recorder = Recorder(folder, monitor.body_names, monitor.link_names, monitor.worker_names, {})
    for i in range(STEPS):
        parts, a = _step(monitor, i)
        recorder.put_robot(RobotState(a.t, Q0, np.zeros(6)))
        for part in parts.values():
            recorder.put_body(part)
        recorder.put_assessment(a)
    recorder.close()
    return folder


def _constant_psd_level(a: Assessment, scene: CellScene, body: str, link: str | None = None) -> Level:
    """What a viewer recomputing from the constant ``psd_m`` would show for a body part (or a link)."""
    d, d_ha = np.asarray(a.distances), np.asarray(a.d_ha_all)
    psd = scene.config.safety.psd_m
    if link is None:
        i = a.body_names.index(body)
        d, d_ha = d[i], d_ha[i]
    else:
        j = a.link_names.index(link)
        d, d_ha = d[:, j], d_ha[:, j]
    return Level.STOP if (d < psd).any() else Level.WARN if (d < d_ha).any() else Level.CLEAR


def _shown(props: dict, node: str) -> Level | None:
    shown = [lv for lv in Level if props.get((f"coboguider/{node}/{lv.name.lower()}", "visible"))]
    assert len(shown) <= 1, shown
    return shown[0] if shown else None


def test_the_scene_shows_the_assessments_levels_not_a_constant_psds(recording):
    table = read_recording(recording).assessments
    assert table.d_ps_all is not None and table.worker_names == ("ana", "ben")
    scene = CellScene(ISO_CELL)
    a = table.assessment(int(1.0 * RATE_HZ))
    assert (a.level, a.body, a.link) == (Level.STOP, "ana_hand", "forearm_link")
    ben = a.body_names.index("ben_hand")
    assert a.d_ps_all is not None and (a.d_ps_all > 2 * ISO_CELL.safety.psd_m).all()  # each pair's S_p
    assert (a.distances[ben] < a.d_ps_all[ben]).any()  # Ben inside some pair's PSD: STOP, as the monitor says
    assert _constant_psd_level(a, scene, "ben_hand") == Level.WARN  # what recomputing from psd_m gives
    assert _constant_psd_level(a, scene, "", OTHER_LINK) == Level.WARN
    props = scene.frame(Q0, {"ana_hand": ANA, "ben_hand": BEN}, a)
    assert _shown(props, "bodies/ben_hand") == Level.STOP and _shown(props, "bodies/ana_hand") == Level.STOP
    assert _shown(props, f"fields/{OTHER_LINK}") == Level.STOP
    assert [(w.name, w.level) for w in a.workers] == [("ana", Level.STOP), ("ben", Level.STOP)]
    later = table.assessment(STEPS - 1)  # Ben far: his own level released, Ana's still STOP
    assert [(w.name, w.level) for w in later.workers] == [("ana", Level.STOP), ("ben", Level.CLEAR)]
    assert hud_state(later, 0.0)["workers"] == [["ana", "STOP"], ["ben", "CLEAR"]]
    bad = dataclasses.replace(later, inputs_ok=False)
    assert hud_state(bad, 0.0)["workers"] == [["ana", "STOP"], ["ben", "STOP"]]


def test_a_recording_without_per_pair_psds_falls_back_to_psd_m_and_says_so(recording, tmp_path, caplog):
    """Made before the d_ps_<body>_<link>_m columns: the constant psd_m (exact in "constant" mode)."""
    old = tmp_path / "old"
    old.mkdir()
    for name in ("robot.csv", "bodies.csv"):
        (old / name).write_bytes((recording / name).read_bytes())
    lines = (recording / "assessment.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [k for k, c in enumerate(header) if not (c.startswith("d_ps_") and c != "d_ps_m")]
    assert len(header) - len(keep) == 14
    (old / "assessment.csv").write_text("\n".join(",".join(line.split(",")[k] for k in keep) for line in lines) + "\n")
    rec = read_recording(old)
    assert rec.assessments.d_ps_all is None
    scene = CellScene(recording_config(rec, ISO_CELL))
    times = np.array([1.0])
    with caplog.at_level(logging.WARNING, logger="coboguider.viewer.playback"):
        (props,) = recording_frames(rec, scene, times)
    assert "no d_ps_<body>_<link>_m columns" in caplog.text and "psd_m (0.250 m)" in caplog.text
    assert _shown(props, "bodies/ben_hand") == Level.WARN


# --------------------------------------------------------------------------- in Chromium

_WORKERS = """() => Array.from(document.querySelectorAll('#cg-workers .cg-worker'))
  .map(e => [e.dataset.worker, e.dataset.level, e.textContent])"""


_ZOOM = """(zoom) => { viewer.camera.zoom = zoom; viewer.camera.updateProjectionMatrix(); viewer.set_dirty(); }"""
"""Zoom the page's camera (1: as the viewer opens; below 1: a wider view)."""


def _body_level(page, name: str, png: Path, zoom: float = 1.0) -> Level:
    """The level whose colour body part ``name`` has on screen, the bodies alone on white (no
    translucent shell over it), the camera zoomed by ``zoom`` (a far part is off the default view)."""
    _wait_for_body(page, name)
    page.evaluate(_ONLY, ["bodies", name])
    page.evaluate(_ZOOM, zoom)
    time.sleep(1.0)
    _rendered(page)
    page.screenshot(path=str(png))
    level = _closest_level(_colour_near(png, _hand_pixel(page, name)))
    page.evaluate(_ZOOM, 1.0)
    page.evaluate(_RESTORE)
    return level


def _wait_for_body(page, name: str, timeout_s: float = 180.0) -> None:
    """Wait until body part ``name`` is in the page's scene (a live page gets it after the meshes)."""
    drawn = f"""(() => {{ const b = viewer.scene_tree.find(["meshcat", "coboguider"]).children["bodies"];
      const n = b && b.children[{json.dumps(name)}]; return !!(n && n.children["stop"]); }})()"""
    assert _wait_for(page, drawn, timeout_s), f"body part {name} not in the scene"


def _workers_shown(page, want: list[list[str]], timeout_s: float = 180.0) -> list:
    """The HUD's worker rows once they are ``want`` ([name, level] each), or as they are at the deadline."""
    text = json.dumps(json.dumps(want, separators=(",", ":")))  # as JSON.stringify writes it, quoted for JS
    script = f"JSON.stringify(({_WORKERS})().map(w => [w[0], w[1]])) === {text}"
    _wait_for(page, script, timeout_s)
    return page.evaluate(_WORKERS)


def test_the_exported_page_shows_the_recorded_levels_and_each_workers(recording, tmp_path):
    pytest.importorskip("playwright")
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    out = export_html(recording, tmp_path / "iso.html", config=ISO_CELL)
    t0 = float(read_recording(recording).assessments.t[0])
    with sync_playwright() as p:
        browser = _browser(p)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(out.path.as_uri(), timeout=300_000)  # a 15 MB page on a busy machine
        _wait_for_scene(page, 5000)
        page.evaluate(f"coboguider.seek({1.0 - t0})")  # both hands near
        near = _workers_shown(page, [["ana", "STOP"], ["ben", "STOP"]])
        page.screenshot(path=str(ARTIFACTS / "iso_export_near.png"))
        ben_near = _body_level(page, "ben_hand", ARTIFACTS / "iso_export_near_ben.png")
        tint = _field_tint(page, OTHER_LINK, ARTIFACTS / "iso_export_near_field.png")
        page.evaluate(_RESTORE)
        page.evaluate(f"coboguider.seek({2.1 - t0})")  # Ben gone: his level released
        apart = _workers_shown(page, [["ana", "STOP"], ["ben", "CLEAR"]])
        page.screenshot(path=str(ARTIFACTS / "iso_export_apart.png"))
        ben_apart = _body_level(page, "ben_hand", ARTIFACTS / "iso_export_apart_ben.png", zoom=0.4)
        browser.close()
    assert [w[:2] for w in near] == [["ana", "STOP"], ["ben", "STOP"]], near
    assert near[0][2] == "ana STOP" and near[1][2] == "ben STOP"
    assert ben_near == Level.STOP  # the monitor's; recomputing from psd_m gives WARN
    assert tint == Level.STOP
    assert [w[:2] for w in apart] == [["ana", "STOP"], ["ben", "CLEAR"]], apart
    assert ben_apart == Level.CLEAR


def test_the_live_view_shows_the_monitors_levels_and_each_workers():
    pytest.importorskip("playwright")
    from playwright.sync_api import sync_playwright

    monitor = Monitor(ISO_CELL)
    viewer = LiveViewer(ISO_CELL, port=7341)
    url = viewer.start()
    try:
        with sync_playwright() as p:
            browser = _browser(p)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url, timeout=120_000)
            _wait_for_scene(page, 5000)
            _wait_for_body(page, "ben_hand")
            for i in range(int(1.0 * RATE_HZ)):  # far, then both near
                parts, a = _step(monitor, i)
                viewer.publish(Q0, parts, a)
            assert a.level == Level.STOP and a.body == "ana_hand"
            near = _workers_shown(page, [["ana", "STOP"], ["ben", "STOP"]])
            ben_near = _body_level(page, "ben_hand", ARTIFACTS / "iso_live_near_ben.png")
            for i in range(int(1.0 * RATE_HZ), STEPS):  # Ben leaves
                parts, a = _step(monitor, i)
                viewer.publish(Q0, parts, a)
            apart = _workers_shown(page, [["ana", "STOP"], ["ben", "CLEAR"]])
            browser.close()
    finally:
        viewer.close()
    assert [w[:2] for w in near] == [["ana", "STOP"], ["ben", "STOP"]], near
    assert ben_near == Level.STOP
    assert [w[:2] for w in apart] == [["ana", "STOP"], ["ben", "CLEAR"]], apart
