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
