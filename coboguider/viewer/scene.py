"""The meshcat scene of the cell and what it shows at one instant.

The scene (all under ``/meshcat/coboguider``, robot base frame, metres):

- ``robot/<geom>``: the UR10's visual (DAE) meshes.
- ``fields/<link>/<colour>``: for every monitored link, three pre-coloured copies (CLEAR green,
  WARN amber, STOP red) of its two shells (:mod:`coboguider.viewer.shells`): ``psd``, the
  link's hull grown by ``psd_m``, and ``hpf``, the Haptic Potential Field at the pair's
  ``d_ha`` (a capsule scaled each frame). What is shown (docs/viewer.md, "What stands out"):

  * the threatening link (the assessment's pair): both shells in the assessment's level;
  * another link some body is inside the HPF of: its PSD shell only, in its own raw level, from
    the assessment's per-pair ``d_ps`` and ``d_ha`` (never recomputed: in ``psd_mode = "iso"``
    each pair's PSD is its own ``S_p``);
  * every other link: nothing;
  * bad input or a fail-safe STOP (start-up, stale data...): every link's PSD shell in STOP
    red, no HPF (the robot is stopped whatever the distances).

- ``bodies/<name>/<colour>``: each tracked body part as what the monitor sees: a sphere of its
  radius, or a capsule placed and turned by the part's orientation (a capsule whose orientation
  is unknown is not drawn, as a part without a position is not).
- ``witness``: a thin rod from the threatening link's witness point to the body part (a sphere's
  centre; a capsule's segment end nearest the link, or its middle when the link faces its side).
- ``tcp_field/size/<colour>``: the paper's TCP-only field, a sphere of radius ``d_ha`` around
  the TCP (off unless asked for; always on in a TCP-only run).

The text (level, reason, numbers, legend) is an HTML panel over the 3D view
(:mod:`coboguider.viewer.page`), fed by :func:`coboguider.viewer.hud.hud_state`.

:class:`CellScene` builds the scene (:meth:`CellScene.build`) and turns one instant
``(q, body positions, assessment)`` into the scene properties to set
(:meth:`CellScene.frame`); :func:`send_changes` sends only what changed to a live viewer and
:class:`Keyframes` writes frames into a meshcat ``Animation``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.animation import Animation
from numpy.typing import ArrayLike
from pinocchio.visualize.meshcat_visualizer import DaeMeshGeometry

from coboguider.config import CellConfig
from coboguider.core.quaternions import rotation_matrix
from coboguider.core.reasons import is_fail_safe
from coboguider.core.state import Assessment, Level
from coboguider.kinematics.robot_models import add_tcp_frame, load_robot
from coboguider.viewer import level_hex
from coboguider.viewer.shells import (
    LinkField,
    MeshGeometry,
    capsule_points,
    convex_mesh,
    hemisphere,
    link_fields,
    open_cylinder,
)

ROOT = "coboguider"
COLOURS = {Level.CLEAR: "clear", Level.WARN: "warn", Level.STOP: "stop"}
"""Node name of each level's pre-coloured copy."""
PSD_OPACITY = 0.32
HPF_OPACITY = 0.12
WITNESS_RADIUS_M = 0.008

Props = dict[tuple[str, str], object]
"""Scene properties of one instant: (node path, "transform" | "scale" | "visible" | "hud") ->
value. A "transform" is a rigid 4x4 matrix; "scale" a 3-list; "visible" a bool; "hud" the
live HUD's content (:func:`coboguider.viewer.hud.hud_state`, not animated). No node carries
both a dynamic transform and a scale (a live ``set_transform`` would reset the scale)."""


FLOOR_HALF_SIZE_M = 3.0
FLOOR_CELL_M = 0.5


def floor_grid(half_size_m: float = FLOOR_HALF_SIZE_M, cell_m: float = FLOOR_CELL_M) -> mg.PointsGeometry:
    """Floor grid at z = 0 around the robot base: squares of ``cell_m`` out to ``half_size_m``."""
    ticks = np.arange(-half_size_m, half_size_m + cell_m / 2, cell_m)
    ends = []
    for c in ticks:
        ends += [(c, -half_size_m, 0.0), (c, half_size_m, 0.0), (-half_size_m, c, 0.0), (half_size_m, c, 0.0)]
    return mg.PointsGeometry(np.array(ends, dtype=np.float32).T)


def _translation(p: ArrayLike) -> np.ndarray:
    """A 4x4 homogeneous transform translating by ``p`` (m)."""
    out = np.eye(4)
    out[:3, 3] = p
    return out


