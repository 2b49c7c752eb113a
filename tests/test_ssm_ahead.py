"""Speed and separation monitoring that slows the robot before it has to stop (docs/ssm.md).

A robot point closes in on a hand along a line; the slider follows the separation predicted as far
ahead as the slider takes to be in force (coboguider.monitor.decision.pair_speed_ratios with a
SliderLead), and the robot follows the slider as the simulated UR does: each command acts the
robot's reaction time after it was sent, and the speed scaling ramps at the controller's limits
(coboguider.sim.playback). While the robot is slowed and no STOP is in force, S_p(v) <= d at
every step: the monitor's own STOP (d < S_p(v_actual)) is never what ends the slowing.
"""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coboguider.config import CellConfig
from coboguider.core.field import iso_allowed_robot_speed, iso_allowed_robot_speed_ahead, iso_separation_distance
from coboguider.core.state import Level
from coboguider.core.stopping import PROGRAM_STOP_DECEL_RAD_S2, SliderLead, slider_lead
from coboguider.live.reaction_policy import ReactionSettings, ReactionState, react
from coboguider.monitor.decision import pair_speed_ratios
from coboguider.sim.playback import DelayedCommands, Playback, next_playback

BASE = CellConfig().with_safety(psd_mode="iso", d_hmax_m=2.0)  # UR's stopping data: S_p(1.5 m/s) = 1.68 m
SAFETY = dataclasses.replace(
    BASE.safety, iso=dataclasses.replace(BASE.safety.iso, human_speed_m_s=0.0, human_speed_far_m_s=0.0)
)
SETTINGS = ReactionSettings(("safeguard_output",), separation_scaling=True)
DT = 0.002


def follow_slider(pair_at, v_prog_m_s, q_prog_rad_s, steps):
    """A robot point moving at the programmed speed ``v_prog_m_s`` (the leading joint at
    ``q_prog_rad_s``) whose slider follows the separation predicted ahead, as the simulated UR
    follows it. ``pair_at(x_m, t_s)`` gives the pair once the point has travelled ``x_m`` along its
    path at time ``t_s``: (d, its speed towards the hand and across the direction per m/s of the
    point's speed (across None: the straight-line prediction), the distance to the hand's centre,
    the hand's speed towards it). Per step (d, speed towards the hand, slider in force, stopping)."""
    iso, stale = SAFETY.iso, SAFETY.stale_limit_s
    x, playback, reaction = 0.0, Playback(1.0), ReactionState()
    robot = DelayedCommands(iso.robot_reaction_time_s, stop=False)
    out = []
    for k in range(steps):
        d, along, across, centre, v_hand = pair_at(x, k * DT)
        speed = playback.scaling * v_prog_m_s
        toward = along * speed
        lead = slider_lead(iso.robot_reaction_time_s, np.array([playback.scaling * q_prog_rad_s]), DT)
        args = (np.array([d]), np.array([toward]), np.array([v_hand]), SAFETY)
        now_ratio = float(pair_speed_ratios(*args)[0])
        passing = None if across is None else (np.array([across * speed]), np.array([centre]))
        ahead = float(pair_speed_ratios(*args, lead=lead, passing=passing)[0])
        level = Level.STOP if d < float(iso_separation_distance(toward, v_hand, iso, stale)) else Level.CLEAR
        reaction, _ = react(reaction, level, True, False, False, k * DT, SETTINGS, now_ratio, ahead, playback.scaling)
        stopping = reaction.stop is not None
        out.append((d, toward, robot.slider, stopping))
        if stopping:
            break
        robot.send(k * DT, reaction.slider, stopping)
        playback = next_playback(playback, robot.slider, robot.stop, q_prog_rad_s, DT, iso.stopping_time_s)
        x += playback.scaling * v_prog_m_s * DT
    return out


