"""The meshcat scene of the cell and what it shows at one instant.

The scene (all under ``/meshcat/coboguider``, robot base frame, metres):

- ``robot/<geom>``: the UR10's visual (DAE) meshes.
- ``fields/<link>/<colour>``: for every monitored link, three pre-coloured copies (CLEAR green,
  WARN amber, STOP red) of its two fields; the link's level shows one copy, hides the others:

  * ``psd``: the PSD shell, the link's convex hull grown by ``psd_m`` (its Minkowski sum with
    a ball), built as the convex hull of the hull's vertices plus a polyhedral ball that
    contains the true ball: drawn outside the true shell by at most
    ``psd_m * (1/rho - 1)`` (:func:`inflated_hull`), about 8 mm at 0.25 m.
  * ``hpf``: the Haptic Potential Field shell at ``d_ha``: the capsule fitted around the hull
    (:func:`fit_capsule`) grown by ``d_ha``, as an open cylinder and two hemispheres scaled
    each frame. It contains the true shell and is drawn outside it by at most the capsule's
    own deviation from the hull (:attr:`LinkField.capsule_deviation_m`, see docs/viewer.md).

- ``bodies/<name>/<colour>``: each tracked body part as a sphere of its radius.
- ``witness``: a thin rod from the threatening link's witness point to the body centre.
- ``tcp_field/size/<colour>``: the paper's TCP-only field, a sphere of radius ``d_ha`` around
  the TCP (off unless asked for; always on in a TCP-only run).
- ``hud``: a panel facing the default camera: level word, threatening pair, distance,
  ``d_ha`` and ``V_a`` as digit glyphs switched by visibility (meshcat 0.3.2 has no text, and
  only visibility and transforms survive in an exported animation).

:class:`CellScene` builds it (:meth:`CellScene.build`) and turns one instant
``(q, body positions, assessment)`` into the scene properties to set
(:meth:`CellScene.frame`); :func:`send_changes` sends only what changed to a live viewer and
:class:`Keyframes` writes frames into a meshcat ``Animation``.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from dataclasses import dataclass

import coal
import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.animation import Animation
from PIL import Image, ImageDraw, ImageFont
from pinocchio.visualize.meshcat_visualizer import DaeMeshGeometry
from scipy.spatial import ConvexHull

from coboguider.config import TOOL_LINK, CellConfig, ToolShape
from coboguider.kinematics.distances import hull_geometry, tool_geometry
from coboguider.kinematics.ur10 import FLANGE_FRAME, load_ur10
from coboguider.state import Assessment, Level
from coboguider.viewer import LEVEL_RGB, level_hex

ROOT = "coboguider"
COLOURS = {Level.CLEAR: "clear", Level.WARN: "warn", Level.STOP: "stop"}
"""Node name of each level's pre-coloured copy."""
CAMERA_TARGET_M = np.array([0.0, 0.0, 0.5])
"""Point the default camera orbits around, base frame, m."""
CAMERA_YAW_RAD = -math.pi / 4
CAMERA_SCALE = 0.85
"""meshcat 0.3.2 ignores ``position`` sent to its camera; the view is set by moving the
camera rig ``/Cameras/default`` instead (translation to the target, yaw, uniform scale of
the rig's default camera offset (3, 0, 1) m in the rig's z-up frame)."""
PSD_OPACITY = 0.35
HPF_OPACITY = 0.13
WITNESS_RADIUS_M = 0.006
BALL_SUBDIVISIONS = 2
"""Icosphere subdivisions of the polyhedral ball used to grow hulls (162 directions)."""

Props = dict[tuple[str, str], object]
"""Scene properties of one instant: (node path, "transform" | "scale" | "visible") -> value.
A "transform" is a rigid 4x4 matrix; "scale" a 3-list; "visible" a bool. No node carries
both a dynamic transform and a scale (a live ``set_transform`` would reset the scale)."""


