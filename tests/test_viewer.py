"""Viewer tests: scene geometry, live viewer and exported page in real headless
Chromium (Debian ``chromium`` driven by Playwright). Screenshots go to ``test-artifacts/``.

What a person sees is checked on the pixels: the robot alone (everything else hidden, white
background) spans >= 40 % of the 3D view's height; the threatening link's fields alone are
tinted with the level's colour; the HUD's text names the level and a reason category."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from support import HAND_CELL

from coboguider.core.reasons import Reason
from coboguider.core.state import BodyState, Level, RobotState
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
from coboguider.monitor import Monitor
from coboguider.recording import assessment_block, assessment_header, read_assessments
from coboguider.viewer import LEVEL_RGB
from coboguider.viewer.hud import hud_state
from coboguider.viewer.live_view import LiveViewer
from coboguider.viewer.playback import export_html
from coboguider.viewer.scene import CellScene
from coboguider.viewer.shells import capsule_deviation_m, convex_mesh, fit_capsule, inflated_hull, link_fields

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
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
VIEWPORT = {"width": 1280, "height": 720}


# --------------------------------------------------------------------------- fixture recording


def make_recording(directory: Path, duration_s: float = 3.5, rate_hz: float = 50.0) -> Path:
    """A small recording: the real Monitor over a slow joint motion and a hand that approaches
    the forearm (rests 0.5 s, then x from -1.4 m to -0.25 m and back at y = 0.3, z = 0.6; ``base``) — CLEAR, WARN,
    STOP, CLEAR."""
    directory.mkdir(parents=True, exist_ok=True)
    config = HAND_CELL
    monitor = Monitor(config)
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    still = 0.5  # hand at rest first: the monitor releases its start-up STOP
    half = (duration_s - still) / 2
    x = np.where(t < still, 1.4, 0.25 + 1.15 * np.abs(t - still - half) / half)
    vx = np.where(t < still, 0.0, np.where(t < still + half, -1.15 / half, 1.15 / half))
    with (
        RobotTraceWriter(directory / "robot.csv") as robot,
        BodyTraceWriter(directory / "bodies.csv") as bodies,
        (directory / "assessment.csv").open("w", newline="") as f,
    ):
        f.write(",".join(assessment_header(("hand",), monitor.link_names, monitor.worker_names)) + "\n")
        for i, ti in enumerate(t):
            q = Q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3]) * math.sin(ti)
            qd = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3]) * math.cos(ti)
            hand = np.array([-x[i], 0.3, 0.6])
            v = np.array([-vx[i], 0.0, 0.0])
            robot.write(ti, q, qd)
            bodies.write("hand", ti, hand, v)
            a = monitor.step(RobotState(ti, q, qd), {"hand": BodyState("hand", ti, hand, v)}, ti)
            f.write(assessment_block([a]))
    return directory


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    return make_recording(tmp_path_factory.mktemp("rec") / "session")


# --------------------------------------------------------------------------- geometry


def test_shells_contain_the_true_fields_within_their_stated_deviation():
    rng = np.random.default_rng(1)
    field = next(f for f in link_fields(HAND_CELL) if f.name == "forearm_link")
    hull_v, _ = convex_mesh(field.hull_points)
    from scipy.spatial import ConvexHull, Delaunay

    # points exactly at psd_m from the hull (vertex + psd_m * random unit vector, kept if the
    # hull's nearest point is that vertex's neighbourhood): must be inside the drawn PSD shell
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    psd = HAND_CELL.safety.psd_m
    probe = hull_v[rng.integers(len(hull_v), size=2000)] + psd * u
    assert Delaunay(field.psd_vertices).find_simplex(probe).min() >= 0
    # every drawn vertex lies within psd + deviation of the hull
    eq = ConvexHull(field.hull_points).equations
    outside = (field.psd_vertices @ eq[:, :3].T + eq[:, 3]).max(axis=1)
    assert outside.max() <= psd + field.psd_deviation_m + 1e-9
    assert field.psd_deviation_m < 0.01
    # the capsule contains the hull and deviates by what it says
    cap = field.capsule
    seg = cap.b - cap.a
    s = np.clip(((field.hull_points - cap.a) @ seg) / (seg @ seg), 0, 1)
    assert np.linalg.norm(field.hull_points - (cap.a + s[:, None] * seg), axis=1).max() <= cap.radius_m + 1e-9
    assert 0 < field.capsule_deviation_m < 0.08


def test_capsule_of_a_rod_fits_it_tightly():
    rng = np.random.default_rng(2)
    axis_t = rng.uniform(-0.5, 0.5, 400)
    angle = rng.uniform(0, 2 * np.pi, 400)
    rod = np.column_stack([0.05 * np.cos(angle), 0.05 * np.sin(angle), axis_t])
    cap = fit_capsule(rod)
    assert cap.radius_m == pytest.approx(0.05, abs=0.006)  # axis tilt of a sampled rod
    seg = cap.b - cap.a
    s = np.clip(((rod - cap.a) @ seg) / (seg @ seg), 0, 1)
    assert np.linalg.norm(rod - (cap.a + s[:, None] * seg), axis=1).max() <= cap.radius_m + 1e-9
    assert 1.0 <= cap.length_m + 2 * cap.radius_m <= 1.1
    assert capsule_deviation_m(cap, rod) == pytest.approx(0.05, abs=0.01)  # the rounded ends


def test_inflated_hull_of_a_cube_is_close_to_the_rounded_cube():
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    v, faces, dev = inflated_hull(cube, 0.5)
    dist = np.linalg.norm(np.maximum(np.abs(v) - 1, 0), axis=1)  # distance to the cube
    assert dist.min() >= 0.5 - 1e-9 and dist.max() <= 0.5 + dev + 1e-9
    assert faces.shape[1] == 3


APPROACH_M_S = -0.5
"""Hand velocity along x in the WARN states: approaching the arm, so that d_ha > PSD."""


def _far_assessment(monitor: Monitor, k: int, x: float = 1.4, vx: float = 0.0):
    """Step ``monitor`` with the robot still at Q0 and the hand at (x, -0.3, 0.6) moving at vx (m/s)."""
    hand = np.array([x, -0.3, 0.6])
    return hand, monitor.step(
        RobotState(k * 0.002, Q0, np.zeros(6)),
        {"hand": BodyState("hand", k * 0.002, hand, np.array([vx, 0.0, 0.0]))},
        k * 0.002,
    )


def _x_where(low: float, high: float) -> float:
    """An x (m) of the approaching hand where the nearest distance d satisfies low < d - d_ha < high."""
    monitor = Monitor(HAND_CELL)
    for x in np.arange(1.2, 0.2, -0.002):
        _, a = _far_assessment(monitor, 0, float(x), APPROACH_M_S)
        if a.inputs_ok and low < a.distance - a.d_ha < high and a.distance > a.d_ps + 0.03:
            return float(x)
    raise AssertionError("no such position")


def test_frame_draws_the_threatening_fields_and_stop_everywhere_on_bad_input(recording):
    table = read_assessments(recording / "assessment.csv")
    scene = CellScene(HAND_CELL)
    links = [f.name for f in scene.fields]
    for level in (Level.CLEAR, Level.WARN, Level.STOP):
        i = int(np.flatnonzero(table.level == level)[-1])
        a = table.assessment(i)
        props = scene.frame(Q0, {"hand": np.array([-1.0, 0.3, 0.6])}, a)
        colour = {Level.CLEAR: "clear", Level.WARN: "warn", Level.STOP: "stop"}[level]
        assert props[(f"coboguider/bodies/hand/{colour}", "visible")]
        assert props[(f"coboguider/fields/{a.link}/{colour}", "visible")]
        assert props[(f"coboguider/fields/{a.link}/{colour}/hpf", "visible")]
        inside = {lk for j, lk in enumerate(a.link_names) if (a.distances[:, j] < a.d_ha_all[:, j]).any()}
        for link in links:  # the others: drawn (PSD only) while the hand is inside their HPF
            shown = any(props[(f"coboguider/fields/{link}/{c}", "visible")] for c in ("clear", "warn", "stop"))
            assert shown == (link == a.link or link in inside), (level, link)
            if link != a.link:
                assert not any(
                    props[(f"coboguider/fields/{link}/{c}/hpf", "visible")] for c in ("clear", "warn", "stop")
                )
    bad = table.assessment(0)
    bad.inputs_ok = False
    props = scene.frame(Q0, {"hand": np.array([-1.0, 0.3, 0.6])}, bad)
    for link in links:  # every link's PSD shell in red, no HPF (d_ha unknown), a red body
        assert props[(f"coboguider/fields/{link}/stop", "visible")]
        assert not props[(f"coboguider/fields/{link}/stop/hpf", "visible")]
        assert not props[(f"coboguider/fields/{link}/clear", "visible")]
    assert props[("coboguider/bodies/hand/stop", "visible")] and not props[("coboguider/witness", "visible")]


def test_hud_carries_the_assessments_reason_with_the_label_of_its_kind():
    config = HAND_CELL
    monitor = Monitor(config)
    _, first = _far_assessment(monitor, 0)
    assert first.level == Level.STOP
    hud = hud_state(first, first.t)
    assert (hud["level"], hud["kind"], hud["reason"]) == ("STOP", "start-up", first.reason.text)
    stale = monitor.step(RobotState(0.0, Q0, np.zeros(6)), {}, 1.0)
    hud = hud_state(stale, 0.0)
    assert (hud["level"], hud["kind"], hud["t"], hud["d"]) == ("STOP", "stale", 1.0, None)
    # a reason text the viewer has never seen is shown as it is, labelled by its kind, never by its wording
    custom = hud_state(dataclasses.replace(first, reason=Reason("guard", "operator pressed the pause key")), 0.0)
    assert (custom["reason"], custom["kind"]) == ("operator pressed the pause key", "heartbeat guard")
    worded = Reason("bad_input", "hand inside forearm_link PSD, says a confused producer")
    assert hud_state(dataclasses.replace(first, reason=worded), 0.0)["kind"] == "bad input"
    old = Reason("unrecorded", "robot model check failed: DH offsets")  # read from a file made before kinds were
    assert hud_state(dataclasses.replace(first, reason=old), 0.0)["kind"] == "kind unrecorded"


def test_a_held_warn_says_it_is_held():
    monitor = Monitor(HAND_CELL)
    for k in range(200):  # far: the start-up STOP is released
        _far_assessment(monitor, k)
    for k in range(200, 210):
        _, a = _far_assessment(monitor, k, _x_where(-0.06, -0.03), APPROACH_M_S)
    assert a.level == Level.WARN and hud_state(a, 0.0)["kind"] == "proximity", a
    _, a = _far_assessment(monitor, 211, _x_where(0.004, 0.012), APPROACH_M_S)  # beyond d_ha, in the band
    assert a.level == Level.WARN and a.distance > a.d_ha
    assert hud_state(a, 0.0)["kind"] == "hysteresis hold" and a.reason.text.startswith("held WARN"), a.reason


# --------------------------------------------------------------------------- browser helpers


def _rendered(page) -> None:
    """Wait until the page has drawn two frames since now (the scene's render loop runs on animation
    frames): the fixed sleeps before each screenshot hold on an idle machine, a starved browser
    may not have drawn the change within them."""
    page.evaluate("() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))")


def _browser(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, args=FLAGS)


def _wait_for_scene(page, min_triangles: int, timeout_s: float = 90.0) -> float:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        if page.evaluate("typeof viewer !== 'undefined' && viewer.renderer.info.render.triangles") or 0:
            if page.evaluate("viewer.renderer.info.render.triangles") >= min_triangles and page.evaluate(_ROBOT_LOADED):
                return time.perf_counter() - t0
        time.sleep(0.2)
    raise AssertionError(f"scene not rendered within {timeout_s} s")


_ROBOT_LOADED = """() => { const r = viewer.scene_tree.find(['meshcat','coboguider','robot']);
  let n = 0; r.object.traverse(o => { if (o.isMesh) n++; }); return n >= 7; }"""

_FIELD_TRIANGLES = """() => { const f = viewer.scene_tree.find(['meshcat','coboguider','fields']).object;
  let t = 0; f.traverse(o => { if (o.isMesh) t += o.geometry.index.count / 3; }); return t; }"""

_ONLY = """(keep) => {
  for (const id of ["cg-hud", "cg-legend", "cg-timeline"]) {
    const e = document.getElementById(id); if (e) e.style.visibility = "hidden"; }
  document.querySelectorAll(".dg").forEach(e => e.style.visibility = "hidden");
  viewer.set_property(["Background"], "visible", false);
  viewer.set_property(["Axes"], "visible", false);
  const root = viewer.scene_tree.find(["meshcat", "coboguider"]);
  for (const name of Object.keys(root.children)) root.children[name].object.visible = false;
  let node = root;
  for (const name of keep) { node = node.children[name]; node.object.visible = true; }
  viewer.set_dirty(); }"""
"""Hide everything but the node ``coboguider/<keep...>`` (and its ancestors), white background."""

_RESTORE = """() => {
  for (const id of ["cg-hud", "cg-legend", "cg-timeline"]) {
    const e = document.getElementById(id); if (e) e.style.visibility = "visible"; }
  document.querySelectorAll(".dg").forEach(e => e.style.visibility = "visible");
  viewer.set_property(["Background"], "visible", true);
  viewer.set_property(["Axes"], "visible", true);
  const root = viewer.scene_tree.find(["meshcat", "coboguider"]);
  for (const name of Object.keys(root.children)) if (name !== "tcp_field") root.children[name].object.visible = true;
  viewer.set_dirty(); }"""

_PANE_HEIGHT = "document.getElementById('meshcat-pane').offsetHeight"


def _hand_pixel(page, name: str = "hand") -> tuple[int, int]:
    """Where the centre of body part ``name`` is on screen, px."""
    return tuple(
        page.evaluate(
            """(name) => {
      const o = viewer.scene_tree.find(['meshcat','coboguider','bodies',name]).object;
      viewer.scene.updateMatrixWorld(true);
      const p = o.getWorldPosition(o.position.clone()).project(viewer.camera);
      const c = viewer.renderer.domElement;
      return [Math.round((p.x + 1) / 2 * c.clientWidth), Math.round((1 - p.y) / 2 * c.clientHeight)]; }""",
            name,
        )
    )


def _colour_near(png: Path, xy: tuple[int, int], r: int = 5) -> np.ndarray:
    """Mean colour around a pixel, leaving out the dark witness rod that may cross it. A pixel off
    the image, or with nothing drawn around it, fails: its mean would be NaN, which is closest to
    no colour and so read as the first level."""
    image = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    x, y = xy
    height, width = image.shape[:2]
    assert r <= x < width - r and r <= y < height - r, f"{xy} is off the {width}x{height} image {png.name}"
    patch = image[y - r : y + r + 1, x - r : x + r + 1].reshape(-1, 3)
    drawn = patch[patch.max(axis=1) >= 90]
    assert len(drawn) >= len(patch) // 2, f"nothing drawn around {xy} in {png.name}"
    return drawn.mean(axis=0)


def _closest_level(rgb: np.ndarray) -> Level:
    return min(Level, key=lambda lv: np.linalg.norm(rgb - np.array(LEVEL_RGB[lv])))


def _drawn(png: Path, height: int) -> np.ndarray:
    """Pixels of the 3D view (top ``height`` rows) that are not the white page, as (n, 3) RGB."""
    image = np.asarray(Image.open(png).convert("RGB"), dtype=float)[:height]
    image[:30, -260:] = 255  # meshcat's "Open Controls" button
    mask = np.abs(255 - image).sum(axis=2) > 24
    return image, mask


def _robot_span(page, png: Path) -> float:
    """Share of the 3D view's height that the robot's pixels span (robot alone on white)."""
    page.evaluate(_ONLY, ["robot"])
    time.sleep(1.0)
    _rendered(page)
    page.screenshot(path=str(png))
    height = page.evaluate(_PANE_HEIGHT)
    _, mask = _drawn(png, height)
    rows = np.flatnonzero(mask.any(axis=1))
    return (rows.max() - rows.min() + 1) / height


def _field_tint(page, link: str, png: Path) -> Level:
    """The level whose colour the link's fields alone (over white) are tinted with: a colour C
    drawn with opacity a over white is 255 - a (255 - C), so 255 - pixel points along 255 - C."""
    page.evaluate(_ONLY, ["fields", link])
    time.sleep(1.0)
    _rendered(page)
    page.screenshot(path=str(png))
    image, mask = _drawn(png, page.evaluate(_PANE_HEIGHT))
    assert mask.sum() > 2000, "the field covers too few pixels"
    tint = (255 - image[mask]).mean(axis=0)
    tint /= np.linalg.norm(tint)

    def along(level: Level) -> float:
        ref = 255 - np.array(LEVEL_RGB[level], dtype=float)
        return float(tint @ ref / np.linalg.norm(ref))

    return max(Level, key=along)


def _hud_text(page) -> dict[str, str]:
    return page.evaluate("""() => { const o = {};
      for (const id of ["cg-level", "cg-kind", "cg-reason", "cg-pair", "cg-t", "cg-d", "cg-dha", "cg-va"])
        o[id] = document.getElementById(id).textContent;
      o.spacing = getComputedStyle(document.getElementById("cg-d")).letterSpacing;
      o.legend = document.getElementById("cg-legend").textContent;
      return o; }""")


def _check_number_text(hud: dict[str, str]) -> None:
    """Numbers read as numbers: digits together, a thin space before the unit, normal spacing."""
    import re

    assert hud["spacing"] == "normal"
    for key in ("cg-d", "cg-dha"):
        assert re.fullmatch(r"\d+\.\d\d\u2009m|\u2013", hud[key]), hud


def _expected_field_triangles(scene: CellScene) -> int:
    from coboguider.viewer.shells import hemisphere, open_cylinder

    per_copy = sum(
        len(f.psd_faces) + len(open_cylinder(f.capsule.length_m)[1]) + 2 * len(hemisphere()[1]) for f in scene.fields
    )
    return 3 * per_copy


# --------------------------------------------------------------------------- live


def _non_loopback_ipv4() -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))  # no packet is sent; picks the outgoing interface
            addr = s.getsockname()[0]
        except OSError:
            return None
    return None if addr.startswith("127.") else addr


def _listening_addresses(port: int) -> set[str]:
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            host, p = local.split(":")
            if state == "0A" and int(p, 16) == port:
                out.add(host)
    return out


def _wait_for(page, script: str, timeout_s: float = 30.0):
    deadline = time.perf_counter() + timeout_s
    while True:
        value = page.evaluate(script)
        if value or time.perf_counter() > deadline:
            return value
        time.sleep(0.2)


def test_live_view_first_frame_and_warn_frame_read_at_a_glance():
    pytest.importorskip("playwright")
    from playwright.sync_api import sync_playwright

    config = HAND_CELL
    monitor = Monitor(config)
    ARTIFACTS.mkdir(exist_ok=True)
    viewer = LiveViewer(config, port=7310)
    url = viewer.start()
    try:
        assert url == "http://127.0.0.1:7310/static/"
        assert _listening_addresses(7310) == {"0100007F"}  # 127.0.0.1 only, no 0.0.0.0, no ::
        other = _non_loopback_ipv4()
        if other is not None:
            with pytest.raises(OSError):
                socket.create_connection((other, 7310), timeout=1.0).close()
        hand, first = _far_assessment(monitor, 0)
        viewer.publish(Q0, {"hand": hand}, first)  # the first state after start-up: STOP, start-up
        with sync_playwright() as p:
            browser = _browser(p)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url, timeout=120_000)
            _wait_for_scene(page, 5000)
            expected = _expected_field_triangles(CellScene(config))
            assert _wait_for(page, f"({_FIELD_TRIANGLES})() === {expected}", 120.0), "fields not loaded"
            assert _wait_for(page, "document.getElementById('cg-kind').textContent === 'start-up'", 60.0)
            time.sleep(0.5)
            _rendered(page)
            first_png = ARTIFACTS / "live_first_frame.png"
            page.screenshot(path=str(first_png))
            hud = _hud_text(page)
            assert (hud["cg-level"], hud["cg-reason"]) == ("STOP", first.reason.text) and "CLEAR" in hud["legend"]
            _check_number_text(hud)
            assert _field_tint(page, "forearm_link", ARTIFACTS / "live_first_frame_field.png") == Level.STOP
            first_span = _robot_span(page, ARTIFACTS / "live_first_frame_robot.png")
            page.evaluate(_RESTORE)
            # WARN: the hand inside the forearm's HPF, outside its PSD (a burst faster than 30 Hz)
            x_warn = _x_where(-0.06, -0.03)
            for k in range(1, 300):
                hand, a = _far_assessment(monitor, k, *((1.4, 0.0) if k < 200 else (x_warn, APPROACH_M_S)))
                viewer.publish(Q0, {"hand": hand}, a)
            assert a.level == Level.WARN
            assert _wait_for(page, "document.getElementById('cg-level').textContent === 'WARN'", 60.0)
            time.sleep(0.5)
            _rendered(page)
            stats = viewer.stats()
            assert stats.published == 300 and stats.dropped > 200 and stats.drawer_alive
            warn_png = ARTIFACTS / "live_warn.png"
            page.screenshot(path=str(warn_png))
            hud = _hud_text(page)
            assert (hud["cg-kind"], hud["cg-reason"]) == ("proximity", a.reason.text)
            assert hud["cg-pair"] == f"hand \u2194 {a.link}"
            _check_number_text(hud)
            hand_x = page.evaluate("viewer.scene_tree.find(['meshcat','coboguider','bodies','hand']).object.position.x")
            assert hand_x == pytest.approx(x_warn)  # the newest state was drawn
            assert _field_tint(page, a.link, ARTIFACTS / "live_warn_field.png") == Level.WARN
            span = _robot_span(page, ARTIFACTS / "live_warn_robot.png")
            browser.close()
        assert first_span >= 0.4 and span >= 0.4, (first_span, span)
    finally:
        viewer.close()
    assert not viewer.stats().drawer_alive


def test_publish_is_cheap_against_the_monitor_step():
    from coboguider.tools.bench.timing import time_calls

    config = HAND_CELL
    monitor = Monitor(config)
    hand = np.array([-0.8, 0.3, 0.6])
    a = monitor.step(RobotState(0.0, Q0, np.zeros(6)), {"hand": BodyState("hand", 0.0, hand, np.zeros(3))}, 0.0)
    with LiveViewer(config, port=7320) as viewer:
        publish = time_calls("publish", lambda i: viewer.publish(Q0, {"hand": hand}, a), 5000)
        step = time_calls(
            "step",
            lambda i: monitor.step(
                RobotState(i * 1e-3, Q0, np.zeros(6)),
                {"hand": BodyState("hand", i * 1e-3, hand, np.zeros(3))},
                i * 1e-3,
            ),
            2000,
        )
        time.sleep(0.1)
        assert viewer.stats().drawn >= 1
    assert publish.median_us < 0.05 * step.median_us, (publish, step)


# --------------------------------------------------------------------------- exported page


def test_exported_page_has_a_timeline_that_seeks_and_a_hud_that_follows(recording, tmp_path):
    pytest.importorskip("playwright")
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    out = export_html(recording, tmp_path / "session.html")
    assert out.size_bytes > 1_000_000 and out.frames == 105
    table = read_assessments(recording / "assessment.csv")
    t_clear = float(table.t[np.flatnonzero(table.level == Level.CLEAR)[0] + 3]) - table.t[0]
    closest = int(np.nanargmin(table.distance))
    assert table.level[closest] == Level.STOP
    t_stop = float(table.t[closest] - table.t[0])
    requests: list[str] = []
    with sync_playwright() as p:
        browser = _browser(p)
        page = browser.new_page(viewport=VIEWPORT)
        page.on("request", lambda r: requests.append(r.url))
        t0 = time.perf_counter()
        page.goto(out.path.as_uri(), timeout=120_000)
        _wait_for_scene(page, 5000)
        expected = _expected_field_triangles(CellScene(HAND_CELL))
        assert _wait_for(page, f"({_FIELD_TRIANGLES})() === {expected}", 120.0), "fields not loaded"
        load_s = time.perf_counter() - t0
        duration = page.evaluate("viewer.animator.duration")
        # the first frame: the start-up STOP, striped (fail-safe) on the timeline
        assert _wait_for(page, "document.getElementById('cg-kind').textContent === 'start-up'")
        page.screenshot(path=str(ARTIFACTS / "export_first_frame.png"))
        page.evaluate(f"coboguider.seek({t_clear})")
        time.sleep(0.6)
        _rendered(page)
        clear_png = ARTIFACTS / "export_clear.png"
        page.screenshot(path=str(clear_png))
        clear = (_colour_near(clear_png, _hand_pixel(page)), _hud_text(page))
        # click on the timeline at the closest approach: the animation, its time field and the HUD go there
        box = page.evaluate("""() => { const r = document.getElementById('cg-timeline-canvas').getBoundingClientRect();
                                       return [r.left, r.top, r.width, r.height]; }""")
        left, top, width, height = box
        x = left + 70 + t_stop / duration * (width - 70 - 16)
        page.mouse.click(x, top + height / 2)
        time.sleep(0.8)
        _rendered(page)
        stop_png = ARTIFACTS / "export_stop.png"
        page.screenshot(path=str(stop_png))
        now, shown_time = page.evaluate("[coboguider.now(), viewer.animator.time]")
        stop = (_colour_near(stop_png, _hand_pixel(page)), _hud_text(page))
        link = table.link[closest]
        tint = _field_tint(page, link, ARTIFACTS / "export_stop_field.png")
        span = _robot_span(page, ARTIFACTS / "export_stop_robot.png")
        browser.close()
    print(
        f"exported page: {out.size_bytes / 1e6:.1f} MB, {out.frames} frames, built in {out.build_s:.1f} s, "
        f"loaded in {load_s:.1f} s"
    )
    assert duration == pytest.approx((out.frames - 1) / 30.0, abs=1e-3)
    assert now == pytest.approx(t_stop, abs=0.05) and shown_time == pytest.approx(now)
    assert _closest_level(clear[0]) == Level.CLEAR and clear[1]["cg-level"] == "CLEAR", clear
    assert _closest_level(stop[0]) == Level.STOP, stop
    assert (stop[1]["cg-level"], stop[1]["cg-kind"]) == ("STOP", "proximity"), stop
    assert stop[1]["cg-reason"] == f"hand inside {link} PSD"
    _check_number_text(stop[1])
    assert tint == Level.STOP
    assert span >= 0.4, span
    foreign = [u for u in requests if not (u.startswith("file://") or u.startswith("data:"))]
    assert requests and not foreign, foreign


def test_hud_says_when_the_mocap_accepts_unsigned_datagrams(recording, tmp_path):
    from coboguider.recording import read_recording
    from coboguider.viewer.playback import recorded_unsigned

    a = read_recording(recording).assessments.assessment(0)
    assert hud_state(a, 0.0, True)["mocap_unsigned"] and not hud_state(a, 0.0)["mocap_unsigned"]
    assert not recorded_unsigned(read_recording(recording))  # no session.json: nothing claimed
    unsigned = tmp_path / "unsigned"
    shutil.copytree(recording, unsigned)
    (unsigned / "session.json").write_text(json.dumps({"mocap_authentication": "UNSIGNED datagrams accepted"}))
    assert recorded_unsigned(read_recording(unsigned))
    (unsigned / "session.json").write_text(json.dumps({"mocap_authentication": "signed datagrams only (key ids 1)"}))
    assert not recorded_unsigned(read_recording(unsigned))
