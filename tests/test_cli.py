"""The command line reads as a user types it: --version, defaults in every --help, no markup."""

from __future__ import annotations

import argparse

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


def test_stops_are_counted_by_reason_proximity_apart_from_fail_safe():
    from coboguider.reasons import format_stop_onsets, stop_onsets
    from coboguider.state import Level

    C, W, S = Level.CLEAR, Level.WARN, Level.STOP
    levels = [S, S, C, W, S, S, C, S, S, C, S, C]
    reasons = ["starting: no input assessed yet"] * 2 + ["clear", "hand inside forearm_link HPF",
               "hand inside forearm_link PSD", "held STOP: hand left forearm_link PSD; ...", "clear",
               "robot sample stale: age 0.081 s outside ±0.050 s", "robot sample stale: age 0.120 s outside ±0.050 s",
               "clear", "robot sample stale: age 0.060 s outside ±0.050 s", "clear"]
    counts = stop_onsets(levels, reasons)
    assert sum(counts.values()) == 4
    text = format_stop_onsets(counts)
    assert text == ("STOPs: 1 proximity (hand inside forearm_link PSD 1), 3 fail-safe "
                    "(stale 2: robot sample stale; start-up 1: starting)"), text
