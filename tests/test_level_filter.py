"""The level's hysteresis (coboguider.monitor.level_filter): a block of samples at once gives
what the samples one by one give (live steps one by one, replay and the audit by blocks)."""

import logging
import os

import numpy as np
import pytest

from coboguider.config import CellConfig
from coboguider.core.reasons import STARTING, Reason
from coboguider.core.state import Level
from coboguider.kinematics.compiled import CORE
from coboguider.monitor import LevelFilter

NO_COMPILER = os.environ.get("COBOGUIDER_NO_COMPILER") == "1"
"""Set where the install had no C++ compiler on purpose (tests/test_compiled_core.py): the Python path runs."""


@pytest.mark.parametrize("hysteresis_m, hold_s", [(0.0, 0.0), (0.02, 0.01), (0.1, 0.05)])
def test_update_block_gives_the_levels_of_update_at_every_sample(hysteresis_m, hold_s):
    safety = CellConfig().with_safety(hysteresis_m=hysteresis_m, release_hold_s=hold_s).safety
    rng = np.random.default_rng(int(hysteresis_m * 100))
    changes = 0
    for _ in range(100):
        n = int(rng.integers(1, 400))
        t = np.cumsum(rng.uniform(0.001, 0.01, n))
        stop = np.cumsum(rng.normal(0.0, 0.02, n)) + rng.uniform(-0.1, 0.3)  # wanders across the boundaries
        warn = stop - rng.uniform(0.0, 0.2)
        missing = [Reason("stale", "robot data missing") if rng.random() < 0.02 else None for _ in range(n)]
        one, block = LevelFilter(safety, announce=False), LevelFilter(safety, announce=False)
        expected, expected_reasons = [], []
        for i in range(n):
            if missing[i] is None:
                expected.append(one.update(float(t[i]), float(stop[i]), float(warn[i]), "hand", "forearm_link"))
            else:
                one.force_stop(missing[i])
                expected.append(Level.STOP)
            expected_reasons.append(one.reason)
        visit = rng.random(n) < 0.05
        k = int(rng.integers(0, n + 1))  # two blocks: the state carries over
        got, reasons = [], []
        for a, b in ((0, k), (k, n)):
            levels, why = block.update_block(
                t[a:b], stop[a:b], warn[a:b], missing[a:b], lambda i: ("hand", "forearm_link"), visit[a:b]
            )
            got += levels.tolist()
            reasons += why
        assert got == [int(level) for level in expected]
        assert block.level == one.level
        assert all(reasons[i] is not None for i in np.flatnonzero(visit))
        for i, reason in enumerate(reasons):  # where the sample itself sets the reason: a level change, a breach
            if reason is not None and (i == 0 or got[i] != got[i - 1] or (missing[i] is None and stop[i] < 0.0)):
                assert reason == expected_reasons[i], i
        changes += int(np.count_nonzero(np.diff(got)))
    assert changes > 100  # the margins did cross the boundaries, the hysteresis and the hold


H, HOLD = 0.0625, 0.5  # exact in binary, so margins and times fall exactly on the boundaries
EXACT = CellConfig().with_safety(hysteresis_m=H, release_hold_s=HOLD).safety
FAR = 1.0  # m, beyond every boundary and its hysteresis


def stopped_by_proximity():
    f = LevelFilter(EXACT, announce=False)
    assert f.update(0.0, -0.01, -0.2, "hand", "forearm_link") == Level.STOP
    assert f.reason == Reason("proximity", "hand inside forearm_link PSD")
    return f


def test_it_starts_at_stop_and_says_nothing_was_assessed():
    f = LevelFilter(EXACT)
    assert f.level == Level.STOP and f.reason == Reason("start_up", "starting: no input assessed yet")


def test_a_margin_below_zero_raises_at_once_and_zero_itself_does_not():
    f = LevelFilter(EXACT, announce=False)
    f.level = Level.CLEAR
    assert f.update(0.0, 0.0, 0.0, "hand", "wrist_1_link") == Level.CLEAR and f.reason == Reason("clear", "clear")
    assert f.update(0.0, 0.0, -1e-12, "hand", "wrist_1_link") == Level.WARN
    assert f.reason == Reason("proximity", "hand inside wrist_1_link HPF")
    assert f.update(0.0, -1e-12, -1e-12, "elbow", "forearm_link") == Level.STOP
    assert f.reason == Reason("proximity", "elbow inside forearm_link PSD")


