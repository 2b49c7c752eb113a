"""The compiled core (coboguider/kinematics/pair_core.cpp) against the Python reference.

Over 10,000 random instants (100 derandomized Hypothesis examples of 100 instants each; as many again
for the HPF's robot side, a robot whose joints speed up and slow down): spheres
and capsules, both PSD modes (and both stopping models, a fixed ``d_ha``, the slider's prediction of
separation scaling), two workers (with the cell's reaction time, and each with their own), bodies
often overlapping a link. The core gives the Python path's distances, witness points, directions
and velocities to 1e-12 m (m/s) given the same call history (coal warm-starts a pair's support
search from its previous call, so both see the same instants in the same order), and the live step the same levels, deciding pairs and values,
worker by worker; a block (replay, the audit) gives what its instants give one by one. The core's own
pass over a step's inputs (``Core.live_step``) takes plain samples in one call and hands every faulty or
unusual one to the Python checks: over 10,000 steps with faults (stale, missing, malformed, out of range,
IMU-only, conflicting streams, a model check near its limit, the heartbeat guard) both monitors give the
same levels, reasons and values.

CI installs a C++ compiler, so there the core must be built: a missing core fails these tests
with the reason. Where no compiler is installed on purpose, ``COBOGUIDER_NO_COMPILER=1`` says
so, and the tests check instead that the Python path runs and says why.
"""

from __future__ import annotations

import dataclasses
import os
from types import MappingProxyType

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from coboguider.config import BodyPart, CellConfig, RobotConfig, Worker
from coboguider.core import field
from coboguider.core.field import IsoSeparation
from coboguider.core.state import Assessment, BodyState, RobotState
from coboguider.kinematics import compiled
from coboguider.kinematics.distances import WholeArmQuery
from coboguider.monitor import Monitor
from coboguider.tools.bench.step_cost import BENCH_TOOL

NO_COMPILER = os.environ.get("COBOGUIDER_NO_COMPILER") == "1"
"""Set where the install had no C++ compiler on purpose (CI has one: there the core must exist)."""

INSTANTS = 100
"""Instants per Hypothesis example (100 examples: 10,000 instants)."""

TOLERANCE_M = 1e-12

PARTS = (
    BodyPart("hand", 0.09, 0, worker="a"),
    BodyPart("forearm", 0.05, 1, shape="capsule", length_m=0.22, worker="a"),
    BodyPart("head", 0.12, 2, worker="b"),
    BodyPart("torso", 0.15, 3, shape="capsule", length_m=0.3, worker="b"),
)
ROBOT = RobotConfig(tool=BENCH_TOOL)
CELLS = {
    "constant": CellConfig(robot=ROBOT, bodies=PARTS, workers=(Worker("a"), Worker("b"))),
    "iso": CellConfig(robot=ROBOT, bodies=PARTS, workers=(Worker("a"), Worker("b"))),
}
CELLS["iso"] = dataclasses.replace(CELLS["iso"], safety=dataclasses.replace(CELLS["iso"].safety, psd_mode="iso"))
CELLS["iso, constant stopping"] = dataclasses.replace(
    CELLS["iso"],
    safety=dataclasses.replace(CELLS["iso"].safety, iso=IsoSeparation(stopping_model="constant")),
)
CELLS["iso, UR's data at 2.2 m/s"] = dataclasses.replace(  # T_s 0.57 s, interpolated in UR's table
    CELLS["iso"],
    safety=dataclasses.replace(CELLS["iso"].safety, iso=IsoSeparation(robot_max_speed_m_s=2.2, payload_kg=5.0)),
)
CELLS["iso, a configured stopping time"] = dataclasses.replace(  # an e-Series Stopping Time Limit
    CELLS["iso"],
    safety=dataclasses.replace(CELLS["iso"].safety, iso=IsoSeparation(robot_stopping_time_s=0.2)),
)
CELLS["fixed d_ha"] = dataclasses.replace(
    CELLS["constant"], safety=dataclasses.replace(CELLS["constant"].safety, fixed_d_ha_m=0.4)
)
CELLS["one sphere"] = CellConfig(robot=ROBOT, bodies=(BodyPart("hand", 0.05, 0),))
CELLS["own reaction times"] = dataclasses.replace(
    CELLS["constant"], workers=(Worker("a", reaction_time_s=0.2), Worker("b", reaction_time_s=0.45))
)
CELLS["iso, slider ahead"] = dataclasses.replace(
    CELLS["iso"], robot=dataclasses.replace(ROBOT, separation_scaling=True)
)
CELLS["iso, slider ahead, constant stopping"] = dataclasses.replace(
    CELLS["iso, constant stopping"], robot=dataclasses.replace(ROBOT, separation_scaling=True)
)

