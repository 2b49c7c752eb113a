"""The robot reaction policy (coboguider.live.reaction_policy): a pure function, stepped by hand."""

from __future__ import annotations

import dataclasses

from coboguider.core.state import Level
from coboguider.live.reaction_policy import ReactionSettings, ReactionState, react

CLEAR, WARN, STOP = Level.CLEAR, Level.WARN, Level.STOP


def run(steps, settings, state=ReactionState()):
    """Feed (t, level, bracelet_ok, at_rest, failed) steps; every command as (t, kind, mode, value)."""
    out = []
    for t, level, ok, rest, failed in steps:
        state, commands = react(state, level, ok, rest, failed, t, settings)
        out += [(t, c.kind, c.mode, round(c.value, 6)) for c in commands]
    return state, out


SAFEGUARD = ReactionSettings(
    ("safeguard_output", "pause"),
    stop_retries=1,
    stopping_time_s=0.5,
    slider_release_s=0.5,
    speed_scaling=True,
    warn_speed_fraction=0.3,
    auto_resume=True,
)


def test_episode_stop_confirmed_release_and_slider_restored_only_after_clear_holds():
    state, out = run(
        [
            (0.0, CLEAR, True, False, False),
            (1.0, WARN, True, False, False),
            (2.0, STOP, True, False, False),
            (2.2, STOP, True, True, False),
            (2.3, STOP, True, True, False),
            (3.0, CLEAR, True, True, False),
            (3.4, CLEAR, True, True, False),
            (3.5, CLEAR, True, True, False),
        ],
        SAFEGUARD,
    )
    assert out == [
        (1.0, "slider", "", 0.3),
        (2.0, "stop", "safeguard_output", 0.0),
        (2.2, "confirmed", "safeguard_output", 0.2),
        (3.0, "release", "safeguard_output", 0.0),
        (3.5, "slider", "", 1.0),
    ]
    assert state.stop is None and state.slider == 1.0


def test_slider_never_raised_while_warn_or_stop():
    _, out = run(
        [
            (0.0, WARN, True, False, False),
            (0.1, STOP, True, True, False),
            (0.2, WARN, True, False, False),
            (5.0, WARN, True, False, False),
            (6.0, CLEAR, True, False, False),
            (6.4, WARN, True, False, False),
            (7.0, CLEAR, True, False, False),
            (7.6, CLEAR, True, False, False),
        ],
        SAFEGUARD,
    )
    sliders = [(t, v) for t, kind, _, v in out if kind == "slider"]
    assert sliders == [(0.0, 0.3), (7.6, 1.0)]  # the WARN at 6.4 s restarted the release hold


def test_unconfirmed_stop_is_retried_then_escalated_then_reported():
    steps = [(round(0.1 * i, 3), STOP, True, False, False) for i in range(25)]
    state, out = run(steps, dataclasses.replace(SAFEGUARD, stopping_time_s=0.45))
    kinds = [(t, kind, mode) for t, kind, mode, _ in out if kind != "slider"]
    assert kinds == [
        (0.0, "stop", "safeguard_output"),
        (0.5, "stop", "safeguard_output"),  # retry: not at rest 0.45 s after the command
        (1.0, "stop", "pause"),  # escalation
        (1.5, "stop", "pause"),
        (2.0, "unconfirmed", "pause"),
    ]
    assert state.stop.unconfirmed and state.stop.sent == ("safeguard_output", "pause")
    _, out = run([(3.0, CLEAR, True, True, False)], SAFEGUARD, state)
    # the output first: play is refused while the safeguard input is low
    assert [(kind, mode) for _, kind, mode, _ in out] == [("release", "safeguard_output"), ("release", "pause")]


def test_a_failed_command_escalates_at_once():
    settings = ReactionSettings(("pause", "slider"), stop_retries=0, stopping_time_s=0.5)
    _, out = run(
        [(0.0, STOP, True, False, False), (0.01, STOP, True, False, True), (0.02, STOP, True, True, False)], settings
    )
    assert out == [(0.0, "stop", "pause", 0.0), (0.01, "stop", "slider", 0.0), (0.02, "confirmed", "slider", 0.02)]


def test_slider_stop_holds_the_minimum_and_is_not_sent_twice():
    settings = ReactionSettings(("slider",), stopping_time_s=0.5, slider_release_s=0.5, speed_scaling=True)
    state, out = run([(0.0, WARN, True, False, False), (1.0, STOP, True, False, False)], settings)
    assert out == [(0.0, "slider", "", 0.3), (1.0, "stop", "slider", 0.0)]
    assert state.slider == 0.01
    _, out = run(
        [(1.1, STOP, True, True, False), (2.0, CLEAR, True, True, False), (2.5, CLEAR, True, True, False)],
        settings,
        state,
    )
    assert out == [(1.1, "confirmed", "slider", 0.1), (2.5, "slider", "", 1.0)]  # nothing to release for a slider