def run_line(d0_m, v_prog_m_s, q_prog_rad_s, v_hand_m_s, steps=2500):
    """Close in on the hand from ``d0_m`` with the programmed speed ``v_prog_m_s`` (the leading joint at
    ``q_prog_rad_s``) and the hand at ``v_hand_m_s``; per step (d, v, slider in force, stopping)."""
    return follow_slider(
        lambda x, t: (d0_m - x - v_hand_m_s * t, 1.0, None, 0.0, v_hand_m_s), v_prog_m_s, q_prog_rad_s, steps
    )


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.3, 2.5),  # initial distance, m
    st.floats(0.1, 1.5),  # programmed speed towards the hand, m/s
    st.floats(0.3, 3.0),  # the leading joint's programmed speed, rad/s
    st.floats(0.0, 0.8),  # the hand's own speed towards the robot, m/s
)
def test_while_slowing_the_robot_stays_outside_its_psd_at_every_step(d0, v_prog, q_prog, v_hand):
    iso, stale = SAFETY.iso, SAFETY.stale_limit_s
    if d0 < float(iso_separation_distance(v_prog, v_hand, iso, stale)):
        return  # inside the PSD from the start: a STOP, nothing to slow
    for d, v, _, stopping in run_line(d0, v_prog, q_prog, v_hand):
        # no step of the approach, slowed or not, needed the monitor's STOP before the policy's own
        assert stopping or float(iso_separation_distance(v, v_hand, iso, stale)) <= d + 1e-12, (d, v)


def test_the_slider_comes_down_before_the_robot_must_stop():
    # 1 m/s at 1.5 m, a still hand: the slider slows the robot well outside its PSD, and it creeps on
    steps = run_line(1.5, 1.0, 1.5, 0.0)
    first_slowed = next(i for i, (_, _, slider, _) in enumerate(steps) if slider < 1.0)
    d, v = steps[first_slowed][:2]
    assert d - float(iso_separation_distance(v, 0.0, SAFETY.iso, SAFETY.stale_limit_s)) > 0.1
    assert min(v for _, v, _, _ in steps) < 0.2  # slowed to a crawl, not stopped by the monitor


def test_without_the_lead_the_same_approach_reaches_the_psd_while_slowing():
    # the control law of the ratio at the same instant: the slider comes down only where S_p(v) > d
    iso, stale = SAFETY.iso, SAFETY.stale_limit_s
    d, v, slider, inside = 1.5, 1.0, 1.0, []
    robot, playback = DelayedCommands(iso.robot_reaction_time_s, stop=False), Playback(1.0)
    for k in range(2000):
        v = playback.scaling * 1.0
        ratio = float(pair_speed_ratios(np.array([d]), np.array([v]), np.zeros(1), SAFETY)[0])
        slider = min(1.0, max(0.01, playback.scaling * ratio)) if math.isfinite(ratio) else 1.0
        inside.append(d < float(iso_separation_distance(v, 0.0, iso, stale)))
        robot.send(k * DT, slider, False)
        playback = next_playback(playback, robot.slider, False, 1.5, DT, iso.stopping_time_s)
        d -= playback.scaling * DT
    assert any(inside)  # the robot's reaction and ramp carry it into its PSD


def test_the_prediction_is_the_ratio_of_now_without_a_lead_and_falls_with_it():
    iso = SAFETY.iso
    d, v_r, v_h = np.array([0.9]), np.array([1.5]), np.array([0.2])
    now = iso_allowed_robot_speed(d, v_h, iso, SAFETY.stale_limit_s)
    assert iso_allowed_robot_speed_ahead(d, v_r, v_h, iso, 0.0, 0.0, SAFETY.stale_limit_s) == pytest.approx(now)
    ahead = [iso_allowed_robot_speed_ahead(d, v_r, v_h, iso, 0.1, r, SAFETY.stale_limit_s)[0] for r in (0.0, 0.2, 0.4)]
    assert now[0] > ahead[0] > ahead[1] > ahead[2] >= 0.0
    # slowed to rho v_r, S_p(rho v_r) is exactly the separation left after the window (the quadratic's root)
    v = ahead[2]
    rho = v / v_r[0]
    covered = v_r[0] * 0.1 + v_r[0] * 0.4 * (1 + rho * rho) / 2 + v_h[0] * 0.5
    s_p = iso_separation_distance(v, v_h[0], iso, SAFETY.stale_limit_s)
    assert rho < 1.0 and s_p == pytest.approx(d[0] - covered)


def test_the_lead_is_the_reaction_the_ramp_to_rest_and_one_period():
    lead = slider_lead(0.1, np.array([0.3, -1.2, 0.5, 0.0, 0.0, 0.0]), 0.002)
    assert lead.fixed_s == pytest.approx(0.102)
    assert lead.ramp_s == pytest.approx(1.2 / PROGRAM_STOP_DECEL_RAD_S2)
    assert lead.longest_s == pytest.approx(0.102 + 0.3)
    assert isinstance(lead, SliderLead)


