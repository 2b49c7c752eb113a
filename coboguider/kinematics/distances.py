"""Distances and witness-point velocities between tracked body parts and the robot.

Two queries with one interface, ``compute(q, qd, centres) -> PairGeometry``:

- :class:`WholeArmQuery`: every monitored link as the convex hull of its collision mesh
  (the paper's ``conv(P)``; conservative, the hull contains the link), an optional tool
  primitive, and every body part as a sphere or a capsule (coal ``Capsule``). Pinocchio places the shapes, coal computes
  the signed distances and witness points, and the velocity of each link's witness point
  follows from the joint's spatial velocity, ``v_p = v_o + w x p`` in the world frame.
- :class:`TcpQuery`: the paper's baseline, the distance from each body sphere to the TCP point.

Frames: everything is in the controller's ``base`` frame (Pinocchio's world, see
:mod:`coboguider.kinematics.robot_models`).
Units: m, m/s, rad, rad/s.

The hot path is built around the cost of crossing into C++ from Python: result objects,
placements and Jacobian buffers are looked up once in ``__init__`` and reused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from coboguider.config import TCP_LINK, TOOL_LINK, RobotConfig, ToolShape
from coboguider.kinematics.body_shapes import BodyShapes, CapsulePairs, body_geometry, pair_centres
from coboguider.kinematics.compiled import CORE, CORE_REASON
from coboguider.kinematics.link_speed import lever_arms, link_speed_bound
from coboguider.kinematics.robot_models import add_tcp_frame, load_robot
from coboguider.kinematics.ur10 import FLANGE_FRAME

_ONES_3 = np.ones(3)

_GJK_TOLERANCE = 1e-9
"""GJK convergence tolerance of every distance query (see WholeArmQuery.__init__)."""

_INSIDE_EPS_M = 1e-6
"""Below this centre-to-witness distance the witness direction is undefined (body inside)."""


@dataclass(slots=True)
class PairGeometry:
    """Geometry of every (body, link) pair, flattened body-major: pair ``k`` is body
    ``k // n_links`` and link ``k % n_links``.

    Attributes:
        distance: signed distance between body part and link shape, m (<= 0 overlapping), (n,).
        witness: closest point on the link, base frame, m, (n, 3).
        direction: unit vector from the link's witness point to the body part's centre (a
            sphere's centre; the point of a capsule's segment nearest to the witness), (n, 3).
        velocity: velocity of the link's witness point (a point fixed to the link), base frame,
            m/s, (n, 3).
        n_links: number of links, to unflatten: ``distance.reshape(-1, n_links)``.
        read: the pairs whose witness point, direction and velocity were read (bool, the shape of
            ``distance``); the others hold NaN there. None: every pair.
        acceleration: the witness point's acceleration from the joint accelerations, ``J(q) q̈``,
            base frame, m/s^2, (n, 3) (:meth:`WholeArmQuery.witness_acceleration`); None: not computed.
    """

    distance: np.ndarray
    witness: np.ndarray
    direction: np.ndarray
    velocity: np.ndarray
    n_links: int
    read: np.ndarray | None = None
    acceleration: np.ndarray | None = None


def tool_geometry(tool: ToolShape) -> tuple[coal.ShapeBase, pin.SE3]:
    """The coal primitive of a tool and its placement in the flange frame ``tool0``."""
    if tool.shape == "box":
        shape = coal.Box(*tool.size_m)
    elif tool.shape == "cylinder":
        shape = coal.Cylinder(tool.size_m[0], tool.size_m[1])
    else:
        shape = coal.Capsule(tool.size_m[0], tool.size_m[1])
    rotation = pin.rpy.rpyToMatrix(np.asarray(tool.rpy_rad, dtype=float))
    return shape, pin.SE3(rotation, np.asarray(tool.xyz_m, dtype=float))


def hull_geometry(collision: pin.GeometryModel, link: str) -> tuple[coal.ConvexBase, pin.GeometryObject]:
    """The convex shape (coal ``Convex``) of a link in a :func:`load_robot` collision model,
    with its geometry object."""
    obj = next(g for g in collision.geometryObjects if g.name == f"{link}_0")
    return obj.geometry, obj


class WholeArmQuery:
    """Signed distances body parts <-> every monitored link hull (and tool), with velocities.

    Args:
        robot: links to monitor and the optional tool.
        bodies: each body part (a sphere's radius in m, or a configured sphere or capsule), in
            the order of the ``centres`` rows.
        compiled: take the compiled core (:mod:`coboguider.kinematics.compiled`) for :meth:`compute`
            and :meth:`compute_batch`: None where it is built, False never (the Python reference),
            True always (an error where it is not built).
    """

    def __init__(self, robot: RobotConfig, bodies: BodyShapes, compiled: bool | None = None):
        self.model, collision, _ = load_robot(robot.model)
        self.data = self.model.createData()
        self.geom_model = pin.GeometryModel()
        link_joints: list[int] = []
        self.link_names: tuple[str, ...] = robot.arm_links
        centroids = []  # per link: its shape's centroid in the shape's own frame (the frame oMg places)
        spheres: list[tuple[int, np.ndarray, float]] = []  # per link: joint, centre (joint frame), radius
        for link in robot.links:
            hull, obj = hull_geometry(collision, link)
            self.geom_model.addGeometryObject(
                pin.GeometryObject(link, obj.parentJoint, obj.parentFrame, obj.placement, hull)
            )
            link_joints.append(obj.parentJoint)
            points = hull.points()
            centre = points.mean(axis=0)
            centroids.append(centre)
            radius = float(np.sqrt(((points - centre) ** 2).sum(axis=1).max()))
            spheres.append((obj.parentJoint, obj.placement.act(centre), radius))
        if robot.tool is not None:
            flange = self.model.getFrameId(FLANGE_FRAME)
            frame = self.model.frames[flange]
            shape, placement = tool_geometry(robot.tool)
            tool_placement = frame.placement * placement
            self.geom_model.addGeometryObject(
                pin.GeometryObject(TOOL_LINK, frame.parentJoint, flange, tool_placement, shape)
            )
            link_joints.append(frame.parentJoint)
            shape.computeLocalAABB()
            centroids.append(np.array(shape.aabb_center))  # a coal primitive is centred on its own origin
            spheres.append((frame.parentJoint, tool_placement.act(centroids[-1]), shape.aabb_radius))
        n_links = len(self.link_names)
        shapes = [body_geometry(b) for b in bodies]
        body_ids = [
            self.geom_model.addGeometryObject(pin.GeometryObject(f"body_{i}", 0, 0, pin.SE3.Identity(), shape))
            for i, (shape, _, _) in enumerate(shapes)
        ]
        body_radii_m = [radius for _, radius, _ in shapes]
        self._capsules = CapsulePairs.of([length for _, _, length in shapes], n_links)
        self._capsule_bodies = [i for i, (_, _, length) in enumerate(shapes) if length > 0.0]
        for b in body_ids:
            for link_id in range(n_links):
                self.geom_model.addCollisionPair(pin.CollisionPair(link_id, b))
        self.geom_data = pin.GeometryData(self.geom_model)
        for request in self.geom_data.distanceRequests:
            # coal's default (1e-6) leaves witness points up to ~1 mm apart between calls on the
            # same input (distances agree, being second order in the witness error); 1e-9 makes
            # them repeatable to ~1 µm at no measurable cost.
            request.gjk_tolerance = _GJK_TOLERANCE
        self.n_bodies = len(body_ids)
        self._results = list(self.geom_data.distanceResults)
        self._body_placements = [self.geom_data.oMg[b] for b in body_ids]
        self._link_placements = [self.geom_data.oMg[i] for i in range(n_links)]
        joint_of_pair = np.tile(np.asarray(link_joints), self.n_bodies)
        # chain[k, p] = 1 when joint k + 1 moves the link of pair p (the base, joint 0, is fixed).
        self._chain_of_pair = (np.arange(1, self.model.njoints)[:, None] <= joint_of_pair[None, :]) * 1.0
        self.n_links = n_links
        self._radius_of_pair = np.repeat(np.asarray(body_radii_m, dtype=float), n_links)
        self._centroids_in_shape = np.asarray(centroids)
        """Each link's centroid in its shape's frame, m, (n_links, 3): world = ``oMg[link].act(centroid)``."""
        self.lever_arms_m = lever_arms(self.model, spheres)  # per (link, joint), m (link_speed.lever_arms)
        if compiled and CORE is None:
            raise ValueError(f"the compiled core is not available: {CORE_REASON}")
        self.core: Any = None
        """The compiled core (``pair_core.Core``, on a copy of this query's geometry data), or None."""
        if CORE is not None and compiled is not False:
            self.core = CORE.Core(
                self.model,
                self.geom_model,
                self.geom_data,
                n_links,
                np.ascontiguousarray(self._chain_of_pair[:, :n_links]),
                np.asarray(body_radii_m, dtype=float),
                np.asarray([length / 2.0 for _, _, length in shapes], dtype=float),
                self._centroids_in_shape,
            )

    @property
    def path(self) -> str:
        """``compiled`` or ``python``: which path :meth:`compute` and :meth:`compute_batch` take."""
        return "python" if self.core is None else "compiled"

    def link_speed_bound(self, qd: np.ndarray) -> np.ndarray:
        """The largest speed of any point of each link, m/s, (..., n_links), at ``qd`` (rad/s, (..., 6))."""
        return link_speed_bound(self.lever_arms_m, qd)

    @property
    def needs_rotations(self) -> bool:
        """Whether a body part is a capsule, whose placement needs its orientation."""
        return self._capsules is not None

    def compute(
        self, q: np.ndarray, qd: np.ndarray, centres: np.ndarray, rotations: np.ndarray | None = None
    ) -> PairGeometry:
        """Geometry of every (body, link) pair at one instant.

        Args:
            q: joint positions, rad, shape (6,).
            qd: joint velocities, rad/s, shape (6,).
            centres: body part centres, base frame, m, shape (n_bodies, 3).
            rotations: body part orientations (rotation matrices, base frame), shape
                (n_bodies, 3, 3); needed when a part is a capsule (:attr:`needs_rotations`).
        """
        if self.core is not None:
            distance, witness, direction, velocity = self.core.geometry(q, qd, centres, rotations)
            return PairGeometry(distance, witness, direction, velocity, self.n_links)
        return self.pair_geometry(self.distances(q, centres, rotations), qd, centres, None, rotations)

    def distances(self, q: np.ndarray, centres: np.ndarray, rotations: np.ndarray | None = None) -> np.ndarray:
        """Signed distance of every pair at one instant, m, (n_pairs,); the witness points wait in
        coal's results for :meth:`pair_geometry`. Arguments as in :meth:`compute`."""
        self.place_and_query(q, centres, rotations)
        return np.array([result.min_distance for result in self._results])

    def pair_geometry(
        self,
        distance: np.ndarray,
        qd: np.ndarray,
        centres: np.ndarray,
        read: np.ndarray | None = None,
        rotations: np.ndarray | None = None,
    ) -> PairGeometry:
        """The geometry of the last :meth:`distances` call (which gave ``distance``): witness points,
        directions and velocities of the pairs of ``read`` (bool (n_pairs,), from the decision's
        ``screen_pairs``; None: all), NaN for the others; other arguments as in :meth:`compute`."""
        results = self._results
        if read is None:
            witness = np.array([result.getNearestPoint1() for result in results])
        else:
            witness = np.full((len(results), 3), np.nan)
            witness[read] = [result.getNearestPoint1() for result, wanted in zip(results, read.tolist()) if wanted]
        overlap = distance.min() <= 0.0
        centroids = self._centroids_world() if overlap else None
        centres = pair_centres(centres, rotations, self._capsules, witness)
        geo = self._finish(distance, witness, self.data.J, qd, centres, centroids)
        geo.read = read
        return geo

    def compute_batch(
        self, q: np.ndarray, qd: np.ndarray, centres: np.ndarray, rotations: np.ndarray | None = None
    ) -> PairGeometry:
        """Geometry of every pair at T instants: arrays get a leading axis of length T.

        Args:
            q, qd: joint positions (rad) and velocities (rad/s), shape (T, 6).
            centres: body part centres, base frame, m, shape (T, n_bodies, 3).
            rotations: body part orientations, shape (T, n_bodies, 3, 3) (see :meth:`compute`).

        The compiled core decides the overlap rule of the directions sample by sample (as
        :meth:`compute`); the Python path over the whole block: where a block holds an overlap,
        the directions of its other samples' pairs may differ in the last bits (``|offset|``
        against ``distance + radius``, equal to coal's tolerance).
        """
        if self.core is not None:
            distance, witness, direction, velocity = self.core.geometry_block(q, qd, centres, rotations)
            return PairGeometry(distance, witness, direction, velocity, self.n_links)
        n_samples, n_pairs = len(q), len(self._results)
        distances, witnesses, jacobians = [], [], []
        results, data, query = self._results, self.data, self.place_and_query
        for i in range(n_samples):  # the C++ calls and the reads of their results, nothing else
            query(q[i], centres[i], None if rotations is None else rotations[i])
            distances += [result.min_distance for result in results]
            witnesses += [result.getNearestPoint1() for result in results]
            jacobians.append(data.J.copy())  # data.J is a view on Pinocchio's buffer
        distance = np.array(distances).reshape(n_samples, n_pairs)
        witness = np.concatenate(witnesses).reshape(n_samples, n_pairs, 3)
        overlap = distance.min(axis=1) <= 0.0
        centroids = np.full((n_samples, self.n_links, 3), np.nan)
        for k in np.flatnonzero(overlap):  # rare: place the links again for their centroids
            query(q[k], centres[k], None if rotations is None else rotations[k])
            centroids[k] = self._centroids_world()
        centres = pair_centres(centres, rotations, self._capsules, witness)
        return self._finish(distance, witness, np.array(jacobians), qd, centres, centroids if overlap.any() else None)

    def place_and_query(self, q: np.ndarray, centres: np.ndarray, rotations: np.ndarray | None = None) -> None:
        """Kinematics, shape placements and coal distances for one instant."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateGeometryPlacements(model, data, self.geom_model, self.geom_data)
        for placement, centre in zip(self._body_placements, centres):
            placement.translation = centre
        if self._capsules is not None:
            if rotations is None:
                raise ValueError("a capsule body part needs its orientation (rotations)")
            for body in self._capsule_bodies:
                self._body_placements[body].rotation = rotations[body]
        pin.computeDistances(self.geom_model, self.geom_data)

    def _centroids_world(self) -> np.ndarray:
        """World positions of the link centroids at the current placements, (n_links, 3)."""
        return np.array([p.act(c) for p, c in zip(self._link_placements, self._centroids_in_shape)])

    def _finish(
        self,
        distance: np.ndarray,
        witness: np.ndarray,
        jacobian: np.ndarray,
        qd: np.ndarray,
        centres: np.ndarray,
        centroids: np.ndarray | None,
    ) -> PairGeometry:
        """Velocities and directions from coal's results; works with or without a leading time axis."""
        velocity = self._point_velocity(jacobian, qd, witness)
        if centres.shape[-2] != witness.shape[-2]:  # one centre per body: the same for its links
            centres = np.repeat(centres, self.n_links, axis=-2)
        offset = centres - witness
        # Outside a link the part's witness lies on the segment centre -> link witness (for a
        # capsule, from the segment's nearest point), so |centre - witness| = distance + radius;
        # overlapping pairs get their own case.
        norm = distance + self._radius_of_pair
        if centroids is not None:  # some pair overlaps: the link centroids were placed
            offset, norm = self._overlap_directions(offset, witness, distance, centroids)
        return PairGeometry(distance, witness, offset / norm[..., None], velocity, self.n_links)

    def _point_velocity(self, jacobian: np.ndarray, qd: np.ndarray, witness: np.ndarray) -> np.ndarray:
        """Velocity of each pair's witness point (fixed to its link) at joint speeds ``qd``, m/s."""
        # Spatial velocity (world frame) of each pair's link: on a serial chain it is the sum
        # of the world Jacobian's columns of the joints up to the link's, weighted by qd.
        twist = jacobian @ (qd[..., :, None] * self._chain_of_pair)
        velocity: np.ndarray = twist[..., :3, :].swapaxes(-1, -2) + _cross(twist[..., 3:, :].swapaxes(-1, -2), witness)
        return velocity

    def witness_acceleration(self, q: np.ndarray, qdd: np.ndarray, geo: PairGeometry) -> np.ndarray:
        """The acceleration of each pair's witness point from the joint accelerations, ``J(q) q̈``,
        base frame, m/s^2, (n_pairs, 3); NaN for the pairs ``geo`` did not read. ``q`` must be the
        configuration of the last :meth:`distances` (or Python :meth:`compute`), which gave ``geo``:
        its Jacobians are reused.

        ``J(q) q̈`` is the point's acceleration when the joints speed up from rest; the
        velocity-product term ``J̇ q̇`` (the centripetal and Coriolis accelerations of a link
        turning at constant joint speeds) is left out: the monitor already takes a link's
        velocity as it is (``V_a``), and what this adds is its change of speed along its path.

        Args:
            q: joint positions, rad, (6,).
            qdd: joint accelerations, rad/s^2, (6,).
            geo: the pair geometry of that instant (its witness points).
        """
        del q  # the Jacobians of the last query are those at q
        return self._point_velocity(self.data.J, qdd, geo.witness)

    def _overlap_directions(
        self, offset: np.ndarray, witness: np.ndarray, distance: np.ndarray, centroids: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Directions for overlapping pairs, where coal's witness points are unreliable.

        A centre still outside the link keeps the witness direction; a centre on or inside
        it (deeper than its radius) points away from the link's centroid (straight up if it
        sits on the centroid).
        """
        offset = offset.copy()
        norm = np.sqrt((offset * offset).sum(axis=-1))
        inside = (distance <= 0.0) & ((norm <= _INSIDE_EPS_M) | (distance <= -self._radius_of_pair))
        for index in zip(*np.nonzero(inside)):
            link = index[-1] % self.n_links
            away = offset[index] + witness[index] - centroids[index[:-1] + (link,)]
            offset[index] = away if away @ away > _INSIDE_EPS_M**2 else (0.0, 0.0, 1.0)
            norm[index] = np.sqrt(offset[index] @ offset[index])
        return offset, norm


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
_CROSS = np.ascontiguousarray(_LEVI_CIVITA.transpose(1, 2, 0).reshape(9, 3))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis as one matrix product (np.cross is slow on small arrays)."""
    product: np.ndarray = (a[..., :, None] * b[..., None, :]).reshape(a.shape[:-1] + (9,)) @ _CROSS
    return product


class TcpQuery:
    """The paper's baseline: distance from each body part to the TCP point.

    ``distance = |c - p_tcp| - r`` (the paper's hand-to-TCP distance less the part's radius,
    so both queries compare with the same PSD; for a capsule ``c`` is its segment's point
    nearest to the TCP).

    Args:
        robot: the TCP offset ``tcp_xyz_m`` in ``tool0``.
        bodies: each body part (see :class:`WholeArmQuery`).
    """

    link_names = (TCP_LINK,)

    def __init__(self, robot: RobotConfig, bodies: BodyShapes):
        self.model, _, _ = load_robot(robot.model)
        self._tcp = add_tcp_frame(self.model, robot.tcp_xyz_m)
        self.data = self.model.createData()
        shapes = [body_geometry(b) for b in bodies]
        self._radii = np.asarray([radius for _, radius, _ in shapes], dtype=float)
        self._capsules = CapsulePairs.of([length for _, _, length in shapes], 1)
        self.n_bodies = len(shapes)
        self.n_links = 1

    @property
    def needs_rotations(self) -> bool:
        """Whether a body part is a capsule, whose placement needs its orientation."""
        return self._capsules is not None

    def compute(
        self, q: np.ndarray, qd: np.ndarray, centres: np.ndarray, rotations: np.ndarray | None = None
    ) -> PairGeometry:
        """Geometry of every (body, TCP) pair; see :meth:`WholeArmQuery.compute`."""
        p, v = self._tcp_state(q, qd)
        return self._finish(p, v, centres, rotations)

    def compute_batch(
        self, q: np.ndarray, qd: np.ndarray, centres: np.ndarray, rotations: np.ndarray | None = None
    ) -> PairGeometry:
        """Geometry at T instants; see :meth:`WholeArmQuery.compute_batch`."""
        p, v = np.empty((len(q), 3)), np.empty((len(q), 3))
        for i in range(len(q)):
            p[i], v[i] = self._tcp_state(q[i], qd[i])
        return self._finish(p[:, None, :], v[:, None, :], centres, rotations)

    def witness_acceleration(self, q: np.ndarray, qdd: np.ndarray, geo: PairGeometry) -> np.ndarray:
        """The TCP's acceleration from the joint accelerations, ``J(q) q̈``, at ``q`` (rad), base
        frame, m/s^2, one row per pair (see :meth:`WholeArmQuery.witness_acceleration`)."""
        _, a = self._tcp_state(q, qdd)  # the TCP's velocity is linear in the joint speeds
        return np.broadcast_to(a, geo.witness.shape).copy()

    def _tcp_state(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (m) and linear velocity (m/s), base frame."""
        pin.forwardKinematics(self.model, self.data, q, qd)
        p = pin.updateFramePlacement(self.model, self.data, self._tcp).translation
        v = pin.getFrameVelocity(self.model, self.data, self._tcp, pin.LOCAL_WORLD_ALIGNED).linear
        return p, v

    def _finish(self, p: np.ndarray, v: np.ndarray, centres: np.ndarray, rotations: np.ndarray | None) -> PairGeometry:
        if self._capsules is not None and rotations is None:
            raise ValueError("a capsule body part needs its orientation (rotations)")
        tcp = np.broadcast_to(p, centres.shape)
        offset = pair_centres(centres, rotations, self._capsules, tcp) - p
        norm = np.sqrt((offset * offset) @ _ONES_3)
        if norm.min() < _INSIDE_EPS_M:
            offset[norm < _INSIDE_EPS_M] = (0.0, 0.0, 1.0)
            norm = np.where(norm < _INSIDE_EPS_M, 1.0, norm)
        witness, velocity = np.empty(offset.shape), np.empty(offset.shape)
        witness[...], velocity[...] = p, v
        return PairGeometry(norm - self._radii, witness, offset / norm[..., None], velocity, 1)


def distance_query(robot: RobotConfig, bodies: BodyShapes, compiled: bool | None = None) -> WholeArmQuery | TcpQuery:
    """The distance query of the method ``robot`` selects: the paper's TCP point when
    ``robot.tcp_only``, else every monitored link and the tool (``compiled``: as in
    :class:`WholeArmQuery`; the TCP query is Python only)."""
    return TcpQuery(robot, bodies) if robot.tcp_only else WholeArmQuery(robot, bodies, compiled)
