"""The pair screen (coboguider.monitor.decision.screen_pairs): reading witness points and
velocities only for the pairs that could be inside their PSD or HPF gives the full
computation's level everywhere, and its deciding pair, values and speed ratio wherever they
decide (a worker of 5 parts x 8 robot shapes, >= 100k random samples, both PSD modes)."""

import dataclasses
import logging

import numpy as np
import pytest

from coboguider.config import BodyPart, CellConfig, RobotConfig
from coboguider.core.state import BodyState, RobotState
from coboguider.kinematics.distances import WholeArmQuery
from coboguider.monitor import LevelFilter, Monitor, decide, pair_approach, pair_limits
from coboguider.monitor.decision import SCREEN_SPEED_SLACK, PairApproach, ratio_exact_below, screen_pairs
from coboguider.tools.bench.step_cost import BENCH_TOOL

RADII = (0.05, 0.06, 0.07, 0.12, 0.18)  # hand, forearm, upper arm, head, torso
ROBOT = RobotConfig(tool=BENCH_TOOL)
N_SAMPLES, CHUNK = 100_000, 10_000


def worker_samples(n: int, rng: np.random.Generator):
    """Joint states and a 5-part worker anywhere from touching the robot to 2.5 m away, at
    speeds from nearly still to fast (rad/s, m, m/s; base frame)."""
    q = rng.uniform(-np.pi, np.pi, (n, 6))
    qd = rng.uniform(-1.0, 1.0, (n, 6)) * rng.choice([0.02, 0.3, 1.0, 2.5], (n, 1))
    azimuth, reach = rng.uniform(-np.pi, np.pi, n), rng.uniform(0.2, 2.5, n)
    centre = np.column_stack([reach * np.cos(azimuth), reach * np.sin(azimuth), rng.uniform(0.0, 1.6, n)])
    centres = centre[:, None, :] + rng.uniform(-0.4, 0.4, (n, len(RADII), 3))
    walk = rng.uniform(-1.0, 1.0, (n, 1, 3)) * rng.choice([0.0, 0.2, 1.0, 2.0], (n, 1, 1))
    velocities = walk + rng.uniform(-0.3, 0.3, (n, len(RADII), 3))
    return q, qd, centres, velocities