def test_a_stop_is_held_while_the_margin_is_below_the_hysteresis_and_says_so():
    f = stopped_by_proximity()
    for t in (0.0, 1.0, 2.0, 3.0):  # a margin of H - 1e-12 never starts the release
        assert f.update(t, H - 1e-12, FAR, "hand", "forearm_link") == Level.STOP
    assert f.reason == Reason(
        "hold", f"held STOP: hand left forearm_link PSD; released once {H:g} m beyond it for {HOLD:g} s"
    )


def test_a_margin_of_exactly_the_hysteresis_starts_the_release_which_ends_exactly_at_the_hold():
    f = stopped_by_proximity()
    assert f.update(1.0, H, FAR, "hand", "forearm_link") == Level.STOP  # the release starts
    assert f.update(1.0 + HOLD - 2**-20, H, FAR, "hand", "forearm_link") == Level.STOP
    assert f.update(1.0 + HOLD, H, FAR, "hand", "forearm_link") == Level.CLEAR
    assert f.reason == Reason("clear", "clear")


def test_a_release_is_cancelled_when_the_margin_comes_back_within_the_hysteresis():
    f = stopped_by_proximity()
    f.update(1.0, FAR, FAR, "hand", "forearm_link")
    f.update(1.25, H / 2, FAR, "hand", "forearm_link")  # back within: the hold starts again
    assert f.update(1.0 + HOLD, FAR, FAR, "hand", "forearm_link") == Level.STOP  # the new hold starts here
    assert f.update(1.0 + 2 * HOLD - 2**-20, FAR, FAR, "hand", "forearm_link") == Level.STOP
    assert f.update(1.0 + 2 * HOLD, FAR, FAR, "hand", "forearm_link") == Level.CLEAR


def test_a_stop_released_into_the_hpf_or_its_band_says_which():
    f = stopped_by_proximity()
    f.update(1.0, FAR, -0.01, "hand", "forearm_link")
    assert f.update(1.0 + HOLD, FAR, -0.01, "hand", "forearm_link") == Level.WARN
    assert f.reason == Reason("proximity", "hand inside forearm_link HPF")
    f = stopped_by_proximity()
    f.update(1.0, FAR, 0.0, "hand", "forearm_link")  # outside the HPF, within its hysteresis band
    assert f.update(1.0 + HOLD, FAR, 0.0, "hand", "forearm_link") == Level.WARN
    assert f.reason == Reason("hold", "hand within the hysteresis band of forearm_link HPF")
    f.update(2.0, FAR, H, "hand", "forearm_link")
    assert f.reason == Reason(
        "hold", f"held WARN: hand left forearm_link HPF; released once {H:g} m beyond it for {HOLD:g} s"
    )
    assert f.update(2.0 + HOLD, FAR, H, "hand", "forearm_link") == Level.CLEAR


def test_a_stop_for_bad_input_keeps_its_reason_while_held_and_needs_a_full_hold():
    f = stopped_by_proximity()
    f.update(1.0, FAR, FAR, "hand", "forearm_link")
    f.force_stop(Reason("stale", "robot sample stale: age 0.070 s outside ±0.050 s"))
    assert f.level == Level.STOP
    assert f.update(1.25, FAR, FAR, "hand", "forearm_link") == Level.STOP  # a new hold starts here
    assert f.reason == Reason("stale", "robot sample stale: age 0.070 s outside ±0.050 s")
    assert f.update(1.0 + HOLD, FAR, FAR, "hand", "forearm_link") == Level.STOP
    assert f.update(1.25 + HOLD, FAR, FAR, "hand", "forearm_link") == Level.CLEAR


def test_bad_input_is_logged_once_per_kind_of_problem(caplog):
    f = LevelFilter(EXACT)
    with caplog.at_level(logging.INFO, logger="coboguider.monitor.level_filter"):
        f.force_stop(Reason("stale", "robot sample stale: age 0.070 s outside ±0.050 s"))
        f.force_stop(Reason("stale", "robot sample stale: age 0.080 s outside ±0.050 s"))  # the same episode
        f.force_stop(Reason("stale", "no robot sample"))  # another problem
    assert [(r.levelno, r.getMessage()) for r in caplog.records] == [
        (logging.WARNING, "STOP: robot sample stale: age 0.070 s outside ±0.050 s"),
        (logging.WARNING, "STOP: no robot sample"),
    ]
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="coboguider.monitor.level_filter"):
        f.update(1.0, FAR, -0.01, "hand", "forearm_link")
        f.update(1.0 + HOLD, FAR, -0.01, "hand", "forearm_link")  # released to WARN
        f.update(2.0, -0.01, -0.01, "hand", "forearm_link")  # raised to STOP
        f.force_stop(Reason("stale", "no robot sample"))  # the level does not change, the problem does
    assert [(r.levelno, r.getMessage()) for r in caplog.records] == [
        (logging.INFO, "WARN: hand inside forearm_link HPF"),
        (logging.WARNING, "STOP: hand inside forearm_link PSD"),
        (logging.WARNING, "STOP: no robot sample"),
    ]
    caplog.clear()
    quiet = LevelFilter(EXACT, announce=False)
    with caplog.at_level(logging.INFO, logger="coboguider.monitor.level_filter"):
        quiet.force_stop(Reason("stale", "no robot sample"))
        quiet.update(0.0, -0.01, -0.01, "hand", "forearm_link")
    assert caplog.records == []