def test_pause_is_released_only_with_auto_resume():
    for auto, released in ((False, []), (True, [("release", "pause")])):
        settings = ReactionSettings(("pause",), auto_resume=auto)
        _, out = run([(0.0, STOP, True, True, False), (0.1, CLEAR, True, True, False)], settings)
        assert [(kind, mode) for _, kind, mode, _ in out if kind == "release"] == released


def test_bracelet_lost_slows_or_stops():
    slow = ReactionSettings(("safeguard_output",), bracelet_lost="slow", warn_speed_fraction=0.2)
    _, out = run(
        [(0.0, CLEAR, False, False, False), (0.2, CLEAR, True, False, False), (0.6, CLEAR, True, False, False)], slow
    )
    assert out == [(0.0, "slider", "", 0.2), (0.6, "slider", "", 1.0)]  # CLEAR held 0.5 s
    stop = ReactionSettings(("safeguard_output",), bracelet_lost="stop")
    _, out = run([(0.0, CLEAR, False, False, False)], stop)
    assert out == [(0.0, "stop", "safeguard_output", 0.0)]


def test_settings_from_the_configuration():
    from coboguider.config import CellConfig

    s = ReactionSettings.of(CellConfig(), auto_resume=True)
    assert s.chain == ("safeguard_output", "pause") and s.auto_resume and s.stopping_time_s == 1.0


SEPARATION = ReactionSettings(
    ("safeguard_output",), separation_scaling=True, slider_stop_below=0.05, slider_raise_per_s=1.0
)


def follow(steps, settings=SEPARATION, state=ReactionState()):
    """Feed (t, level, speed_ratio) steps (bracelet fine, robot moving); the slider after each."""
    sliders, commands = [], []
    for t, level, ratio in steps:
        state, out = react(state, level, True, False, False, t, settings, ratio)
        sliders.append(state.slider)
        commands += [(t, c.kind, c.mode) for c in out if c.kind != "slider"]
    return sliders, commands


def test_separation_scaling_lowers_the_slider_at_once_to_what_the_separation_allows():
    # the robot may keep 40 % of its speed, then 25 % of that: slider 0.4, then 0.1 (0.4 x 0.25)
    sliders, commands = follow([(0.0, CLEAR, 0.4), (0.01, CLEAR, 0.25)])
    assert sliders == [0.4, 0.1] and commands == []


def test_separation_scaling_raises_the_slider_at_its_rate_and_never_while_stop():
    sliders, _ = follow(
        [
            (0.0, CLEAR, 0.2),
            (0.1, CLEAR, 10.0),
            (0.2, CLEAR, 10.0),
            (0.3, STOP, 10.0),
            (0.4, WARN, 10.0),
            (2.0, CLEAR, float("inf")),
        ]
    )
    # 0.2, then +1.0/s: 0.3 at 0.1 s and 0.4 at 0.2 s; held at STOP; released to what is allowed (1.0)
    assert sliders == [0.2, 0.3, 0.4, 0.4, 1.0, 1.0]


def test_separation_scaling_rounds_down_and_stays_at_or_above_one_percent():
    sliders, _ = follow([(0.0, CLEAR, 0.567), (0.01, CLEAR, 0.06)])
    assert sliders == [0.56, 0.03]  # 0.56 x 0.06 = 0.0336, rounded down


def test_separation_scaling_below_its_floor_is_a_stop_through_the_configured_reaction():
    sliders, commands = follow([(0.0, CLEAR, 0.5), (0.01, CLEAR, 0.04), (0.02, CLEAR, float("inf"))])
    # 0.5 x 0.04 = 0.02 < 0.05: STOP (safeguard output), released once the separation allows more
    assert commands == [(0.01, "stop", "safeguard_output"), (0.02, "release", "safeguard_output")]
    # lowered at the STOP; with the release, what the separation allows (no link approaching: 1)
    assert sliders[1:] == [0.02, 1.0]


def test_separation_scaling_releases_the_slider_a_stop_lowered_and_follows_the_separation_from_there():
    # STOP from the hand's own speed (ratio 0): slider to 0.01 while the stop holds the robot, never raised
    sliders, commands = follow(
        [
            (0.0, CLEAR, 0.8),
            (0.1, STOP, 0.0),
            (0.2, STOP, 5.0),
            (0.3, WARN, float("inf")),
            (0.4, WARN, 0.5),
            (0.5, CLEAR, float("inf")),
        ]
    )
    assert commands == [(0.1, "stop", "safeguard_output"), (0.3, "release", "safeguard_output")]
    # 0.8 before the STOP, 0.01 during it; released to what the separation allows (1: nothing approaches),
    # then 1.0 x 0.5 = 0.5, then 0.6 (at 1.0 / s)
    assert sliders == [0.8, 0.01, 0.01, 1.0, 0.5, 0.6]


