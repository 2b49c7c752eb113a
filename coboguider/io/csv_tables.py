"""Result tables as CSV (a study's ``results.csv``, an audit's ``failures.csv``, the durable
rows of :mod:`coboguider.io.durable_csv`): one convention for a cell's text and one writer of a
whole table.

A cell is empty for None and for a non-finite float (NaN: no value), ``repr`` for a float (the
shortest text that reads back to the same bits), ``str`` otherwise. Lines end in ``\\n``;
cells are quoted only when they need it (the :mod:`csv` module's minimal quoting).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path


def cell_text(value: object) -> str:
    """A cell's text: empty for None and non-finite floats, ``repr`` for floats (exact)."""
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else repr(value)
    return str(value)


def write_table(path: str | Path, columns: Sequence[str], rows: Iterable[Mapping[str, object]]) -> Path:
    """Write a whole table to ``path``: the header, then one line per row with its cells by
    column name (a column a row lacks is empty; see :func:`cell_text`). Returns the path."""
    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        writer.writerows([cell_text(row.get(c)) for c in columns] for row in rows)
    return path
