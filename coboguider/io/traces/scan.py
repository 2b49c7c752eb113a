"""The checking pass over a trace file: text blocks, rows, numbers, unit checks, bad rows with reasons."""

from __future__ import annotations

import io
import itertools
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv

from coboguider.io.traces.checks import (
    BadRows,
    PartScan,
    QuaternionCheck,
    RangeCheck,
    Table,
    check_numbers,
    finish_scan,
    new_part,
    trace_error,
)
from coboguider.io.traces.formats import PART
from coboguider.io.traces.text import delimiter_of, split_header, text_blocks


def column_group(path: Path, header_has: Sequence[str], columns: Sequence[str], what: str) -> list[str]:
    """Columns of a group (velocities, orientation) to read: all of them or none; a partial set is an error."""
    present = [c for c in columns if c in header_has]
    if present and len(present) != len(columns):
        missing = [c for c in columns if c not in present]
        raise trace_error(
            path, 1, missing[0], "missing_column", f"{what} columns incomplete: has {present}, lacks {missing}"
        )
    return present


def _parse_numbers(
    rows: list[str],
    use: list[int],
    names: Sequence[str],
    lines: np.ndarray,
    bad: BadRows,
    nullable: Sequence[str] = (),
    delimiter: str = ",",
) -> tuple[np.ndarray, np.ndarray]:
    """Parse the used columns: np.loadtxt when all cells are numbers, else row by row (the
    common case, rows of plain numbers, is :func:`plain_rows`' first).

    Returns the values and a mask of rows that parsed; the others are reported
    to ``bad`` as ``non_numeric``. An empty cell of a ``nullable`` column is NaN.
    """
    parsed = np.ones(len(rows), dtype=bool)
    if not rows:
        return np.empty((0, len(use))), parsed
    try:
        return np.loadtxt(rows, delimiter=delimiter, usecols=use, comments=None, dtype=np.float64, ndmin=2), parsed
    except ValueError:
        pass
    out = np.zeros((len(rows), len(use)))
    for i, row in enumerate(rows):
        cells = row.split(delimiter)
        for j, idx in enumerate(use):
            cell = cells[idx].strip()
            if not cell and names[j] in nullable:
                out[i, j] = math.nan
                continue
            try:
                if "_" in cell:
                    raise ValueError(cell)
                out[i, j] = float(cell)
            except ValueError:
                bad.add(int(lines[i]), names[j], "non_numeric", f"not a number: {cell!r}")
                parsed[i] = False
                break
    return out, parsed


