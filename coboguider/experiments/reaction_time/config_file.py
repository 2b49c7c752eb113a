"""Write a cell configuration with a worker's measured reaction time: a percentile of the worker's
trials into the worker's ``[[worker]]`` table (the TOML edited line by line, comments kept)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coboguider.config import ConfigError, load_config
from coboguider.config.toml_lines import add_key, find, set_value, tables, toml_text
from coboguider.errors import UsageError
from coboguider.experiments.reaction_time.trials import TrialResult

DEFAULT_PERCENTILE = 95.0
"""The percentile of a worker's reaction times the HPF is given by default: the field then
assumes a reaction slower than 95 % of the measured ones (the mean leaves half of them slower)."""


@dataclass(frozen=True)
class ChosenReactionTime:
    """A worker's reaction time for the HPF, chosen from measured trials.

    Attributes:
        reaction_time_s: the ``percentile``-th percentile of the measured reaction times, s
            (numpy's linear interpolation between the closest ranks).
        percentile: in (0, 100].
        trials: how many measured reaction times it is taken over.
        who: whose they are (participants, for the file's note).
    """

    reaction_time_s: float
    percentile: float
    trials: int
    who: str

    @property
    def note(self) -> str:
        """Where the value comes from, as written to ``reaction_time_source``."""
        return (
            f"percentile {self.percentile:g} of {self.trials} measured reaction times "
            f"(coboguider reaction-time, {self.who})"
        )


def chosen_reaction_time(trials: Sequence[TrialResult], percentile: float = DEFAULT_PERCENTILE) -> ChosenReactionTime:
    """The ``percentile``-th percentile of the trials' measured reaction times.

    Raises:
        UsageError: the percentile is not in (0, 100], or no trial has a reaction time.
    """
    if not (math.isfinite(percentile) and 0 < percentile <= 100):
        raise UsageError(f"--percentile must be in (0, 100], got {percentile!r}")
    measured = [t.reaction_time_s for t in trials if t.reaction_time_s is not None]
    if not measured:
        raise UsageError("no trial has a measured reaction time: no configuration written")
    who = ", ".join(dict.fromkeys(t.participant for t in trials))
    value = float(np.percentile(np.asarray(measured), percentile))
    return ChosenReactionTime(value, float(percentile), len(measured), f"participant {who}")


def write_config(source: str | Path, out: str | Path, chosen: ChosenReactionTime, worker: str | None = None) -> Path:
    """Copy the cell configuration ``source`` to ``out`` with ``chosen`` as the reaction time of
    ``worker`` (its ``[[worker]]`` table's ``reaction_time_s`` and ``reaction_time_source``;
    every other line, comments included, kept); validated by loading it back.

    Args:
        worker: the worker's name; None: the configuration's only worker.

    Raises:
        UsageError: the reaction time is not a positive number, ``out`` exists, or ``worker`` is
            None with several workers, or names none.
        ConfigError: the source is not a valid configuration, has no ``[[worker]]`` table for
            the worker, or the result does not load back.
    """
    value_s = chosen.reaction_time_s
    if not (math.isfinite(value_s) and value_s > 0):
        raise UsageError(f"reaction time must be a positive number, got {value_s!r}")
    source, out = Path(source), Path(out)
    names = [w.name for w in load_config(source).workers]
    if worker is None:
        if len(names) != 1:
            raise UsageError(f"{source} has several workers ({', '.join(names)}): name one (--worker)")
        worker = names[0]
    if worker not in names:
        raise UsageError(f"{source} has no worker {worker!r} (workers: {', '.join(names)})")
    if out.exists():
        raise UsageError(f"{out} exists: not overwritten")
    index = names.index(worker)
    table = f"worker[{index}]"
    lines = source.read_text(encoding="utf-8").splitlines(keepends=True)
    if table not in tables(lines):
        raise ConfigError(f"{source}: no [[worker]] table for worker {worker!r}: add one (name = {worker!r})")
    value = f"{value_s:.4f}"
    for key, text in (("reaction_time_s", value), ("reaction_time_source", toml_text(chosen.note))):
        line = find(lines, table, key)
        if line is None:
            add_key(lines, table, key, text)
        else:
            set_value(lines, line, text)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text("".join(lines), encoding="utf-8")
    try:
        loaded = load_config(tmp).workers[index]
    except ConfigError:
        tmp.unlink()
        raise
    if loaded.reaction_time_s != float(value):
        tmp.unlink()
        raise ConfigError(f"{out}: worker {worker!r}'s reaction_time_s reads back as {loaded.reaction_time_s}")
    os.replace(tmp, out)
    return out