# --------------------------------------------------------------------------- geometry


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: vertices (n, 3) on the unit sphere and outward triangles (m, 3)."""
    t = (1 + 5**0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(i: int, j: int) -> int:
            key = (min(i, j), max(i, j))
            if key not in cache:
                m = verts[i] + verts[j]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return np.array(verts), np.array(faces, dtype=np.uint32)


def outer_ball(subdivisions: int = BALL_SUBDIVISIONS) -> tuple[np.ndarray, float]:
    """Directions whose convex hull contains the unit ball, and the factor ``1/rho`` applied.

    ``rho`` is the inradius of the icosphere polytope; its vertices divided by ``rho`` span a
    polytope that contains the unit ball and lies within ``1/rho`` of the centre.
    """
    verts, faces = icosphere(subdivisions)
    normals = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    rho = float(np.abs((normals * verts[faces[:, 0]]).sum(axis=1)).min())
    return verts / rho, 1.0 / rho


def convex_mesh(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of points as vertices and outward-oriented triangles."""
    hull = ConvexHull(points)
    used = np.unique(hull.simplices)
    index = np.full(len(points), -1)
    index[used] = np.arange(len(used))
    vertices = points[used]
    faces = index[hull.simplices]
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    outward = (np.cross(b - a, c - a) * hull.equations[:, :3]).sum(axis=1) < 0
    faces[outward] = faces[outward][:, ::-1]
    return vertices, faces.astype(np.uint32)


def inflated_hull(points: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The convex hull of ``points`` grown by ``radius_m``, as an outer polyhedral approximation.

    Returns vertices (m), outward triangles and the maximum distance by which the drawn shell
    lies outside the true one, ``radius_m * (1/rho - 1)`` (0 for radius 0).
    """
    if radius_m <= 0:
        vertices, faces = convex_mesh(points)
        return vertices, faces, 0.0
    directions, factor = outer_ball()
    grown = (points[:, None, :] + radius_m * directions[None, :, :]).reshape(-1, 3)
    vertices, faces = convex_mesh(grown)
    return vertices, faces, radius_m * (factor - 1.0)


@dataclass(frozen=True)
class Capsule:
    """A capsule: the points within ``radius_m`` of the segment ``a``-``b`` (link frame, m)."""

    a: np.ndarray
    b: np.ndarray
    radius_m: float

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.b - self.a))

    def frame(self) -> np.ndarray:
        """4x4 transform from the capsule frame (origin at ``a``, z along a->b) to the link frame."""
        axis = self.b - self.a
        z = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-9 else np.array([0.0, 0.0, 1.0])
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        out = np.eye(4)
        out[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        out[:3, 3] = self.a
        return out


def fit_capsule(points: np.ndarray) -> Capsule:
    """The capsule around ``points`` along their principal axis (through the middle of their
    cross-section), radius the largest distance of a point from that axis, segment as short
    as covering every point allows."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    axis = vt[0]
    across = (points - centre) @ vt[1:].T  # the axis passes through the middle of the cross-section
    centre = centre + 0.5 * (across.min(axis=0) + across.max(axis=0)) @ vt[1:]
    rel = points - centre
    t = rel @ axis
    perp = np.linalg.norm(rel - t[:, None] * axis, axis=1)
    radius = float(perp.max())
    reach = np.sqrt(np.maximum(radius**2 - perp**2, 0.0))
    t_lo, t_hi = float((t + reach).min()), float((t - reach).max())
    if t_lo > t_hi:  # squat: a sphere covers it
        mid = 0.5 * (t_lo + t_hi)
        c = centre + mid * axis
        return Capsule(c, c.copy(), float(np.linalg.norm(points - c, axis=1).max()))
    return Capsule(centre + t_lo * axis, centre + t_hi * axis, radius)


def capsule_deviation_m(capsule: Capsule, hull_points: np.ndarray, samples: int = 24) -> float:
    """Largest distance from a point of the capsule's surface to the convex hull of ``hull_points``.

    Because the capsule contains the hull, this bounds how far the capsule grown by any
    radius lies outside the hull grown by the same radius.
    """
    vertices, faces = convex_mesh(hull_points)
    hull = coal.Convex.convexHull([v for v in vertices.astype(float)], False, "Qt")
    probe = coal.Sphere(1e-9)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    frame = capsule.frame()
    theta = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    ring = np.column_stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)])
    pts = [ring * capsule.radius_m + [0, 0, z] for z in np.linspace(0, capsule.length_m, samples)]
    directions, _ = icosphere(2)
    pts += [capsule.radius_m * directions[directions[:, 2] <= 0],
            capsule.radius_m * directions[directions[:, 2] >= 0] + [0, 0, capsule.length_m]]
    local = np.vstack(pts) @ frame[:3, :3].T + frame[:3, 3]
    worst = 0.0
    identity = coal.Transform3s()
    for p in local:
        result.clear()
        place = coal.Transform3s(np.eye(3), p)
        worst = max(worst, coal.distance(hull, identity, probe, place, request, result))
    return worst


