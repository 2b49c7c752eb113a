"""CSV text of numbers and free text, for files written at high rates (replay, recordings).

:func:`fixed_point_text` formats a whole block of numbers at once: ``"%.6f"`` costs ~190 ns per
value in Python, and an assessment row has ~30 of them, more than the monitor step itself.
Formatting a block with NumPy costs a fraction of that per value; the text is the same as
``"%.{decimals}f"`` except in the rare last-digit ties that the product ``x * 10**decimals``
rounds differently (a difference of one unit in the last decimal).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_FAST_LIMIT = 1e9
"""Rows holding a |value| at or above this fall back to ``%`` formatting (int64 headroom)."""

_COMMA, _NEWLINE, _POINT, _MINUS, _ZERO = (ord(c) for c in ",\n.-0")


def fixed_point_text(values: np.ndarray, decimals: int = 6) -> np.ndarray:
    """Each row of a 2-D array as comma-separated fixed-point text (``"%.{decimals}f"``, see the
    module's note on ties); NaN (and inf) as an empty cell.

    Args:
        values: shape (n_rows, n_columns), any unit.
        decimals: digits after the point, 1 to 9.

    Returns:
        the rows' text (ASCII, no line ends) as a text matrix (:func:`text_lines`), uint8
        (n_rows, width).
    """
    values = np.asarray(values, dtype=np.float64)
    n_rows, n_cols = values.shape
    if n_rows == 0 or n_cols == 0:
        return np.zeros((n_rows, 0), dtype=np.uint8)
    if not 0 < decimals <= 9:
        raise ValueError(f"decimals must be 1..9, not {decimals}")
    finite = np.isfinite(values)
    slow = np.asarray((np.abs(np.where(finite, values, 0.0)) >= _FAST_LIMIT).any(axis=1))  # typed: an array
    if slow.any():
        fast = fixed_point_text(np.where(slow[:, None], 0.0, values), decimals)
        cell = f"%.{decimals}f"
        rows = {
            i: ",".join(cell % v if np.isfinite(v) else "" for v in values[i].tolist()) for i in np.flatnonzero(slow)
        }
        slow_text = text_matrix(list(rows.values()))
        out = np.zeros((n_rows, max(fast.shape[1], slow_text.shape[1])), dtype=np.uint8)
        out[:, : fast.shape[1]] = fast
        out[list(rows)] = 0
        out[list(rows), : slow_text.shape[1]] = slow_text
        return out
    scaled = np.rint(np.where(finite, values, 0.0) * 10.0**decimals)
    units = np.abs(scaled).astype(np.int64)
    # Quotients by a constant, and remainders from them: NumPy divides an array by a scalar
    # several times faster than np.divmod does (which also gives the remainder); int32 faster still.
    whole = units // 10**decimals
    fraction = (units - whole * 10**decimals).astype(np.int32)
    whole = whole.astype(np.int32)
    int_digits = max(1, len(str(int(whole.max()))))
    width = 1 + int_digits + 1 + decimals + 1  # sign, integer part, point, decimals, separator
    # One plane per character position (contiguous writes); 0 = no character.
    text = np.zeros((width, n_rows, n_cols), dtype=np.uint8)
    np.copyto(text[0], _MINUS, where=np.signbit(scaled))  # "%.6f" % -1e-9 == "-0.000000"
    for k in range(int_digits):  # integer part from the units digit up; leading zeros dropped
        significant = k == 0 or whole > 0
        rest = whole // 10
        np.copyto(text[int_digits - k], whole - rest * 10 + _ZERO, where=significant, casting="unsafe")
        whole = rest
    text[int_digits + 1] = _POINT
    for k in range(decimals):  # decimals from the last one up
        rest = fraction // 10
        text[int_digits + 1 + decimals - k] = fraction - rest * 10 + _ZERO
        fraction = rest
    text[:, ~finite] = 0
    text[-1, :, :-1] = _COMMA
    return text.transpose(1, 2, 0).reshape(n_rows, n_cols * width)


def text_matrix(cells: Sequence[str]) -> np.ndarray:
    """Text cells (UTF-8) as a text matrix (:func:`text_lines`), uint8 (len(cells), longest)."""
    encoded = [cell.encode() for cell in cells]
    width = max(map(len, encoded), default=0)
    if width == 0:
        return np.zeros((len(encoded), 0), dtype=np.uint8)
    return np.array(encoded, dtype=f"S{width}").view(np.uint8).reshape(len(encoded), width)


def text_lines(columns: Sequence[np.ndarray | str]) -> str:
    """Lines of text from text matrices side by side: each a uint8 (n_lines, width) array of UTF-8
    bytes in which 0 is no character (the cells of a column padded to one width), or a string
    written on every line (a separator); each line ends with a line feed."""
    n = next(c.shape[0] for c in columns if isinstance(c, np.ndarray))
    text_cells = dict.fromkeys(c for c in columns if isinstance(c, str))  # each once
    separators = {c: np.repeat(np.frombuffer(c.encode(), dtype=np.uint8)[None], n, axis=0) for c in text_cells}
    parts = [separators[c] if isinstance(c, str) else c for c in columns]
    text = np.concatenate([*parts, np.full((n, 1), _NEWLINE, dtype=np.uint8)], axis=1)
    return text.tobytes().translate(None, b"\0").decode()  # the padding dropped (faster than a mask)


def quoted(text: str) -> str:
    """A free-text cell, quoted when it needs it (commas, quotes, line breaks)."""
    if "," in text or '"' in text or "\n" in text or "\r" in text:
        return '"' + text.replace('"', '""') + '"'
    return text