def test_a_block_holds_the_boundaries_exactly_as_the_samples_one_by_one():
    t = np.array([0.0, 1.0, 1.0 + HOLD - 2**-20, 1.0 + HOLD, 2.0, 2.0 + HOLD])
    stop = np.array([-0.01, H, H, H, FAR, FAR])
    warn = np.array([-0.2, FAR, FAR, FAR, -0.01, 0.0])
    levels, reasons = LevelFilter(EXACT, announce=False).update_block(
        t, stop, warn, [None] * 6, lambda i: ("hand", "forearm_link"), np.ones(6, dtype=bool)
    )
    assert levels.tolist() == [Level.STOP, Level.STOP, Level.STOP, Level.CLEAR, Level.WARN, Level.WARN]
    assert reasons[3] == Reason("clear", "clear") and reasons[4] == Reason("proximity", "hand inside forearm_link HPF")


def test_a_block_without_visits_holds_the_boundaries_exactly_too():
    """Without ``visit``, the block skips the samples that cannot change the state: those
    skipped by the boundaries' own comparisons (a margin exactly 0 or exactly h)."""
    t = np.array([0.0, 1.0, 1.25, 1.0 + HOLD, 2.0, 2.25, 2.5, 2.5 + HOLD, 3.5, 3.75, 3.75 + HOLD])
    stop = np.array([-0.01, H, H, H, 0.0, 0.0, FAR, FAR, FAR, FAR, FAR])
    warn = np.array([-0.2, FAR, FAR, FAR, -0.01, -0.01, H, H, 0.0, H, H])
    one = LevelFilter(EXACT, announce=False)
    expected = [int(one.update(float(t[i]), float(stop[i]), float(warn[i]), "hand", "arm")) for i in range(len(t))]
    levels, reasons = LevelFilter(EXACT, announce=False).update_block(
        t, stop, warn, [None] * len(t), lambda i: ("hand", "arm")
    )
    assert levels.tolist() == expected
    # visited (a reason) exactly where the state changes: the release starts (1, 6) and ends
    # (3, 7), WARN rises (4); not where a margin sits exactly on a boundary it does not cross (5, 8)
    assert [i for i, r in enumerate(reasons) if r is not None] == [1, 3, 4, 6, 7]
    assert (
        expected == [Level.STOP] * 3 + [Level.CLEAR] + [Level.WARN] * 3 + [Level.CLEAR, Level.CLEAR] + [Level.CLEAR] * 2
    )


def test_a_start_up_stop_keeps_its_reason_while_held():
    f = LevelFilter(EXACT, announce=False)
    assert f.update(0.0, FAR, FAR, "hand", "forearm_link") == Level.STOP
    assert f.reason == Reason("start_up", "starting: no input assessed yet")
    assert f.update(HOLD, FAR, FAR, "hand", "forearm_link") == Level.CLEAR


def test_a_level_change_is_logged_once_and_never_without_announce(caplog):
    loud, quiet = LevelFilter(EXACT), LevelFilter(EXACT, announce=False)
    with caplog.at_level(logging.INFO, logger="coboguider.monitor.level_filter"):
        for f in (loud, quiet):
            f.update(0.0, FAR, FAR, "hand", "forearm_link")
            f.update(HOLD, FAR, FAR, "hand", "forearm_link")  # released: CLEAR
            f.update(1.0, -0.01, -0.01, "hand", "forearm_link")  # STOP
            f.update(1.25, -0.02, -0.02, "hand", "forearm_link")  # still STOP: no new line
    assert [(r.levelno, r.getMessage()) for r in caplog.records] == [
        (logging.INFO, "CLEAR: clear"),
        (logging.WARNING, "STOP: hand inside forearm_link PSD"),
    ]