def tool_points(tool: ToolShape, segments: int = 24) -> np.ndarray:
    """Surface points of a tool primitive in its own frame (its convex hull is the primitive)."""
    theta = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    if tool.shape == "box":
        h = np.asarray(tool.size_m) / 2
        return np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    radius, length = tool.size_m
    ring = np.column_stack([radius * np.cos(theta), radius * np.sin(theta), np.zeros_like(theta)])
    if tool.shape == "cylinder":
        return np.vstack([ring + [0, 0, -length / 2], ring + [0, 0, length / 2]])
    ball, _ = icosphere(2)
    return np.vstack([radius * ball + [0, 0, -length / 2], radius * ball + [0, 0, length / 2]])


def hemisphere(segments: int = 24, rings: int = 8, up: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Unit hemisphere (z >= 0 if ``up``, else z <= 0), open at the equator; vertices, triangles."""
    verts = []
    for i in range(rings + 1):
        phi = (np.pi / 2) * i / rings  # 0 at the equator
        for j in range(segments):
            th = 2 * np.pi * j / segments
            verts.append((np.cos(phi) * np.cos(th), np.cos(phi) * np.sin(th), np.sin(phi)))
    faces = []
    for i in range(rings):
        for j in range(segments):
            a, b = i * segments + j, i * segments + (j + 1) % segments
            c, d = a + segments, b + segments
            faces += [(a, b, d), (a, d, c)]
    verts = np.array(verts)
    faces = np.array(faces, dtype=np.uint32)
    if not up:
        verts[:, 2] *= -1
        faces = faces[:, ::-1].copy()
    return verts, faces


def open_cylinder(length_m: float, segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Unit-radius open cylinder from z = 0 to z = ``length_m``; vertices, triangles."""
    th = 2 * np.pi * np.arange(segments) / segments
    ring = np.column_stack([np.cos(th), np.sin(th), np.zeros(segments)])
    verts = np.vstack([ring, ring + [0, 0, length_m]])
    faces = []
    for j in range(segments):
        a, b = j, (j + 1) % segments
        faces += [(a, b, b + segments), (a, b + segments, a + segments)]
    return verts, np.array(faces, dtype=np.uint32)


class MeshGeometry(mg.Geometry):
    """A triangle mesh with vertex normals (and optional uv), as a three.js BufferGeometry."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None,
                 uv: np.ndarray | None = None):
        super().__init__()
        self.vertices = np.asarray(vertices, dtype=np.float32)
        self.faces = np.asarray(faces, dtype=np.uint32)
        self.normals = vertex_normals(self.vertices, self.faces) if normals is None else normals
        self.uv = uv

    def lower(self, object_data):
        attrs = {
            "position": mg.pack_numpy_array(self.vertices.T),
            "normal": mg.pack_numpy_array(np.asarray(self.normals, dtype=np.float32).T),
        }
        if self.uv is not None:
            attrs["uv"] = mg.pack_numpy_array(np.asarray(self.uv, dtype=np.float32).T)
        return {"uuid": self.uuid, "type": "BufferGeometry",
                "data": {"attributes": attrs, "index": mg.pack_numpy_array(self.faces.T)}}


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals of a triangle mesh."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    out = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(out, faces[:, k], n)
    return out / np.maximum(np.linalg.norm(out, axis=1), 1e-12)[:, None]


# --------------------------------------------------------------------------- text


GLYPHS = "0123456789+-"
"""Glyphs of a HUD digit cell."""
HUD_ROWS = ("d     ~#.## m", "d_ha   #.## m", "V_a   ~#.## m/s")
"""HUD number rows: fixed text, ``~`` a sign cell, ``#`` a digit cell (one character a cell)."""
HUD_CELL_M = (0.075, 0.12)
"""Width and height of a HUD character cell, m."""
_TEXT_PX = 64


def _font(size_px: int) -> ImageFont.ImageFont:
    return ImageFont.load_default(size=size_px)


def text_png(cells: str, *, fg=(20, 20, 20), bg=(255, 255, 255, 0), px: int = _TEXT_PX,
             cell_aspect: float = HUD_CELL_M[0] / HUD_CELL_M[1], monospace: bool = True) -> bytes:
    """PNG of a text: each character centred in its own cell (monospace layout) or as one string."""
    font = _font(int(px * 0.8))
    cell_w = int(round(px * cell_aspect))
    if monospace:
        image = Image.new("RGBA", (cell_w * len(cells), px), bg)
        draw = ImageDraw.Draw(image)
        for i, ch in enumerate(cells):
            if ch != " ":
                draw.text((i * cell_w + cell_w / 2, px / 2), ch, font=font, fill=fg, anchor="mm")
    else:
        width = int(draw_width(cells, font)) + px // 2
        image = Image.new("RGBA", (width, px), bg)
        ImageDraw.Draw(image).text((width / 2, px / 2), cells, font=font, fill=fg, anchor="mm")
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


def draw_width(text: str, font: ImageFont.ImageFont) -> float:
    """Width of ``text`` in pixels."""
    left, _, right, _ = font.getbbox(text)
    return right - left


def text_quad(png: bytes, width_m: float, height_m: float, *, left: float = 0.0, bottom: float = 0.0):
    """A textured rectangle in the local x-y plane facing +z, lower-left corner at (left, bottom)."""
    v = np.array([[0, 0, 0], [width_m, 0, 0], [width_m, height_m, 0], [0, height_m, 0]]) + [left, bottom, 0]
    geometry = MeshGeometry(v, np.array([[0, 1, 2], [0, 2, 3]]), normals=np.tile([0.0, 0.0, 1.0], (4, 1)),
                            uv=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float))
    texture = mg.ImageTexture(image=mg.PngImage(png))
    return geometry, mg.MeshBasicMaterial(map=texture, transparent=True, opacity=1.0)


