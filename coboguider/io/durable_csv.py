"""A CSV file whose rows survive an interrupted run: each row is flushed and fsynced at once.

For rare, precious rows (reaction-time trials, robot commands), not for high-rate traces
(those go through :mod:`coboguider.io.traces` in blocks). Cells follow
:func:`coboguider.io.csv_tables.cell_text`.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from coboguider.io.csv_tables import cell_text


class DurableCsv:
    """A CSV file to which each row is appended, flushed and fsynced at once (an interrupted run
    keeps every row written). The header is written when the file is new."""

    def __init__(self, path: str | Path, columns: Sequence[str]):
        self.path, self.columns = Path(path), tuple(columns)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._file = open(self.path, "a", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file, lineterminator="\n")
        if new:
            self._write(self.columns)

    def _write(self, cells: Sequence[object]) -> None:
        self._writer.writerow([cell_text(c) for c in cells])
        self._file.flush()
        os.fsync(self._file.fileno())

    def append(self, row: Mapping[str, object]) -> None:
        self._write([row.get(c) for c in self.columns])

    def close(self) -> None:
        self._file.close()
