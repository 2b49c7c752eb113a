"""The shipped cell configurations (``models/*.toml``), generated from the code that owns their values.

The dataclasses of :mod:`coboguider.config.schema` own every default; :data:`SHIPPED` names each
shipped file's configuration (the defaults, and the paper's reaction-time set-up as changes to
them). :func:`render` writes a configuration's values into a file's lines and keeps its comments
(the prose of the file is the file's own): a value that differs is rewritten, a field the file lacks
is added to its table. ``tests/test_config.py`` fails when a file differs from its rendering.
Regenerate after changing a default::

    python -m coboguider.config.shipped          # rewrite models/*.toml
    python -m coboguider.config.shipped --check  # exit 1 naming the files that differ
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from typing import Any

from coboguider.config.load import MODELS_DIR
from coboguider.config.schema import BodyPart, CellConfig, RobotConfig, SafetyConfig, Worker
from coboguider.config.toml_lines import add_key, key_lines, set_value, tables, toml_text

REACTION_TIME_CELL = CellConfig(
    safety=SafetyConfig(psd_m=0.20, fixed_d_ha_m=0.40),
    robot=RobotConfig(reaction="stop_j", escalation=(), slider_raise_per_s=1.0),
    bodies=(BodyPart("hand", 0.05),),
    workers=(Worker(),),
)
"""The paper's reaction-time experiment (sec. IV): PSD 0.20 m, a constant haptic activation
distance of 0.40 m, CoboGuider driving the robot itself (``stop_j``), one hand sphere."""

SHIPPED: dict[str, CellConfig] = {"ur10_cell.toml": CellConfig(), "ur10_reaction_time.toml": REACTION_TIME_CELL}
"""Each file of ``models/`` and the configuration it holds."""


def render(text: str, cfg: CellConfig) -> str:
    """``text`` (a cell configuration TOML) with ``cfg``'s values: a differing value rewritten in
    place, a field missing from a table (``[[...]]`` tables excepted) added as its last key.

    Raises:
        ValueError: the file names a table or key ``cfg`` does not have, or sets a key that is
            None in ``cfg`` (leave such keys out of the file).
    """
    lines = text.splitlines(keepends=True)
    objects = _tables_of(cfg)
    for line in reversed(key_lines(lines)):
        obj = objects.get(line.table)
        if obj is None or line.key not in {f.name for f in dataclasses.fields(obj)}:
            raise ValueError(f"{line.table}.{line.key}: not a key of the configuration")
        value = getattr(obj, line.key)
        if value is None:
            raise ValueError(f"{line.table}.{line.key}: None in the configuration, so not in its file")
        if line.parsed != _plain(value):
            set_value(lines, line, toml_text(value))
    present = {(k.table, k.key) for k in key_lines(lines)}
    for name in tables(lines):
        obj = objects.get(name)
        if obj is None or name.endswith("]"):
            continue
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if (name, f.name) not in present and value is not None and not dataclasses.is_dataclass(value):
                add_key(lines, name, f.name, toml_text(value))
    return "".join(lines)


def _tables_of(cfg: CellConfig) -> dict[str, Any]:
    """The configuration's objects by the name of their table."""
    objects: dict[str, Any] = {
        "safety": cfg.safety,
        "safety.iso": cfg.safety.iso,
        "robot": cfg.robot,
        "robot.heartbeat": cfg.robot.heartbeat,
        "mocap": cfg.mocap,
        "haptic": cfg.haptic,
        "live": cfg.live,
    }
    if cfg.robot.tool is not None:
        objects["robot.tool"] = cfg.robot.tool
    objects.update({f"body[{i}]": b for i, b in enumerate(cfg.bodies)})
    objects.update({f"worker[{i}]": w for i, w in enumerate(cfg.workers)})
    return objects


def _plain(value: Any) -> Any:
    """A value as TOML reads it back (tuples are lists)."""
    return [_plain(v) for v in value] if isinstance(value, (tuple, list)) else value


def main(argv: Sequence[str] | None = None) -> int:
    """Rewrite the shipped files from :data:`SHIPPED` (``--check``: only say which differ, exit 1)."""
    parser = argparse.ArgumentParser(prog="python -m coboguider.config.shipped", description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file differs")
    args = parser.parse_args(argv)
    differ = []
    for name, cfg in SHIPPED.items():
        path = MODELS_DIR / name
        old = path.read_text(encoding="utf-8")
        new = render(old, cfg)
        if new != old:
            differ.append(path)
            if not args.check:
                path.write_text(new, encoding="utf-8")
                print(f"wrote {path}")
    if args.check and differ:
        print("differ from their configuration (python -m coboguider.config.shipped):", *differ)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
