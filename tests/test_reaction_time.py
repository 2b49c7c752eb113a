"""The reaction-time protocol (paper sec. IV): IK, the stopwatch, trials.csv, the report, the
configuration output, and the whole protocol on the emulated cell (UR emulator process with the
real ur_rtde client, RecyGlide emulator on a pty, mocap over UDP) with a simulated hand whose
reaction delays are known. Loopback addresses 127.0.0.71 and .72 are this file's.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from coboguider.config import load_config
from coboguider.core.reasons import Reason
from coboguider.core.state import Assessment, BodyState, Level
from coboguider.experiments.reaction_time import (
    DEFAULT_CONFIG,
    DEMO_SEED_Q,
    RETRIED,
    TRIAL_COLUMNS,
    ArmKinematics,
    ChosenReactionTime,
    DemoHand,
    Protocol,
    Stopwatch,
    TrialResult,
    add_parser,
    chosen_reaction_time,
    main,
    read_trials,
    run_demo,
    summaries,
    threshold_time,
    write_config,
)
from coboguider.io.robot import URLinkConfig, URRobot
from coboguider.io.robot.probes import probe_rtde
from coboguider.sim import Feedback

ROOT = Path(__file__).resolve().parent.parent
FAST = Protocol(trials=6, retries=6, speed_m_s=0.15, return_speed_m_s=0.3, reaction_timeout_s=2.0)
"""Faster than the paper's approach so the file stays quick: PSD is reached 1.3 s after HAD entry."""
SYSTEM_DELAY_BOUND_S = 0.15
"""Per trial, measured - simulated must lie in [0, this] (less the stopwatch's slack, below). The
system's own delay is the monitor step and haptic write, the pty, the mocap period (0.5 ms) and UDP: a few ms on an idle machine,
tens on a busy one (printed, split into its parts, which must add up exactly). The bound is for
a stopwatch on the wrong event (the level's release hold, 0.2 s; the trial's return motion), which
is off by more than this."""
MEAN_BOUND_S = 0.1
"""|mean measured - mean simulated| over the trials (the same reasoning, on the mean)."""


# --------------------------------------------------------------------------- kinematics


def test_ik_reaches_targets_with_the_tool_down():
    kin = ArmKinematics()
    seed = np.asarray(DEMO_SEED_Q)
    rng = np.random.default_rng(1)
    targets = np.column_stack([rng.uniform(0.4, 0.95, 40), rng.uniform(-0.4, 0.4, 40), rng.uniform(0.05, 0.8, 40)])
    for target in targets:
        r = kin.solve(target, seed)
        assert r.success, (target, r)
        tcp = kin.tcp(r.q)  # forward kinematics, independently of the solver's errors
        assert np.linalg.norm(tcp.translation - target) < 1e-4
        assert tcp.rotation[:, 2] @ np.array([0.0, 0.0, -1.0]) > math.cos(1e-3)
    far = kin.solve([2.5, 0.0, 0.3], seed)
    assert not far.success and far.position_error_m > 1.0


def test_joint_speed_keeps_the_tcp_at_the_requested_speed():
    kin = ArmKinematics()
    q0 = kin.solve([0.7, 0.1, 0.72], np.asarray(DEMO_SEED_Q)).q
    q1 = kin.solve([0.6, 0.25, 0.2], q0).q
    v = kin.joint_speed_for(q0, q1, 0.05)
    dq = (q1 - q0) / np.max(np.abs(q1 - q0))  # the leading joint moves at v: dq/dt = v * dq
    s = np.linspace(0, 1, 400)
    speeds = [np.linalg.norm(kin.tcp_velocity(q0 + si * (q1 - q0), v * dq)) for si in s]
    assert max(speeds) <= 0.05 * 1.001
    assert max(speeds) > 0.05 * 0.99
    assert math.isinf(kin.joint_speed_for(q0, q0, 0.05))


