"""Live view: a separate process draws the newest monitor state at <= 30 Hz, dropping frames.

The monitor's loop calls :meth:`LiveViewer.publish` at its own rate. ``publish`` only keeps
a reference to its arguments (newest wins, nothing is copied, nothing blocks). A copier
thread in the monitor's process wakes at the drawing rate, writes the newest state into a
shared-memory block guarded by a sequence counter (a seqlock: the writer never waits), and
counts the states that were overwritten before being copied (dropped). The drawer process
reads the newest complete block, turns it into scene properties
(:meth:`~coboguider.viewer.scene.CellScene.frame`) and sends only what changed to the
meshcat server, a third process listening on ``host`` (127.0.0.1 by default) only.

Arrays handed to ``publish`` must not be modified in place afterwards (the monitor's
Assessment and RobotState arrays are fresh each step). A body part handed over as its
:class:`~coboguider.core.state.BodyState` brings its orientation, which turns a capsule part; one
handed over as a position alone is drawn where it is, and a capsule's not at all (its
orientation is unknown).
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.reasons import REASON_KINDS, UNRECORDED, Reason, ReasonKind
from coboguider.core.state import Assessment, BodyState, Level, WorkerLevel
from coboguider.errors import DeviceError
from coboguider.viewer.page import live_page
from coboguider.viewer.server import Server, start_server

log = logging.getLogger(__name__)

MAX_RATE_HZ = 30.0
READY_TIMEOUT_S = 60.0
_SCALARS = (
    "t",
    "level",
    "inputs_ok",
    "body",
    "link",
    "distance",
    "d_ps",
    "d_ha",
    "v_approach",
    "dir_x",
    "dir_y",
    "dir_z",
    "reason_kind",
)
"""The scalar slots of the shared block (``reason_kind``: the kind's index in
:data:`~coboguider.core.reasons.REASON_KINDS`)."""


REASON_BYTES = 256
"""Room for the assessment's reason in the shared block (UTF-8, longer texts are cut)."""