@pytest.fixture(scope="module")
def blocks():
    """The full geometry of N_SAMPLES samples in chunks: distances, approach (both ISO speeds),
    top link and body speeds, and the largest deviation of a direction's norm from 1."""
    query = WholeArmQuery(ROBOT, RADII)
    rng = np.random.default_rng(13)
    out, worst_norm = [], 0.0
    for _ in range(N_SAMPLES // CHUNK):
        q, qd, centres, velocities = worker_samples(CHUNK, rng)
        geo = query.compute_batch(q, qd, centres)
        approach = pair_approach(
            geo, np.repeat(velocities, query.n_links, axis=1), CellConfig().safety, iso_speeds=True
        )
        outside = geo.distance > 0.0
        worst_norm = max(worst_norm, float(np.abs(np.linalg.norm(geo.direction, axis=2) - 1.0)[outside].max()))
        top = (query.link_speed_bound(qd).max(axis=1), np.linalg.norm(velocities, axis=2).max(axis=1))
        out.append((geo.distance, approach, top))
    return out, worst_norm


SAFETIES = {
    "constant": CellConfig().safety,
    "constant, fixed d_ha": dataclasses.replace(CellConfig().safety, fixed_d_ha_m=0.6),
    "iso": dataclasses.replace(CellConfig().safety, psd_mode="iso"),
}


@pytest.mark.parametrize(
    "name, scaling", [("constant", False), ("constant, fixed d_ha", False), ("iso", False), ("iso", True)]
)
def test_the_screened_decision_is_the_full_one_wherever_it_decides(blocks, name, scaling):
    safety, h = SAFETIES[name], SAFETIES[name].hysteresis_m
    cap = ratio_exact_below(scaling)
    full_levels, screened_levels = LevelFilter(safety, announce=False), LevelFilter(safety, announce=False)
    skipped = deciding = 0
    for k, (distance, approach, top) in enumerate(blocks[0]):
        full = decide(distance, approach, safety)
        screen = screen_pairs(distance, *top, safety, exact_ratio_below=cap)
        screened = decide(distance, screen.fill(approach), safety, screen=screen)
        # the level: the same side of 0 and of the hysteresis for both margins, so the same filter output
        for a, b in ((full.stop_margin, screened.stop_margin), (full.warn_margin, screened.warn_margin)):
            assert np.array_equal(a < 0.0, b < 0.0) and np.array_equal(a < h, b < h)
        t = (k * CHUNK + np.arange(CHUNK)) * 0.002
        no_input: list[str | None] = [None] * CHUNK
        levels_full, _ = full_levels.update_block(t, full.stop_margin, full.warn_margin, no_input, lambda i: ("", ""))
        levels_screened, _ = screened_levels.update_block(
            t, screened.stop_margin, screened.warn_margin, no_input, lambda i: ("", "")
        )
        assert np.array_equal(levels_full, levels_screened)
        # each margin where it is below the hysteresis, and where the deciding pair's margin is (a
        # pair inside its PSD, or the nearest its HPF: it decides the level), that pair and its values
        for field in ("stop_margin", "warn_margin"):
            below = getattr(full, field) < h
            assert np.array_equal(getattr(full, field)[below], getattr(screened, field)[below]), field
        decides = (full.stop_margin < 0.0) | (full.warn_margin < h)
        for field in ("pair", "distance", "d_ps", "d_ha", "v_approach", "intensity"):
            assert np.array_equal(getattr(full, field)[decides], getattr(screened, field)[decides]), field
        # the speed ratio, wherever it can matter; above, both are beyond that
        exact = full.speed_ratio < cap
        assert np.array_equal(full.speed_ratio[exact], screened.speed_ratio[exact])
        assert np.all(screened.speed_ratio[~exact] >= cap)
        # a pair left out is the hysteresis outside its true PSD and HPF, and its d_ha bounds the true one
        d_ps, d_ha = pair_limits(approach, safety)
        out = ~screen.read
        assert np.all((distance - d_ha)[out] >= h) and np.all((distance - d_ps)[out] >= h)
        assert np.all(screened.d_ha_all[out] >= d_ha[out]) and np.array_equal(screened.d_ha_all[~out], d_ha[~out])
        assert np.all(screen.read[np.arange(CHUNK), distance.argmin(axis=1)])  # the nearest pair
        skipped += int(out.sum())
        deciding += int(decides.sum())
    share = skipped / (N_SAMPLES * distance.shape[1])
    logging.getLogger(__name__).info("%s: %.1f %% of the pairs screened out", name, 100 * share)
    assert deciding > N_SAMPLES // 20  # the samples exercise the pairs that decide...
    # ...and the screen leaves pairs out (few with scaling, fewer with UR's stopping time of 0.5 s:
    # a larger S_p widens where the speed ratio must be exact)
    assert share > (0.0002 if scaling else 0.2)


def test_directions_are_unit_vectors_well_within_the_screen_slack(blocks):
    # coal's witness points and distances agree, so |direction| = 1 to rounding: the slack on the
    # speed bounds (1e-9 relative) covers it with room to spare
    assert blocks[1] < SCREEN_SPEED_SLACK / 100


def test_the_screen_threshold_is_the_psd_and_hpf_at_the_top_speeds_plus_the_hysteresis():
    safety = CellConfig().safety  # psd 0.25 m, t_r 0.3243 s, d_hmax 1.3 m, hysteresis 0.02 m
    distance = np.array([0.3, 0.9, 0.96, 2.0])
    screen = screen_pairs(distance, 1.5, 0.5, safety)  # V_a <= 2 m/s: d_ha <= 0.25 + 2 * 0.3243
    assert float(screen.threshold_m) == pytest.approx(0.25 + 2.0 * 0.3243 + 0.02)
    assert screen.read.tolist() == [True, True, False, False]
    far = screen_pairs(np.array([3.0, 2.5, 4.0]), 1.5, 0.5, safety)
    assert far.read.tolist() == [False, True, False]  # the nearest pair is always read
    still = screen_pairs(distance, 0.0, 0.0, safety)  # at rest: d_ha = d_ps
    assert float(still.threshold_m) == pytest.approx(0.25 + 0.02)
    # ISO: S_p grows with both top speeds
    iso = dataclasses.replace(safety, psd_mode="iso")
    slow, fast = screen_pairs(distance, 0.2, 0.0, iso), screen_pairs(distance, 1.5, 1.0, iso)
    assert float(fast.threshold_m) > float(slow.threshold_m)
    d_ps, d_ha = pair_limits(PairApproach(np.array(1.5 + 1.0), np.array(1.5), np.array(1.0)), iso)
    assert float(fast.threshold_m) == pytest.approx(max(float(d_ps), float(d_ha)) + 0.02)


@pytest.mark.parametrize("robot_accel_m_s2", [0.0, 5.0])
def test_the_live_monitor_screened_and_in_full_agree_wherever_a_pair_decides(caplog, robot_accel_m_s2):
    # with the HPF's robot side (the joints' speeds drawn anew every 2 ms: their differenced accelerations
    # are far above the bound, so each pair takes the bound or 0), the screen bounds it by robot_accel_m_s2
    caplog.set_level(logging.ERROR)
    names = ("hand", "forearm", "upper_arm", "head", "torso")
    config = CellConfig(
        robot=ROBOT,
        bodies=tuple(BodyPart(n, r, k) for k, (n, r) in enumerate(zip(names, RADII))),
        safety=dataclasses.replace(CellConfig().safety, robot_accel_m_s2=robot_accel_m_s2),
    )
    screening = dataclasses.replace(config, safety=dataclasses.replace(config.safety, screen_pairs=True))
    # the screen is a Python-path optimisation: compared with the Python path reading every pair
    screened, full = Monitor(screening, announce=False), Monitor(config, announce=False, compiled=False)
    q, qd, centres, velocities = worker_samples(3000, np.random.default_rng(5))
    h, decided = config.safety.hysteresis_m, 0
    for i in range(len(q)):
        t = i * 0.002
        robot = RobotState(t, q[i], qd[i])
        bodies = {n: BodyState(n, t, centres[i, k], velocities[i, k]) for k, n in enumerate(names)}
        a, b = screened.step(robot, bodies, t), full.step(robot, bodies, t)
        assert a.level == b.level and a.inputs_ok == b.inputs_ok
        assert np.array_equal(a.distances, b.distances, equal_nan=True)
        if not b.inputs_ok or min(b.distances.ravel() - b.d_ha_all.ravel()) >= h:
            continue
        decided += 1
        assert (a.body, a.link, a.distance, a.d_ps, a.d_ha, a.v_approach, a.intensity) == (
            b.body,
            b.link,
            b.distance,
            b.d_ps,
            b.d_ha,
            b.v_approach,
            b.intensity,
        )
        assert np.array_equal(a.direction, b.direction)
    assert decided > 300, decided


def test_replay_screens_the_pairs_as_the_live_monitor_does(tmp_path):
    """A hand walking in from 2 m to the swinging arm and back: replay with the screen gives the
    screened live monitor's level, deciding pair and d_ha at every sample, and replay without it
    the same levels."""
    import csv

    from coboguider.io.traces import BodyTraceWriter, RobotTraceWriter
    from coboguider.offline.replay import replay

    rate_hz, q0 = 250.0, np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    t = np.arange(int(3.0 * rate_hz)) / rate_hz
    swing, w = np.array([0.0, 0.5, -0.4, 0.0, 0.0, 0.0]), 2 * np.pi * 0.5
    q, qd = q0 + np.outer(np.sin(w * t), swing), np.outer(w * np.cos(w * t), swing)
    reach = 2.0 - 1.5 * np.sin(np.pi * t / t[-1])  # m from the base, in and out again
    direction = np.array([-0.8, -0.3, 0.0]) / np.linalg.norm([-0.8, -0.3, 0.0])
    hand = direction * reach[:, None] + (0.0, 0.0, 1.0)
    hand_v = np.gradient(hand, t, axis=0)
    with RobotTraceWriter(tmp_path / "robot.csv") as writer:
        for i in range(len(t)):
            writer.write(t[i], q[i], qd[i])
    with BodyTraceWriter(tmp_path / "bodies.csv") as writer:
        for i in range(len(t)):
            writer.write("hand", t[i], hand[i], hand_v[i])
    plain = CellConfig(robot=ROBOT, bodies=(BodyPart("hand", 0.05),))  # one sphere on its tracker
    config = dataclasses.replace(plain, safety=dataclasses.replace(plain.safety, screen_pairs=True))
    rows = {}
    for name, cfg in (("screened", config), ("plain", plain)):
        replay(tmp_path / "robot.csv", tmp_path / "bodies.csv", cfg, tmp_path / name)
        with open(tmp_path / name / "assessment.csv") as f:
            rows[name] = list(csv.DictReader(f))
    assert [r["level"] for r in rows["screened"]] == [r["level"] for r in rows["plain"]]
    monitor, levels = Monitor(config, announce=False), set()
    for i, row in enumerate(rows["screened"]):
        now = float(row["t_s"])
        a = monitor.step(RobotState(now, q[i], qd[i]), {"hand": BodyState("hand", now, hand[i], hand_v[i])}, now)
        assert (row["level"], row["link"]) == (a.level.name, a.link), i
        assert float(row["d_ha_m"]) == pytest.approx(a.d_ha, abs=1e-6)  # the csv keeps 6 decimals
        levels.add(a.level.name)
    assert levels == {"CLEAR", "WARN", "STOP"}