def plain_rows(
    rows: list[str], use: list[int], text: int | None, delimiter: str
) -> tuple[np.ndarray, list[str] | None] | None:
    """The used columns of rows whose cells there are all plain decimal numbers, (len(rows),
    len(use)), and the stripped cells of column ``text`` (None: no such column), parsed by
    Arrow's CSV reader on one thread (correctly rounded: the values ``float`` and np.loadtxt
    give); None when a used cell is anything else (blank, quoted, ``1_0``...): the slower
    parsers of :func:`_parse_numbers` then decide. About 3x faster than np.loadtxt."""
    names = [str(j) for j in range(rows[0].count(delimiter) + 1)]
    if max(use + [text or 0]) >= len(names):
        return None
    types = {names[j]: pa.float64() for j in use}
    if text is not None:
        types[names[text]] = pa.dictionary(pa.int32(), pa.string())
    try:
        table = pa_csv.read_csv(
            io.BytesIO("\n".join(rows).encode()),
            read_options=pa_csv.ReadOptions(column_names=names, use_threads=False, block_size=1 << 30),
            parse_options=pa_csv.ParseOptions(
                delimiter=delimiter, quote_char=False, escape_char=False, double_quote=False, ignore_empty_lines=False
            ),
            convert_options=pa_csv.ConvertOptions(
                column_types=types, include_columns=list(types), null_values=[], strings_can_be_null=False
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    if table.num_rows != len(rows):
        return None
    values = np.column_stack([float_column(table.column(names[j])) for j in use])
    return values, None if text is None else text_column(table.column(names[text]))


def float_column(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """An Arrow float64 column without nulls as a NumPy array (read from its buffers: Arrow's
    own ``to_numpy`` imports pandas, ~0.6 s)."""
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    parts = [np.frombuffer(c.buffers()[1], dtype=np.float64, count=len(c), offset=8 * c.offset) for c in chunks]
    return np.concatenate(parts) if len(parts) != 1 else parts[0]


def text_column(column: pa.ChunkedArray) -> list[str]:
    """A dictionary-encoded Arrow text column without nulls as its cells, stripped."""
    cells: list[str] = []
    for chunk in column.chunks:
        words = np.array([word.strip() for word in chunk.dictionary.to_pylist()] + [""], dtype=object)
        index = np.frombuffer(chunk.indices.buffers()[1], dtype=np.int32, count=len(chunk), offset=4 * chunk.offset)
        cells += words[index].tolist()
    return cells


def _classify_lines(
    lines: list[str], first_line: int, end: bool, n_fields: int, bad: BadRows, delimiter: str
) -> tuple[np.ndarray, np.ndarray]:
    """Which lines of a block are data rows (not blank) and which of those can be parsed.

    Returns:
        (positions of the rows in ``lines``, mask of the rows with the header's field count;
        the others are reported to ``bad``: ``wrong_field_count``, or ``unterminated_row``
        for a last row without a line end).
    """
    commas = np.fromiter(map(str.count, lines, itertools.repeat(delimiter)), dtype=np.int64, count=len(lines))
    odd = np.flatnonzero(commas != n_fields - 1).tolist()
    torn = len(lines) - 1 if end and lines and lines[-1].strip() else None
    if torn is not None and torn not in odd:
        odd.append(torn)
    blank = {i for i in odd if not lines[i].strip()}
    rows_at = (
        np.arange(len(lines))
        if not blank
        else np.array([i for i in range(len(lines)) if i not in blank], dtype=np.int64)
    )
    ok = np.ones(len(rows_at), dtype=bool)
    for i in sorted(set(odd) - blank):
        ok[np.searchsorted(rows_at, i)] = False
        if i == torn:
            bad.add(
                first_line + i, None, "unterminated_row", "last row has no line end (torn write of a killed recorder?)"
            )
        else:
            bad.add(first_line + i, None, "wrong_field_count", f"{commas[i] + 1} fields, header has {n_fields}")
    return rows_at, ok


def scan_trace(
    path: Path,
    wanted: Sequence[str],
    optional: Sequence[str],
    checks: Sequence[RangeCheck | QuaternionCheck],
    skip_bad_rows: bool,
    default_name: str,
    by_part: bool,
    nullable: Sequence[str] = (),
) -> tuple[tuple[str, ...], dict[str, PartScan], dict[str, int]]:
    """Pass over a CSV a block at a time: validate every row, spool the kept ones per part. Fields
    are split at the header row's delimiter (:func:`~coboguider.io.traces.text.delimiter_of`).

    Args:
        wanted, optional: numeric columns that must be / may be there (``wanted[0]`` is the timestamp).
        checks: range and quaternion checks, applied in order.
        nullable: optional columns a row may leave empty or NaN, all together (an absent
            orientation); one of them NaN without the others is a ``non_finite`` bad row.
        default_name: the part name of the rows of a file without a ``part`` column.
        by_part: rows belong to the part named in their ``part`` column, if there is one.

    Returns:
        (column names spooled after timestamp and ordinal, part name -> scan, skipped counts).
    """
    blocks = text_blocks(path)
    line, lines, end = next(blocks)
    if not lines[0].strip():
        raise trace_error(path, 1, None, "empty", "empty file: no header row")
    header, delimiter = split_header(path, lines[0]), delimiter_of(lines[0])
    missing = [n for n in wanted if n not in header]
    if missing:
        raise trace_error(
            path, 1, missing[0], "missing_column", f"header lacks column(s) {missing}; found {list(header)}"
        )
    names = tuple(wanted) + tuple(n for n in optional if n in header)
    use = [header.index(n) for n in names]
    group = [j for j, n in enumerate(names) if n in nullable]
    part_index = header.index(PART) if by_part and PART in header else None
    bad = BadRows(path, skip_bad_rows)
    parts: dict[str, PartScan] = {}
    if part_index is None:
        parts[default_name] = new_part()
    ordinal = 0
    first = [(line + 1, lines[1:], end)]
    for line, lines, end in itertools.chain(first, blocks):
        rows_at, ok = _classify_lines(lines, line, end, len(header), bad, delimiter)
        numbers = line + rows_at
        ordinals = ordinal + np.flatnonzero(ok)
        ordinal += len(rows_at)
        good = lines if len(rows_at) == len(lines) and ok.all() else [lines[i] for i in rows_at[ok].tolist()]
        good_lines = numbers[ok]
        plain = plain_rows(good, use, part_index, delimiter) if good else None
        if plain is not None:
            (values, cells), parsed = plain, np.ones(len(good), dtype=bool)
        else:
            values, parsed = _parse_numbers(good, use, names, good_lines, bad, nullable, delimiter)
            cells = (
                None if part_index is None else [r.split(delimiter, part_index + 1)[part_index].strip() for r in good]
            )
        table = check_numbers(
            Table(path, names, values, good_lines, ordinals, cells, bad).select(parsed), group, checks
        )
        if table.parts is None:
            parts[default_name].order_and_keep(table)
            continue
        labels = np.array(table.parts, dtype=object)
        for i in np.flatnonzero(labels == ""):
            bad.add(int(table.lines[i]), PART, "missing_part", "empty part name")
        for name in dict.fromkeys(table.parts):
            if name:
                if name not in parts:
                    parts[name] = new_part()
                parts[name].order_and_keep(table.select(labels == name))
    if ordinal == 0:
        raise trace_error(path, 2, None, "empty", "no data rows after the header")
    skipped = finish_scan(path, checks, bad, parts)
    if not parts:
        raise trace_error(path, None, PART, "empty", f"no rows with a part name (skipped {skipped})")
    return names[1:], parts, skipped
