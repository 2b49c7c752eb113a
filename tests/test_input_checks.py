"""The live step's input checks (coboguider.monitor.input_checks) and the limits they apply
(coboguider.monitor.limits): each problem is named in its reason, and each limit holds at its
exact boundary (inclusive) and fails just past it."""

import math

import numpy as np
import pytest

from coboguider.config import CellConfig
from coboguider.core.reasons import Reason
from coboguider.core.state import BodyState, RobotState
from coboguider.core.ur_models import MODELS
from coboguider.kinematics.ur10 import JOINT_NAMES
from coboguider.monitor.input_checks import InputChecks, sample_time
from coboguider.monitor.limits import (
    JOINT_POSITION_TOLERANCE_RAD,
    JOINT_SPEED_TOLERANCE,
    MAX_BODY_POSITION_M,
    body_range_reason,
    joint_limits,
    robot_in_range,
    robot_range_reason,
)

CONFIG = CellConfig().with_safety(stale_limit_s=0.0625, imu_only_limit_s=0.25)  # exact in binary: ages at the limit
STALE_S = CONFIG.safety.stale_limit_s
Q = np.array([0.0, -0.6, 0.9, -1.8, -1.57, 0.0])


@pytest.fixture
def checks():
    return InputChecks(CONFIG)


def body(t=1.0, position=(0.5, 0.0, 0.3), velocity=(0.0, 0.0, 0.0), **kw):
    return BodyState("hand", t, np.asarray(position, dtype=float), np.asarray(velocity, dtype=float), **kw)


def test_a_good_robot_sample_passes_at_both_ends_of_the_stale_window(checks):
    for age in (0.0, STALE_S, -STALE_S):
        assert checks.robot_problem(RobotState(1.0, Q, np.zeros(6)), 1.0 + age) is None, age


def test_a_missing_robot_sample_is_named(checks):
    assert checks.robot_problem(None, 1.0) == Reason("stale", "no robot sample")


@pytest.mark.parametrize("age", [STALE_S + 0.0078125, -STALE_S - 0.0078125])
def test_a_robot_sample_past_the_stale_limit_says_its_age(checks, age):
    why = checks.robot_problem(RobotState(1.0, Q, np.zeros(6)), 1.0 + age)
    assert why == Reason("stale", f"robot sample stale: age {age:.3f} s outside ±{STALE_S:.3f} s")


@pytest.mark.parametrize(
    "q, qd",
    [(np.zeros(5), np.zeros(6)), (np.zeros(6), np.zeros(7)), ([0.0] * 6, np.zeros(6)), (np.zeros(6), [0.0] * 6)],
)
def test_a_malformed_robot_sample_says_its_shapes(checks, q, qd):
    why = checks.robot_problem(RobotState(1.0, q, qd), 1.0)
    assert why == Reason(
        "bad_input", f"robot sample malformed: q shape {np.shape(q)}, qd shape {np.shape(qd)}, expected (6,)"
    )


def test_a_robot_joint_out_of_range_is_named(checks):
    qd = np.zeros(6)
    qd[2] = 10.0  # the elbow far beyond its 3.14 rad/s
    why = checks.robot_problem(RobotState(1.0, Q, qd), 1.0)
    assert why is not None and why.kind == "bad_input"
    assert why.text.startswith("robot joint elbow_joint at 10.000 rad/s: out of range")


def test_a_tripped_heartbeat_guard_is_a_stop_of_its_own_kind(checks):
    why = checks.robot_problem(RobotState(1.0, Q, np.zeros(6), guard_tripped=True), 1.0)
    assert why is not None and why.kind == "guard" and why.text.startswith("heartbeat guard tripped:")