def _layout(n_bodies: int, n_links: int, n_workers: int) -> dict[str, slice]:
    """Slices of the shared block: seq | q | bodies (position, orientation x, y, z, w) | scalars |
    distances | d_ha_all | d_ps_all | each worker's level | reason."""
    sizes = (
        ("seq", 1),
        ("q", 6),
        ("bodies", 7 * n_bodies),
        ("scalars", len(_SCALARS)),
        ("distances", n_bodies * n_links),
        ("d_ha_all", n_bodies * n_links),
        ("d_ps_all", n_bodies * n_links),
        ("workers", n_workers),
        ("reason", REASON_BYTES // 8),
    )
    out, start = {}, 0
    for name, n in sizes:
        out[name] = slice(start, start + n)
        start += n
    out["size"] = slice(start, start)
    return out


@dataclass(frozen=True)
class LiveStats:
    """Counters of a live viewer.

    Attributes:
        published: states handed to ``publish``.
        copied: states copied to the drawer's shared block.
        dropped: states overwritten before being copied, plus copies the drawer never drew.
        drawn: frames the drawer drew.
        last_frame_ms: wall time of the drawer's last frame (compute + meshcat calls), ms.
        max_frame_ms: the longest frame so far, ms.
        drawer_alive: the drawing process is running.
    """

    published: int
    copied: int
    dropped: int
    drawn: int
    last_frame_ms: float
    max_frame_ms: float
    drawer_alive: bool


class LiveViewer:
    """Live meshcat view of the cell, fed newest-wins by the monitor.

    Args:
        config: the cell configuration.
        host: address the meshcat server listens on (loopback by default).
        port: its HTTP port; None picks a free one from 7000.
        max_rate_hz: drawing rate limit, Hz (<= 30).
        show_tcp_field: also draw the TCP-only field in a whole-arm run.
    """

    def __init__(
        self,
        config: CellConfig,
        host: str = "127.0.0.1",
        port: int | None = None,
        *,
        max_rate_hz: float = MAX_RATE_HZ,
        show_tcp_field: bool = False,
    ):
        self.config = config
        self.host, self.port = host, port
        self.period_s = 1.0 / min(max_rate_hz, MAX_RATE_HZ)
        self.show_tcp_field = show_tcp_field
        self.body_names = tuple(b.name for b in config.bodies)
        self.link_names = config.robot.monitored_links
        self.worker_names = tuple(w.name for w in config.workers)
        self._layout = _layout(len(self.body_names), len(self.link_names), len(self.worker_names))
        self.url: str | None = None
        self._server: Server | None = None
        self._drawer: mp.process.BaseProcess | None = None
        self._latest: tuple | None = None
        self._published = 0
        self._copied_at = 0
        self._copied = 0
        self._dropped = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._copier: threading.Thread | None = None

    # ----------------------------------------------------------------- lifecycle

    def start(self) -> str:
        """Start the server and the drawer, wait until the scene is built; print and return the URL."""
        ctx = mp.get_context("spawn")
        self._server = start_server(self.host, self.port, page=live_page())
        n = self._layout["size"].start
        self._block = ctx.Array("d", n, lock=False)
        self._block_view = np.frombuffer(self._block, dtype=np.float64)
        self._drawer_stats = ctx.Array("d", 3, lock=False)  # drawn, skipped copies, last frame ms
        self._drawer_max = ctx.Value("d", 0.0, lock=False)
        self._ready, self._drawer_stop = ctx.Event(), ctx.Event()
        self._drawer = ctx.Process(
            target=_draw_loop,
            name="coboguider-viewer",
            daemon=True,
            args=(
                self.config,
                self.show_tcp_field,
                self._server.zmq_url,
                self._block,
                self._drawer_stats,
                self._drawer_max,
                self._layout,
                self.period_s,
                self._ready,
                self._drawer_stop,
            ),
        )
        self._drawer.start()
        if not self._ready.wait(READY_TIMEOUT_S):
            self.close()
            raise DeviceError(f"viewer drawer did not build the scene within {READY_TIMEOUT_S} s")
        self._copier = threading.Thread(target=self._copy_loop, name="coboguider-viewer-copier", daemon=True)
        self._copier.start()
        self.url = self._server.web_url
        print(f"CoboGuider live view: {self.url}")
        return self.url

    def close(self) -> None:
        """Stop the copier, the drawer and the server (idempotent)."""
        self._stop.set()
        self._wake.set()
        if self._copier is not None:
            self._copier.join(2.0)
            self._copier = None
        if self._drawer is not None:
            self._drawer_stop.set()
            self._drawer.join(3.0)
            if self._drawer.is_alive():
                self._drawer.kill()
                self._drawer.join(2.0)
            self._drawer = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    def __enter__(self) -> LiveViewer:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ----------------------------------------------------------------- the hot path

    def publish(self, q: np.ndarray, parts: Mapping[str, np.ndarray | BodyState], assessment: Assessment) -> None:
        """Hand the newest state to the viewer: joint positions (rad, (6,)), the body parts (by
        name: the sample, or its centre alone, base frame, m) and the assessment. Never blocks,
        never copies; newest wins."""
        self._latest = (q, parts, assessment)
        self._published += 1

    # ----------------------------------------------------------------- copier

    def stats(self) -> LiveStats:
        """Current counters (see :class:`LiveStats`)."""
        s = self._drawer_stats
        return LiveStats(
            self._published,
            self._copied,
            self._dropped + int(s[1]),
            int(s[0]),
            float(s[2]),
            float(self._drawer_max.value),
            self._drawer is not None and self._drawer.is_alive(),
        )

    def _copy_loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.period_s)
            latest, published = self._latest, self._published
            if latest is None or published == self._copied_at:
                continue
            try:
                self._write(*latest)
            except Exception:  # a malformed state must not kill the viewer; it is shown as STOP
                log.exception("viewer: could not copy a published state; shown as bad input")
                self._write_bad()
            self._dropped += published - self._copied_at - 1
            self._copied_at = published
            self._copied += 1

    def _write(self, q, parts: Mapping[str, np.ndarray | BodyState], a: Assessment) -> None:
        lay, block = self._layout, np.empty(self._layout["size"].start)
        block[lay["q"]] = np.asarray(q, dtype=float).reshape(6)
        bodies = block[lay["bodies"]].reshape(-1, 7)
        for i, name in enumerate(self.body_names):
            body = parts.get(name)
            p, orientation = (body.position, body.orientation) if isinstance(body, BodyState) else (body, None)
            bodies[i, :3] = np.nan if p is None else np.asarray(p, dtype=float).reshape(3)
            bodies[i, 3:] = np.nan if orientation is None else np.asarray(orientation, dtype=float).reshape(4)
        rows = [list(a.body_names).index(b) if b in a.body_names else -1 for b in self.body_names]
        cols = [list(a.link_names).index(lk) if lk in a.link_names else -1 for lk in self.link_names]
        d_ps_all = np.full(np.shape(a.distances), np.nan) if a.d_ps_all is None else a.d_ps_all
        for name, src in (("distances", a.distances), ("d_ha_all", a.d_ha_all), ("d_ps_all", d_ps_all)):
            src = np.asarray(src, dtype=float)
            out = block[lay[name]].reshape(len(rows), len(cols))
            for i, r in enumerate(rows):
                for j, c in enumerate(cols):
                    out[i, j] = src[r, c] if r >= 0 and c >= 0 else np.nan
        levels = {w.name: float(w.level) for w in a.workers}
        block[lay["workers"]] = [levels.get(name, math.nan) for name in self.worker_names]
        block[lay["reason"]] = _encode_reason(a.reason.text)
        d = np.asarray(a.direction, dtype=float).reshape(3)
        block[lay["scalars"]] = (
            a.t,
            int(a.level),
            float(a.inputs_ok),
            self.body_names.index(a.body) if a.body in self.body_names else -1,
            self.link_names.index(a.link) if a.link in self.link_names else -1,
            a.distance,
            a.d_ps,
            a.d_ha,
            a.v_approach,
            d[0],
            d[1],
            d[2],
            REASON_KINDS.index(a.reason.kind),
        )
        self._commit(block)

    def _write_bad(self) -> None:
        block = np.full(self._layout["size"].start, np.nan)
        block[self._layout["scalars"]] = (
            (math.nan, int(Level.STOP), 0.0, -1, -1) + (math.nan,) * 7 + (REASON_KINDS.index("bad_input"),)
        )
        block[self._layout["workers"]] = float(Level.STOP)
        block[self._layout["reason"]] = _encode_reason("bad input: the viewer could not read the state")
        self._commit(block)

    def _commit(self, block: np.ndarray) -> None:
        """Seqlock write: odd sequence while writing, even when complete."""
        view = self._block_view
        seq = view[0]
        view[0] = seq + 1
        view[1:] = block[1:]
        view[0] = seq + 2


