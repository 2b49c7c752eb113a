"""Viewer tests: scene geometry, recording files, live viewer and exported page in real headless
Chromium (Debian ``chromium`` driven by Playwright). Screenshots go to ``test-artifacts/``."""

from __future__ import annotations

import csv
import math
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from coboguider.config import CellConfig
from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
from coboguider.monitor import Monitor
from coboguider.state import BodyState, Level, RobotState
from coboguider.viewer import LEVEL_RGB
from coboguider.viewer.live import LiveViewer
from coboguider.viewer.playback import export_html
from coboguider.io.recording import assessment_block, assessment_header
from coboguider.viewer.recording import read_assessments
from coboguider.viewer.scene import (
    HUD_ROWS, CellScene, capsule_deviation_m, convex_mesh, fit_capsule, format_cells, inflated_hull,
    link_fields,
)

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
FLAGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run"]
Q0 = np.array([0.0, -1.2, 1.5, -0.3, 1.57, 0.0])
VIEWPORT = {"width": 1280, "height": 720}


# --------------------------------------------------------------------------- fixture recording


def make_recording(directory: Path, duration_s: float = 3.5, rate_hz: float = 50.0) -> Path:
    """A small recording: the real Monitor over a slow joint motion and a hand that approaches
    the forearm (rests 0.5 s, then x from 1.4 m to 0.25 m and back at y = -0.3, z = 0.6) — CLEAR, WARN, STOP, CLEAR."""
    directory.mkdir(parents=True, exist_ok=True)
    config = CellConfig()
    monitor = Monitor(config)
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    still = 0.5  # hand at rest first: the monitor releases its start-up STOP
    half = (duration_s - still) / 2
    x = np.where(t < still, 1.4, 0.25 + 1.15 * np.abs(t - still - half) / half)
    vx = np.where(t < still, 0.0, np.where(t < still + half, -1.15 / half, 1.15 / half))
    with (RobotTraceWriter(directory / "robot.csv") as robot,
          BodyTraceWriter(directory / "bodies.csv") as bodies,
          (directory / "assessment.csv").open("w", newline="") as f):
        f.write(",".join(assessment_header(("hand",), monitor.link_names)) + "\n")
        for i, ti in enumerate(t):
            q = Q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3]) * math.sin(ti)
            qd = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3]) * math.cos(ti)
            hand = np.array([x[i], -0.3, 0.6])
            v = np.array([vx[i], 0.0, 0.0])
            robot.write(ti, q, qd)
            bodies.write("hand", ti, hand, v)
            a = monitor.step(RobotState(ti, q, qd), {"hand": BodyState("hand", ti, hand, v)}, ti)
            f.write(assessment_block([a]))
    return directory


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    return make_recording(tmp_path_factory.mktemp("rec") / "session")


def test_recording_layout_and_round_trip(recording):
    header = next(csv.reader((recording / "assessment.csv").open()))
    assert header[:13] == ["t_s", "level", "reason", "body", "link", "distance_m", "d_ps_m", "d_ha_m",
                           "v_approach_m_s", "intensity", "dir_x", "dir_y", "dir_z"]
    assert header[13:15] == ["robot_t_s", "t_hand_s"]
    assert header[15] == "d_hand_base_link_m" and header[15 + 7] == "d_ha_hand_base_link_m"
    table = read_assessments(recording / "assessment.csv")
    assert table.body_names == ("hand",) and table.link_names[3] == "forearm_link"
    first_clear = int(np.flatnonzero(table.level == Level.CLEAR)[0])
    assert {Level(v) for v in table.level[first_clear:]} == {Level.CLEAR, Level.WARN, Level.STOP}
    for i in range(len(table)):  # the scalar columns describe the named pair, bit for bit
        j = table.link_names.index(table.link[i])
        assert table.distance[i] == table.distances[i, 0, j] and table.d_ha[i] == table.d_ha_all[i, 0, j]


def test_malformed_assessment_rows_are_shown_as_stop(tmp_path, recording):
    lines = (recording / "assessment.csv").read_text().splitlines()
    cells = lines[5].split(",")
    cells[1] = "GREEN"
    cells[5] = "abc"
    bad = tmp_path / "assessment.csv"
    bad.write_text("\n".join([lines[0], ",".join(cells), lines[6][:40]]) + "\n")
    table = read_assessments(bad)
    assert list(table.level) == [Level.STOP, Level.STOP]
    assert math.isnan(table.distance[0]) and not table.assessment(0).inputs_ok