def test_a_tcp_pose_the_model_disagrees_with_is_stop_and_one_it_agrees_with_is_not(checks):
    model = checks.model_check
    model.disagreement_m(Q, np.zeros(6))
    tcp = np.zeros(6)
    tcp[:3] = model.data.oMi[model.joint].act(model.tcp_in_joint_m)
    assert checks.robot_problem(RobotState(1.0, Q, np.zeros(6), tcp), 1.0) is None
    far = tcp.copy()
    far[0] += 0.1
    assert checks.robot_problem(RobotState(1.0, Q, np.zeros(6), far), 1.0) == model.message(0.1)
    assert model.message(0.1).kind == "model_check"


def test_the_joint_limits_are_the_models_with_their_tolerances():
    for model in MODELS.values():
        q_limit, qd_limit = joint_limits(model)
        assert q_limit.tolist() == [x + JOINT_POSITION_TOLERANCE_RAD for x in model.joint_position_limit_rad]
        assert qd_limit.tolist() == [x * JOINT_SPEED_TOLERANCE for x in model.joint_speed_limit_rad_s]


def test_a_robot_state_is_in_range_up_to_its_limits_inclusive():
    limits = joint_limits(CONFIG.robot.ur_model)
    q_limit, qd_limit = limits
    assert robot_in_range(q_limit, qd_limit, limits) and robot_in_range(-q_limit, -qd_limit, limits)
    for i in range(6):
        for limit, put in ((q_limit, "q"), (qd_limit, "qd")):
            past = limit.copy()
            past[i] = np.nextafter(limit[i], np.inf)
            state = (past, np.zeros(6)) if put == "q" else (np.zeros(6), past)
            assert not robot_in_range(*state, limits), (i, put)
            state = (-past, np.zeros(6)) if put == "q" else (np.zeros(6), -past)
            assert not robot_in_range(*state, limits), (i, put)
        nan = np.zeros(6)
        nan[i] = np.nan
        assert not robot_in_range(nan, np.zeros(6), limits) and not robot_in_range(np.zeros(6), nan, limits)
    block = np.stack([np.zeros(6), q_limit * 2])
    assert robot_in_range(block, np.zeros((2, 6)), limits).tolist() == [True, False]
    assert robot_in_range(np.zeros((2, 6)), block * qd_limit / q_limit, limits).tolist() == [True, False]


def test_the_range_reason_names_the_first_joint_out_of_range():
    model = CONFIG.robot.ur_model
    q = np.zeros(6)
    q[3], q[4] = 7.0, np.nan
    assert robot_range_reason(q, np.zeros(6), model).text == (
        f"robot joint {JOINT_NAMES[3]} at 7.000 rad: out of range (not finite or beyond the "
        f"{model.label}'s ±{model.joint_position_limit_rad[3]:.3f} rad)"
    )
    q[3] = 0.0
    assert robot_range_reason(q, np.zeros(6), model).text.startswith(f"robot joint {JOINT_NAMES[4]} at nan rad:")
    qd = np.zeros(6)
    qd[1], qd[5] = -9.0, 9.0
    assert robot_range_reason(np.zeros(6), qd, model).text == (
        f"robot joint {JOINT_NAMES[1]} at -9.000 rad/s: out of range (not finite or beyond the "
        f"{model.label}'s speed limit {model.joint_speed_limit_rad_s[1]:.3f} rad/s)"
    )
    qd[1] = 0.0
    assert robot_range_reason(np.zeros(6), qd, model).text.startswith(f"robot joint {JOINT_NAMES[5]} at 9.000 rad/s")


def test_a_good_body_sample_passes_at_both_ends_of_the_stale_window():
    checks = InputChecks(CONFIG)
    for age in (0.0, STALE_S, -STALE_S):
        assert checks.body_problem("hand", body(), 1.0 + age) is None, age