def _encode_reason(text: str) -> np.ndarray:
    """A reason as the float64 slots of the shared block (its UTF-8 bytes, zero-padded)."""
    raw = text.encode("utf-8")[: REASON_BYTES - 1].ljust(REASON_BYTES, b"\0")
    return np.frombuffer(raw, dtype=np.float64)


def _decode_reason(slots: np.ndarray) -> str:
    return slots.tobytes().rstrip(b"\0").decode("utf-8", "ignore")


def _kind(slot: float) -> ReasonKind:
    """A reason's kind from its slot (an index in :data:`REASON_KINDS`; anything else: unrecorded)."""
    return REASON_KINDS[int(slot)] if slot in range(len(REASON_KINDS)) else UNRECORDED


def read_block(
    view: np.ndarray,
    layout: dict[str, slice],
    body_names: tuple[str, ...],
    link_names: tuple[str, ...],
    worker_names: tuple[str, ...],
) -> tuple[np.ndarray, dict[str, np.ndarray], Assessment, dict[str, np.ndarray]]:
    """Decode a copied shared block into (q, body positions, assessment, body orientations).
    Per-pair ``d_ps`` all NaN (the published assessment had none): ``d_ps_all`` None; workers
    all NaN (it had none): no workers; a worker's level that is no level: STOP."""
    nb, nl = len(body_names), len(link_names)
    s = dict(zip(_SCALARS, view[layout["scalars"]]))
    bodies = view[layout["bodies"]].reshape(nb, 7)
    bi, li = int(s["body"]) if math.isfinite(s["body"]) else -1, int(s["link"]) if math.isfinite(s["link"]) else -1
    level = Level(int(s["level"])) if s["level"] in (0, 1, 2) else Level.STOP
    d_ps_all = view[layout["d_ps_all"]].reshape(nb, nl)
    levels = view[layout["workers"]]
    workers = tuple(
        WorkerLevel(name, Level(int(v)) if v in (0, 1, 2) else Level.STOP, math.nan, np.full(3, np.nan), "", "")
        for name, v in zip(worker_names, levels.tolist())
    )
    a = Assessment(
        t=s["t"],
        level=level,
        reason=Reason(_kind(s["reason_kind"]), _decode_reason(view[layout["reason"]])),
        body=body_names[bi] if bi >= 0 else "",
        link=link_names[li] if li >= 0 else "",
        distance=s["distance"],
        d_ps=s["d_ps"],
        d_ha=s["d_ha"],
        v_approach=s["v_approach"],
        direction=np.array([s["dir_x"], s["dir_y"], s["dir_z"]]),
        intensity=math.nan,
        distances=view[layout["distances"]].reshape(nb, nl),
        d_ha_all=view[layout["d_ha_all"]].reshape(nb, nl),
        v_approach_all=np.full((nb, nl), np.nan),
        body_names=body_names,
        link_names=link_names,
        inputs_ok=s["inputs_ok"] == 1.0,
        workers=workers if np.isfinite(levels).any() else (),
        d_ps_all=d_ps_all if np.isfinite(d_ps_all).any() else None,
    )
    return (
        view[layout["q"]].copy(),
        {n: bodies[i, :3] for i, n in enumerate(body_names)},
        a,
        {n: bodies[i, 3:] for i, n in enumerate(body_names)},
    )


