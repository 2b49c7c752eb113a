"""A recording shown in meshcat: played with play/seek, or exported as one self-contained page.

The timeline is ``assessment.csv``'s span, sampled at ``fps`` (30 by default; lowered so that
a long recording stays within ``max_frames``). At each displayed time the joint positions
and body centres are linearly interpolated from ``robot.csv`` / ``bodies.csv`` (the parts'
orientations, which turn capsules, spherically: slerp) and the assessment is the newest row at
or before it (what the monitor had decided then): its level, its per-pair ``d_ps`` and ``d_ha``
(what colours the links and parts other than the threatening pair's) and each worker's level.

The frames become a meshcat ``Animation`` (transforms, scales and visibility only: colours
are switched between pre-coloured copies, which is what survives in an exported page). The
page (:mod:`coboguider.viewer.page`) adds the HUD of each frame and a timeline under the
scene (nearest distance, ``d_ha``, PSD, level) whose cursor follows the playback; a click
on it seeks there. The meshcat controls (top right, "Animations") play, pause and scrub;
``coboguider.seek(t_s)`` (s from the start) seeks from script.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import meshcat
import numpy as np

from coboguider.config import TCP_LINK, UR10_LINKS, BodyPart, CellConfig, load_config
from coboguider.errors import UsageError
from coboguider.io.traces import slerp
from coboguider.recording import Recording, read_recording, read_session
from coboguider.viewer.hud import hud_state
from coboguider.viewer.page import Timeline, meshcat_index, with_overlay
from coboguider.viewer.page import timeline as page_timeline
from coboguider.viewer.scene import CellScene, Keyframes, Props, send_changes
from coboguider.viewer.server import Server, start_server

log = logging.getLogger(__name__)

DEFAULT_FPS = 30.0
MAX_FRAMES = 3000
DEFAULT_RADIUS_M = 0.05


def recording_config(recording: Recording, config: CellConfig | None = None) -> CellConfig:
    """The configuration to draw a recording with: ``config`` (or the defaults) with the
    recording's links and body parts (their shapes from ``config``; a capsule without recorded
    orientations is drawn as a sphere), TCP-only when its only link is ``"tcp"``."""
    config = load_config(None) if config is None else config
    table = recording.assessments
    tcp_only = table.link_names == (TCP_LINK,)
    links = tuple(lk for lk in table.link_names if lk in UR10_LINKS)
    tool = config.robot.tool if "tool" in table.link_names else None
    if "tool" in table.link_names and tool is None:
        log.warning("%s: the recording monitors a tool but the configuration has none: not drawn", recording.path)
    parts = {b.name: b for b in config.bodies}
    bodies = []
    for name in table.body_names:
        part = parts.get(name)
        if part is None:
            log.warning(
                "%s: body part %r not in the configuration, drawn with radius %.3f m",
                recording.path,
                name,
                DEFAULT_RADIUS_M,
            )
            part = BodyPart(name, DEFAULT_RADIUS_M)
        trace = recording.bodies.get(name)
        if part.shape == "capsule" and (trace is None or not trace.has_orientation):
            log.warning(
                "%s: capsule part %r has no recorded orientation: drawn as a sphere of its radius", recording.path, name
            )
            part = BodyPart(name, part.radius_m)
        bodies.append(part)
    robot = replace(config.robot, links=links or config.robot.links, tool=tool, tcp_only=tcp_only)
    return replace(config, robot=robot, bodies=tuple(bodies) or config.bodies)


def timeline(recording: Recording, fps: float, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Displayed times, s: the assessment span at ``fps``, at most ``max_frames`` of them."""
    t = recording.assessments.t
    t = t[np.isfinite(t)]
    t0, t1 = float(t.min()), float(t.max())
    n = int(np.floor((t1 - t0) * fps)) + 1
    return np.linspace(t0, t0 + (n - 1) / fps, n) if n <= max_frames else np.linspace(t0, t1, max_frames)


def frame_rows(recording: Recording, times: np.ndarray) -> np.ndarray:
    """The assessment row shown at each displayed time: the newest at or before it."""
    table = recording.assessments
    return np.clip(np.searchsorted(table.t, times, side="right") - 1, 0, len(table) - 1)


def recording_frames(recording: Recording, scene: CellScene, times: np.ndarray) -> list[Props]:
    """Scene properties at each displayed time (interpolated robot and bodies, held assessment)."""
    robot = recording.robot
    q = np.column_stack([np.interp(times, robot.t, robot.q[:, j]) for j in range(robot.q.shape[1])])
    bodies = {
        name: np.column_stack([np.interp(times, b.t, b.position[:, k]) for k in range(3)])
        for name, b in recording.bodies.items()
    }
    orientations = {}
    for name, b in recording.bodies.items():
        if b.orientation is not None:
            q_xyzw, missing = slerp(b.t, b.orientation, times)
            q_xyzw[missing] = np.nan  # next to a sample without one: not drawn turned
            orientations[name] = q_xyzw
    table = recording.assessments
    if table.d_ps_all is None:
        log.warning(
            "%s: recorded before each pair's PSD was (no d_ps_<body>_<link>_m columns): the parts and links "
            "other than the threatening pair's are judged against the configuration's psd_m (%.3f m), "
            "the monitor's own only in psd_mode 'constant'",
            recording.path,
            scene.config.safety.psd_m,
        )
    rows = frame_rows(recording, times)
    return [
        scene.frame(
            q[i],
            {n: p[i] for n, p in bodies.items()},
            table.assessment(int(rows[i])),
            {n: o[i] for n, o in orientations.items()},
        )
        for i in range(len(times))
    ]