def test_the_slider_is_the_allowed_share_of_the_programmed_speed():
    # robot at half its programmed speed (s = 0.5), may keep 60 % of its actual speed: slider 0.3
    state, _ = react(ReactionState(), Level.CLEAR, True, False, False, 0.0, SETTINGS, 0.9, 0.6, 0.5)
    assert state.slider == 0.3
    # at rest after a release (s = 0, nothing approaching): its programmed speed is unknown, the slider held
    held = dataclasses.replace(state, slider=0.4)
    state, _ = react(held, Level.CLEAR, True, True, False, 0.1, SETTINGS, math.inf, math.inf, 0.0)
    assert state.slider == 0.4


def test_the_prediction_never_raises_a_stop():
    # now the separation allows twice the speed; ahead it allows nothing: slider at its floor, no STOP
    state, commands = react(ReactionState(), Level.CLEAR, True, False, False, 0.0, SETTINGS, 2.0, 0.0, 1.0)
    assert state.stop is None and state.slider == 0.01 and not [c for c in commands if c.kind == "stop"]
    # the separation now allows less than slider_stop_below of the programmed speed: STOP
    state, commands = react(ReactionState(), Level.CLEAR, True, False, False, 0.0, SETTINGS, 0.04, 0.0, 1.0)
    assert state.stop is not None and [c.mode for c in commands if c.kind == "stop"] == ["safeguard_output"]


HAND_RADIUS_M = 0.05


def run_pass(x0_m, offset_m, v_prog_m_s, q_prog_rad_s, steps=2500, passing=True):
    """A robot point moving along x at the programmed ``v_prog_m_s`` past a still hand sphere at
    ``offset_m`` across its path, starting ``x0_m`` before it; the slider follows the separation
    predicted for a passing link (or, ``passing=False``, a straight approach). Per step (d, speed
    towards the hand, slider in force, stopping)."""

    def pair_at(x_m, _t_s):
        offset = np.array([x0_m - x_m, offset_m])  # point -> hand centre
        centre = float(np.hypot(*offset))
        along, across = offset / centre  # per m/s of the point's speed (along x): towards, and across
        return centre - HAND_RADIUS_M, float(along), abs(float(across)) if passing else None, centre, 0.0

    return follow_slider(pair_at, v_prog_m_s, q_prog_rad_s, steps)


@settings(max_examples=100, deadline=None)
@given(
    st.floats(0.3, 2.0),  # how far before the hand the point starts, m
    st.floats(0.1, 0.6),  # the hand's offset across the path (its centre), m
    st.floats(0.2, 1.5),  # programmed speed, m/s
    st.floats(0.3, 3.0),  # the leading joint's programmed speed, rad/s
)
def test_a_link_slowed_for_a_passing_pass_stays_outside_its_psd_at_every_step(x0, offset, v_prog, q_prog):
    iso, stale = SAFETY.iso, SAFETY.stale_limit_s
    centre = math.hypot(x0, offset)
    if centre - HAND_RADIUS_M < float(iso_separation_distance(v_prog * x0 / centre, 0.0, iso, stale)):
        return  # inside the PSD from the start: a STOP, nothing to slow
    for d, toward, _, stopping in run_pass(x0, offset, v_prog, q_prog):
        assert stopping or float(iso_separation_distance(toward, 0.0, iso, stale)) <= d + 1e-12, (d, toward)


def test_a_passing_link_is_slowed_less_than_a_straight_approach_would_be():
    # 1.2 m/s past a hand 0.25 m off its path: the straight-line prediction slows it, the passing one less
    passing, straight = run_pass(1.0, 0.25, 1.2, 1.5), run_pass(1.0, 0.25, 1.2, 1.5, passing=False)
    assert not any(s for *_, s in passing) and not any(s for *_, s in straight)
    assert len(passing) == len(straight) == 2500
    assert min(slider for _, _, slider, _ in passing) > min(slider for _, _, slider, _ in straight)
    lost = [sum(1.0 - slider for _, _, slider, _ in steps) * DT for steps in (passing, straight)]
    assert lost[0] < 0.95 * lost[1]  # time lost to the slider, s: 0.39 against 0.44
