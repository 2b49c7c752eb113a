"""The checking pass over a trace file: text blocks, rows, numbers, unit checks, bad rows with reasons."""

from __future__ import annotations

import io
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv

from coboguider.io.traces.checks import (
    BadRows,
    PartScan,
    QuaternionCheck,
    RangeCheck,
    RowsAsRead,
    Table,
    check_numbers,
    finish_scan,
    new_part,
    trace_error,
)
from coboguider.io.traces.formats import PART
from coboguider.io.traces.text import block_lines, byte_blocks, delimiter_of, split_header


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
    return _plain_text("\n".join(rows).encode(), len(rows), rows[0].count(delimiter) + 1, use, text, delimiter)


def _plain_text(
    data: bytes, n_rows: int, n_fields: int, use: list[int], text: int | None, delimiter: str
) -> tuple[np.ndarray, list[str] | None] | None:
    """:func:`plain_rows` of the UTF-8 text of ``n_rows`` rows of ``n_fields`` fields each (a row
    with another number of fields, an empty one included, makes it None)."""
    names = [str(j) for j in range(n_fields)]
    if max(use + [text or 0]) >= len(names):
        return None
    types = {names[j]: pa.float64() for j in use}
    if text is not None:
        types[names[text]] = pa.dictionary(pa.int32(), pa.string())
    try:
        table = pa_csv.read_csv(
            io.BytesIO(data),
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
    if table.num_rows != n_rows:
        return None
    values = np.column_stack([float_column(table.column(names[j])) for j in use])
    return values, None if text is None else text_column(table.column(names[text]))


def _plain_block(
    block: bytes, breaks: int, n_fields: int, use: list[int], text: int | None, delimiter: str
) -> tuple[np.ndarray, list[str] | None] | None:
    """:func:`plain_rows` of ``breaks`` whole lines (each with its line feed) of ASCII text (no CR),
    straight from their bytes, when every line has the header's ``n_fields`` fields; None for any
    other block (the line-by-line checks then decide)."""
    if not block or not block.isascii() or b"\r" in block:
        return None
    return _plain_text(block, breaks, n_fields, use, text, delimiter)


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


@dataclass(frozen=True)
class _Columns:
    """Where a file's columns are: its header, the columns read (``names`` at ``use``), the rows'
    as-read columns (``also``), the part column, the nullable ones, the delimiter."""

    header: tuple[str, ...]
    names: tuple[str, ...]
    use: list[int]
    also: list[int]
    part_index: int | None
    nullable: Sequence[str]
    delimiter: str


def _parse_lines(
    lines: list[str],
    line: int,
    end: bool,
    c: _Columns,
    bad: BadRows,
    rows_as_read: RowsAsRead | None,
    ordinal: int,
    n_wanted: int,
) -> tuple[np.ndarray, list[str] | None, np.ndarray, np.ndarray, np.ndarray, int]:
    """A block's lines checked one by one (field counts, blank lines, a torn last line) and parsed
    (:func:`plain_rows`, else :func:`_parse_numbers`); the rows as read kept when the block is
    whole and plain, else abandoned.

    Returns:
        (values, part cells, file lines and ordinals of the rows parsed, mask of the rows whose
        numbers parsed, data rows in the block).
    """
    rows_at, ok = _classify_lines(lines, line, end, len(c.header), bad, c.delimiter)
    numbers = line + rows_at
    ordinals = ordinal + np.flatnonzero(ok)
    good = lines if len(rows_at) == len(lines) and ok.all() else [lines[i] for i in rows_at[ok].tolist()]
    good_lines = numbers[ok]
    plain = None
    if rows_as_read is not None and rows_as_read.complete:
        whole = len(good) == len(lines) - (1 if end and lines and not lines[-1] else 0)  # but the final ""
        plain = plain_rows(good, c.use + c.also, c.part_index, c.delimiter) if whole and good else None
        if plain is not None:
            rows_as_read.keep(np.column_stack([plain[0][:, :n_wanted], plain[0][:, len(c.use) :]]))
            plain = plain[0][:, : len(c.use)], plain[1]
        elif good or not whole:
            rows_as_read.abandon()
    if plain is None and good:
        plain = plain_rows(good, c.use, c.part_index, c.delimiter)
    if plain is not None:
        (values, cells), parsed = plain, np.ones(len(good), dtype=bool)
    else:
        values, parsed = _parse_numbers(good, c.use, c.names, good_lines, bad, c.nullable, c.delimiter)
        cells = (
            None
            if c.part_index is None
            else [r.split(c.delimiter, c.part_index + 1)[c.part_index].strip() for r in good]
        )
    return values, cells, good_lines, ordinals, parsed, len(rows_at)


def scan_trace(
    path: Path,
    wanted: Sequence[str],
    optional: Sequence[str],
    checks: Sequence[RangeCheck | QuaternionCheck],
    skip_bad_rows: bool,
    default_name: str,
    by_part: bool,
    nullable: Sequence[str] = (),
    as_read: Sequence[str] = (),
) -> tuple[tuple[str, ...], dict[str, PartScan], dict[str, int], RowsAsRead | None]:
    """Pass over a CSV a block at a time: validate every row, spool the kept ones per part. Fields
    are split at the header row's delimiter (:func:`~coboguider.io.traces.text.delimiter_of`).

    Args:
        wanted, optional: numeric columns that must be / may be there (``wanted[0]`` is the timestamp).
        checks: range and quaternion checks, applied in order.
        nullable: optional columns a row may leave empty or NaN, all together (an absent
            orientation); one of them NaN without the others is a ``non_finite`` bad row.
        default_name: the part name of the rows of a file without a ``part`` column.
        by_part: rows belong to the part named in their ``part`` column, if there is one.
        as_read: columns of the header also kept for every data row as parsed, before any
            check, after the ``wanted`` ones (:class:`~coboguider.io.traces.checks.RowsAsRead`:
            complete when every data row is plain numbers there, else abandoned).

    Returns:
        (column names spooled after timestamp and ordinal, part name -> scan, skipped counts,
        the rows as read: None without ``as_read``).
    """
    blocks = byte_blocks(path)
    line, block, end, breaks = next(blocks)
    cut = block.find(b"\n") + 1 if not end and block.isascii() else 0  # the block's text is read as it is
    first: tuple[int, bytes | None, list[str] | None, bool, int]
    if cut:  # (there is a line end in a block before the last)
        lines = [block[: cut - 1].decode().removesuffix("\r")]
        first = (line + 1, block[cut:], None, end, breaks - 1)
    else:
        lines = block_lines(path, line, block, end)
        first = (line + 1, None, lines[1:], end, 0)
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
    also = [header.index(n) for n in as_read]
    rows_as_read = RowsAsRead(tuple(wanted) + tuple(as_read)) if as_read else None
    bad = BadRows(path, skip_bad_rows)
    parts: dict[str, PartScan] = {}
    if part_index is None:
        parts[default_name] = new_part()
    columns = _Columns(header, names, use, also, part_index, nullable, delimiter)
    ordinal = 0
    rest = ((b.line, b.data, None, b.end, b.breaks) for b in blocks)
    for line, raw, text, end, breaks in itertools.chain([first], rest):
        plain = None
        if raw is not None and not end:  # whole lines: straight from the bytes when they are plain
            if rows_as_read is not None and rows_as_read.complete:
                plain = _plain_block(raw, breaks, len(header), use + also, part_index, delimiter)
                if plain is not None:
                    rows_as_read.keep(np.column_stack([plain[0][:, : len(wanted)], plain[0][:, len(use) :]]))
                    plain = plain[0][:, : len(use)], plain[1]
            if plain is None:
                plain = _plain_block(raw, breaks, len(header), use, part_index, delimiter)
                if plain is not None and rows_as_read is not None and rows_as_read.complete:
                    rows_as_read.abandon()
        if plain is not None:
            (values, cells), n = plain, len(plain[0])
            good_lines, ordinals, parsed = line + np.arange(n), ordinal + np.arange(n), np.ones(n, dtype=bool)
            ordinal += n
        else:
            lines = text if text is not None else block_lines(path, line, b"" if raw is None else raw, end)
            values, cells, good_lines, ordinals, parsed, n = _parse_lines(
                lines, line, end, columns, bad, rows_as_read, ordinal, len(wanted)
            )
            ordinal += n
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
    return names[1:], parts, skipped, rows_as_read