def recorded_unsigned(recording: Recording) -> bool:
    """Whether the recorded run accepted unsigned mocap datagrams: its ``session.json`` (in the
    recording, or beside a replay written inside one) says ``mocap_authentication: UNSIGNED...``."""
    for folder in (recording.path, recording.path.parent):
        try:
            session = read_session(folder)
        except UsageError:
            continue
        return str(session.extra.get("mocap_authentication", "")).startswith("UNSIGNED")
    return False


def recording_timeline(recording: Recording, times: np.ndarray) -> Timeline:
    """The page's timeline and HUDs at the displayed times (time from the first frame, s)."""
    table = recording.assessments
    rows = frame_rows(recording, times)
    flat = table.distances.reshape(len(table), -1)[rows]
    finite = np.isfinite(flat).any(axis=1)
    nearest = np.full(len(rows), np.nan)
    nearest[finite] = np.nanmin(flat[finite], axis=1)
    t0 = float(times[0])
    unsigned = recorded_unsigned(recording)
    huds = [hud_state(table.assessment(int(r)), t0, unsigned) for r in rows]
    return page_timeline(
        times,
        t0,
        nearest,
        table.d_ha[rows],
        table.d_ps[rows],
        table.level[rows],
        [table.reason[int(r)] for r in rows],
        huds,
    )


def load_animation(
    vis: meshcat.Visualizer,
    recording: Recording,
    *,
    config: CellConfig | None = None,
    fps: float = DEFAULT_FPS,
    max_frames: int = MAX_FRAMES,
    show_tcp_field: bool = False,
) -> int:
    """Build the scene in ``vis``, set frame 0 as its state and load the animation (paused).
    Returns the number of frames."""
    scene = CellScene(recording_config(recording, config), show_tcp_field=show_tcp_field)
    scene.build(vis)
    times = timeline(recording, fps, max_frames)
    frames = recording_frames(recording, scene, times)
    rate = fps if len(times) < 2 else 1.0 / (times[1] - times[0])
    keys = Keyframes(vis, rate)
    for props in frames:
        keys.add(props)
    send_changes(vis, frames[0], {})
    vis.set_animation(keys.finish(), play=False)
    return len(frames)


@dataclass
class Playback:
    """A recording loaded in a meshcat server.

    Attributes:
        url: the page to open.
        frames: number of animation frames.
        vis: the visualizer (for more drawing).
        server: the server process (``close()`` stops it).
    """

    url: str
    frames: int
    vis: meshcat.Visualizer
    server: Server

    def close(self) -> None:
        """Stop the server."""
        self.server.stop()

    def __enter__(self) -> Playback:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def play(
    recording_dir: str | Path,
    *,
    config: CellConfig | None = None,
    fps: float = DEFAULT_FPS,
    host: str = "127.0.0.1",
    port: int | None = None,
    show_tcp_field: bool = False,
) -> Playback:
    """Load a recording in a new meshcat server on ``host``; print and return where to open it.
    Use the "Animations" controls of the page to play, pause and scrub."""
    recording = read_recording(recording_dir)
    page = with_overlay(
        meshcat_index(),
        recording_timeline(recording, timeline(recording, fps)),
        title=f"CoboGuider - {Path(recording_dir).name}",
    )
    server = start_server(host, port, page=page)
    try:
        vis = meshcat.Visualizer(zmq_url=server.zmq_url)
        frames = load_animation(vis, recording, config=config, fps=fps, show_tcp_field=show_tcp_field)
    except BaseException:
        server.stop()
        raise
    print(f"CoboGuider playback of {recording_dir}: {server.web_url} ({frames} frames)")
    return Playback(server.web_url, frames, vis, server)


@dataclass(frozen=True)
class Export:
    """An exported page: path, number of frames, size (bytes) and build time (s)."""

    path: Path
    frames: int
    size_bytes: int
    build_s: float


def export_html(
    recording_dir: str | Path,
    out_html: str | Path,
    *,
    config: CellConfig | None = None,
    fps: float = DEFAULT_FPS,
    max_frames: int = MAX_FRAMES,
    show_tcp_field: bool = False,
) -> Export:
    """Write a recording as one self-contained HTML page (meshes, scripts and animation inlined;
    opens from ``file://`` with no server and no network). A temporary meshcat server on the
    loopback builds the scene and is stopped afterwards."""
    t0 = time.perf_counter()
    recording = read_recording(recording_dir)
    server = start_server("127.0.0.1")
    try:
        vis = meshcat.Visualizer(zmq_url=server.zmq_url)
        frames = load_animation(
            vis, recording, config=config, fps=fps, max_frames=max_frames, show_tcp_field=show_tcp_field
        )
        html = vis.static_html()
    finally:
        server.stop()
    html = with_overlay(
        html,
        recording_timeline(recording, timeline(recording, fps, max_frames)),
        title=f"CoboGuider - {Path(recording_dir).name}",
    )
    out = Path(out_html)
    out.write_text(html, encoding="utf-8")
    return Export(out, frames, out.stat().st_size, time.perf_counter() - t0)