def format_cells(value: float, signed: bool, digits: int = 3) -> str | None:
    """The sign and digit cells of a number shown as ``[s]d.dd`` (clamped), None if not finite."""
    if not math.isfinite(value):
        return None
    limit = 10 ** (digits - 2) - 0.01
    v = min(max(value, -limit), limit)
    v = 0.0 if round(v, 2) == 0 else v  # no "-0.00"
    text = f"{abs(v):.2f}".replace(".", "").rjust(digits, "0")
    return (("-" if v < 0 else "+") if signed else "") + text


# --------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class LinkField:
    """Display geometry of one monitored link (shapes in the link's geometry frame, m).

    Attributes:
        name: link name (or ``"tool"``).
        parent_joint: Pinocchio joint moving it.
        placement: geometry frame in the joint frame.
        hull_points: vertices of its convex hull (the monitored shape).
        capsule: the capsule fitted around the hull (HPF shell before growing).
        capsule_deviation_m: how far the capsule lies outside the hull at most.
        psd_vertices, psd_faces: the PSD shell mesh.
        psd_deviation_m: how far the PSD shell lies outside the true one at most.
    """

    name: str
    parent_joint: int
    placement: pin.SE3
    hull_points: np.ndarray
    capsule: Capsule
    capsule_deviation_m: float
    psd_vertices: np.ndarray
    psd_faces: np.ndarray
    psd_deviation_m: float


def link_fields(config: CellConfig) -> tuple[LinkField, ...]:
    """The display geometry of every monitored link and the tool (hulls as the monitor's)."""
    model, collision, _ = load_ur10()
    out = []
    psd = config.safety.psd_m
    for link in config.robot.links:
        hull, obj = hull_geometry(collision, link)
        out.append(_link_field(link, obj.parentJoint, obj.placement, np.asarray(hull.points()), psd))
    tool = config.robot.tool
    if tool is not None:
        flange = model.frames[model.getFrameId(FLANGE_FRAME)]
        _, placement = tool_geometry(tool)
        out.append(_link_field(TOOL_LINK, flange.parentJoint, flange.placement * placement,
                               tool_points(tool), psd))
    return tuple(out)