CELLS["iso, acceleration bounds, slider ahead"] = dataclasses.replace(  # field.haptic_radius's two bounds
    CELLS["iso, slider ahead"],
    safety=dataclasses.replace(CELLS["iso"].safety, hand_accel_m_s2=5.0, hand_start_accel_m_s2=1.0),
)
CELLS["constant, acceleration bounds"] = dataclasses.replace(  # moving: the pair's approach speed
    CELLS["own reaction times"],
    safety=dataclasses.replace(CELLS["constant"].safety, hand_accel_m_s2=3.0, hand_start_accel_m_s2=0.5),
)

CELLS["iso, the robot's acceleration, slider ahead"] = dataclasses.replace(  # field.haptic_radius's robot side
    CELLS["iso, acceleration bounds, slider ahead"],
    safety=dataclasses.replace(  # the shift tool's: measured speeds (no K), so that S_p leaves an HPF below d_hmax
        CELLS["iso, acceleration bounds, slider ahead"].safety,
        iso=IsoSeparation(human_speed_m_s=0.0, human_speed_far_m_s=0.0),
        robot_accel_m_s2=5.0,
    ),
)
CELLS["constant, the robot's acceleration"] = dataclasses.replace(  # and in "constant" mode (no PSD growth)
    CELLS["constant, acceleration bounds"],
    safety=dataclasses.replace(CELLS["constant, acceleration bounds"].safety, robot_accel_m_s2=50.0),
)
JOINT_ACCEL_RAD_S2 = 4.0
"""With the HPF's robot side the scenes' joint speeds follow a random walk at up to this joint
acceleration, rad/s^2 (elsewhere they are drawn anew at every step): so the measured accelerations
(monitor/joint_accel.py) are a robot's, mostly below the cells' bounds."""


def _same_ratio(a: float, b: float) -> bool:
    """Two speed ratios agree: equal (both inf), or to 1e-9 relative (the core's witness velocities
    differ from numpy's in the last bits, and a ratio divides by one)."""
    return a == b or abs(a - b) <= 1e-9 * abs(b)


def _no_core_as_said() -> None:
    """With ``COBOGUIDER_NO_COMPILER=1``: no core is loaded, the Python path runs and says why."""
    assert compiled.CORE is None, "COBOGUIDER_NO_COMPILER=1, yet the compiled core is built and loads"
    with pytest.raises(ValueError, match="not available"):
        WholeArmQuery(ROBOT, PARTS, compiled=True)
    assert Monitor(CELLS["one sphere"], announce=False).path == "python"


def _core_or_fail() -> None:
    """Fail (not skip) where the core should be built and is not."""
    assert compiled.CORE is not None, (
        f"the compiled core is not available ({compiled.CORE_REASON}); CI installs g++, so it must build. "
        "Where no C++ compiler is installed on purpose, set COBOGUIDER_NO_COMPILER=1"
    )


def _scene(rng: np.random.Generator, n_bodies: int):
    """A random joint state and body parts near the arm (about a third of them overlapping a link)."""
    q = rng.uniform(-np.pi, np.pi, 6)
    qd = rng.uniform(-1.5, 1.5, 6)
    centres = rng.uniform([-1.0, -1.0, -0.3], [1.0, 1.0, 1.3], (n_bodies, 3))
    rotations = Rotation.random(n_bodies, random_state=rng).as_matrix()
    velocities = rng.uniform(-1.0, 1.0, (n_bodies, 3))
    return q, qd, centres, rotations, velocities


@pytest.fixture(scope="module")
def queries() -> tuple[WholeArmQuery, WholeArmQuery] | None:
    if NO_COMPILER:
        _no_core_as_said()
        return None
    _core_or_fail()
    return WholeArmQuery(ROBOT, PARTS, compiled=True), WholeArmQuery(ROBOT, PARTS, compiled=False)


