"""Write a cell configuration with the measured reaction time (the TOML edited line by line, comments kept)."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from coboguider.config import ConfigError, load_config
from coboguider.errors import UsageError


def write_config(source: str | Path, out: str | Path, reaction_time_s: float) -> Path:
    """Copy the cell configuration ``source`` to ``out`` with ``safety.reaction_time_s`` replaced
    (every other line, comments included, kept); validated by loading it back.

    Raises:
        ValueError: ``reaction_time_s`` not a positive number, or ``out`` exists.
        ConfigError: the source is not a valid configuration, or the result does not load back.
    """
    if not (math.isfinite(reaction_time_s) and reaction_time_s > 0):
        raise UsageError(f"reaction time must be a positive number, got {reaction_time_s!r}")
    source, out = Path(source), Path(out)
    load_config(source)
    if out.exists():
        raise UsageError(f"{out} exists: not overwritten")
    lines = source.read_text(encoding="utf-8").splitlines(keepends=True)
    value = f"{reaction_time_s:.4f}"
    table, header_at, done = "", None, False
    key = re.compile(r"^(\s*reaction_time_s\s*=\s*)([^#\r\n]*?)(\s*(#.*)?)(\r?\n)?$")
    for i, line in enumerate(lines):
        head = re.match(r"^\s*\[+\s*([^\]]+?)\s*\]+", line)
        if head:
            table = head.group(1)
            if table == "safety":
                header_at = i
            continue
        m = key.match(line)
        if table == "safety" and m:
            old_value, tail, comment, newline = m.group(2), m.group(3), m.group(4), m.group(5) or ""
            if comment:  # keep the comment in its column when the new value fits
                width = len(old_value) + len(tail) - len(tail.lstrip())
                comment = " " * max(1, width - len(value)) + comment
            lines[i] = m.group(1) + value + (comment or "") + newline
            done = True
    if not done:
        if header_at is None:
            raise ConfigError(f"{source}: no [safety] table")
        lines.insert(header_at + 1, f"reaction_time_s = {value}\n")
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text("".join(lines), encoding="utf-8")
    try:
        loaded = load_config(tmp)
    except ConfigError:
        tmp.unlink()
        raise
    if loaded.safety.reaction_time_s != float(value):
        tmp.unlink()
        raise ConfigError(f"{out}: reaction_time_s reads back as {loaded.safety.reaction_time_s}, not {value}")
    os.replace(tmp, out)
    return out


# --------------------------------------------------------------------------- plots
