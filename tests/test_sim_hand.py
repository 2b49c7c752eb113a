"""The simulated worker's hand and its reaction models (:mod:`coboguider.sim.hand`,
:mod:`coboguider.sim.feedback`)."""

import numpy as np
import pytest

from coboguider.sim import ASSEMBLY_POINT_M, WITHDRAW_S, HandModel, RobotProgram, withdrawal_waypoint

A = np.asarray(ASSEMBLY_POINT_M)


@pytest.fixture(scope="module")
def program():
    return RobotProgram()


def test_reaction_delays_follow_the_feedback_model(program):
    haptic, visual, none = (HandModel(program, seed=3, feedback=f) for f in ("haptic", "visual", "none"))
    stimuli = {}
    for name, hand in (("haptic", haptic), ("visual", visual), ("none", none)):
        stimuli[name] = [hand.stimulate(10.0 * i) for i in range(400)]
    h = np.array([s.delay_s for s in stimuli["haptic"]])
    assert h.mean() == pytest.approx(0.3243, abs=0.01)
    assert h.std() == pytest.approx(0.0715, abs=0.01)
    assert h.min() >= 0.1
    v = [s.delay_s for s in stimuli["visual"] if s.outcome != "missed"]
    assert np.mean(v) == pytest.approx(0.6, abs=0.03)
    assert sum(s.outcome == "missed" for s in stimuli["visual"]) / 400 == pytest.approx(0.3, abs=0.06)
    assert all(s.delay_s is None and s.outcome == "no_feedback" for s in stimuli["none"])
    assert all(s.outcome == "not_reaching" for s in stimuli["haptic"])  # never scheduled a reach


def test_hand_state_is_pure_and_its_velocity_analytic(program):
    hand = HandModel(program, seed=1)
    hand.follow_program(3.5, 3.5)  # the shelf reach of cycle 0 starts at 3.1 s
    times = np.arange(0.0, 3.5, 0.01)
    before = [hand.state(t) for t in times]
    assert hand.reaching(3.4)
    stimulus = hand.stimulate(3.5)
    assert stimulus.outcome == "withdrew"
    hand.follow_program(20.0, 20.0)
    for t, (p, v) in zip(times, before):
        p2, v2 = hand.state(t)
        assert np.array_equal(p, p2) and np.array_equal(v, v2)
    h = 1e-6
    for t in np.arange(0.0, 20.0, 0.0137):
        fd = (hand.state(t + h)[0] - hand.state(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(fd, hand.state(t)[1], atol=1e-4)
    withdrawn = hand.actions[0].withdrawn_at_s
    assert withdrawn == pytest.approx(3.5 + stimulus.delay_s)
    p_w = hand.state(withdrawn)[0]
    p_jerk, v_jerk = hand.state(withdrawn + WITHDRAW_S)
    assert np.linalg.norm(p_jerk - withdrawal_waypoint(p_w, A)) < 1e-9 and np.linalg.norm(v_jerk) < 1e-9
    p_end, v_end = hand.state(hand.actions[0].t_end_s + 0.01)
    assert np.linalg.norm(p_end - A) < 0.05 and np.linalg.norm(v_end) < 0.3
    speeds = [np.linalg.norm(hand.state(t)[1]) for t in np.arange(withdrawn, hand.actions[0].t_end_s, 0.005)]
    assert max(speeds) < 3.0  # a fast human arm movement (it was 5 m/s with one 0.35 s sweep home)