def _close(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max())


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_core_gives_the_python_geometry(queries, seed: int) -> None:
    if queries is None:  # COBOGUIDER_NO_COMPILER=1, checked by the fixture
        return
    core, python = queries
    rng = np.random.default_rng(seed)
    overlaps = 0
    for _ in range(INSTANTS):
        q, qd, centres, rotations, _ = _scene(rng, len(PARTS))
        a, b = core.compute(q, qd, centres, rotations), python.compute(q, qd, centres, rotations)
        overlaps += int(b.distance.min() <= 0.0)
        assert _close(a.distance, b.distance) <= TOLERANCE_M
        assert _close(a.witness, b.witness) <= TOLERANCE_M
        assert _close(a.direction, b.direction) <= TOLERANCE_M
        assert _close(a.velocity, b.velocity) <= TOLERANCE_M
    assert 0 < overlaps < INSTANTS  # both the overlap rule and the witness rule were exercised


def _both_monitors(cell: str) -> tuple[CellConfig, tuple[str, ...], Monitor, Monitor]:
    """The configuration of ``cell``, its parts' names, and its compiled and Python monitors."""
    _core_or_fail()
    config = CELLS[cell]
    fast, reference = Monitor(config, announce=False, compiled=True), Monitor(config, announce=False, compiled=False)
    assert (fast.path, reference.path) == ("compiled", "python")
    return config, tuple(b.name for b in config.bodies), fast, reference


def _steps(monitor: Monitor, rng: np.random.Generator, names: tuple[str, ...], n: int, smooth: bool | None = None):
    """``n`` live steps 2 ms apart on random scenes (a body part's samples at the robot's time); ``smooth``
    (None: where the HPF has its robot side) the joint speeds change by at most :data:`JOINT_ACCEL_RAD_S2`
    per second."""
    out = []
    smooth = monitor.config.safety.robot_accel_m_s2 > 0.0 if smooth is None else smooth
    walk = rng.uniform(-1.5, 1.5, 6)
    for i in range(n):
        t = 0.002 * i
        q, qd, centres, rotations, velocities = _scene(rng, len(names))
        if smooth:
            qd = walk = walk + rng.uniform(-JOINT_ACCEL_RAD_S2, JOINT_ACCEL_RAD_S2, 6) * 0.002
        quaternions = Rotation.from_matrix(rotations).as_quat()
        bodies = {name: BodyState(name, t, centres[k], velocities[k], quaternions[k]) for k, name in enumerate(names)}
        out.append(monitor.step(RobotState(t, q, qd), bodies, t))
    return out


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cell=st.sampled_from(sorted(CELLS)))
def test_the_compiled_step_decides_as_the_python_step(seed: int, cell: str) -> None:
    if NO_COMPILER:
        _no_core_as_said()
        return
    config, names, fast, reference = _both_monitors(cell)
    predicted = 0
    for a, b in zip(
        _steps(fast, np.random.default_rng(seed), names, INSTANTS),
        _steps(reference, np.random.default_rng(seed), names, INSTANTS),
    ):
        predicted += int(np.isfinite(b.slider_ratio))
        _same_step(a, b)
    assert (predicted > 0) == config.robot.separation_scaling  # the slider's prediction was compared


def _same_step(a: Assessment, b: Assessment) -> None:
    """The compiled step's assessment ``a`` is the Python step's ``b``: levels, pairs, values to 1e-12 m."""
    assert (a.level, a.reason, a.body, a.link) == (b.level, b.reason, b.body, b.link)
    for name in ("distance", "d_ps", "d_ha", "v_approach", "intensity"):
        assert abs(getattr(a, name) - getattr(b, name)) <= TOLERANCE_M, name
    assert _same_ratio(a.speed_ratio, b.speed_ratio) and _same_ratio(a.slider_ratio, b.slider_ratio)
    assert _close(a.direction, b.direction) <= TOLERANCE_M
    for name in ("distances", "d_ha_all", "d_ps_all", "v_approach_all"):
        assert _close(getattr(a, name), getattr(b, name)) <= TOLERANCE_M, name
    for wa, wb in zip(a.workers, b.workers, strict=True):
        assert (wa.name, wa.level, wa.body, wa.link) == (wb.name, wb.level, wb.body, wb.link)
        assert abs(wa.intensity - wb.intensity) <= TOLERANCE_M