def test_demo_hand_crosses_the_threshold_exactly_at_the_drawn_delay():
    hand = DemoHand((0.7, 0.1, 0.1), seed=2)
    for t in np.arange(0.0, 0.5, 0.0005):
        p, v = hand(t)
        assert np.linalg.norm(v) < 0.1  # resting tremor stays below the threshold
    render = time.monotonic()
    stim = hand.stimulate(render)
    t_cross = hand.motion_time(stim.t_cross_s)
    assert np.linalg.norm(hand(t_cross - 1e-4)[1]) < 0.1 < np.linalg.norm(hand(t_cross + 1e-4)[1])
    assert stim.t_cross_s - render == pytest.approx(stim.delay_s)
    assert threshold_time(0.3, 0.35, 0.1) == pytest.approx(0.0233, abs=5e-4)


# --------------------------------------------------------------------------- the stopwatch


def _assessment(t, level, distance=0.5, ok=True, reason=""):
    nan = np.full((1, 1), np.nan)
    return Assessment(
        t,
        level,
        Reason("stale" if not ok else "clear" if level == Level.CLEAR else "proximity", reason or level.name.lower()),
        "hand",
        "wrist_3_link",
        distance,
        0.2,
        0.4,
        0.1,
        np.zeros(3),
        0.0,
        nan,
        nan,
        nan,
        ("hand",),
        ("wrist_3_link",),
        ok,
    )


def _hand(t, speed):
    return BodyState("hand", t, np.array([0.7, 0.1, 0.1]), np.array([speed, 0.0, 0.0]))


def test_stopwatch_runs_from_the_warn_onset_to_the_first_fast_sample():
    w = Stopwatch("hand", 0.1)
    w.put_assessment(_assessment(0.99, Level.CLEAR))
    tr = w.arm()
    w.put_body(_hand(1.0, 0.05))
    w.put_assessment(_assessment(1.0, Level.CLEAR))
    w.put_assessment(_assessment(1.2, Level.WARN, 0.399))
    for t, speed in ((1.3, 0.09), (1.4, 0.099)):  # tremor: not a reaction
        w.put_body(_hand(t, speed))
    assert not w.done.is_set()
    w.put_body(_hand(1.5124, 0.12))
    assert w.done.is_set()
    assert tr.reaction_t - tr.onset_t == pytest.approx(0.3124)
    assert tr.onset_distance_m == 0.399 and tr.onset_level == "WARN"


def test_stopwatch_tells_faults_and_early_movement_from_reactions():
    w = Stopwatch("hand", 0.1)
    w.put_assessment(_assessment(0.0, Level.CLEAR))
    tr = w.arm()
    w.put_assessment(_assessment(0.1, Level.STOP, math.nan, ok=False, reason="hand sample stale"))
    assert w.done.is_set() and tr.onset_t is None and tr.fault == "hand sample stale"
    w.put_assessment(_assessment(0.2, Level.STOP))  # the hysteresis tail of that STOP ...
    tr = w.arm()
    w.put_assessment(_assessment(0.3, Level.STOP))  # ... is not a HAD entry
    assert w.done.is_set() and tr.onset_t is None and "before any HAD entry" in tr.fault
    w.put_assessment(_assessment(0.4, Level.CLEAR))
    tr = w.arm()
    w.put_body(_hand(0.45, 0.3))
    w.put_assessment(_assessment(0.5, Level.WARN, 0.39))
    assert w.done.is_set() and tr.moving_at_onset


# --------------------------------------------------------------------------- records and report


def _write_trials(path, rows):
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(TRIAL_COLUMNS)
        for participant, trial, outcome, rt in rows:
            cells = {c: "" for c in TRIAL_COLUMNS}
            cells.update(
                participant=participant, trial=trial, outcome=outcome, reaction_time_s="" if rt is None else rt
            )
            writer.writerow([cells[c] for c in TRIAL_COLUMNS])