def test_body_problems_are_named(checks):
    assert checks.body_problem("hand", None, 1.0) == Reason("stale", "no sample of body part 'hand'")
    for age in (STALE_S + 0.0078125, -STALE_S - 0.0078125):
        assert checks.body_problem("hand", body(), 1.0 + age) == Reason(
            "stale", f"hand sample stale: age {age:.3f} s outside ±{STALE_S:.3f} s"
        )
    conflict = "stream 'hand' from 10.0.0.5:9000 and 10.0.0.6:9000"
    assert checks.body_problem("hand", body(conflict=conflict), 1.0) == Reason(
        "bad_input", f"conflicting mocap streams for hand: {conflict}"
    )
    malformed = BodyState("hand", 1.0, np.zeros(2), np.zeros(3))
    assert checks.body_problem("hand", malformed, 1.0) == Reason(
        "bad_input", "hand sample malformed: position shape (2,), velocity shape (3,)"
    )
    malformed = BodyState("hand", 1.0, [0.0, 0.0, 0.0], np.zeros(3))
    assert checks.body_problem("hand", malformed, 1.0) == Reason(
        "bad_input", "hand sample malformed: position shape (3,), velocity shape (3,)"
    )
    malformed = BodyState("hand", 1.0, np.zeros(3), [0.0, 0.0, 0.0])
    assert checks.body_problem("hand", malformed, 1.0) == Reason(
        "bad_input", "hand sample malformed: position shape (3,), velocity shape (3,)"
    )
    far = body(position=(MAX_BODY_POSITION_M + 0.1, 0.0, 0.0))
    assert checks.body_problem("hand", far, 1.0) == body_range_reason("hand", far.position, far.velocity)


def test_the_body_range_reason_shows_the_values():
    reason = body_range_reason("hand", np.array([np.nan, 0.0, 1.0]), np.array([0.0, 20.0, 0.0]))
    assert reason == Reason(
        "bad_input", "hand state not finite or out of range: position [nan  0.  1.] m, velocity [ 0. 20.  0.] m/s"
    )


def test_imu_only_tracking_is_allowed_up_to_its_limit_and_resets_on_an_optical_fix():
    checks = InputChecks(CONFIG)
    limit = CONFIG.safety.imu_only_limit_s
    assert checks.body_problem("hand", body(t=1.0, optical=False), 1.0) is None
    assert checks.body_problem("hand", body(t=1.0 + limit, optical=False), 1.0 + limit) is None
    late = 1.0 + limit + 0.0078125
    assert checks.body_problem("hand", body(t=late, optical=False), late) == Reason(
        "stale", f"hand tracked by IMU only for {late - 1.0:.3f} s > {limit:.3f} s"
    )
    # another part's optical fix does not reset the hand's time
    assert checks.body_problem("elbow", body(t=late), late) is None
    assert checks.body_problem("hand", body(t=late, optical=False), late) is not None
    # the hand's own optical fix does: a new IMU-only episode starts from its first sample
    assert checks.body_problem("hand", body(t=2.0), 2.0) is None
    assert checks.body_problem("hand", body(t=2.5, optical=False), 2.5) is None
    assert checks.body_problem("hand", body(t=2.5 + limit, optical=False), 2.5 + limit) is None


def test_a_sample_time_is_its_t_or_nan():
    assert sample_time(body(t=1.5)) == 1.5
    assert sample_time(RobotState(2, Q, np.zeros(6))) == 2.0
    assert math.isnan(sample_time(None))
    assert math.isnan(sample_time(RobotState("2", Q, np.zeros(6))))


def test_a_joint_exactly_at_its_limit_is_not_the_one_named():
    model = CONFIG.robot.ur_model
    q_limit, qd_limit = joint_limits(model)
    q = np.zeros(6)
    q[0], q[2] = q_limit[0], 7.0
    assert robot_range_reason(q, np.zeros(6), model).text.startswith(f"robot joint {JOINT_NAMES[2]} at 7.000 rad:")
    qd = np.zeros(6)
    qd[0], qd[4] = -qd_limit[0], 9.0
    assert robot_range_reason(np.zeros(6), qd, model).text.startswith(f"robot joint {JOINT_NAMES[4]} at 9.000 rad/s")
