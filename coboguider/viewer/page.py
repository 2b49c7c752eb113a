"""The page around the meshcat view: camera, HUD, legend and (recordings) a timeline.

meshcat 0.3.2 draws no text, and only transforms and visibility survive in an exported
animation; so the words and numbers are HTML over the 3D view, drawn by ``overlay.js`` (with
``overlay.css``), which this module inserts into meshcat's page:

- live (:func:`live_page`): the page the server hands out; the drawer sets the HUD's content
  as the property ``hud`` of the scene node ``/meshcat/coboguider/hud``
  (:func:`coboguider.viewer.hud.hud_state`), the script shows the newest.
- recordings (:func:`with_overlay` with a :class:`Timeline`): the HUD of every frame and the
  timeline's curves are in the page; the script shows the frame at the animation's time,
  draws a cursor there and seeks where the timeline is clicked.

The camera is placed by the script (world coordinates, z up) at :data:`CAMERA_POSITION_M`
looking at :data:`CAMERA_TARGET_M`: the UR10 and the worker's side of the cell fill the view.
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass
from importlib.resources import files

import numpy as np

from coboguider.core.reasons import Reason, is_fail_safe
from coboguider.core.state import LEVEL_NAMES, Level, LevelName
from coboguider.offline.report.style import LINES, level_css

CAMERA_TARGET_M = (-0.4, -0.15, 0.45)
"""Point the camera looks at, base frame, m: between the UR10 and the worker's side."""
CAMERA_POSITION_M = (-1.58, 1.25, 1.2)
"""Camera position, base frame, m: on the worker's side (-x, +y), 2.0 m from the target and
22 degrees above it, so that the arm fills about half the view's height."""
CAMERA_FOV_DEG = 42.0
"""Vertical field of view, degrees."""

_BODY_END = "</body>"


def _legend() -> str:
    swatch = "".join(f'<span class="sw" style="background:{level_css(lv)}"></span>{lv.name} ' for lv in Level)
    return (
        f'<div id="cg-legend"><div>{swatch}</div>'
        "<div>inner shell: PSD, the STOP boundary</div>"
        "<div>outer shell: HPF at d_ha, the warning boundary</div>"
        "<div>black rod: nearest points, link \u2192 body</div>"
        "<div>sphere: tracked body part</div>"
        "<div>floor grid: 0.5 m squares</div></div>"
    )


_HUD = """<div id="cg-hud"><div><span id="cg-level">–</span><span id="cg-kind">waiting</span></div>
<div id="cg-reason">waiting for the monitor's first state</div><div id="cg-pair"></div><div id="cg-workers"></div>
<table id="cg-numbers"><tr><td>t</td><td class="v" id="cg-t"></td><td>d</td><td class="v" id="cg-d"></td></tr>
<tr><td>d_ha</td><td class="v" id="cg-dha"></td><td>PSD</td><td class="v" id="cg-dps"></td></tr>
<tr><td>V_a</td><td class="v" id="cg-va"></td><td></td><td></td></tr></table></div>"""


def _timeline_html() -> str:
    def key(name: str) -> str:
        line = LINES[name]
        style = "dashed" if line.dash else "solid"
        return f'<span><i style="border-top: 2px {style} {line.colour}"></i>{html.escape(line.label)}</span>'

    hatch = (
        f'<span><i style="border-top: 8px solid {level_css(Level.STOP)}; opacity: 0.55"></i>'
        "striped STOP: fail-safe (input / start-up)</span>"
    )
    return (
        f'<div id="cg-timeline"><div id="cg-timeline-key">{key("distance")}{key("d_ha")}{key("psd")}{hatch}'
        '<span>click to seek</span></div><canvas id="cg-timeline-canvas"></canvas></div>'
    )