# --------------------------------------------------------------------------- geometry


def test_hud_number_cells():
    assert format_cells(0.2349, signed=True) == "+023"
    assert format_cells(-0.05, signed=True) == "-005"
    assert format_cells(42.0, signed=False) == "999"
    assert format_cells(math.nan, signed=True) is None
    assert [row.count("~") + row.count("#") for row in HUD_ROWS] == [4, 3, 4]


def test_shells_contain_the_true_fields_within_their_stated_deviation():
    rng = np.random.default_rng(1)
    field = next(f for f in link_fields(CellConfig()) if f.name == "forearm_link")
    hull_v, _ = convex_mesh(field.hull_points)
    from scipy.spatial import ConvexHull, Delaunay
    # points exactly at psd_m from the hull (vertex + psd_m * random unit vector, kept if the
    # hull's nearest point is that vertex's neighbourhood): must be inside the drawn PSD shell
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    psd = CellConfig().safety.psd_m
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


def test_frame_colours_follow_the_levels(recording):
    table = read_assessments(recording / "assessment.csv")
    scene = CellScene(CellConfig())
    for level in (Level.CLEAR, Level.STOP):
        i = int(np.flatnonzero(table.level == level)[0])
        props = scene.frame(Q0, {"hand": np.array([1.0, -0.3, 0.6])}, table.assessment(i))
        assert props[("coboguider/bodies/hand/" + ("clear" if level == Level.CLEAR else "stop"), "visible")]
        assert props[("coboguider/hud/level/" + ("clear" if level == Level.CLEAR else "stop"), "visible")]
    bad = table.assessment(0)
    bad.inputs_ok = False
    props = scene.frame(Q0, {"hand": np.array([1.0, -0.3, 0.6])}, bad)
    assert props[("coboguider/hud/level/bad_input", "visible")]
    assert all(props[(f"coboguider/fields/{f.name}/stop", "visible")] for f in scene.fields)


# --------------------------------------------------------------------------- browser helpers


def _browser(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, args=FLAGS)


def _wait_for_scene(page, min_triangles: int, timeout_s: float = 30.0) -> float:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        if page.evaluate("typeof viewer !== 'undefined' && viewer.renderer.info.render.triangles") or 0:
            if page.evaluate("viewer.renderer.info.render.triangles") >= min_triangles and page.evaluate(
                    _ROBOT_LOADED):
                return time.perf_counter() - t0
        time.sleep(0.2)
    raise AssertionError(f"scene not rendered within {timeout_s} s")


_ROBOT_LOADED = """() => { const r = viewer.scene_tree.find(['meshcat','coboguider','robot']);
  let n = 0; r.object.traverse(o => { if (o.isMesh) n++; }); return n >= 7; }"""

_FIELD_TRIANGLES = """() => { const f = viewer.scene_tree.find(['meshcat','coboguider','fields']).object;
  let t = 0; f.traverse(o => { if (o.isMesh) t += o.geometry.index.count / 3; }); return t; }"""


def _hand_pixel(page) -> tuple[int, int]:
    return tuple(page.evaluate("""() => {
      const o = viewer.scene_tree.find(['meshcat','coboguider','bodies','hand']).object;
      viewer.scene.updateMatrixWorld(true);
      const p = o.getWorldPosition(o.position.clone()).project(viewer.camera);
      return [Math.round((p.x + 1) / 2 * innerWidth), Math.round((1 - p.y) / 2 * innerHeight)]; }"""))


def _colour_near(png: Path, xy: tuple[int, int], r: int = 3) -> np.ndarray:
    image = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    x, y = xy
    return image[y - r : y + r + 1, x - r : x + r + 1].reshape(-1, 3).mean(axis=0)


def _closest_level(rgb: np.ndarray) -> Level:
    return min(Level, key=lambda lv: np.linalg.norm(rgb - np.array(LEVEL_RGB[lv])))


def _expected_field_triangles(scene: CellScene) -> int:
    from coboguider.viewer.scene import hemisphere, open_cylinder
    per_copy = sum(len(f.psd_faces) + len(open_cylinder(f.capsule.length_m)[1]) + 2 * len(hemisphere()[1])
                   for f in scene.fields)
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