def _draw_loop(config, show_tcp_field, zmq_url, block, stats, frame_max, layout, period_s, ready, stop) -> None:
    """Drawer process: build the scene, then draw the newest complete block at most every period."""
    import meshcat

    from coboguider.viewer.hud import hud_state
    from coboguider.viewer.scene import ROOT, CellScene, send_changes

    logging.basicConfig(level=logging.INFO)
    vis = meshcat.Visualizer(zmq_url=zmq_url)
    scene = CellScene(config, show_tcp_field=show_tcp_field)
    scene.build(vis)
    body_names = tuple(b.name for b in config.bodies)
    link_names = config.robot.monitored_links
    worker_names = tuple(w.name for w in config.workers)
    shared = np.frombuffer(block, dtype=np.float64)
    sent: dict = {}
    last_seq = 0.0
    t_first = math.nan
    ready.set()
    while not stop.is_set():
        t0 = time.perf_counter()
        seq = shared[0]
        if seq != last_seq and seq % 2 == 0:
            copy = shared.copy()
            if shared[0] == seq:  # not torn
                stats[1] += max(0.0, (seq - last_seq) / 2 - 1)
                last_seq = seq
                try:
                    q, bodies, a, orientations = read_block(copy, layout, body_names, link_names, worker_names)
                    t_first = a.t if math.isnan(t_first) else t_first
                    props = scene.frame(q, bodies, a, orientations)
                    props[(f"{ROOT}/hud", "hud")] = hud_state(a, t_first, scene.config.mocap.allow_unsigned)
                    send_changes(vis, props, sent)
                except Exception:
                    log.exception("viewer: could not draw a frame")
                ms = (time.perf_counter() - t0) * 1e3
                stats[0] += 1
                stats[2] = ms
                frame_max.value = max(frame_max.value, ms)
        stop.wait(max(0.0, period_s - (time.perf_counter() - t0)))