ROBOT_SIDE = sorted(name for name, cell in CELLS.items() if cell.safety.robot_accel_m_s2 > 0.0)
"""The cells whose HPF has its robot side (``robot_accel_m_s2``)."""


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cell=st.sampled_from(ROBOT_SIDE))
def test_the_core_widens_the_field_for_the_robots_acceleration_as_the_python_step_does(seed: int, cell: str) -> None:
    """10,000 steps of a robot whose joints speed up and slow down: the compiled step's d_ha (with
    the witness points' measured accelerations towards the bodies, field.haptic_radius's robot side)
    is the Python step's to 1e-12 m, and wider than the paper's HPF wherever a link speeds up
    towards a part (and nowhere narrower)."""
    if NO_COMPILER:
        _no_core_as_said()
        return
    config, names, fast, reference = _both_monitors(cell)
    paper_config = dataclasses.replace(config, safety=dataclasses.replace(config.safety, robot_accel_m_s2=0.0))
    paper = Monitor(paper_config, announce=False, compiled=False)
    widened = 0
    for a, b, c in zip(
        _steps(fast, np.random.default_rng(seed), names, INSTANTS),
        _steps(reference, np.random.default_rng(seed), names, INSTANTS),
        _steps(paper, np.random.default_rng(seed), names, INSTANTS, smooth=True),
    ):
        _same_step(a, b)
        assert (b.d_ha_all >= c.d_ha_all - TOLERANCE_M).all()
        widened += int((b.d_ha_all > c.d_ha_all + 1e-6).any())
    assert widened > INSTANTS // 2  # the term was at work (the first step has no acceleration yet)


def test_the_core_takes_urs_stopping_time_as_the_python_path_does() -> None:
    if NO_COMPILER:
        _no_core_as_said()
        return
    _core_or_fail()
    ur = CELLS["iso, UR's data at 2.2 m/s"].safety
    assert compiled.core_safety(ur).stopping_time_s == pytest.approx(0.57) == ur.iso.stopping_time_s
    assert compiled.core_safety(CELLS["iso"].safety).stopping_time_s == pytest.approx(0.5)  # 1.5 m/s, 10 kg
    assert compiled.core_safety(CELLS["iso, a configured stopping time"].safety).stopping_time_s == 0.2


def test_a_block_gives_what_its_instants_give(queries) -> None:
    if queries is None:
        return
    # coal warm-starts each pair's support search from its previous call (GJKSolver's support hint),
    # so a result depends on the pair's history in the last bits (and more where shapes overlap):
    # two fresh queries, one given the block and one its instants, have the same history.
    core, one_by_one = (WholeArmQuery(ROBOT, PARTS, compiled=True) for _ in range(2))
    rng = np.random.default_rng(7)
    scenes = [_scene(rng, len(PARTS)) for _ in range(200)]
    q, qd, centres, rotations = (np.array([s[i] for s in scenes]) for i in range(4))
    block = core.compute_batch(q, qd, centres, rotations)
    assert (block.distance <= 0.0).any(axis=1).any() and (block.distance > 0.0).all(axis=1).any()
    for i in range(len(scenes)):
        one = one_by_one.compute(q[i], qd[i], centres[i], rotations[i])
        for name in ("distance", "witness", "direction", "velocity"):
            assert np.array_equal(getattr(block, name)[i], getattr(one, name)), name


def test_bad_input_is_refused_by_the_core(queries) -> None:
    if queries is None:
        return
    core, _ = queries
    q, qd, centres, rotations, _ = _scene(np.random.default_rng(1), len(PARTS))
    with pytest.raises(ValueError, match="orientation"):
        core.compute(q, qd, centres, None)
    with pytest.raises(ValueError, match="centres"):
        core.compute(q, qd, centres[:2], rotations)
    with pytest.raises(ValueError, match="rotations"):
        core.compute(q, qd, centres, rotations[:, :2])


def test_the_path_that_runs_is_said() -> None:
    line = compiled.core_path_line()
    if NO_COMPILER:
        assert compiled.CORE is None and compiled.CORE_PATH == "python"
        assert "python path" in line and "not built" in line, line
        _no_core_as_said()
        return
    _core_or_fail()
    assert compiled.CORE_PATH == "compiled" and "compiled path" in line, line
    assert Monitor(CELLS["one sphere"], announce=False).path == "compiled"