def test_live_viewer_listens_on_loopback_and_draws_newest_state():
    pytest.importorskip("playwright")
    from playwright.sync_api import sync_playwright

    config = CellConfig()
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
        socket.create_connection(("127.0.0.1", 7310), timeout=1.0).close()

        def publish(x: float, k: int) -> None:
            hand = np.array([x, -0.3, 0.6])
            a = monitor.step(RobotState(k * 0.002, Q0, np.zeros(6)),
                             {"hand": BodyState("hand", k * 0.002, hand, np.zeros(3))}, k * 0.002)
            viewer.publish(Q0, {"hand": hand}, a)

        for k in range(300):  # far: CLEAR after the release hold; a burst faster than 30 Hz
            publish(1.4, k)
        time.sleep(0.4)
        stats = viewer.stats()
        assert stats.published == 300 and stats.dropped > 250 and stats.drawn >= 1 and stats.drawer_alive
        with sync_playwright() as p:
            browser = _browser(p)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url)
            _wait_for_scene(page, 20000)
            expected = _expected_field_triangles(CellScene(config))
            deadline = time.perf_counter() + 15
            while page.evaluate(_FIELD_TRIANGLES) != expected and time.perf_counter() < deadline:
                time.sleep(0.3)
            assert page.evaluate(_FIELD_TRIANGLES) == expected
            clear_png = ARTIFACTS / "live_clear.png"
            page.screenshot(path=str(clear_png))
            clear_rgb = _colour_near(clear_png, _hand_pixel(page))
            for k in range(300, 330):
                publish(0.3, k)  # hand at the forearm: STOP
                time.sleep(0.005)
            time.sleep(0.5)
            stop_png = ARTIFACTS / "live_stop.png"
            page.screenshot(path=str(stop_png))
            stop_rgb = _colour_near(stop_png, _hand_pixel(page))
            hand_x = page.evaluate("viewer.scene_tree.find(['meshcat','coboguider','bodies','hand']).object.position.x")
            browser.close()
        assert _closest_level(clear_rgb) == Level.CLEAR, clear_rgb
        assert _closest_level(stop_rgb) == Level.STOP, stop_rgb
        assert hand_x == pytest.approx(0.3)  # the newest state was drawn
    finally:
        viewer.close()
    assert not viewer.stats().drawer_alive


def test_publish_is_cheap_against_the_monitor_step():
    from coboguider.bench import time_calls

    config = CellConfig()
    monitor = Monitor(config)
    hand = np.array([0.8, -0.3, 0.6])
    a = monitor.step(RobotState(0.0, Q0, np.zeros(6)), {"hand": BodyState("hand", 0.0, hand, np.zeros(3))}, 0.0)
    with LiveViewer(config, port=7320) as viewer:
        publish = time_calls("publish", lambda i: viewer.publish(Q0, {"hand": hand}, a), 5000)
        step = time_calls("step", lambda i: monitor.step(
            RobotState(i * 1e-3, Q0, np.zeros(6)), {"hand": BodyState("hand", i * 1e-3, hand, np.zeros(3))},
            i * 1e-3), 2000)
        time.sleep(0.1)
        assert viewer.stats().drawn >= 1
    assert publish.median_us < 0.05 * step.median_us, (publish, step)


# --------------------------------------------------------------------------- exported page


def test_exported_page_is_self_contained_and_scrubbable(recording, tmp_path):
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
        page.goto(out.path.as_uri())
        _wait_for_scene(page, 20000)
        load_s = time.perf_counter() - t0
        duration = page.evaluate("viewer.animator.duration")
        page.evaluate("viewer.animator.play(); viewer.animator.pause()")  # activate the clips, paused
        shots = {}
        for name, t in (("clear", t_clear), ("stop", t_stop)):
            page.evaluate(f"viewer.animator.seek({t})")
            time.sleep(0.6)
            png = ARTIFACTS / f"export_{name}.png"
            page.screenshot(path=str(png))
            shots[name] = _colour_near(png, _hand_pixel(page))
        browser.close()
    print(f"exported page: {out.size_bytes / 1e6:.1f} MB, {out.frames} frames, built in {out.build_s:.1f} s, "
          f"loaded in {load_s:.1f} s")
    assert duration == pytest.approx((out.frames - 1) / 30.0, abs=1e-3)
    assert _closest_level(shots["clear"]) == Level.CLEAR, shots
    assert _closest_level(shots["stop"]) == Level.STOP, shots
    foreign = [u for u in requests if not (u.startswith("file://") or u.startswith("data:"))]
    assert requests and not foreign, foreign
