"""The one safety decision (coboguider.monitor.decision): hand-computed cases, and the same
result for one instant and for a block of samples (live and replay share it)."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coboguider.config import CellConfig
from coboguider.core.field import IsoSeparation
from coboguider.core.state import Level
from coboguider.core.stopping import SliderLead
from coboguider.monitor import PairApproach, cue_intensity, decide, pair_limits

SAFETY = dataclasses.replace(  # psd 0.25 m, t_r 0.3243 s; T_s 0.3 s (a measured stopping time, not UR's data)
    CellConfig().safety, iso=IsoSeparation(robot_stopping_time_s=0.3)
)


def test_the_pair_inside_a_psd_decides_even_when_another_is_deeper_in_its_hpf():
    # pair 0: 0.20 m, inside the 0.25 m PSD; pair 1: 0.30 m but approaching at 2 m/s
    # (d_ha = 0.25 + 2 * 0.3243 = 0.8986 m: 0.5986 m deep in its HPF, deeper than pair 0's)
    distance = np.array([0.20, 0.30])
    d = decide(distance, PairApproach(np.array([0.0, 2.0])), SAFETY)
    assert int(d.pair) == 0
    assert float(d.stop_margin) == pytest.approx(0.20 - 0.25)
    assert float(d.warn_margin) == pytest.approx(0.30 - (0.25 + 2.0 * SAFETY.reaction_time_s))
    assert float(d.distance) == 0.20 and float(d.d_ps) == 0.25
    assert float(d.intensity) == 1.0  # inside the PSD: full depth


def test_outside_every_psd_the_deepest_in_its_hpf_decides_with_its_depth():
    distance = np.array([0.60, 0.40])
    d = decide(distance, PairApproach(np.array([1.0, 0.0])), SAFETY)
    d_ha0 = 0.25 + 1.0 * SAFETY.reaction_time_s  # 0.5743 m: pair 0 is 0.0257 m outside
    # pair 1 (not approaching: d_ha = d_ps) is 0.15 m outside its HPF; pair 0 is nearer its own
    assert float(d.warn_margin) == pytest.approx(0.60 - d_ha0) and int(d.pair) == 0
    assert float(d.warn_margin) > 0.0 and float(d.intensity) == 0.0
    d = decide(np.array([0.50, 0.40]), PairApproach(np.array([1.0, 0.0])), SAFETY)
    assert int(d.pair) == 0 and float(d.warn_margin) == pytest.approx(0.50 - d_ha0)
    assert float(d.intensity) == pytest.approx((d_ha0 - 0.50) / (d_ha0 - 0.25))


def test_the_bracelet_gets_full_intensity_at_stop_whatever_the_depth():
    assert cue_intensity(Level.STOP, 0.2) == 1.0
    assert cue_intensity(Level.WARN, 0.2) == 0.2
    levels = np.array([Level.CLEAR, Level.STOP, Level.WARN], dtype=np.int8)
    assert cue_intensity(levels, np.array([0.0, 0.3, 0.4])).tolist() == [0.0, 1.0, 0.4]


def test_of_pair_picks_the_deciding_pairs_row():
    distance = np.array([[0.5, 0.2, 0.9], [0.1, 0.8, 0.7]])
    d = decide(distance, PairApproach(np.zeros((2, 3))), SAFETY)
    direction = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    assert d.pair.tolist() == [1, 0]
    assert d.of_pair(direction).tolist() == [direction[0, 1].tolist(), direction[1, 0].tolist()]


block = st.integers(1, 6).flatmap(
    lambda n_pairs: st.tuples(
        arrays(np.float64, (5, n_pairs), elements=st.floats(-0.2, 2.0)),
        arrays(np.float64, (5, n_pairs), elements=st.floats(-3.0, 3.0)),
        arrays(np.float64, (5, n_pairs), elements=st.floats(-3.0, 3.0)),
    )
)


leads = st.tuples(
    arrays(np.float64, (5,), elements=st.floats(0.0, 0.2)), arrays(np.float64, (5,), elements=st.floats(0.0, 0.8))
)


@settings(max_examples=300, deadline=None)
@given(block, st.sampled_from(["constant", "iso"]), st.none() | leads)
def test_a_block_gives_what_each_instant_gives(inputs, psd_mode, lead):
    distance, v_a, toward = inputs
    safety = dataclasses.replace(SAFETY, psd_mode=psd_mode)
    approach = PairApproach(v_a, toward, toward[:, ::-1].copy())
    whole = decide(distance, approach, safety, lead=None if lead is None else SliderLead(*lead))
    for i in range(len(distance)):
        one_lead = None if lead is None else SliderLead(float(lead[0][i]), float(lead[1][i]))
        one = decide(distance[i], PairApproach(v_a[i], toward[i], toward[i, ::-1].copy()), safety, lead=one_lead)
        for name in (
            "stop_margin",
            "warn_margin",
            "pair",
            "distance",
            "d_ps",
            "d_ha",
            "v_approach",
            "intensity",
            "speed_ratio",
            "slider_ratio",
        ):
            assert getattr(one, name) == getattr(whole, name)[i], name
        assert np.array_equal(one.d_ha_all, whole.d_ha_all[i])


def test_the_speed_ratio_is_the_allowed_over_the_actual_speed_of_the_tightest_approaching_pair():
    from coboguider.core.field import iso_allowed_robot_speed

    safety = dataclasses.replace(SAFETY, psd_mode="iso")
    distance = np.array([1.2, 0.9, 0.3])
    robot_toward = np.array([1.0, 0.5, -0.2])  # the third link moves away: it sets no limit
    body_toward = np.zeros(3)
    d = decide(distance, PairApproach(np.zeros(3), robot_toward, body_toward), safety)
    allowed = iso_allowed_robot_speed(distance[:2], 0.0, safety.iso, safety.stale_limit_s)
    assert float(d.speed_ratio) == pytest.approx(min(allowed[0] / 1.0, allowed[1] / 0.5))
    away = decide(distance, PairApproach(np.zeros(3), -np.abs(robot_toward), body_toward), safety)
    assert float(away.speed_ratio) == np.inf
    assert float(decide(distance, PairApproach(np.zeros(3), robot_toward, body_toward), SAFETY).speed_ratio) == np.inf


def test_a_denormal_approach_speed_allows_any_ratio_without_a_warning():
    import warnings

    safety = dataclasses.replace(SAFETY, psd_mode="iso")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's overflow RuntimeWarning fails the test
        d = decide(np.array([1.2]), PairApproach(np.zeros(1), np.array([5e-324]), np.zeros(1)), safety)
    assert float(d.speed_ratio) == np.inf


def test_a_fixed_activation_distance_replaces_eq_3_but_never_falls_inside_the_psd():
    fixed = dataclasses.replace(SAFETY, fixed_d_ha_m=0.6)
    # a still pair, an approaching one and a receding one: the same d_ha, whatever the speed
    v_a = np.array([0.0, 2.0, -1.0])
    d_ps, d_ha = pair_limits(PairApproach(v_a), fixed)
    assert d_ps == 0.25 and d_ha.tolist() == [0.6, 0.6, 0.6]
    d = decide(np.array([0.5, 0.7, 0.9]), PairApproach(v_a), fixed)
    assert int(d.pair) == 0 and float(d.warn_margin) == pytest.approx(0.5 - 0.6)
    assert float(d.intensity) == pytest.approx((0.6 - 0.5) / (0.6 - 0.25))
    # a fixed d_ha below the PSD is raised to it: the field starts at the PSD, not inside it
    low = dataclasses.replace(SAFETY, fixed_d_ha_m=0.1)
    assert pair_limits(PairApproach(v_a), low)[1].tolist() == [0.25, 0.25, 0.25]
    # in ISO mode each pair's own S_p raises it where S_p is larger
    iso = dataclasses.replace(SAFETY, psd_mode="iso", fixed_d_ha_m=1.0)
    approach = PairApproach(np.zeros(2), np.array([0.0, 1.5]), np.zeros(2))
    d_ps, d_ha = pair_limits(approach, iso)
    assert d_ps[0] < 1.0 < d_ps[1] and d_ha.tolist() == [1.0, d_ps[1]]
    block = pair_limits(PairApproach(np.zeros((4, 3))), fixed)[1]
    assert block.shape == (4, 3) and np.all(block == 0.6)


def test_iso_mode_needs_the_pair_speeds_towards_each_other():
    iso = dataclasses.replace(SAFETY, psd_mode="iso")
    with pytest.raises(ValueError) as raised:
        pair_limits(PairApproach(np.zeros(2)), iso)
    assert str(raised.value) == "psd_mode 'iso' needs the pair speeds towards each other (iso_speeds=True)"
    with pytest.raises(ValueError, match="iso_speeds=True"):
        pair_limits(PairApproach(np.zeros(2), np.zeros(2)), iso)


def test_the_iso_psd_adds_the_extra_robot_uncertainty():
    iso = dataclasses.replace(SAFETY, psd_mode="iso")
    approach = PairApproach(np.zeros(2), np.array([0.0, 1.0]), np.array([0.5, 0.0]))
    d_ps, d_ha = pair_limits(approach, iso)
    more_ps, more_ha = pair_limits(approach, iso, 0.03)
    assert more_ps == pytest.approx(d_ps + 0.03) and more_ha == pytest.approx(np.minimum(d_ha + 0.03, 1.3))
    assert pair_limits(PairApproach(np.zeros(2)), SAFETY, 0.03)[0] == 0.25  # constant mode: the PSD as set


def test_the_pair_speeds_towards_each_other_are_along_the_direction_from_link_to_body():
    from coboguider.kinematics.distances import PairGeometry
    from coboguider.monitor import pair_approach

    up = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    geo = PairGeometry(
        distance=np.array([0.5, 0.5]),
        witness=np.zeros((2, 3)),
        direction=up,
        velocity=np.array([[0.0, 0.0, 0.4], [0.3, 0.0, -0.2]]),  # link 0 rises towards the body
        n_links=2,
    )
    v_body = np.array([[0.0, 0.0, -0.5], [0.0, 0.0, 0.1]])  # body 0 comes down towards the link
    weights = dataclasses.replace(SAFETY, k_r=2.0, k_h=0.5)
    a = pair_approach(geo, v_body, weights, iso_speeds=True)
    assert a.robot_toward.tolist() == pytest.approx([0.4, -0.2])
    assert a.body_toward.tolist() == pytest.approx([0.5, -0.1])
    assert a.v_approach.tolist() == pytest.approx([2.0 * 0.4 + 0.5 * 0.5, 2.0 * -0.2 - 0.5 * 0.1])
    plain = pair_approach(geo, v_body, weights, iso_speeds=False)
    assert plain.robot_toward is None and plain.body_toward is None
    assert plain.v_approach.tolist() == a.v_approach.tolist()
    some = a.of_pairs(np.array([1]))
    assert (some.v_approach.tolist(), some.robot_toward.tolist(), some.body_toward.tolist()) == (
        [a.v_approach[1]],
        [a.robot_toward[1]],
        [a.body_toward[1]],
    )
    assert plain.of_pairs(np.array([1])).robot_toward is None


def test_above_the_screen_cap_the_separation_slider_is_1_whatever_the_slider():
    """The pair screen keeps the speed ratio exact below ``ratio_exact_below``: with separation
    scaling up to where even the lowest slider times the ratio is 2 (so the slider the reaction
    policy sets is 1 either way), without it up to 1 (below 1 the robot is too fast)."""
    from coboguider.core.ur_models import MIN_SPEED_FRACTION
    from coboguider.live.reaction_policy import separation_slider
    from coboguider.monitor.decision import ratio_exact_below

    cap = ratio_exact_below(True)
    assert MIN_SPEED_FRACTION * cap == pytest.approx(2.0)
    assert separation_slider(MIN_SPEED_FRACTION, cap) == 1.0
    assert ratio_exact_below(False) == 1.0


def test_the_screen_reads_every_pair_whose_speed_ratio_could_be_below_the_cap():
    from coboguider.core.field import iso_separation_distance
    from coboguider.monitor.decision import SCREEN_SPEED_SLACK, screen_pairs

    iso = dataclasses.replace(SAFETY, psd_mode="iso")
    distance = np.array([0.9, 1.2, 1.35, 6.0])  # plain: 1.084 m (the HPF at 0.5 m/s); the cap: 1.367 m
    plain = screen_pairs(distance, 0.5, 0.0, iso)
    capped = screen_pairs(distance, 0.5, 0.0, iso, exact_ratio_below=4.0)
    slack = 1.0 + SCREEN_SPEED_SLACK
    ratio_m = iso_separation_distance(0.5 * slack * 4.0, 0.0, iso.iso, iso.stale_limit_s) * slack
    assert float(capped.threshold_m) == ratio_m and float(plain.threshold_m) < ratio_m  # the slack widens it
    assert plain.read.tolist() == [True, False, False, False]
    assert capped.read.tolist() == [True, True, True, False]
    # the extra robot uncertainty widens the cap's distance as it does the PSD
    wider = screen_pairs(distance, 0.5, 0.0, iso, 0.03, exact_ratio_below=4.0)
    assert float(wider.threshold_m) == pytest.approx(ratio_m + 0.03)
    # the cap is for the ISO mode only, and at 1 the PSD bound covers it
    assert screen_pairs(distance, 0.5, 0.0, SAFETY, exact_ratio_below=4.0).threshold_m == pytest.approx(
        screen_pairs(distance, 0.5, 0.0, SAFETY).threshold_m
    )
    assert float(screen_pairs(distance, 0.5, 0.0, iso, exact_ratio_below=1.0).threshold_m) == float(plain.threshold_m)
    blocked = screen_pairs(np.stack([distance, distance[::-1]]), np.array([0.5, 0.5]), np.zeros(2), iso, 0.0, 4.0)
    assert blocked.read.tolist() == [[True, True, True, False], [False, True, True, True]]
    assert blocked.threshold_m == pytest.approx([ratio_m, ratio_m])


def test_the_screen_threshold_is_the_largest_field_at_the_top_speeds_plus_the_hysteresis_and_a_slack():
    from coboguider.monitor.decision import SCREEN_SPEED_SLACK, screen_pairs

    weights = dataclasses.replace(SAFETY, k_r=2.0, k_h=-0.5)  # |k| bounds the approach speed
    screen = screen_pairs(np.array([0.3, 2.0]), 0.5, 0.4, weights)
    slack = 1.0 + SCREEN_SPEED_SLACK
    assert float(screen.bound.v_approach) == (2.0 * 0.5 * slack + 0.5 * 0.4 * slack)
    assert (float(screen.bound.robot_toward), float(screen.bound.body_toward)) == (0.5 * slack, 0.4 * slack)
    # d_ha at V_a = 1.2 m/s, 0.25 + 1.2 * 0.3243 m: the slack only ever widens it
    unslacked = 0.25 + 1.2 * SAFETY.reaction_time_s + SAFETY.hysteresis_m
    assert float(screen.threshold_m) == pytest.approx(unslacked) and float(screen.threshold_m) > unslacked
    # ISO, at rest: the PSD with the extra robot uncertainty, plus the hysteresis
    iso = dataclasses.replace(SAFETY, psd_mode="iso", hysteresis_m=0.0)
    still = screen_pairs(np.array([0.3, 2.0]), 0.0, 0.0, iso, 0.03)
    d_ps, d_ha = pair_limits(PairApproach(np.array(0.0), np.array(0.0), np.array(0.0)), iso, 0.03)
    assert float(still.threshold_m) == float(np.maximum(d_ps, d_ha))
    # ... a cap of exactly 1 adds nothing to it (the PSD covers it), any cap above 1 does
    assert float(screen_pairs(np.array([0.3, 2.0]), 0.5, 0.0, iso, exact_ratio_below=1.0).threshold_m) == float(
        screen_pairs(np.array([0.3, 2.0]), 0.5, 0.0, iso).threshold_m
    )
    assert float(screen_pairs(np.array([0.3, 2.0]), 1.5, 0.0, iso, exact_ratio_below=1.5).threshold_m) > float(
        screen_pairs(np.array([0.3, 2.0]), 1.5, 0.0, iso).threshold_m
    )
    # by default the cap is 1: at 1.5 m/s the threshold is the HPF's, d_hmax (1.3 m)
    assert float(screen_pairs(np.array([0.3, 2.0]), 1.5, 0.0, iso).threshold_m) == pytest.approx(1.3)


def test_a_pair_exactly_at_the_screen_threshold_is_left_out():
    from coboguider.monitor.decision import screen_pairs

    first = screen_pairs(np.array([0.1, 5.0]), 0.5, 0.0, SAFETY)
    at = float(first.threshold_m)
    assert screen_pairs(np.array([0.1, at, np.nextafter(at, 0.0)]), 0.5, 0.0, SAFETY).read.tolist() == [
        True,
        False,
        True,
    ]
    block = screen_pairs(np.array([[0.1, at, np.nextafter(at, 0.0)]] * 2), np.array([0.5, 0.5]), np.zeros(2), SAFETY)
    assert block.read.tolist() == [[True, False, True]] * 2


@pytest.mark.parametrize("block", [False, True])
def test_the_screen_fills_the_pairs_it_leaves_out_with_its_bounds(block):
    from coboguider.monitor.decision import screen_pairs

    distance = np.array([0.3, 0.4, 3.0, 4.0])
    exact = PairApproach(np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.5, 0.6, 0.7, 0.8]), np.array([0.9, 1.0, 1.1, 1.2]))
    speeds = (1.0, 0.5)
    if block:
        distance = np.stack([distance, distance])
        exact = PairApproach(*(np.stack([a, a]) for a in (exact.v_approach, exact.robot_toward, exact.body_toward)))
        speeds = (np.array([1.0, 1.0]), np.array([0.5, 0.5]))
    screen = screen_pairs(distance, *speeds, SAFETY)
    filled = screen.fill(exact)
    read = [True, True, False, False]
    assert np.array_equal(screen.read, np.broadcast_to(read, distance.shape))
    for got, want, bound in (
        (filled.v_approach, exact.v_approach, screen.bound.v_approach),
        (filled.robot_toward, exact.robot_toward, screen.bound.robot_toward),
        (filled.body_toward, exact.body_toward, screen.bound.body_toward),
    ):
        assert np.array_equal(got[..., :2], want[..., :2])
        assert np.array_equal(got[..., 2:], np.broadcast_to(bound, got[..., 2:].shape))
    assert np.all(screen.bound.v_approach == screen.bound.robot_toward + screen.bound.body_toward)
    plain = screen.fill(PairApproach(exact.v_approach))
    assert plain.robot_toward is None and plain.body_toward is None


def test_of_pair_picks_the_deciding_pairs_entry_of_one_instant():
    d = decide(np.array([0.5, 0.2, 0.9]), PairApproach(np.zeros(3)), SAFETY)
    assert d.of_pair(np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])).tolist() == [3.0, 4.0]


def test_the_pair_speeds_of_a_block_are_along_each_pairs_direction():
    from coboguider.kinematics.distances import PairGeometry
    from coboguider.monitor import pair_approach

    rng = np.random.default_rng(2)
    direction = rng.normal(size=(4, 3, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    velocity, v_body = rng.normal(size=(4, 3, 3)), rng.normal(size=(4, 3, 3))
    geo = PairGeometry(np.ones((4, 3)), np.zeros((4, 3, 3)), direction, velocity, 3)
    a = pair_approach(geo, v_body, SAFETY, iso_speeds=True)
    assert a.robot_toward.shape == a.body_toward.shape == (4, 3)
    assert a.robot_toward == pytest.approx(np.einsum("tpk,tpk->tp", velocity, direction))
    assert a.body_toward == pytest.approx(-np.einsum("tpk,tpk->tp", v_body, direction))


def test_the_speed_ratio_counts_the_extra_uncertainty_the_pairs_read_and_each_sample():
    from coboguider.core.field import iso_allowed_robot_speed
    from coboguider.monitor.decision import pair_speed_ratios, speed_ratio

    iso = dataclasses.replace(SAFETY, psd_mode="iso")
    distance, robot_toward, body_toward = np.array([1.2, 1.4]), np.array([1.0, 0.5]), np.zeros(2)
    allowed = iso_allowed_robot_speed(distance, 0.0, iso.iso, iso.stale_limit_s, 0.03)
    assert speed_ratio(distance, robot_toward, body_toward, iso, 0.03) == pytest.approx(allowed[0] / 1.0)
    d = decide(distance, PairApproach(np.zeros(2), robot_toward, body_toward), iso, 0.03)
    assert float(d.speed_ratio) == pytest.approx(allowed[0] / 1.0)
    plain = iso_allowed_robot_speed(distance, 0.0, iso.iso, iso.stale_limit_s)
    assert speed_ratio(distance, robot_toward, body_toward, iso) == pytest.approx(plain[0])
    assert pair_speed_ratios(distance, robot_toward, body_toward, iso) == pytest.approx(plain / robot_toward)
    # only the pairs read count
    read = np.array([False, True])
    assert speed_ratio(distance, robot_toward, body_toward, iso, 0.0, read) == pytest.approx(plain[1] / 0.5)
    assert speed_ratio(distance, robot_toward, body_toward, iso, 0.0, np.zeros(2, dtype=bool)) == np.inf
    # a block: the smallest of each sample
    block = speed_ratio(np.stack([distance, distance[::-1]]), np.stack([robot_toward] * 2), np.zeros((2, 2)), iso)
    assert block.shape == (2,) and block[0] == pytest.approx(plain[0]) and block[0] != block[1]


def test_a_link_at_rest_sets_no_speed_limit_even_too_near_for_any_speed():
    from coboguider.monitor.decision import pair_speed_ratios

    iso = dataclasses.replace(SAFETY, psd_mode="iso")
    assert pair_speed_ratios(np.array([0.1]), np.array([0.0]), np.zeros(1), iso).tolist() == [np.inf]
    assert pair_speed_ratios(np.array([0.1]), np.array([0.2]), np.zeros(1), iso).tolist() == [0.0]


def test_the_pairs_a_screen_leaves_out_take_no_part_in_the_margins_or_the_speed_ratio():
    from coboguider.monitor.decision import screen_pairs

    iso = dataclasses.replace(SAFETY, psd_mode="iso")
    distance = np.array([1.0, 3.0])
    screen = screen_pairs(distance, 0.2, 0.0, iso)
    assert screen.read.tolist() == [True, False]
    # pair 1 (left out) given a made-up nearer distance and a fast approach: it changes nothing
    # but its own d_ha
    fake = PairApproach(np.array([0.0, 1.0]), np.array([0.2, 1.0]), np.array([0.0, 1.0]))
    d = decide(np.array([1.0, 0.1]), fake, iso, screen=screen)
    full = decide(distance[:1], PairApproach(np.zeros(1), np.array([0.2]), np.zeros(1)), iso)
    assert (float(d.stop_margin), float(d.warn_margin), int(d.pair)) == (
        float(full.stop_margin),
        float(full.warn_margin),
        0,
    )
    assert float(d.speed_ratio) == float(full.speed_ratio)
    block = decide(
        np.array([[1.0, 0.1]] * 2),
        PairApproach(*(np.stack([a, a]) for a in (fake.v_approach, fake.robot_toward, fake.body_toward))),
        iso,
        screen=screen_pairs(np.array([distance] * 2), np.array([0.2, 0.2]), np.zeros(2), iso),
    )
    assert block.pair.tolist() == [0, 0] and block.stop_margin.tolist() == [float(full.stop_margin)] * 2
    assert block.speed_ratio.tolist() == [float(full.speed_ratio)] * 2


def test_a_pair_exactly_on_its_psd_does_not_decide_over_one_deeper_in_its_hpf():
    # pair 0 exactly at the 0.25 m PSD (margin 0: not inside), pair 1 deep in its HPF
    distance, approach = np.array([0.25, 0.4]), PairApproach(np.array([0.0, 2.0]))
    one = decide(distance, approach, SAFETY)
    assert float(one.stop_margin) == 0.0 and int(one.pair) == 1
    block = decide(np.stack([distance] * 2), PairApproach(np.stack([approach.v_approach] * 2)), SAFETY)
    assert block.pair.tolist() == [1, 1]
    assert block.speed_ratio.tolist() == [np.inf, np.inf]  # constant mode: no speed limit


def test_a_link_speeding_up_towards_the_body_widens_its_hpf_by_the_robots_term():
    """pair_approach takes the witness points' accelerations towards the bodies (up to the bound):
    the HPF of a link speeding up towards its body grows by A t_r (t_r / 2 + T_gr), T_gr = T_r + T_s / 2
    ("iso"; 0 for a constant PSD); one speeding up away, or sideways, keeps the paper's."""
    from coboguider.core.field import iso_robot_time_s
    from coboguider.kinematics.distances import PairGeometry
    from coboguider.monitor import pair_approach

    up = np.array([0.0, 0.0, 1.0])
    accel = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, -2.0], [2.0, 0.0, 0.0], [0.0, 0.0, 9.0]])
    geo = PairGeometry(np.full(4, 0.6), np.zeros((4, 3)), np.tile(up, (4, 1)), np.zeros((4, 3)), 4, None, accel)
    t_r = SAFETY.reaction_time_s
    measured = IsoSeparation(robot_stopping_time_s=0.3, human_speed_m_s=0.0, human_speed_far_m_s=0.0)  # no K
    iso = dataclasses.replace(SAFETY, psd_mode="iso", iso=measured, robot_accel_m_s2=5.0)
    for safety, t_gr in (
        (dataclasses.replace(SAFETY, robot_accel_m_s2=5.0), 0.0),
        (iso, iso_robot_time_s(measured, SAFETY.stale_limit_s)),
    ):
        approach = pair_approach(geo, np.zeros(3), safety, iso_speeds=True)
        np.testing.assert_array_equal(approach.robot_accel, [2.0, 0.0, 0.0, 5.0])
        d_ps, d_ha = pair_limits(approach, safety)
        term = t_r * (t_r / 2 + t_gr)
        np.testing.assert_allclose(d_ha - d_ps, [2.0 * term, 0.0, 0.0, 5.0 * term])
        paper = dataclasses.replace(safety, robot_accel_m_s2=0.0)  # the default: the paper's HPF
        assert pair_approach(geo, np.zeros(3), paper, iso_speeds=True).robot_accel is None
