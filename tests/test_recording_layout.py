"""The recording layout: pairs, assessment.csv's columns, frames."""

import numpy as np
import pytest

from coboguider.errors import UsageError
from coboguider.recording import (
    SCALAR_COLUMNS,
    assessment_header,
    pair_axes,
    pair_columns,
    pairs_of,
    psd_columns,
    to_base,
    worker_columns,
)


def test_pairs_are_body_major_and_their_axes_come_back():
    pairs = pairs_of(("hand", "head"), ("upper_arm_link", "tcp"))
    assert pairs == (("hand", "upper_arm_link"), ("hand", "tcp"), ("head", "upper_arm_link"), ("head", "tcp"))
    assert pair_axes(pairs) == (("hand", "head"), ("upper_arm_link", "tcp"))


@pytest.mark.parametrize(
    "pairs",
    [
        (("hand", "tcp"), ("head", "upper_arm_link")),  # not every body with every link
        (("hand", "tcp"), ("head", "tcp"), ("hand", "wrist_1_link"), ("head", "wrist_1_link")),  # link-major
    ],
)
def test_pairs_that_are_not_a_body_major_grid_are_refused(pairs):
    with pytest.raises(UsageError, match="not every body with every link"):
        pair_axes(pairs)


def test_assessment_columns_follow_the_pairs():
    header = assessment_header(("hand", "head"), ("forearm_link", "tcp"), ("ana", "ben"))
    assert tuple(header[: len(SCALAR_COLUMNS)]) == SCALAR_COLUMNS
    assert header[len(SCALAR_COLUMNS) : len(SCALAR_COLUMNS) + 3] == ["t_hand_s", "t_head_s", "d_hand_forearm_link_m"]
    assert pair_columns(("hand", "head"), ("forearm_link", "tcp")) == (
        "d_hand_forearm_link_m",
        "d_hand_tcp_m",
        "d_head_forearm_link_m",
        "d_head_tcp_m",
        "d_ha_hand_forearm_link_m",
        "d_ha_hand_tcp_m",
        "d_ha_head_forearm_link_m",
        "d_ha_head_tcp_m",
    )
    assert header[-14:-6] == list(pair_columns(("hand", "head"), ("forearm_link", "tcp")))
    assert (
        header[-6:-2]
        == list(psd_columns(("hand", "head"), ("forearm_link", "tcp")))
        == [
            "d_ps_hand_forearm_link_m",
            "d_ps_hand_tcp_m",
            "d_ps_head_forearm_link_m",
            "d_ps_head_tcp_m",
        ]
    )
    assert header[-2:] == list(worker_columns(("ana", "ben"))) == ["level_ana", "level_ben"]


def test_frames():
    assert np.array_equal(to_base("base"), np.ones(3))
    assert np.array_equal(to_base("base_link"), np.array([-1.0, -1.0, 1.0]))
    with pytest.raises(UsageError, match="unknown recording frame 'world'"):
        to_base("world")