@dataclass(frozen=True)
class Timeline:
    """A recording's frames for the page: time (s from the start), nearest distance, the
    threatening pair's ``d_ha`` and ``d_ps`` (m, None where not finite), level name, fail-safe
    STOP flag and HUD content per frame; ``frame_s`` the frame period, s."""

    t: list[float]
    nearest: list[float | None]
    d_ha: list[float | None]
    d_ps: list[float | None]
    level: list[LevelName]
    fail_safe: list[bool]
    hud: list[dict]
    frame_s: float

    def settings(self) -> dict:
        finite = [v for v in self.nearest + self.d_ha if v is not None]
        d_max = max(1.0, min(2.0, max(finite, default=1.0) * 1.1))
        t_end = self.t[-1] if self.t else 1.0
        return {**self.__dict__, "d_max_m": d_max, "d_ticks_m": _ticks(d_max), "t_ticks_s": _ticks(t_end)}


def _ticks(top: float, count: int = 6) -> list[float]:
    """Round tick values from 0 to ``top``."""
    if top <= 0:
        return [0.0]
    raw = top / count
    step = 10 ** math.floor(math.log10(raw))
    step = next(s * step for s in (1, 2, 5, 10) if s * step >= raw)
    return [round(k * step, 6) for k in range(int(top / step) + 1)]


def _finite(values: np.ndarray) -> list[float | None]:
    return [round(float(v), 4) if math.isfinite(v) else None for v in values]


def timeline(
    times: np.ndarray,
    t0_s: float,
    nearest: np.ndarray,
    d_ha: np.ndarray,
    d_ps: np.ndarray,
    levels: np.ndarray,
    reasons: list[Reason],
    huds: list[dict],
) -> Timeline:
    """The page's timeline from per-frame arrays (times on the recording's clock, s)."""
    frame_s = float(times[1] - times[0]) if len(times) > 1 else 1.0
    level_names = [LEVEL_NAMES[int(v)] for v in levels]
    fail_safe = [name == "STOP" and is_fail_safe(r.kind) for name, r in zip(level_names, reasons)]
    return Timeline(
        [round(float(t - t0_s), 4) for t in times],
        _finite(nearest),
        _finite(d_ha),
        _finite(d_ps),
        level_names,
        fail_safe,
        huds,
        frame_s,
    )


def overlay_html(line: Timeline | None = None) -> str:
    """The style, panels and script to insert before meshcat's ``</body>``."""
    settings = {
        "camera": {"position_m": CAMERA_POSITION_M, "target_m": CAMERA_TARGET_M, "fov_deg": CAMERA_FOV_DEG},
        "colours": {lv.name: level_css(lv) for lv in Level},
        "style": {name: {"colour": ln.colour, "dash": list(ln.dash)} for name, ln in LINES.items()},
        "timeline": None if line is None else line.settings(),
    }
    here = files("coboguider.viewer")
    data = json.dumps(settings, separators=(",", ":")).replace("</", "<\\/")
    return (
        f"<style>{here.joinpath('overlay.css').read_text()}</style>{_HUD}{_legend()}"
        f"{_timeline_html() if line is not None else ''}"
        f'<script type="application/json" id="coboguider-settings">{data}</script>'
        f"<script>{here.joinpath('overlay.js').read_text()}</script>"
    )


def with_overlay(page: str, line: Timeline | None = None, title: str | None = None) -> str:
    """meshcat's page ``page`` with :func:`overlay_html` inserted (and its title replaced)."""
    at = page.rindex(_BODY_END)
    if title is not None:
        page = page.replace("<title>MeshCat</title>", f"<title>{html.escape(title)}</title>", 1)
        at = page.rindex(_BODY_END)
    return page[:at] + overlay_html(line) + page[at:]


def meshcat_index() -> str:
    """meshcat's own ``index.html`` (the page its server hands out)."""
    import meshcat

    return files(meshcat).joinpath("viewer", "dist", "index.html").read_text()


def live_page() -> str:
    """The live view's page: meshcat's with the overlay."""
    return with_overlay(meshcat_index(), title="CoboGuider live view")