def test_the_core_predicts_a_passing_link_as_the_python_path_does() -> None:
    """The slider's prediction, pair by pair, over 10,000 random pairs (most of them passing their
    body; a fifth straight approaches), in both stopping models: the core's ``passing_shares`` and ``iso_allowed_ahead`` give field.passing_shares and
    field.iso_allowed_robot_speed_ahead to 1e-12."""
    if NO_COMPILER:
        _no_core_as_said()
        return
    _core_or_fail()
    rng = np.random.default_rng(27)
    n = 10_000
    d, radius = rng.uniform(-0.05, 1.5, n), rng.uniform(0.02, 0.15, n)
    toward, across = rng.uniform(-0.3, 1.5, n), rng.uniform(0.0, 1.5, n)
    across[::5] = 0.0  # straight approaches
    body = rng.uniform(-0.3, 1.0, n)
    fixed, ramp = rng.uniform(0.0, 0.2, n), rng.uniform(0.0, 0.5, n)
    window = fixed + ramp / 2.0
    share, kept = field.passing_shares(d, d + radius, toward, across, window)
    core_share, core_kept = np.array(
        [compiled.CORE.passing_shares(*x) for x in zip(d, d + radius, toward, across, window)]
    ).T
    assert np.abs(share - core_share).max() <= TOLERANCE_M and np.abs(kept - core_kept).max() <= TOLERANCE_M
    assert (kept == 0.0).any() and ((kept > 0.0) & (kept < 1.0)).any()  # passed within the window, and not yet
    assert (share < 0.5).mean() > 0.1 and (share == 1.0).mean() > 0.2  # passing links and straight ones
    for cell, extra in (("iso", 0.0), ("iso, constant stopping", 0.013)):
        safety = CELLS[cell].safety
        iso, core_s = safety.iso, compiled.core_safety(safety)
        args = (d, toward, body, iso, fixed, ramp, safety.stale_limit_s, extra)
        allowed = field.iso_allowed_robot_speed_ahead(*args, share, kept)
        core = np.array(
            [
                compiled.CORE.iso_allowed_ahead(core_s, a, v, h, extra, f, r, k, g)
                for a, v, h, f, r, k, g in zip(d, toward, body, fixed, ramp, share, kept)
            ]
        )
        assert np.abs(allowed - core).max() <= TOLERANCE_M * max(1.0, float(np.abs(allowed).max())), cell
        # a passing link is allowed at least what a straight approach is
        straight = field.iso_allowed_robot_speed_ahead(*args)
        assert (allowed >= straight - 1e-12).all() and (allowed > straight + 1e-3).any(), cell


def test_a_core_built_from_another_interface_is_refused() -> None:
    """A core built from an older pair_core.cpp (no INTERFACE: 1) returns other values: refused, not misread."""
    assert compiled.interface_mismatch(compiled.CORE_INTERFACE) is None
    reason = compiled.interface_mismatch(1)
    assert reason is not None and f"interface 1, this code calls interface {compiled.CORE_INTERFACE}" in reason
    if compiled.CORE is not None:
        assert compiled.CORE.INTERFACE == compiled.CORE_INTERFACE


def test_a_core_built_for_other_versions_is_refused() -> None:
    assert compiled.version_mismatch(("4.1.0", "3.0.3"), ("4.1.0", "3.0.3")) is None
    for running in (("4.1.1", "3.0.3"), ("4.1.0", "3.1.0")):
        reason = compiled.version_mismatch(("4.1.0", "3.0.3"), running)
        assert reason is not None and "built for pinocchio 4.1.0 / coal 3.0.3" in reason, reason


