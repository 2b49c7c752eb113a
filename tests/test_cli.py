"""The command line reads as a user types it: --version, defaults in every --help, no markup."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from coboguider import __version__
from coboguider.cli import build_parser, main


def _parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, path + (name,))


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"coboguider {__version__}"


def test_every_help_shows_defaults_and_no_markup():
    parsers = dict(_parsers(build_parser()))
    assert {("demo",), ("replay",), ("view",), ("study", "analyze"), ("reaction-time",)} <= set(parsers)
    for path, parser in parsers.items():
        text = parser.format_help()
        assert "`" not in text, (path, [line for line in text.splitlines() if "`" in line])
        assert "(default: None)" not in text and "(default: False)" not in text, path
    assert "(default: 20.0)" in parsers[("demo",)].format_help()  # --duration
    assert "(default: 30.0)" in parsers[("view",)].format_help()  # --fps
    assert "(default: recorded)" in parsers[("replay",)].format_help()  # --retime


ROBOT_HEADER = (
    "timestamp," + ",".join(f"actual_q_{j}" for j in range(6)) + "," + ",".join(f"actual_qd_{j}" for j in range(6))
)


def test_a_bad_trace_is_reported_once_as_numbers_and_the_flag_to_type(tmp_path):
    robot = tmp_path / "robot.csv"
    robot.write_text(ROBOT_HEADER + "\n0," + ",".join(["0"] * 12) + "\n0.002,nan," + ",".join(["0"] * 11) + "\n")
    bodies = tmp_path / "bodies.csv"
    bodies.write_text("timestamp,part,x,y,z,vx,vy,vz\n0,hand,0.5,0,0.5,0,0,0\n0.002,hand,0.5,0,0.5,0,0,0\n")
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from coboguider.cli import main; sys.exit(main())",
            "replay",
            str(robot),
            "--body",
            str(bodies),
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    err = done.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("coboguider: error: "), done.stderr  # once, not logged as well
    assert "robot.csv:3, column 'actual_q_0': value nan" in err[0] and "--skip-bad-rows" in err[0]
    assert "np.float64" not in err[0] and "skip_bad_rows=" not in err[0]


def test_replay_summary_counts_its_stops_by_reason(tmp_path):
    from coboguider.cli import format_summary
    from coboguider.config import CellConfig
    from coboguider.offline.replay import replay
    from coboguider.sim import SimConfig, simulate

    simulate(CellConfig(), SimConfig(duration_s=20.0, seed=0), tmp_path / "sim")
    summary = replay(
        tmp_path / "sim" / "robot.csv",
        {"hand": tmp_path / "sim" / "bodies.csv"},
        CellConfig(),
        tmp_path / "out",
        plot=False,
    )
    stops = summary["stops"]["whole_arm"]
    assert stops["proximity"] + stops["fail_safe"] == summary["metrics"]["whole_arm"]["stop_onsets"]
    assert stops["by_reason"]["start-up: starting"] == 1 and stops["fail_safe"] >= 1  # the start-up STOP
    text = format_summary(summary)
    assert f"whole arm: STOPs: {stops['proximity']} proximity" in text and "start-up 1: starting" in text
    assert "TCP only: STOPs:" in text and "no sample had data" not in text


def _cli(*args: str, cwd=None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "import sys; from coboguider.cli import main; sys.exit(main())", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


@pytest.mark.parametrize("case", ["missing file", "not a recording", "bad configuration", "negative rate"])
def test_a_user_error_is_one_line_and_exit_code_2(tmp_path, case):
    robot, bodies = tmp_path / "robot.csv", tmp_path / "bodies.csv"
    robot.write_text(ROBOT_HEADER + "\n0," + ",".join(["0"] * 12) + "\n0.002," + ",".join(["0"] * 12) + "\n")
    bodies.write_text("timestamp,part,x,y,z,vx,vy,vz\n0,hand,0.5,0,0.5,0,0,0\n0.002,hand,0.5,0,0.5,0,0,0\n")
    (tmp_path / "bad.toml").write_text("[safety]\npsd_m = -1\n")
    out = str(tmp_path / "out")
    args, expected = {
        "missing file": (["replay", str(tmp_path / "nothing.csv"), "--body", str(bodies), "--out", out], "nothing.csv"),
        "not a recording": (["replay", str(tmp_path), "--as-recorded", "--out", out], "is not a recording folder"),
        "bad configuration": (
            ["replay", str(robot), "--body", str(bodies), "--config", str(tmp_path / "bad.toml"), "--out", out],
            "bad.toml: missing key safety.pdd_m",
        ),
        "negative rate": (
            ["replay", str(robot), "--body", str(bodies), "--retime", "uniform", "--rate", "-5", "--out", out],
            "rate_hz must be > 0",
        ),
    }[case]
    done = _cli(*args)
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(err) == 1 and err[0].startswith("coboguider: error: ") and expected in err[0], done.stderr


def test_every_user_facing_error_has_the_one_base():
    """The CLI catches :class:`CoboGuiderError` (and ``OSError``) only, so each error a user can
    cause must derive from it; each keeps the built-in base callers may catch."""
    from coboguider.config import ConfigError
    from coboguider.emulators.recyglide import CommandError
    from coboguider.errors import CoboGuiderError, DeviceError, UsageError
    from coboguider.experiments.study import StudyError
    from coboguider.io.haptic.protocol import FrameError
    from coboguider.io.traces import TraceError
    from coboguider.live import RobotRefused
    from coboguider.tools.calibration.fit import CalibrationError

    for error in (ConfigError, TraceError, CalibrationError, StudyError, FrameError, CommandError, UsageError):
        assert issubclass(error, CoboGuiderError) and issubclass(error, ValueError), error
    for error in (RobotRefused, DeviceError):
        assert issubclass(error, CoboGuiderError) and issubclass(error, RuntimeError), error
    assert not issubclass(KeyError, CoboGuiderError)  # a bug is not caught as a user error