def test_a_block_gives_int8_levels_and_each_samples_own_pair_in_its_reason():
    t = np.array([0.0, 1.0, 2.0])
    stop, warn = np.array([-0.01, FAR, -0.01]), np.array([-0.2, FAR, -0.2])
    levels, reasons = LevelFilter(EXACT, announce=False).update_block(
        t, stop, warn, [None] * 3, lambda i: ("hand", f"link_{i}"), np.ones(3, dtype=bool)
    )
    assert levels.dtype == np.int8
    assert reasons[0] == Reason("proximity", "hand inside link_0 PSD") and reasons[2] == Reason(
        "proximity", "hand inside link_2 PSD"
    )


def test_a_stop_margin_within_the_hysteresis_holds_a_stop_without_a_visit():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    stop, warn = np.array([-0.01, H / 2, H / 2, H / 2]), np.full(4, FAR)
    levels, reasons = LevelFilter(EXACT, announce=False).update_block(t, stop, warn, [None] * 4, lambda i: ("h", "l"))
    assert levels.tolist() == [Level.STOP] * 4
    assert reasons == [None] * 4  # held at STOP from the start: nothing can change


def test_the_kind_of_problem_is_the_text_before_the_first_colon(caplog):
    f = LevelFilter(EXACT)
    with caplog.at_level(logging.INFO, logger="coboguider.monitor.level_filter"):
        f.force_stop(Reason("stale", "robot sample stale: age 0.070 s: late"))
        f.force_stop(Reason("stale", "robot sample stale: age 0.080 s: late"))
    assert len(caplog.records) == 1


REASONS_MISSING = (
    Reason("stale", "robot data missing (gap > 0.050 s)"),
    Reason("stale", "hand data missing (gap > 0.050 s or outside its trace)"),
    Reason("bad_input", "robot joint 2 speed 4.000 rad/s beyond its limit 3.142 rad/s"),
)


def _random_block(rng: np.random.Generator, h: float, hold: float, n: int):
    """Margins and times that sit on the filter's boundaries often: margins exactly 0, exactly h
    and one ulp either side, times whose differences are exactly the hold (dyadic steps) or not."""
    exact = np.array([0.0, h, np.nextafter(h, -1.0), np.nextafter(h, 2.0), -0.0, np.nextafter(0.0, -1.0), FAR, -FAR])
    if rng.random() < 0.5:  # dyadic steps: sums stay exact, so now - since == hold happens
        steps = rng.choice([hold, hold / 2, hold / 4, 2.0**-10, 0.0], size=n)
    else:
        steps = rng.uniform(0.0, 2.0 * hold + 1e-3, n)
    t = rng.uniform(0.0, 10.0) // 1.0 + np.cumsum(steps)

    def margins() -> np.ndarray:
        walk = np.cumsum(rng.normal(0.0, 0.02, n)) + rng.uniform(-0.1, 0.2)
        return np.where(rng.random(n) < 0.4, rng.choice(exact, size=n), walk)

    stop = margins()
    warn = np.where(rng.random(n) < 0.5, margins(), stop - rng.uniform(0.0, 0.2, n))
    missing = [REASONS_MISSING[int(rng.integers(3))] if rng.random() < 0.03 else None for _ in range(n)]
    pair = rng.integers(0, 6, n)
    return t, stop, warn, missing, pair


