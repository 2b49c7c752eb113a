"""A trace file's text: its header row and delimiter, and its lines a block at a time (memory bounded
by the block, not the file)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

from coboguider.io.traces.formats import TraceError

READ_BYTES = 1 << 20
"""Bytes read at a time: the readers' memory is bounded by this, not by the trace length."""
DELIMITERS = (",", "\t", " ")
"""Field delimiters, in the order they are tried on the header row: a comma (CoboGuider, ur_rtde's
recorder), a tab, a single space (UR's RTDE client library, ``examples/record.py``: its
``csv_writer.CSVWriter`` is a ``csv.writer`` with ``delimiter=" "``)."""


def text_blocks(path: Path) -> Iterator[tuple[int, list[str], bool]]:
    """The file's lines, a block at a time: (1-based number of the block's first line, lines
    without line ends, last block?). The last line of the last block is the text after the
    final line break ("" when the file ends with one)."""
    for block in byte_blocks(path):
        yield block.line, block_lines(path, block.line, block.data, block.end), block.end


class ByteBlock(NamedTuple):
    """A block of a file's bytes (:func:`byte_blocks`).

    Attributes:
        line: 1-based number of its first line.
        data: the bytes, whole lines with their line ends (the last block: the text after the
            final line break, empty when the file ends with one).
        end: the last block.
        breaks: line feeds in ``data``.
    """

    line: int
    data: bytes
    end: bool
    breaks: int


def byte_blocks(path: Path) -> Iterator[ByteBlock]:
    """The file's bytes, a block of whole lines at a time (:class:`ByteBlock`); :func:`block_lines`
    makes a block's lines."""
    try:
        f = path.open("rb")
    except OSError as exc:
        raise TraceError(path, None, None, "unreadable", f"cannot read file: {exc}") from exc
    with f:
        line, rest = 1, b""
        while True:
            try:
                data = f.read(READ_BYTES)
            except OSError as exc:
                raise TraceError(path, None, None, "unreadable", f"cannot read file: {exc}") from exc
            end = not data
            data = rest + data
            cut = len(data) if end else data.rfind(b"\n") + 1
            if cut == 0 and not end:  # no line end in this block yet
                rest = data
                continue
            block, rest = data[:cut], data[cut:]
            breaks = block.count(b"\n")
            yield ByteBlock(line, block, end, breaks)
            if end:
                return
            line += breaks


def block_lines(path: Path, line: int, block: bytes, end: bool) -> list[str]:
    """The lines of a block of :func:`byte_blocks` (UTF-8, a byte order mark dropped at the file's
    start; CR LF line ends read as LF), without line ends.

    Raises:
        TraceError: the block is not UTF-8 text (naming the line).
    """
    try:
        text = block.decode("utf-8-sig" if line == 1 else "utf-8")
    except UnicodeDecodeError as exc:
        bad = next(i for i, raw in enumerate(block.split(b"\n")) if not _decodes(raw))
        raise TraceError(path, None, None, "unreadable", f"not UTF-8 text (line {line + bad}): {exc}") from exc
    lines = (text.replace("\r\n", "\n") if "\r" in text else text).split("\n")
    if not end:
        lines.pop()  # the block ends with a line break
    return lines


def _decodes(raw: bytes) -> bool:
    try:
        raw.decode("utf-8")
        return True
    except UnicodeDecodeError:
        return False


def read_header(path: Path) -> tuple[str, ...]:
    """The column names of a trace file's header row."""
    try:
        with path.open("r", encoding="utf-8-sig", newline="") as f:
            first = f.readline()
    except (OSError, UnicodeDecodeError) as exc:
        raise TraceError(path, None, None, "unreadable", f"cannot read file: {exc}") from exc
    if not first.strip():
        raise TraceError(path, 1, None, "empty", "empty file: no header row")
    return split_header(path, first.rstrip("\r\n"))


def delimiter_of(line: str) -> str:
    """The field delimiter of a header row: the first of :data:`DELIMITERS` it holds (a header
    of one column: a comma)."""
    stripped = line.strip()
    return next((d for d in DELIMITERS if d in stripped), ",")


def split_header(path: Path, line: str) -> tuple[str, ...]:
    """The column names of a header row, split at its delimiter (:func:`delimiter_of`; a name
    repeated is an error)."""
    header = tuple(name.strip() for name in line.strip().split(delimiter_of(line)))
    dupes = sorted({n for n in header if header.count(n) > 1})
    if dupes:
        raise TraceError(path, 1, dupes[0], "bad_header", f"header repeats column(s) {dupes}")
    return header


def found_columns(header: tuple[str, ...], shown: int = 8) -> str:
    """What a header row was read as, for an error message: the number of columns and the first
    ``shown`` of them (one column holding the whole row: a delimiter not recognised)."""
    names = ", ".join(repr(n) for n in header[:shown]) + (", ..." if len(header) > shown else "")
    return f"{len(header)} column(s): {names}"
