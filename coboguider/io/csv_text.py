"""CSV text of numbers and free text, for files written at high rates (replay, recordings).

:func:`fixed_point_rows` formats a whole block of numbers at once: ``"%.6f"`` costs ~190 ns per
value in Python, and an assessment row has ~30 of them, more than the monitor step itself.
Formatting a block with NumPy costs a fraction of that per value; the text is the same as
``"%.{decimals}f"`` except in the rare last-digit ties that the product ``x * 10**decimals``
rounds differently (a difference of one unit in the last decimal).
"""

from __future__ import annotations

import numpy as np

_FAST_LIMIT = 1e9
"""Rows holding a |value| at or above this fall back to ``%`` formatting (int64 headroom)."""

_COMMA, _NEWLINE, _POINT, _MINUS, _ZERO = (ord(c) for c in ",\n.-0")


def fixed_point_rows(values: np.ndarray, decimals: int = 6) -> list[str]:
    """Each row of a 2-D array as comma-separated fixed-point text; NaN (and inf) as an empty cell.

    Args:
        values: shape (n_rows, n_columns), any unit.
        decimals: digits after the point, 1 to 9.

    Returns:
        ``n_rows`` strings, no line ends.
    """
    values = np.asarray(values, dtype=np.float64)
    n_rows, n_cols = values.shape
    if n_rows == 0:
        return []
    if n_cols == 0:
        return [""] * n_rows
    if not 0 < decimals <= 9:
        raise ValueError(f"decimals must be 1..9, not {decimals}")
    finite = np.isfinite(values)
    slow = np.asarray((np.abs(np.where(finite, values, 0.0)) >= _FAST_LIMIT).any(axis=1))  # typed: an array
    if slow.any():
        out = fixed_point_rows(np.where(slow[:, None], 0.0, values), decimals)
        cell = f"%.{decimals}f"
        for i in np.flatnonzero(slow):
            out[i] = ",".join(cell % v if np.isfinite(v) else "" for v in values[i].tolist())
        return out
    scaled = np.rint(np.where(finite, values, 0.0) * 10.0**decimals)
    units = np.abs(scaled).astype(np.int64)
    whole, fraction = (part.astype(np.int32) for part in np.divmod(units, 10**decimals))  # int32 divides faster
    int_digits = max(1, len(str(int(whole.max()))))
    width = 1 + int_digits + 1 + decimals + 1  # sign, integer part, point, decimals, separator
    # One plane per character position (contiguous writes); 0 = no character.
    text = np.zeros((width, n_rows, n_cols), dtype=np.uint8)
    np.copyto(text[0], _MINUS, where=np.signbit(scaled))  # "%.6f" % -1e-9 == "-0.000000"
    for k in range(int_digits):  # integer part from the units digit up; leading zeros dropped
        significant = k == 0 or whole > 0
        whole, digit = np.divmod(whole, 10)
        np.copyto(text[int_digits - k], digit + _ZERO, where=significant, casting="unsafe")
    text[int_digits + 1] = _POINT
    for k in range(decimals):  # decimals from the last one up
        fraction, digit = np.divmod(fraction, 10)
        text[int_digits + 1 + decimals - k] = digit + _ZERO
    text[:, ~finite] = 0
    text[-1] = _COMMA
    text[-1, :, -1] = _NEWLINE
    rows = text.transpose(1, 2, 0)
    return rows.tobytes().replace(b"\0", b"").decode("ascii").split("\n")[:-1]


def quoted(text: str) -> str:
    """A free-text cell, quoted when it needs it (commas, quotes, line breaks)."""
    if "," in text or '"' in text or "\n" in text or "\r" in text:
        return '"' + text.replace('"', '""') + '"'
    return text