def _pair_names(k: int) -> tuple[str, str]:
    return ("hand", "forearm")[k % 2], ("shoulder_link", "upper_arm_link", "forearm_link")[k // 2]


@pytest.mark.parametrize("hysteresis_m, hold_s", [(H, HOLD), (0.0, 0.0), (0.02, 0.2), (0.0, 0.25), (0.125, 0.0)])
def test_the_compiled_filter_gives_every_samples_level_and_reason_as_the_python_filter(hysteresis_m, hold_s):
    """Property: over many random blocks (margins and times on the boundaries: a margin exactly h,
    a release exactly at ``release_hold_s``; missing inputs; the state carried from block to block)
    the compiled core's ``level_filter_block`` and :meth:`LevelFilter.update` at every sample give
    the same levels and the same reasons (kind and text), sample by sample."""
    safety = CellConfig().with_safety(hysteresis_m=hysteresis_m, release_hold_s=hold_s).safety
    if _without_the_core(safety):
        return
    rng = np.random.default_rng(int(hysteresis_m * 1000 + hold_s * 100))
    seen: set[tuple[str, str]] = set()
    samples = 0
    for _ in range(400):
        reference, compiled = LevelFilter(safety, announce=False), LevelFilter(safety, announce=False)
        for _ in range(int(rng.integers(1, 4))):  # blocks in a row: the state carries over
            n = int(rng.integers(0, 120))
            t, stop, warn, missing, pair = _random_block(rng, hysteresis_m, max(hold_s, 2.0**-6), n)
            expected = reference.update_each(t, stop, warn, missing, pair, _pair_names, compiled=False)
            got = compiled.update_each(t, stop, warn, missing, pair, _pair_names, compiled=True)
            assert got[0].dtype == np.int8 and got[0].tolist() == expected[0].tolist()
            assert got[1] == expected[1]  # Reason: kind and text
            assert (compiled.level, compiled.reason) == (reference.level, reference.reason)
            seen.update(_family(r) for r in expected[1])
            samples += n
    assert samples > 40_000
    # every reason the filter gives was given (a hysteresis band needs h > 0)
    families = {"start_up", *(r.text for r in REASONS_MISSING), "clear", "PSD", "HPF", "held STOP", "held WARN"}
    assert families | ({"band"} if hysteresis_m > 0 else set()) <= seen


def _without_the_core(safety) -> bool:
    """With ``COBOGUIDER_NO_COMPILER=1``: no core, the calls run, and asking for the core says why
    (True: nothing to compare). Elsewhere the core must be built (False)."""
    if not NO_COMPILER:
        assert CORE is not None, "the compiled core is not built (where that is on purpose: COBOGUIDER_NO_COMPILER=1)"
        return False
    block = (np.array([0.0]), np.array([1.0]), np.array([1.0]), [None], np.array([0]), _pair_names)
    with pytest.raises(ValueError, match="compiled core is not available"):
        LevelFilter(safety, announce=False).update_each(*block, compiled=True)
    assert LevelFilter(safety, announce=False).update_each(*block)[1] == [STARTING]
    return True


def _family(reason: Reason) -> str:
    """Which of the filter's reasons ``reason`` is (the pair left out)."""
    if reason.kind == "proximity":
        return reason.text[-3:]
    if reason.kind == "hold":
        return reason.text[:9] if reason.text.startswith("held") else "band"
    return reason.kind if reason.kind in ("start_up", "clear") else reason.text


def test_the_compiled_filter_holds_the_boundaries_exactly():
    """A margin of exactly h starts a release, which ends exactly at the hold; exactly 0 is outside."""
    t = np.array([0.0, 1.0, 1.0 + HOLD - 2**-20, 1.0 + HOLD, 2.0, 2.25, 2.25 + HOLD, 3.0, 3.0, 3.0 + HOLD])
    stop = np.array([-0.01, H, H, H, FAR, FAR, FAR, 0.0, H, H])
    warn = np.array([-0.2, FAR, FAR, FAR, -0.01, 0.0, 0.0, FAR, H, H])
    missing: list[Reason | None] = [None] * 7 + [REASONS_MISSING[0], None, None]
    pair = np.array([0, 0, 0, 0, 2, 2, 3, 3, 4, 5])
    for compiled in (False,) if _without_the_core(EXACT) else (False, True):
        levels, reasons = LevelFilter(EXACT, announce=False).update_each(
            t, stop, warn, missing, pair, _pair_names, compiled=compiled
        )
        S, W, C = Level.STOP, Level.WARN, Level.CLEAR
        assert levels.tolist() == [S, S, S, C, W, W, W, S, S, C]
        assert reasons == [
            Reason("proximity", "hand inside shoulder_link PSD"),
            Reason("hold", f"held STOP: hand left shoulder_link PSD; released once {H:g} m beyond it for {HOLD:g} s"),
            Reason("hold", f"held STOP: hand left shoulder_link PSD; released once {H:g} m beyond it for {HOLD:g} s"),
            Reason("clear", "clear"),
            Reason("proximity", "hand inside upper_arm_link HPF"),
            Reason("hold", f"held WARN: hand left upper_arm_link HPF; released once {H:g} m beyond it for {HOLD:g} s"),
            Reason(
                "hold", f"held WARN: forearm left upper_arm_link HPF; released once {H:g} m beyond it for {HOLD:g} s"
            ),
            REASONS_MISSING[0],
            REASONS_MISSING[0],  # a STOP for bad input keeps its reason while held
            Reason("clear", "clear"),
        ]