def test_report_statistics_on_hand_made_trial_files(tmp_path, capsys):
    a = [0.30, 0.25, None, 0.41, 0.28]
    b = [0.5592, 0.33, 0.1815]
    (tmp_path / "A").mkdir()
    (tmp_path / "B").mkdir()
    _write_trials(
        tmp_path / "A" / "trials.csv",
        [("A", i + 1, "reacted" if x is not None else "no_reaction", x) for i, x in enumerate(a)],
    )
    _write_trials(tmp_path / "B" / "trials.csv", [("B", i + 1, "reacted", x) for i, x in enumerate(b)])
    trials = read_trials(tmp_path / "A") + read_trials(tmp_path / "B" / "trials.csv")
    assert trials[2].reaction_time_s is None and trials[2].outcome == "no_reaction"
    per, overall = summaries(trials)
    xa = np.array([x for x in a if x is not None])
    assert per[0].label == "A" and per[0].measured == 4 and per[0].outcomes == {"reacted": 4, "no_reaction": 1}
    assert per[0].mean_s == pytest.approx(np.sum(xa) / 4)
    assert per[0].sd_s == pytest.approx(math.sqrt(np.sum((xa - xa.mean()) ** 2) / 3))
    assert (per[0].fastest_s, per[0].fastest) == (0.25, ("A", 2))
    everything = np.r_[xa, b]
    assert overall.mean_s == pytest.approx(everything.mean()) and overall.sd_s == pytest.approx(everything.std(ddof=1))
    assert (overall.fastest_s, overall.fastest, overall.slowest_s, overall.slowest) == (
        0.1815,
        ("B", 3),
        0.5592,
        ("B", 1),
    )
    out = tmp_path / "report"
    assert (
        main(
            [
                "report",
                str(tmp_path / "A"),
                str(tmp_path / "B"),
                "--out",
                str(out),
                "--write-config",
                str(tmp_path / "measured.toml"),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert f"{overall.mean_s:.4f}" in printed and "no_reaction 1" in printed
    assert (out / "participants.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    measured = load_config(tmp_path / "measured.toml")
    assert measured.workers[0].reaction_time_s == round(float(np.percentile(everything, 95)), 4)  # pooled trials
    assert measured.workers[0].reaction_time_source.endswith("participant A, B)")
    assert measured.safety.reaction_time_s == 0.3243  # the cell's stays the paper's mean


def test_bad_trial_files_are_refused_with_the_line(tmp_path):
    _write_trials(tmp_path / "trials.csv", [("A", 1, "reacted", 0.3), ("A", 2, "reacted", "0.3s")])
    with pytest.raises(ValueError, match=r"trials.csv:3: column reaction_time_s"):
        read_trials(tmp_path)
    _write_trials(tmp_path / "trials.csv", [("A", 1, "reacted", -0.2)])
    with pytest.raises(ValueError, match="non-negative"):
        read_trials(tmp_path)


def _chosen(value_s: float, trials: int = 10) -> ChosenReactionTime:
    return ChosenReactionTime(value_s, 95.0, trials, "participant P01")


@pytest.mark.parametrize("source", ["ur10_reaction_time.toml", "ur10_cell.toml"])
def test_write_config_sets_only_the_workers_reaction_time(tmp_path, source):
    src = ROOT / "models" / source
    out = write_config(src, tmp_path / "out.toml", _chosen(0.28714))
    before, after = src.read_text().splitlines(), out.read_text().splitlines()
    added = [line for line in after if line not in before]
    assert added == [
        "reaction_time_s = 0.2871",
        'reaction_time_source = "percentile 95 of 10 measured reaction times (coboguider reaction-time, '
        'participant P01)"',
    ]
    assert [line for line in after if line not in added] == before  # every other line kept, in order
    original, loaded = load_config(src), load_config(out)
    worker = dataclasses.replace(original.workers[0], reaction_time_s=0.2871, reaction_time_source=_chosen(0).note)
    assert loaded == dataclasses.replace(original, workers=(worker,))
    assert loaded.safety.reaction_time_s == original.safety.reaction_time_s  # the cell's stays
    again = write_config(out, tmp_path / "again.toml", _chosen(0.41, 12))  # a written file: replaced in place
    assert len(again.read_text().splitlines()) == len(after)
    assert load_config(again).workers[0].reaction_time_s == 0.41 and "of 12 measured" in again.read_text()
    with pytest.raises(ValueError, match="exists"):
        write_config(src, out, _chosen(0.3))
    with pytest.raises(ValueError, match="no worker 'bob'"):
        write_config(src, tmp_path / "bob.toml", _chosen(0.3), worker="bob")
    for bad in (math.nan, -0.1, 0.0):
        with pytest.raises(ValueError):
            write_config(src, tmp_path / "bad.toml", _chosen(bad))
    assert not (tmp_path / "bad.toml").exists() and not (tmp_path / "bob.toml").exists()


def test_the_chosen_reaction_time_is_numpys_percentile_of_the_measured_trials():
    times = [0.31, 0.27, 0.45, None, 0.33, 0.52]
    trials = [TrialResult("P2", i + 1, "reacted" if t else "no_reaction", t) for i, t in enumerate(times)]
    chosen = chosen_reaction_time(trials)
    assert chosen.reaction_time_s == pytest.approx(np.percentile([0.31, 0.27, 0.45, 0.33, 0.52], 95))
    assert (chosen.percentile, chosen.trials, chosen.who) == (95.0, 5, "participant P2")
    assert chosen_reaction_time(trials, 50).reaction_time_s == pytest.approx(0.33)
    assert chosen.reaction_time_s > np.mean([0.31, 0.27, 0.45, 0.33, 0.52])  # slower than the mean
    for bad in (0.0, 101.0, math.nan):
        with pytest.raises(ValueError, match="percentile"):
            chosen_reaction_time(trials, bad)
    with pytest.raises(ValueError, match="no trial has a measured reaction time"):
        chosen_reaction_time(trials[3:4])


def test_cli_wiring():
    import argparse

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    run = parser.parse_args(["reaction-time", "--participant", "P3", "--trials", "4", "--speed", "0.08", "--demo"])
    assert run.func.__name__ == "main_run" and (run.participant, run.trials, run.speed, run.demo) == (
        "P3",
        4,
        0.08,
        True,
    )
    assert run.config == str(DEFAULT_CONFIG)
    report = parser.parse_args(["reaction-time", "report", "d1", "d2", "--out", "o"])
    assert report.func.__name__ == "main_report" and report.dirs == ["d1", "d2"] and report.out == "o"


def test_move_j_refuses_bad_targets_without_sending(caplog):
    robot = URRobot(URLinkConfig())
    with caplog.at_level(logging.ERROR, logger="coboguider.io.robot.ur_robot"):
        assert not robot.move_j([0.0, float("nan"), 0, 0, 0, 0], 0.1, 0.1)
        assert not robot.move_j([0.0] * 5, 0.1, 0.1)
        assert not robot.move_j("abc", 0.1, 0.1)
        assert not robot.move_j([0.0] * 6, -1.0, 0.1)
        assert not robot.move_j([0.0] * 6, 0.1, 0.1)  # well formed, but no link
    messages = caplog.text
    assert messages.count("moveJ refused") == 4 and "no control link" in messages


# --------------------------------------------------------------------------- the protocol, end to end


def test_demo_protocol_recovers_the_simulated_reaction_times(tmp_path):
    config = load_config(DEFAULT_CONFIG)
    # 0.05 s on the cell. Here the monitor's process is the test's: a step of the protocol's own
    # thread (its IK at the trial's start) or the interpreter can hold the loop up for 0.16 s (once,
    # in CI), the reactions' watchdog then stops the robot before the PSD, and the missed cue's
    # trial ends as stopped by the protocol: the limit is twice that, and the watchdog's with it.
    config = config.with_safety(stale_limit_s=0.3)
    feedback = Feedback("haptic", miss_rate=0.2)  # seed 9: the third cue is missed
    result = run_demo(config, FAST, "SIM", tmp_path / "run", seed=9, host="127.0.0.71", feedback=feedback)
    trials, rows = result.trials, result.simulated
    assert read_trials(tmp_path / "run") == trials  # what was written is what was measured
    assert len(rows) == len(trials) and sum(t.outcome not in RETRIED for t in trials) == FAST.trials
    pairs = [(t, r) for t, r in zip(trials, rows) if t.outcome == "reacted" and r["simulated_outcome"] == "withdrew"]
    assert len(pairs) >= 4, [t.outcome for t in trials]
    measured = np.array([t.reaction_time_s for t, _ in pairs])
    simulated = np.array([r["simulated_delay_s"] for _, r in pairs])
    system = measured - simulated
    print(
        f"\nmeasured {measured.mean():.4f} ± {measured.std(ddof=1):.4f} s, simulated {simulated.mean():.4f} ± "
        f"{simulated.std(ddof=1):.4f} s over {len(pairs)} trials; system delay mean {system.mean() * 1e3:.2f} ms, "
        f"max {system.max() * 1e3:.2f} ms (bound {SYSTEM_DELAY_BOUND_S * 1e3:.0f} ms per trial, "
        f"{MEAN_BOUND_S * 1e3:.0f} ms on the mean)"
    )
    for key in ("bracelet_delay_s", "sampling_delay_s", "mocap_delay_s"):
        d = result.delays[key]
        print(f"  {key}: mean {d['mean_s'] * 1e3:.2f} ms, max {d['max_s'] * 1e3:.2f} ms")
    # non-negative but for the stopwatch's slack (the mocap part may be negative, see below)
    slack = np.minimum([r["mocap_delay_s"] for _, r in pairs], 0.0)
    assert np.all(system >= slack - 1e-9) and np.all(system < SYSTEM_DELAY_BOUND_S), system
    assert abs(measured.mean() - simulated.mean()) < MEAN_BOUND_S
    for t, r in pairs:
        parts = r["bracelet_delay_s"] + r["sampling_delay_s"] + r["mocap_delay_s"]
        assert parts == pytest.approx(t.reaction_time_s - r["simulated_delay_s"], abs=1e-9)
        assert r["bracelet_delay_s"] > 0  # causal order: onset, render
        # the stopwatch stops at the sample's time as the receiver bounds it (its arrival minus the
        # upper bound of its delay, docs/mocap-protocol.md): up to the bound's slack before the true
        # sample time, never more than the stale limit (a sample bounded older is stale)
        assert -config.safety.stale_limit_s < r["mocap_delay_s"] < SYSTEM_DELAY_BOUND_S
        assert t.d_ha_m == 0.4 and t.d_ps_m == 0.2 and t.onset_distance_m <= 0.4
        assert t.tcp_speed_at_onset_m_s <= FAST.speed_m_s * 1.01
    missed = [t for t, r in zip(trials, rows) if r["simulated_outcome"] == "missed"]
    assert missed, [r["simulated_outcome"] for r in rows]
    for t in missed:  # the hand stayed: no number, and the monitor stopped the robot at the PSD
        assert t.outcome == "no_reaction" and t.reaction_time_s is None
        assert t.robot_stopped_by == "monitor" and t.min_distance_m < 0.2
    with open(tmp_path / "run" / "trials.csv") as f:
        no_number = [row for row in csv.DictReader(f) if row["outcome"] == "no_reaction"]
    assert no_number and all(row["reaction_time_s"] == "" for row in no_number)
    for name in ("participants.png", "trial-fastest.png", "trial-slowest.png"):
        assert (tmp_path / "run" / name).read_bytes()[:4] == b"\x89PNG"
    for name in ("robot.csv", "bodies.csv", "assessment.csv", "session.json"):
        assert (tmp_path / "run" / name).stat().st_size > 0


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


def test_trials_survive_a_sigkill_mid_run(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "coboguider.experiments.reaction_time",
            "--demo",
            "--participant",
            "K",
            "--trials",
            "10",
            "--speed",
            "0.15",
            "--return-speed",
            "0.3",
            "--timeout",
            "2",
            "--out",
            str(out),
            "--demo-host",
            "127.0.0.72",
            "--no-plots",
        ],
        env=env,
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    k = 2
    trials = out / "trials.csv"
    children: set[int] = set()
    try:
        deadline = time.monotonic() + 120  # polls; a busy machine runs the trials slower
        while time.monotonic() < deadline and proc.poll() is None:
            children.update(_children(proc.pid))
            if trials.exists() and trials.read_text().count("\n") >= 1 + k:
                break
            time.sleep(0.05)
        children.update(_children(proc.pid))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        text = trials.read_text()
        assert text.endswith("\n")  # no torn line
        rows = read_trials(out)
        assert len(rows) >= k and [r.trial for r in rows] == list(range(1, len(rows) + 1))
        assert all(r.participant == "K" for r in rows)
        # nothing is left behind: the UR emulator (death signal) and the robot link child (pipe closed)
        assert len(children) >= 2
        gone = time.monotonic() + 10
        while time.monotonic() < gone and (any(_alive(c) for c in children) or probe_rtde("127.0.0.72", 0.2) is None):
            time.sleep(0.1)
        left = [c for c in children if _alive(c)]
        assert not left and probe_rtde("127.0.0.72", 0.2) is not None
    finally:
        if proc.poll() is None:
            proc.kill()
        for c in children:
            if _alive(c):
                os.kill(c, signal.SIGKILL)


def test_the_cli_writes_the_workers_percentile_from_a_simulated_session(tmp_path):
    """A simulated session through the real command line: ``--write-config`` puts the chosen
    percentile of the trials it measured into the worker's table, naming the percentile and the
    number of trials; ``report --write-config`` rewrites a written file in place; the session and
    the configuration say which reaction time the worker's HPF uses and where it came from."""
    source = tmp_path / "cell.toml"  # a loaded 2-core test machine: the stale limit as in the demo test
    source.write_text(DEFAULT_CONFIG.read_text().replace("stale_limit_s = 0.05 ", "stale_limit_s = 0.15 "))
    run, written, again = tmp_path / "run", tmp_path / "measured.toml", tmp_path / "again.toml"
    command = [sys.executable, "-m", "coboguider.experiments.reaction_time"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    trial = ["--trials", "4", "--speed", "0.15", "--return-speed", "0.3", "--timeout", "2", "--seed", "3"]
    where = ["--out", str(run), "--demo-host", "127.0.0.74", "--no-plots", "--config", str(source)]
    args = [*command, "--demo", "--participant", "W", *trial, *where, "--write-config", str(written)]
    done = subprocess.run([*args, "--percentile", "90"], env=env, cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    measured = [t.reaction_time_s for t in read_trials(run) if t.reaction_time_s is not None]
    assert measured
    config = load_config(written)
    worker = config.workers[0]
    assert worker.reaction_time_s == round(float(np.percentile(measured, 90)), 4)
    assert worker.reaction_time_source.startswith(f"percentile 90 of {len(measured)} measured reaction times")
    assert "participant W" in worker.reaction_time_source and f"percentile 90 of {len(measured)}" in done.stdout
    original = load_config(source)
    assert config == dataclasses.replace(
        original,
        workers=(
            dataclasses.replace(
                original.workers[0],
                **{"reaction_time_s": worker.reaction_time_s, "reaction_time_source": worker.reaction_time_source},
            ),
        ),
    )
    assert config.reaction_times() == {
        "worker": {
            "reaction_time_s": worker.reaction_time_s,
            "source": f"[[worker]] reaction_time_s: {worker.reaction_time_source}",
        }
    }
    session = json.loads((run / "session.json").read_text())
    assert session["reaction_times"] == original.reaction_times()  # the run's own: the cell's t_r
    assert session["reaction_times"]["worker"]["source"] == "the cell's [safety] reaction_time_s"
    report = [*command, "report", str(run), "--out", str(tmp_path / "report"), "--no-plots", "--config", str(written)]
    done = subprocess.run(
        [*report, "--write-config", str(again)], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    rewritten = load_config(again).workers[0]
    assert rewritten.reaction_time_s == round(float(np.percentile(measured, 95)), 4)  # the default percentile
    assert rewritten.reaction_time_source.startswith(f"percentile 95 of {len(measured)} measured")
    for text in (written.read_text(), again.read_text()):  # [safety]'s and the worker's, once each
        assert sum(line.startswith("reaction_time_s = ") for line in text.splitlines()) == 2