def test_without_separation_scaling_the_ratio_changes_nothing():
    settings = dataclasses.replace(SEPARATION, separation_scaling=False)
    sliders, commands = follow([(0.0, CLEAR, 0.01), (0.1, CLEAR, 0.01)], settings)
    assert sliders == [1.0, 1.0] and commands == []


def test_a_confirmed_stop_that_is_lost_is_sent_again_and_escalates():
    """Motion after confirmation (the evidence comes from the reactions thread) re-sends the stop at
    once, as a retry: the second loss escalates."""
    settings = ReactionSettings(("safeguard_output", "pause"), stop_retries=1, stopping_time_s=0.5)
    state, out = run([(0.0, STOP, True, False, False), (0.2, STOP, True, True, False)], settings)
    state, lost = react(state, STOP, True, False, False, 1.0, settings, lost="joint speed 0.150 rad/s")
    assert [(c.kind, c.mode) for c in lost] == [("lost", "safeguard_output"), ("stop", "safeguard_output")]
    assert "joint speed 0.150" in lost[1].note and state.stop.confirmed_t is None
    state, again = react(state, STOP, True, True, False, 1.2, settings)
    state, lost = react(state, STOP, True, False, False, 2.0, settings, lost="runtime_state PLAYING (2), not PAUSED")
    assert [c.kind for c in again] == ["confirmed"] and [(c.kind, c.mode) for c in lost] == [
        ("lost", "safeguard_output"),
        ("stop", "pause"),
    ]


def test_the_retry_note_says_what_was_read_back():
    settings = ReactionSettings(("safeguard_output",), stop_retries=1, stopping_time_s=0.5)
    state, _ = react(ReactionState(), STOP, True, False, False, 0.0, settings)
    why = "safeguard_output: digital output 0 reads back high (actual_digital_output_bits 0x01)"
    _, out = react(state, STOP, True, False, False, 0.6, settings, why_not=why)
    assert out[0].kind == "stop" and why in out[0].note


def test_a_failed_release_is_sent_again_with_the_ones_after_it_then_given_up():
    settings = ReactionSettings(("safeguard_output", "pause"), stop_retries=0, stopping_time_s=0.5, auto_resume=True)
    state, _ = run([(0.0, STOP, True, False, False), (0.6, STOP, True, False, False)], settings)
    assert state.stop.sent == ("safeguard_output", "pause")
    state, out = react(state, CLEAR, True, True, False, 1.0, settings)
    assert [(c.kind, c.mode) for c in out] == [("release", "safeguard_output"), ("release", "pause")]
    # the output went high, play failed (a manual Safeguard Reset not pressed yet): only play again
    state, out = react(state, CLEAR, True, True, False, 1.5, settings, released=("safeguard_output",))
    assert out == [] and state.releasing == ("pause",)
    state, out = react(state, CLEAR, True, True, False, 2.0, settings)
    assert [(c.kind, c.mode) for c in out] == [("release", "pause")] and "retry 1" in out[0].note
    t, kinds = 2.0, []
    while state.releasing:
        t += 0.5
        state, out = react(state, CLEAR, True, True, False, t, settings)
        kinds += [c.kind for c in out]
    assert kinds == ["release", "release", "release", "unreleased"]  # 5 attempts in all, then given up
    state, out = react(state, CLEAR, True, True, False, t + 100.0, settings)
    assert out == []


def test_separation_scaling_raises_at_its_rate_also_in_steps_shorter_than_a_percent():
    # 4 /s in 2 ms steps (0.008 a step): the rounding to whole percents does not slow the ramp
    settings = dataclasses.replace(SEPARATION, slider_raise_per_s=4.0)
    steps = [(0.0, CLEAR, 0.2)] + [(k * 0.002, CLEAR, 10.0) for k in range(1, 200)]
    sliders, _ = follow(steps, settings)
    full_s = next(k for k, x in enumerate(sliders) if x == 1.0) * 0.002
    assert 0.198 <= full_s <= 0.204  # 0.8 at 4 /s: 0.2 s (it took 0.32 s when each step's remainder was lost)
    assert all(0.0 <= b - a <= 0.01 + 1e-12 for a, b in zip(sliders, sliders[1:]))