def _link_field(name: str, joint: int, placement: pin.SE3, points: np.ndarray, psd_m: float) -> LinkField:
    capsule = fit_capsule(points)
    vertices, faces, deviation = inflated_hull(points, psd_m)
    return LinkField(name, joint, pin.SE3(placement), points, capsule,
                     capsule_deviation_m(capsule, points), vertices, faces, deviation)


def camera_rig() -> np.ndarray:
    """Transform of ``/Cameras/default``: target, yaw and scale (see :data:`CAMERA_SCALE`)."""
    c, s = math.cos(CAMERA_YAW_RAD), math.sin(CAMERA_YAW_RAD)
    out = np.eye(4)
    out[:3, :3] = CAMERA_SCALE * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out[:3, 3] = CAMERA_TARGET_M
    return out


def camera_position() -> np.ndarray:
    """World position of the default camera, m (meshcat's offset (3, 0, 1) through the rig)."""
    return (camera_rig() @ [3.0, 0.0, 1.0, 1.0])[:3]


def _translation(p: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = p
    return out


def _material(level: Level, opacity: float) -> mg.Material:
    if opacity >= 1.0:
        return mg.MeshLambertMaterial(color=level_hex(level))
    return mg.MeshLambertMaterial(color=level_hex(level), transparent=True, opacity=opacity,
                                  depthWrite=False)


class CellScene:
    """The cell's scene: layout, building, and the properties of one instant.

    Args:
        config: the cell configuration (links, tool, bodies, PSD).
        tcp_only: the recording/monitor is the paper's TCP-only method (no link fields; the
            TCP field is shown). None reads ``config.robot.tcp_only``.
        show_tcp_field: also draw the TCP-only field in a whole-arm run.
    """

    def __init__(self, config: CellConfig, *, tcp_only: bool | None = None, show_tcp_field: bool = False):
        self.config = config
        self.tcp_only = config.robot.tcp_only if tcp_only is None else tcp_only
        self.show_tcp_field = show_tcp_field or self.tcp_only
        self.model, _, self.visual = load_ur10()
        self.data = self.model.createData()
        self.visual_data = pin.GeometryData(self.visual)
        self.fields = () if self.tcp_only else link_fields(config)
        self.link_names = ("tcp",) if self.tcp_only else tuple(f.name for f in self.fields)
        self.body_radii = {b.name: b.radius_m for b in config.bodies}
        flange = self.model.getFrameId(FLANGE_FRAME)
        frame = self.model.frames[flange]
        self.model.addFrame(pin.Frame("viewer_tcp", frame.parentJoint, flange,
                                      frame.placement * pin.SE3(np.eye(3), np.asarray(config.robot.tcp_xyz_m, float)),
                                      pin.FrameType.OP_FRAME))
        self.data = self.model.createData()
        self._tcp = self.model.getFrameId("viewer_tcp")
        self.pairs = tuple((b, lk) for b in self.body_radii for lk in self.link_names)

    # ----------------------------------------------------------------- building

    def build(self, vis: meshcat.Visualizer) -> None:
        """Send the whole scene (meshes, shells, spheres, HUD, camera) to a visualizer."""
        root = vis[ROOT]
        root.delete()
        vis["/Cameras/default"].set_transform(camera_rig())
        for g in self.visual.geometryObjects:
            dae = DaeMeshGeometry(g.meshPath)
            dae.set_scale(np.asarray(g.meshScale))
            dae.path = root[f"robot/{g.name}"].path
            vis.window.send(dae)
        for f in self.fields:
            self._build_field(root[f"fields/{f.name}"], f)
        for name, radius in self.body_radii.items():
            for level, colour in COLOURS.items():
                root[f"bodies/{name}/{colour}"].set_object(mg.Sphere(radius), _material(level, 1.0))
        root["witness/length/half"].set_transform(_translation([0, 0.5, 0]))
        root["witness/length/half/rod"].set_object(
            mg.Cylinder(1.0, WITNESS_RADIUS_M), mg.MeshLambertMaterial(color=0x202020))
        for level, colour in COLOURS.items():
            root[f"tcp_field/size/{colour}"].set_object(mg.Sphere(1.0), _material(level, HPF_OPACITY * 1.5))
        root["tcp_field"].set_property("visible", self.show_tcp_field)
        self._build_hud(root["hud"])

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

    def hud_pose(self) -> np.ndarray:
        """Pose of the HUD panel: facing the default camera, left of the robot, base frame."""
        d = CAMERA_TARGET_M - camera_position()
        d /= np.linalg.norm(d)
        right = np.cross(d, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, d)
        out = np.eye(4)
        out[:3, :3] = np.column_stack([right, up, -d])
        out[:3, 3] = CAMERA_TARGET_M - 2.2 * right + 0.3 * up
        return out

    def _build_hud(self, hud) -> None:
        hud.set_transform(self.hud_pose())
        w, h = HUD_CELL_M
        words = {"clear": ("CLEAR", Level.CLEAR), "warn": ("WARN", Level.WARN),
                 "stop": ("STOP", Level.STOP), "bad_input": ("STOP: bad input", Level.STOP)}
        row_y = [h * (len(HUD_ROWS) - 1 - i) for i in range(len(HUD_ROWS))]
        top = row_y[0] + 1.4 * h
        for key, (word, level) in words.items():
            png = text_png(word, fg=(255, 255, 255), bg=LEVEL_RGB[level] + (255,), monospace=False,
                           px=_TEXT_PX)
            aspect = Image.open(io.BytesIO(png)).size
            hud[f"level/{key}"].set_object(*text_quad(png, 1.3 * h * aspect[0] / aspect[1], 1.3 * h, bottom=top))
        for k, (body, link) in enumerate(self.pairs):
            png = text_png(f"{body} - {link}", monospace=False)
            aspect = Image.open(io.BytesIO(png)).size
            hud[f"pair/{k}"].set_object(*text_quad(png, h * aspect[0] / aspect[1], h, bottom=-1.2 * h))
        glyph_png = {g: text_png(g) for g in GLYPHS}
        for r, row in enumerate(HUD_ROWS):
            fixed = "".join(" " if ch in "~#" else ch for ch in row)
            hud[f"row{r}/text"].set_object(*text_quad(text_png(fixed), w * len(row), h, bottom=row_y[r]))
            for c, ch in enumerate(row):
                if ch not in "~#":
                    continue
                for g in GLYPHS:
                    hud[f"row{r}/cell{c}/{g}"].set_object(
                        *text_quad(glyph_png[g], w, h, left=c * w, bottom=row_y[r]))

    # ----------------------------------------------------------------- one instant

    def frame(self, q: np.ndarray, body_positions: Mapping[str, np.ndarray], a: Assessment) -> Props:
        """Scene properties showing robot configuration ``q`` (rad), the body centres (base
        frame, m) and an assessment. Bad input (``inputs_ok`` False or NaN) shows STOP everywhere."""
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
        link_level, link_d_ha = self._per_link(a, bad)
        for f in self.fields:
            node = f"{base}fields/{f.name}"
            props[(node, "transform")] = (self.data.oMi[f.parent_joint] * f.placement).homogeneous
            level = link_level[f.name]
            radius = f.capsule.radius_m + link_d_ha[f.name]
            for lv, colour in COLOURS.items():
                props[(f"{node}/{colour}", "visible")] = lv == level
            shown = f"{node}/{COLOURS[level]}/hpf"
            props[(f"{shown}/cyl", "scale")] = [radius, radius, 1.0]
            props[(f"{shown}/cap_a", "scale")] = [radius] * 3
            props[(f"{shown}/at_b/cap_b", "scale")] = [radius] * 3
        body_level = self._per_body(a, bad)
        centres = {}
        for name in self.body_radii:
            p = np.asarray(body_positions.get(name, (np.nan,) * 3), dtype=float)
            ok = p.shape == (3,) and bool(np.all(np.isfinite(p)))
            props[(f"{base}bodies/{name}", "visible")] = ok
            if ok:
                centres[name] = p
                props[(f"{base}bodies/{name}", "transform")] = _translation(p)
            for lv, colour in COLOURS.items():
                props[(f"{base}bodies/{name}/{colour}", "visible")] = lv == body_level[name]
        self._witness(props, a, centres, bad)
        if self.show_tcp_field:
            tcp = self.data.oMf[self._tcp].translation
            props[(f"{base}tcp_field", "transform")] = _translation(tcp)
            d_ha = link_d_ha.get("tcp", a.d_ha)
            r = d_ha if math.isfinite(d_ha) else self.config.safety.psd_m
            props[(f"{base}tcp_field/size", "scale")] = [r] * 3
            level = Level.STOP if bad else link_level.get("tcp", a.level)
            for lv, colour in COLOURS.items():
                props[(f"{base}tcp_field/size/{colour}", "visible")] = lv == level
        self._hud(props, a, bad)
        return props

    def _per_link(self, a: Assessment, bad: bool) -> tuple[dict[str, Level], dict[str, float]]:
        """Level and shown ``d_ha`` of each link: raw comparison of every body's distance with
        the PSD and its ``d_ha``; the threatening link shows the assessment's level (hysteresis)."""
        psd = self.config.safety.psd_m
        levels: dict[str, Level] = {}
        d_has: dict[str, float] = {}
        index = {name: i for i, name in enumerate(a.link_names)}
        for link in self.link_names:
            j = index.get(link)
            if bad or j is None:
                levels[link], d_has[link] = Level.STOP, psd
                continue
            d = np.asarray(a.distances, dtype=float)[:, j]
            d_ha = np.asarray(a.d_ha_all, dtype=float)[:, j]
            k = int(np.nanargmin(d - d_ha)) if np.any(np.isfinite(d - d_ha)) else 0
            d_has[link] = float(d_ha[k]) if math.isfinite(d_ha[k]) else psd
            if link == a.link:
                levels[link] = a.level
            elif np.nanmin(d) < psd:
                levels[link] = Level.STOP
            elif np.nanmin(d - d_ha) < 0:
                levels[link] = Level.WARN
            else:
                levels[link] = Level.CLEAR
        return levels, d_has

    def _per_body(self, a: Assessment, bad: bool) -> dict[str, Level]:
        psd = self.config.safety.psd_m
        index = {name: i for i, name in enumerate(a.body_names)}
        out = {}
        for name in self.body_radii:
            i = index.get(name)
            if bad or i is None:
                out[name] = Level.STOP
            elif name == a.body:
                out[name] = a.level
            else:
                d = np.asarray(a.distances, dtype=float)[i]
                d_ha = np.asarray(a.d_ha_all, dtype=float)[i]
                out[name] = (Level.STOP if np.nanmin(d) < psd
                             else Level.WARN if np.nanmin(d - d_ha) < 0 else Level.CLEAR)
        return out

    def _witness(self, props: Props, a: Assessment, centres: dict[str, np.ndarray], bad: bool) -> None:
        node = f"{ROOT}/witness"
        centre = centres.get(a.body)
        direction = np.asarray(a.direction, dtype=float)
        show = not bad and centre is not None and a.distance > 0 and np.all(np.isfinite(direction))
        props[(node, "visible")] = bool(show)
        if not show:
            return
        length = a.distance + self.body_radii[a.body]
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

    def _hud(self, props: Props, a: Assessment, bad: bool) -> None:
        node = f"{ROOT}/hud"
        shown_level = "bad_input" if bad else COLOURS[a.level]
        for key in ("clear", "warn", "stop", "bad_input"):
            props[(f"{node}/level/{key}", "visible")] = key == shown_level
        for k, (body, link) in enumerate(self.pairs):
            props[(f"{node}/pair/{k}", "visible")] = not bad and (body, link) == (a.body, a.link)
        values = (a.distance, a.d_ha, a.v_approach)
        for r, row in enumerate(HUD_ROWS):
            cells = [c for c, ch in enumerate(row) if ch in "~#"]
            text = None if bad else format_cells(values[r], signed=row[cells[0]] == "~", digits=row.count("#"))
            for i, c in enumerate(cells):
                for g in GLYPHS:
                    props[(f"{node}/row{r}/cell{c}/{g}", "visible")] = text is not None and text[i] == g


# --------------------------------------------------------------------------- output


def send_changes(vis: meshcat.Visualizer, props: Props, sent: Props) -> int:
    """Send the properties that differ from ``sent`` (updated in place); returns the call count."""
    calls = 0
    for key, value in props.items():
        old = sent.get(key)
        if old is not None and np.array_equal(old, value):
            continue
        path, kind = key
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
            elif not np.array_equal(last[1], value):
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
