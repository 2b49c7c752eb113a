"""The block formatter writes what ``"%.6f"`` writes (NaN as empty), fast or slow path; text
matrices side by side make the lines their cells make."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coboguider.io.csv_text import fixed_point_text, quoted, text_lines, text_matrix


def fixed_point_rows(values: np.ndarray, decimals: int = 6) -> list[str]:
    """The rows' text of :func:`fixed_point_text`, one string a row."""
    return text_lines([fixed_point_text(values, decimals)]).split("\n")[:-1] if len(values) else []


def reference(values: np.ndarray, decimals: int) -> list[str]:
    return [",".join(f"%.{decimals}f" % v if math.isfinite(v) else "" for v in row) for row in values.tolist()]


def test_matches_percent_format_on_typical_and_edge_values():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3000, 17)) * rng.choice([1e-9, 1e-4, 1.0, 30.0, 4e4], size=(3000, 17))
    x[0, :6] = [np.nan, np.inf, -np.inf, -0.0, -1e-9, 5e-7]  # empty, empty, empty, "-0.000000", ...
    x[1] = np.nan
    x[2, 3] = 3e12  # beyond the fast path: that row falls back to "%"
    x[4, -1], x[5, 0], x[5, -1] = -3e12, np.nan, 2e9  # slow rows shorter and longer than the fast ones
    x[6] = 1e10
    for decimals in (6, 3, 1):
        assert fixed_point_rows(x, decimals) == reference(x, decimals)


@settings(max_examples=300, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 6), st.integers(1, 5)),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
    )
)
def test_any_floats_differ_at_most_in_the_last_digit_tie(x):
    got, want = fixed_point_rows(x), reference(x, 6)
    for g_row, w_row in zip(got, want):
        for g, w in zip(g_row.split(","), w_row.split(",")):
            if g != w:  # x * 1e6 rounded differently from the exact decimal: one unit in the 6th decimal
                assert abs(float(g) - float(w)) <= 1.000001e-6 * max(1.0, abs(float(w)) * 1e-9)


def test_shapes_and_arguments():
    assert fixed_point_rows(np.empty((0, 3))) == []
    assert fixed_point_rows(np.empty((2, 0))) == ["", ""]
    with pytest.raises(ValueError):
        fixed_point_rows(np.zeros((1, 1)), decimals=12)


def test_quoted_cells():
    assert quoted("plain") == "plain"
    assert quoted('a, "b"') == '"a, ""b"""'


def test_text_matrices_side_by_side_make_lines():
    names = text_matrix(["a", "", "ünïcode, quoted"])
    assert names.dtype == np.uint8 and names.shape == (3, len("ünïcode, quoted".encode()))
    numbers = fixed_point_text(np.array([[1.5, np.nan], [-0.25, 2.0], [np.nan, np.nan]]), 2)
    assert text_lines([names, ";", numbers, "|"]) == "a;1.50,|\n;-0.25,2.00|\nünïcode, quoted;,|\n"
    assert text_matrix([]).shape == (0, 0) and text_matrix(["", ""]).shape == (2, 0)
    assert text_lines([text_matrix(["", ""])]) == "\n\n"