@pytest.mark.parametrize("compiled_path", [True, False])
def test_a_worker_with_a_longer_reaction_time_is_warned_further_out(compiled_path: bool) -> None:
    """Two workers' hands at one place moving alike: each HPF is ``d_ps + V_a t_r`` with the
    worker's own ``t_r`` (``[[worker]] reaction_time_s``; unset: the cell's), on either path."""
    if compiled_path and NO_COMPILER:
        _no_core_as_said()
        return
    if compiled_path:
        _core_or_fail()
    hands = (BodyPart("hand_a", 0.05, 0, worker="a"), BodyPart("hand_b", 0.05, 1, worker="b"))
    for t_r_a, t_r_b in ((0.2, 0.45), (None, 0.45)):
        config = CellConfig(
            robot=ROBOT, bodies=hands, workers=(Worker("a", reaction_time_s=t_r_a), Worker("b", reaction_time_s=t_r_b))
        )
        monitor = Monitor(config, announce=False, compiled=compiled_path)
        assert monitor.path == ("compiled" if compiled_path else "python")
        q, qd = np.array([0.0, -1.2, 1.4, -1.6, -1.57, 0.0]), np.array([0.6, 0.4, -0.3, 0.0, 0.0, 0.0])
        centre, velocity = np.array([0.75, 0.25, 0.45]), np.array([-0.9, -0.3, 0.0])  # towards the arm
        bodies = {n: BodyState(n, 0.0, centre, velocity, np.array([0.0, 0.0, 0.0, 1.0])) for n in ("hand_a", "hand_b")}
        a = monitor.step(RobotState(0.0, q, qd), bodies, 0.0)
        d_ha, v_a = a.d_ha_all, a.v_approach_all
        assert np.array_equal(a.distances[0], a.distances[1]) and np.array_equal(v_a[0], v_a[1])
        t_r = np.array([[config.reaction_time_s("a")], [config.reaction_time_s("b")]])
        assert t_r[0, 0] == (0.2 if t_r_a else config.safety.reaction_time_s)
        expected = np.minimum(config.safety.d_hmax_m, config.safety.psd_m + np.maximum(v_a, 0.0) * t_r)
        assert _close(d_ha, expected) <= TOLERANCE_M
        approaching = v_a[1] > 0.05
        assert approaching.any() and (d_ha[1][approaching] > d_ha[0][approaching] + 0.05 * 0.1).all()


FAULTS = (
    "robot missing",
    "robot stale",
    "robot from the future",
    "joint not finite",
    "joint beyond its range",
    "joint speed beyond its limit",
    "joints as integers",
    "joints of the wrong shape",
    "heartbeat guard tripped",
    "model check agrees",
    "model check at its limit",
    "model check disagrees",
    "model check not finite",
    "part missing",
    "part stale",
    "part position not finite",
    "part beyond the workspace",
    "part too fast",
    "part position as a list",
    "conflicting streams",
    "IMU only",
    "orientation missing",
    "orientation not a unit quaternion",
    "orientation a little off unit",
    "orientation as a list",
    "samples in a read-only mapping",
)
"""What the faulty steps of :func:`test_the_core_hands_faulty_inputs_to_the_python_checks` do (some are
usable inputs of an unusual type or value, which the core leaves to the Python checks too)."""


def _faulty_step(monitor: Monitor, fault: str | None, scene, t: float, names: tuple[str, ...], part: int):
    """One live step at time ``t`` (s) on ``scene`` (:func:`_scene`), with ``fault`` applied to body part ``part``."""
    q, qd, centres, rotations, velocities = scene
    quaternions = Rotation.from_matrix(rotations).as_quat()
    robot_t, tcp_pose, guard = t, None, False
    if fault == "robot stale":
        robot_t = t - 0.06
    elif fault == "robot from the future":
        robot_t = t + 0.06
    elif fault == "joint not finite":
        q = q.copy()
        q[part % 6] = np.nan
    elif fault == "joint beyond its range":
        q = q.copy()
        q[part % 6] = 7.0
    elif fault == "joint speed beyond its limit":
        qd = qd.copy()
        qd[part % 6] = 9.0
    elif fault == "joints as integers":
        q = np.round(q).astype(int)
    elif fault == "joints of the wrong shape":
        q = q[:5]
    elif fault == "heartbeat guard tripped":
        guard = True
    elif fault is not None and fault.startswith("model check"):
        check = monitor.checks.model_check
        pin.forwardKinematics(check.model, check.data, q)
        offset = {"agrees": 0.5, "at its limit": 1.0 - 1e-12, "disagrees": 1.5, "not finite": np.nan}
        gap = check.limit_m * offset[fault.removeprefix("model check ")]
        tcp_pose = np.concatenate(
            [check.data.oMi[check.joint].act(check.tcp_in_joint_m) + (gap, 0.0, 0.0), np.zeros(3)]
        )
    robot = None if fault == "robot missing" else RobotState(robot_t, q, qd, tcp_pose, guard)
    bodies = {}
    for k, name in enumerate(names):
        position, velocity, orientation = centres[k], velocities[k], quaternions[k]
        body_t, optical, conflict = t, True, ""
        if k == part:
            if fault == "part stale":
                body_t = t - 0.06
            elif fault == "part position not finite":
                position = np.array([np.nan, 0.0, 0.0])
            elif fault == "part beyond the workspace":
                position = np.array([5.1, 0.0, 0.0])
            elif fault == "part too fast":
                velocity = np.array([0.0, 10.5, 0.0])
            elif fault == "part position as a list":
                position = position.tolist()
            elif fault == "conflicting streams":
                conflict = "tracker 3 and tracker 5"
            elif fault == "IMU only":
                optical = False
            elif fault == "orientation missing":
                orientation = None
            elif fault == "orientation not a unit quaternion":
                orientation = orientation * 1.5
            elif fault == "orientation a little off unit":
                orientation = orientation * 1.05
            elif fault == "orientation as a list":
                orientation = orientation.tolist()
        if not (k == part and fault == "part missing"):
            bodies[name] = BodyState(name, body_t, position, velocity, orientation, optical, conflict)
    return monitor.step(robot, MappingProxyType(bodies) if fault == "samples in a read-only mapping" else bodies, t)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cell=st.sampled_from(sorted(CELLS)))