def _material(level: Level, opacity: float) -> mg.Material:
    if opacity >= 1.0:
        return mg.MeshLambertMaterial(color=level_hex(level))
    return mg.MeshLambertMaterial(color=level_hex(level), transparent=True, opacity=opacity, depthWrite=False)


class CellScene:
    """The cell's scene: layout, building, and the properties of one instant.

    Args:
        config: the cell configuration (links, tool, bodies, PSD); ``config.robot.tcp_only``:
            the recording/monitor is the paper's TCP-only method (no link fields; the TCP
            field is shown).
        show_tcp_field: also draw the TCP-only field in a whole-arm run.
    """

    def __init__(self, config: CellConfig, *, show_tcp_field: bool = False):
        self.config = config
        self.tcp_only = config.robot.tcp_only
        self.show_tcp_field = show_tcp_field or self.tcp_only
        self.model, _, self.visual = load_robot(config.robot.model)
        self.visual_data = pin.GeometryData(self.visual)
        self.fields = () if self.tcp_only else link_fields(config)
        self.link_names = config.robot.monitored_links if self.tcp_only else tuple(f.name for f in self.fields)
        self.bodies = {b.name: b for b in config.bodies}
        self._tcp = add_tcp_frame(self.model, config.robot.tcp_xyz_m)
        self.data = self.model.createData()

    # ----------------------------------------------------------------- building

    def build(self, vis: meshcat.Visualizer) -> None:
        """Send the whole scene (meshes, shells, spheres) to a visualizer."""
        root = vis[ROOT]
        root.delete()
        for g in self.visual.geometryObjects:
            dae = DaeMeshGeometry(g.meshPath)
            dae.set_scale(np.asarray(g.meshScale))
            dae.path = root[f"robot/{g.name}"].path
            vis.window.send(dae)
        for f in self.fields:
            self._build_field(root[f"fields/{f.name}"], f)
        for name, part in self.bodies.items():
            shape = (
                MeshGeometry(*convex_mesh(capsule_points(part.radius_m, part.length_m)))
                if part.shape == "capsule"
                else mg.Sphere(part.radius_m)
            )
            for level, colour in COLOURS.items():
                root[f"bodies/{name}/{colour}"].set_object(shape, _material(level, 1.0))
        root["witness/length/half"].set_transform(_translation([0, 0.5, 0]))
        root["witness/length/half/rod"].set_object(
            mg.Cylinder(1.0, WITNESS_RADIUS_M), mg.MeshLambertMaterial(color=0x202020)
        )
        for level, colour in COLOURS.items():
            root[f"tcp_field/size/{colour}"].set_object(mg.Sphere(1.0), _material(level, HPF_OPACITY * 1.5))
        root["tcp_field"].set_property("visible", self.show_tcp_field)
        vis["/Grid"].set_property("visible", False)
        root["floor"].set_object(mg.LineSegments(floor_grid(), mg.LineBasicMaterial(color=0x606060)))

    def _build_field(self, node, f: LinkField) -> None:
        cap = f.capsule
        cyl = MeshGeometry(*open_cylinder(cap.length_m))
        low, high = MeshGeometry(*hemisphere(up=False)), MeshGeometry(*hemisphere(up=True))
        psd = MeshGeometry(f.psd_vertices, f.psd_faces)
        for level, colour in COLOURS.items():
            c = node[colour]
            c["psd"].set_object(psd, _material(level, PSD_OPACITY))
            hpf = c["hpf"]
            hpf.set_transform(cap.frame())
            hpf["cyl"].set_object(cyl, _material(level, HPF_OPACITY))
            hpf["cap_a"].set_object(low, _material(level, HPF_OPACITY))
            hpf["at_b"].set_transform(_translation([0, 0, cap.length_m]))
            hpf["at_b/cap_b"].set_object(high, _material(level, HPF_OPACITY))

    # ----------------------------------------------------------------- one instant

    def frame(
        self,
        q: np.ndarray,
        body_positions: Mapping[str, np.ndarray],
        a: Assessment,
        body_orientations: Mapping[str, np.ndarray] | None = None,
    ) -> Props:
        """Scene properties showing robot configuration ``q`` (rad), the body centres (base
        frame, m), their orientations (unit quaternions x, y, z, w, base frame: what turns a
        capsule) and an assessment. Bad input (``inputs_ok`` False or NaN) shows STOP everywhere."""
        props: Props = {}
        base = f"{ROOT}/"
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,) or not np.all(np.isfinite(q)):
            q = pin.neutral(self.model)
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        pin.updateGeometryPlacements(self.model, self.data, self.visual, self.visual_data)
        for g, placement in zip(self.visual.geometryObjects, self.visual_data.oMg):
            props[(f"{base}robot/{g.name}", "transform")] = placement.homogeneous
        bad = not a.inputs_ok or not math.isfinite(a.distance)
        shown = self.shown_fields(a, bad or (a.level == Level.STOP and is_fail_safe(a.reason.kind)))
        for f in self.fields:
            node = f"{base}fields/{f.name}"
            props[(node, "transform")] = (self.data.oMi[f.parent_joint] * f.placement).homogeneous
            level, with_hpf, d_ha = shown.get(f.name, (None, False, math.nan))
            for lv, colour in COLOURS.items():
                props[(f"{node}/{colour}", "visible")] = lv == level
                props[(f"{node}/{colour}/hpf", "visible")] = lv == level and with_hpf
            if with_hpf and level is not None:
                radius = f.capsule.radius_m + d_ha
                hpf = f"{node}/{COLOURS[level]}/hpf"
                props[(f"{hpf}/cyl", "scale")] = [radius, radius, 1.0]
                props[(f"{hpf}/cap_a", "scale")] = [radius] * 3
                props[(f"{hpf}/at_b/cap_b", "scale")] = [radius] * 3
        body_level = self._per_body(a, bad)
        poses = {}
        for name, part in self.bodies.items():
            pose = body_pose(body_positions.get(name), (body_orientations or {}).get(name), part.shape == "capsule")
            props[(f"{base}bodies/{name}", "visible")] = pose is not None
            if pose is not None:
                poses[name] = pose
                props[(f"{base}bodies/{name}", "transform")] = pose
            for lv, colour in COLOURS.items():
                props[(f"{base}bodies/{name}/{colour}", "visible")] = lv == body_level[name]
        self._witness(props, a, poses, bad)
        if self.show_tcp_field:
            tcp = self.data.oMf[self._tcp].translation
            props[(f"{base}tcp_field", "transform")] = _translation(tcp)
            j = a.link_names.index("tcp") if "tcp" in a.link_names else None
            d_ha = a.d_ha if j is None or bad else float(np.nanmin(np.asarray(a.d_ha_all, float)[:, j]))
            r = d_ha if math.isfinite(d_ha) else self.config.safety.psd_m
            props[(f"{base}tcp_field/size", "scale")] = [r] * 3
            level = Level.STOP if bad else a.level
            for lv, colour in COLOURS.items():
                props[(f"{base}tcp_field/size/{colour}", "visible")] = lv == level
        return props

    def pair_psd(self, a: Assessment) -> np.ndarray:
        """Every pair's PSD, m, (n_bodies, n_links): the assessment's own ``d_ps_all``; for one
        that has none (a recording made before it was recorded) the configuration's ``psd_m``,
        which is what the monitor used in ``psd_mode = "constant"``."""
        if a.d_ps_all is not None:
            return np.asarray(a.d_ps_all, dtype=float)
        return np.full(np.shape(a.distances), self.config.safety.psd_m)

    def shown_fields(self, a: Assessment, stop_everywhere: bool) -> dict[str, tuple[Level, bool, float]]:
        """The links whose fields are drawn: link -> (level colour, HPF shell drawn too, its
        ``d_ha`` m). The threatening link shows the assessment's level (with hysteresis);
        another link is drawn (PSD shell only) while some body is inside its HPF, in its raw
        level from the assessment's per-pair values (inside the pair's ``d_ps``: STOP, else
        WARN). ``stop_everywhere`` (bad input, or a fail-safe STOP such as start-up or stale
        data): every PSD shell, STOP."""
        if stop_everywhere:
            return {f.name: (Level.STOP, False, math.nan) for f in self.fields}
        out: dict[str, tuple[Level, bool, float]] = {}
        distances = np.asarray(a.distances, dtype=float)
        d_ha_all, d_ps_all = np.asarray(a.d_ha_all, dtype=float), self.pair_psd(a)
        for j, link in enumerate(a.link_names):
            if link == a.link:
                out[link] = (a.level, True, a.d_ha if math.isfinite(a.d_ha) else self.config.safety.psd_m)
                continue
            d = distances[:, j]
            if np.any(d < d_ha_all[:, j]):
                out[link] = (Level.STOP if np.any(d < d_ps_all[:, j]) else Level.WARN, False, math.nan)
        return out

    def _per_body(self, a: Assessment, bad: bool) -> dict[str, Level]:
        """Each body part's colour: STOP on bad input, the assessment's level for its part, and
        for the others their raw level from the assessment's per-pair ``d_ps`` and ``d_ha``."""
        index = {name: i for i, name in enumerate(a.body_names)}
        distances = np.asarray(a.distances, dtype=float)
        d_ha_all, d_ps_all = np.asarray(a.d_ha_all, dtype=float), self.pair_psd(a)
        out = {}
        for name in self.bodies:
            i = index.get(name)
            if bad or i is None:
                out[name] = Level.STOP
            elif name == a.body:
                out[name] = a.level
            else:
                d = distances[i]
                inside_psd, inside_hpf = np.any(d < d_ps_all[i]), np.any(d < d_ha_all[i])
                out[name] = Level.STOP if inside_psd else Level.WARN if inside_hpf else Level.CLEAR
        return out

    def _witness(self, props: Props, a: Assessment, poses: dict[str, np.ndarray], bad: bool) -> None:
        node = f"{ROOT}/witness"
        pose = poses.get(a.body)
        direction = np.asarray(a.direction, dtype=float)
        show = not bad and pose is not None and a.distance > 0 and np.all(np.isfinite(direction))
        props[(node, "visible")] = bool(show)
        if not show or pose is None:
            return
        part = self.bodies[a.body]
        centre = pose[:3, 3]
        if part.shape == "capsule":  # the link sees the segment end it faces, else the segment's side
            axis = pose[:3, 2]
            along = float(direction @ axis)
            centre = centre - np.sign(along) * (abs(along) > 1e-6) * part.length_m / 2 * axis
        length = a.distance + part.radius_m
        witness = centre - direction * length
        y = direction / np.linalg.norm(direction)
        helper = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(y, helper)
        x /= np.linalg.norm(x)
        pose = np.eye(4)
        pose[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
        pose[:3, 3] = witness
        props[(node, "transform")] = pose
        props[(f"{node}/length", "scale")] = [1.0, float(length), 1.0]


def body_pose(position: ArrayLike | None, orientation: ArrayLike | None, turned: bool) -> np.ndarray | None:
    """The 4x4 pose of a body part drawn at ``position`` (m, base frame): turned by its
    ``orientation`` (unit quaternion x, y, z, w, base frame) when ``turned`` (a capsule), else
    a translation; None when the position, or a capsule's orientation, is missing or malformed
    (:func:`~coboguider.core.quaternions.rotation_matrix`, the monitor's test)."""
    p = np.asarray((np.nan,) * 3 if position is None else position, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        return None
    pose = _translation(p)
    if turned:
        rotation = None if orientation is None else rotation_matrix(orientation)
        if rotation is None:
            return None
        pose[:3, :3] = rotation
    return pose


# --------------------------------------------------------------------------- output


def send_changes(vis: meshcat.Visualizer, props: Props, sent: Props) -> int:
    """Send the properties that differ from ``sent`` (updated in place); returns the call count."""
    calls = 0
    for key, value in props.items():
        old = sent.get(key)
        path, kind = key
        if old is not None and (old == value if kind == "hud" else np.array_equal(np.asarray(old), np.asarray(value))):
            continue
        node = vis[path]
        if kind == "transform":
            node.set_transform(value)
        else:
            node.set_property(kind, value)
        sent[key] = value
        calls += 1
    return calls


_JS_TYPES = {"scale": "vector3", "visible": "boolean"}


class Keyframes:
    """Writes frames of properties into a meshcat ``Animation``.

    A key is written where a value changes, plus the frame before the change (tracks
    interpolate linearly between keys) and the last frame, so that every track spans the
    whole animation and seeking anywhere shows the recorded state.
    """

    def __init__(self, vis: meshcat.Visualizer, fps: float):
        self.vis = vis
        self.animation = Animation(default_framerate=fps)
        self._last: dict[tuple[str, str], tuple[int, object]] = {}
        self._written: dict[tuple[str, str], int] = {}
        self.frames = 0

    def _key(self, frame: int, key: tuple[str, str], value) -> None:
        path, kind = key
        with self.animation.at_frame(self.vis, frame) as f:
            node = f[path]
            if kind == "transform":
                node.set_transform(value)
            else:
                node.set_property(kind, _JS_TYPES[kind], bool(value) if kind == "visible" else list(value))
        self._written[key] = frame

    def add(self, props: Props) -> None:
        """Append one frame."""
        i = self.frames
        for key, value in props.items():
            last = self._last.get(key)
            if last is None:
                self._key(i, key, value)
            elif not np.array_equal(np.asarray(last[1]), np.asarray(value)):
                if self._written[key] < i - 1:
                    self._key(i - 1, key, last[1])
                self._key(i, key, value)
            self._last[key] = (i, value)
        self.frames += 1

    def finish(self) -> Animation:
        """Close every track at the last frame and return the animation."""
        end = self.frames - 1
        for key, (_, value) in self._last.items():
            if self._written[key] < end:
                self._key(end, key, value)
        return self.animation
