"""A TOML file edited line by line: its key lines found by table, a value replaced or a key added,
every other line (comments included) kept as it is.

Pure functions on a list of lines (each with its line ending). Tables are named as
:func:`coboguider.config.load.load_config`'s messages name them: ``"safety"``, ``"safety.iso"``, and
the ``n``-th ``[[worker]]`` table ``"worker[n]"``. Only what the shipped configurations use is
understood: ``key = value`` lines at the start of a line (a list may continue on further lines),
comments after ``#``, basic (double-quoted) strings.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

_HEADER = re.compile(r"^\[(\[?)\s*([A-Za-z0-9_.]+)\s*\]\]?")
_KEY = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\s*=\s*")


@dataclass(frozen=True)
class KeyLine:
    """One ``key = value`` of a TOML file.

    Attributes:
        table: the table it is in (``""`` before the first header).
        key: its key.
        start, end: the lines it spans, ``lines[start:end]``.
        value: the value's text (lines joined, the comment left out).
        comment: the comment on its last line, from ``#``; empty: none.
        comment_col: the column of that ``#`` on its line; -1: no comment.
    """

    table: str
    key: str
    start: int
    end: int
    value: str
    comment: str
    comment_col: int

    @property
    def parsed(self) -> Any:
        """The value as TOML reads it."""
        return tomllib.loads(f"v = {self.value}")["v"]


@dataclass(frozen=True)
class Table:
    """A table's header line and the line after its last key (where a key is added)."""

    name: str
    header: int
    end: int


def key_lines(lines: Sequence[str]) -> list[KeyLine]:
    """Every ``key = value`` of the file, in order."""
    return _scan(lines)[0]


def tables(lines: Sequence[str]) -> dict[str, Table]:
    """Every table of the file by name (``[[x]]`` tables numbered ``x[0]``, ``x[1]``...)."""
    return _scan(lines)[1]


def find(lines: Sequence[str], table: str, key: str) -> KeyLine | None:
    """The line of ``key`` in ``table``, or None."""
    return next((k for k in key_lines(lines) if k.table == table and k.key == key), None)


def set_value(lines: list[str], line: KeyLine, text: str, comment: str | None = None) -> None:
    """Replace the value of ``line`` by ``text`` (TOML), keeping its comment in its column where the
    value fits (``comment``: a new comment, from ``#``)."""
    head = f"{line.key} = {text}"
    note = line.comment if comment is None else comment
    col = line.comment_col if line.comment_col >= 0 else len(head) + 2
    tail = " " * max(1, col - len(head)) + note if note else ""
    lines[line.start : line.end] = [head + tail + _ending(lines[line.end - 1])]


def add_key(lines: list[str], table: str, key: str, text: str, comment: str = "") -> None:
    """Add ``key = text`` as the last key of ``table`` (which must exist)."""
    at = tables(lines)[table].end
    ending = _ending(lines[at - 1])
    tail = f"  {comment}" if comment else ""
    lines.insert(at, f"{key} = {text}{tail}{ending or chr(10)}")
    if not ending:
        lines[at - 1] += "\n"


def toml_text(value: Any) -> str:
    """A value as TOML text: booleans, numbers, strings, and tuples or lists of them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    raise TypeError(f"no TOML text for {value!r}")


def _ending(line: str) -> str:
    return line[len(line.rstrip("\r\n")) :]


def _scan(lines: Sequence[str]) -> tuple[list[KeyLine], dict[str, Table]]:
    found: list[KeyLine] = []
    named: dict[str, Table] = {}
    counts: dict[str, int] = {}
    table, header, i = "", -1, 0
    while i < len(lines):
        head, key = _HEADER.match(lines[i]), _KEY.match(lines[i])
        if head:
            name = head.group(2)
            if head.group(1):
                counts[name] = counts.get(name, -1) + 1
                name = f"{name}[{counts[name]}]"
            table, header = name, i
            named[table] = Table(table, i, i + 1)
            i += 1
            continue
        if key:
            end, value, comment, col = _value(lines, i, key.end())
            found.append(KeyLine(table, key.group(1), i, end, value, comment, col))
            named[table] = Table(table, header, end)
            i = end
            continue
        i += 1
    return found, named


def _value(lines: Sequence[str], start: int, offset: int) -> tuple[int, str, str, int]:
    """Where a value starting at ``lines[start][offset:]`` ends: (end line, its text, the comment, its column)."""
    parts: list[str] = []
    depth, i, col = 0, start, offset
    while True:
        text = lines[i].rstrip("\r\n")
        cut, in_string = len(text), False
        for j in range(col, len(text)):
            c = text[j]
            if c == '"' and text[j - 1] != "\\":
                in_string = not in_string
            elif not in_string and c in "[{":
                depth += 1
            elif not in_string and c in "]}":
                depth -= 1
            elif not in_string and c == "#":
                cut = j
                break
        parts.append(text[col:cut].rstrip())
        if depth <= 0 or i + 1 == len(lines):
            comment = text[cut:] if cut < len(text) else ""
            return i + 1, "\n".join(p for p in parts if p), comment, cut if comment else -1
        i, col = i + 1, 0
