"""The data types that flow through the monitor (coboguider.core.state)."""

from coboguider.core.state import LEVEL_NAMES, Level


def test_each_level_is_named_by_its_value():
    assert LEVEL_NAMES == tuple(level.name for level in sorted(Level))
    assert [LEVEL_NAMES[level] for level in Level] == ["CLEAR", "WARN", "STOP"]