def test_the_core_hands_faulty_inputs_to_the_python_checks(seed: int, cell: str) -> None:
    if NO_COMPILER:
        _no_core_as_said()
        return
    _, names, fast, reference = _both_monitors(cell)
    rng = np.random.default_rng(seed)
    for i in range(INSTANTS):
        scene, t = _scene(rng, len(names)), 0.002 * i
        fault = FAULTS[rng.integers(len(FAULTS))] if rng.random() < 0.5 else None
        part = int(rng.integers(len(names)))
        a, b = (_faulty_step(m, fault, scene, t, names, part) for m in (fast, reference))
        assert (a.level, a.reason, a.inputs_ok, a.body, a.link) == (b.level, b.reason, b.inputs_ok, b.body, b.link)
        assert np.array_equal(a.sample_times, b.sample_times, equal_nan=True)
        assert _same_ratio(a.speed_ratio, b.speed_ratio) and _same_ratio(a.slider_ratio, b.slider_ratio)
        for name in ("distances", "d_ha_all", "d_ps_all", "v_approach_all"):
            assert _close(getattr(a, name), getattr(b, name)) <= TOLERANCE_M or not b.inputs_ok, name
        assert [(w.level, w.body, w.link) for w in a.workers] == [(w.level, w.body, w.link) for w in b.workers]


def test_the_core_takes_plain_samples_in_one_call_and_leaves_the_others() -> None:
    if NO_COMPILER:
        _no_core_as_said()
        return
    _core_or_fail()
    config = CELLS["iso, slider ahead"]
    names = tuple(b.name for b in config.bodies)
    core = Monitor(config, announce=False, compiled=True)._core
    q, qd, centres, rotations, velocities = _scene(np.random.default_rng(3), len(names))
    quaternions = Rotation.from_matrix(rotations).as_quat()

    def bodies(k: int | None = None, **change) -> dict[str, BodyState]:
        """Every part's plain sample at 0.01 s, with ``change`` applied to part ``k``'s."""
        plain = {n: BodyState(n, 0.01, centres[i], velocities[i], quaternions[i]) for i, n in enumerate(names)}
        if k is not None:
            plain[names[k]] = dataclasses.replace(plain[names[k]], **change)
        return plain

    robot, qdd = RobotState(0.0, q, qd), np.zeros(6)  # the joints' accelerations (monitor/joint_accel.py)
    out = core.live_step(robot, bodies(), 0.012, qdd)
    assert out is not None and out[0] == (0.0, *[0.01] * len(names))
    assert out[1].shape == (len(names), len(config.robot.links) + 1)  # the links and the tool
    capsule = next(i for i, b in enumerate(config.bodies) if b.shape == "capsule")
    for robot_sample, samples in [
        (None, bodies()),
        (RobotState(0.0, q.astype(np.float32), qd), bodies()),
        (RobotState(0.0, q, qd, guard_tripped=True), bodies()),
        (robot, {n: b for n, b in bodies().items() if n != names[1]}),
        (robot, bodies(0, optical=False)),
        (robot, bodies(0, conflict="two streams")),
        (robot, bodies(capsule, orientation=None)),
        (robot, bodies(capsule, orientation=quaternions[capsule] * 1.2)),
    ]:
        assert core.live_step(robot_sample, samples, 0.012, qdd) is None
    assert core.live_step(robot, bodies(), 0.2, qdd) is None  # every sample stale
    with pytest.raises(ValueError, match="qdd"):
        core.live_step(robot, bodies(), 0.012, np.zeros(5))
