"""Whole-arm distance queries against independent references.

- pybullet's getClosestPoints on the same URDF (an independent engine), placed in ``base``;
- coal's exact distance to the original (non-convex) meshes;
- finite differences of the body-fixed witness point for the velocities.
"""

import coal
import numpy as np
import pinocchio as pin
import pytest

from coboguider.config import UR10_LINKS, RobotConfig, ToolShape
from coboguider.kinematics.compiled import CORE_PATH
from coboguider.kinematics.distances import TcpQuery, WholeArmQuery
from coboguider.kinematics.robot_models import BASE_LINK_IN_BASE, load_robot
from coboguider.kinematics.ur10 import JOINT_NAMES, load_urdf

RADIUS = 0.05
ROBOT = RobotConfig(model="ur10")
"""The model whose meshes the URDF (and so pybullet) has."""


def random_samples(n, seed, query):
    """Random configurations and hand centres in the UR10's workspace, hand outside every link."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(-np.pi, np.pi, 6)
        c = rng.uniform([-1.3, -1.3, -0.3], [1.3, 1.3, 1.5], 3)
        if np.linalg.norm(c) > 1.5:
            continue
        geo = query.compute(q, np.zeros(6), c[None])
        if geo.distance.min() > 0.005:
            out.append((q, c, geo.distance.copy()))
    return out


@pytest.fixture(scope="module")
def query():
    return WholeArmQuery(ROBOT, (RADIUS,))


def test_joint_order_is_the_controllers():
    model, _, _ = load_urdf()
    assert tuple(model.names[1:]) == JOINT_NAMES


def test_distances_agree_with_pybullet(query):
    from coboguider.kinematics.pybullet_reference import PybulletReference

    reference = PybulletReference(RADIUS)
    try:
        samples = random_samples(2000, 1, query)
        worst = 0.0
        for q, c, distance in samples:
            reference.set_state(q, c)
            for k, link in enumerate(UR10_LINKS):
                worst = max(worst, abs(reference.distance(link) - distance[k]))
        print(f"max |coal hull - pybullet| over {len(samples)} samples x 7 links: {worst * 1e3:.3f} mm")
        assert worst < 0.002
    finally:
        reference.close()


def test_hull_distance_never_exceeds_mesh_distance(query):
    model, collision, _ = load_urdf()  # the meshes themselves, world = base_link
    data = model.createData()
    meshes = {g.name[:-2]: g for g in collision.geometryObjects if g.name[:-2] in UR10_LINKS}
    sphere = coal.Sphere(RADIUS)
    request, worst_gap = coal.DistanceRequest(), 0.0
    for q, c, distance in random_samples(300, 2, query):
        pin.forwardKinematics(model, data, q)
        for k, link in enumerate(UR10_LINKS):
            g = meshes[link]
            placement = BASE_LINK_IN_BASE * data.oMi[g.parentJoint] * g.placement
            result = coal.DistanceResult()
            coal.distance(
                g.geometry,
                coal.Transform3s(placement.rotation, placement.translation),
                sphere,
                coal.Transform3s(np.eye(3), c),
                request,
                result,
            )
            assert distance[k] <= result.min_distance + 1e-6, (link, q, c)
            worst_gap = max(worst_gap, result.min_distance - distance[k])
    print(f"largest mesh - hull distance: {worst_gap * 1e3:.1f} mm (hull is conservative)")


def test_body_inside_a_link_has_non_positive_distance(query):
    q = np.array([0.3, -1.0, 1.2, -0.4, 0.9, 0.1])
    query.place_and_query(q, np.zeros((1, 3)))  # the Python path's placements (the core keeps its own)
    forearm = UR10_LINKS.index("forearm_link")
    centroid = query._link_placements[forearm].act(query._centroids_in_shape[forearm])
    geo = query.compute(q, np.zeros(6), centroid[None])
    assert geo.distance[forearm] <= 0.0
    np.testing.assert_allclose(np.linalg.norm(geo.direction, axis=1), 1.0)


def test_witness_velocities_match_finite_differences(query):
    model, _, _ = load_robot(ROBOT.model)
    data = model.createData()
    rng = np.random.default_rng(3)
    dt, worst = 1e-6, 0.0
    for q, c, _ in random_samples(200, 4, query):
        qd = rng.uniform(-1.5, 1.5, 6)
        geo = query.compute(q, qd, c[None])
        pin.forwardKinematics(model, data, q)
        frames = [data.oMi[j].copy() for j in range(model.njoints)]
        pin.forwardKinematics(model, data, pin.integrate(model, q, qd * dt))
        for k in range(len(UR10_LINKS)):
            joint = query.geom_model.geometryObjects[k].parentJoint
            local = frames[joint].actInv(geo.witness[k])
            fd = (data.oMi[joint].act(local) - geo.witness[k]) / dt
            worst = max(worst, np.linalg.norm(fd - geo.velocity[k]))
    assert worst < 1e-4


def test_tool_is_a_monitored_link():
    tool = ToolShape("cylinder", (0.04, 0.2), (0.0, 0.0, 0.1))
    q_with = WholeArmQuery(RobotConfig(model="ur10", tool=tool), (RADIUS,))
    assert q_with.link_names[-1] == "tool"
    model, _, _ = load_robot(ROBOT.model)
    data = model.createData()
    q = np.array([0.0, -1.2, 1.4, -1.6, -1.57, 0.0])
    pin.framesForwardKinematics(model, data, q)
    flange = data.oMf[model.getFrameId("tool0")]
    tip = flange.act(np.array([0.0, 0.0, 0.2 + RADIUS + 0.03]))  # 3 cm beyond the tool's end cap
    geo = q_with.compute(q, np.zeros(6), tip[None])
    assert geo.distance[-1] == pytest.approx(0.03, abs=1e-6)
    assert geo.distance[:-1].min() > geo.distance[-1]


def test_tcp_query_is_point_distance_less_radius():
    tcp = TcpQuery(RobotConfig(model="ur10", tcp_xyz_m=(0.0, 0.0, 0.1)), (RADIUS,))
    model, _, _ = load_robot(ROBOT.model)
    data = model.createData()
    q, qd = np.array([0.2, -1.0, 1.0, -1.0, 0.5, 0.0]), np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    pin.framesForwardKinematics(model, data, q)
    p = data.oMf[model.getFrameId("tool0")].act(np.array([0.0, 0.0, 0.1]))
    c = p + np.array([0.3, 0.4, 0.0])
    geo = tcp.compute(q, qd, c[None])
    assert geo.distance[0] == pytest.approx(0.5 - RADIUS)
    np.testing.assert_allclose(geo.direction[0], [0.6, 0.8, 0.0])
    # base rotation at 0.3 rad/s: TCP speed = 0.3 * horizontal distance from the base axis
    assert np.linalg.norm(geo.velocity[0]) == pytest.approx(0.3 * np.linalg.norm(p[:2]), rel=1e-6)


def test_batch_equals_one_at_a_time(query):
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-np.pi, np.pi, (300, 6)), rng.uniform(-1.0, 1.0, (300, 6))
    centres = rng.uniform(-0.8, 0.8, (300, 1, 3))  # many inside or overlapping links
    batch = query.compute_batch(q, qd, centres)
    for i in range(len(q)):
        one = query.compute(q[i], qd[i], centres[i])
        for name in ("distance", "witness", "direction", "velocity"):
            np.testing.assert_allclose(getattr(batch, name)[i], getattr(one, name), atol=1e-9, err_msg=name)
    assert (batch.distance <= 0).any()


def test_capsule_distances_agree_with_pybullet():
    """A capsule body part (the forearm's shape) against pybullet's capsule over 2000 random poses."""
    from scipy.spatial.transform import Rotation

    from coboguider.config import BodyPart
    from coboguider.kinematics.pybullet_reference import PybulletReference

    radius, length = 0.05, 0.22
    capsule = BodyPart("forearm", radius, shape="capsule", length_m=length)
    query = WholeArmQuery(ROBOT, (capsule,))
    reference = PybulletReference(radius, capsule_length_m=length)
    rng = np.random.default_rng(7)
    try:
        worst, n = 0.0, 0
        while n < 2000:
            q = rng.uniform(-np.pi, np.pi, 6)
            c = rng.uniform([-1.3, -1.3, -0.3], [1.3, 1.3, 1.5], 3)
            rotation = Rotation.random(random_state=rng)
            geo = query.compute(q, np.zeros(6), c[None], rotation.as_matrix()[None])
            if np.linalg.norm(c) > 1.5 or geo.distance.min() <= 0.005:
                continue
            n += 1
            reference.set_state(q, c, rotation.as_quat())
            for k, link in enumerate(UR10_LINKS):
                worst = max(worst, abs(reference.distance(link) - geo.distance[k]))
        print(f"max |coal capsule - pybullet capsule| over {n} poses x 7 links: {worst * 1e3:.3f} mm")
        assert worst < 0.002
    finally:
        reference.close()


def test_capsule_direction_points_from_the_witness_to_the_nearest_axis_point():
    """Outside a link, witness + (distance + r) * direction lands on the capsule's axis segment."""
    from scipy.spatial.transform import Rotation

    from coboguider.config import BodyPart

    radius, length = 0.05, 0.22
    query = WholeArmQuery(ROBOT, (BodyPart("forearm", radius, shape="capsule", length_m=length),))
    rng = np.random.default_rng(8)
    checked = 0
    while checked < 200:
        q, c = rng.uniform(-np.pi, np.pi, 6), rng.uniform([-1.0, -1.0, 0.0], [1.0, 1.0, 1.2], 3)
        rotation = Rotation.random(random_state=rng).as_matrix()
        geo = query.compute(q, np.zeros(6), c[None], rotation[None])
        if geo.distance.min() <= 0.005:
            continue
        checked += 1
        on_axis = geo.witness + (geo.distance + radius)[:, None] * geo.direction
        along = (on_axis - c) @ rotation[:, 2]
        off_axis = on_axis - c - along[:, None] * rotation[:, 2]
        assert np.all(np.abs(along) <= length / 2 + 1e-6)
        assert np.abs(off_axis).max() < 1e-4


def test_a_block_with_capsule_parts_gives_what_each_instant_gives():
    """compute_batch and compute agree with capsule parts (their per-pair centres are taken for
    every capsule at once, over the block's leading axis too). Witness points repeat to ~1 µm
    between calls (GJK's warm start differs), so directions to ~1e-5."""
    import pinocchio as pin

    from coboguider.kinematics.distances import WholeArmQuery
    from coboguider.tools.bench.step_cost import BENCH_TOOL, WORKER_PARTS

    query = WholeArmQuery(RobotConfig(tool=BENCH_TOOL), WORKER_PARTS)
    rng = np.random.default_rng(8)
    n, n_parts = 40, len(WORKER_PARTS)
    q, qd = rng.uniform(-np.pi, np.pi, (n, 6)), rng.uniform(-1.0, 1.0, (n, 6))
    centres = rng.uniform([-1.2, -1.2, -0.2], [1.2, 1.2, 1.4], (n, 1, 3)) + rng.uniform(-0.3, 0.3, (n, n_parts, 3))
    quaternions = rng.normal(size=(n, n_parts, 4))
    rotations = np.array([[pin.Quaternion(x / np.linalg.norm(x)).matrix() for x in row] for row in quaternions])
    block = query.compute_batch(q, qd, centres, rotations)
    for i in range(n):
        one = query.compute(q[i], qd[i], centres[i], rotations[i])
        assert np.allclose(one.distance, block.distance[i], atol=1e-9)
        assert np.allclose(one.direction, block.direction[i], atol=1e-4)


PLACED_TOOL = ToolShape("cylinder", (0.05, 0.2), (0.02, 0.01, 0.1), rpy_rad=(0.3, 0.2, 0.1))
"""A tool whose shape is placed off the flange (turned and shifted): its geometry's placement is not the identity."""


def _independent_centroid(link: str, q: np.ndarray) -> np.ndarray:
    """The world centroid of ``link``'s shape at ``q``, m, from the robot model's own frames (not the query's
    placements): the tool's cylinder centre from ``tool0`` and its configured placement; the base link's hull
    centroid (mesh frame) turned by the URDF's ``base_link`` placement in ``base``."""
    model, collision, _ = load_robot(ROBOT.model)
    if link == "tool":
        data = model.createData()
        pin.framesForwardKinematics(model, data, q)
        rotation = pin.rpy.rpyToMatrix(np.asarray(PLACED_TOOL.rpy_rad))
        placement = data.oMf[model.getFrameId("tool0")] * pin.SE3(rotation, np.asarray(PLACED_TOOL.xyz_m))
        return placement.translation.copy()
    hull = next(g for g in collision.geometryObjects if g.name == f"{link}_0").geometry
    return BASE_LINK_IN_BASE.act(np.asarray(hull.points()).mean(axis=0))


@pytest.mark.parametrize("compiled", [False, None])
@pytest.mark.parametrize("link", ["tool", "base_link"])
def test_a_body_deep_inside_a_placed_shape_points_away_from_its_centroid(link: str, compiled: bool | None):
    """A body whose centre is deep inside a shape placed off its joint (the tool, turned and shifted off the
    flange; the base link's mesh, turned by pi in ``base``) points away from the shape's own centroid: the
    centroid is placed once (both paths: the Python reference, and the compiled core where it is built)."""
    query = WholeArmQuery(RobotConfig(model="ur10", tool=PLACED_TOOL), (0.02,), compiled=compiled)
    assert query.path == ("python" if compiled is False else CORE_PATH)
    k = query.link_names.index(link)
    q = np.array([0.4, -1.1, 1.3, -1.2, 0.8, 0.5])
    centroid = _independent_centroid(link, q)
    for offset in ([0.012, 0.0, 0.0], [0.0, -0.008, 0.006], [-0.005, 0.004, -0.01]):
        centre = centroid + np.asarray(offset)
        geo = query.compute(q, np.zeros(6), centre[None])
        assert geo.distance[k] <= -0.02  # deeper than the body's radius: the centroid rule
        expected = np.asarray(offset) / np.linalg.norm(offset)
        np.testing.assert_allclose(geo.direction[k], expected, atol=1e-9)
