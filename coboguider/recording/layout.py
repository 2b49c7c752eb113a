"""The on-disk layout of a recording folder: file names, frames, ``assessment.csv``'s columns
and the (body, link) pairs they are laid out by.

A recording folder holds:

- ``robot.csv``: robot samples in the ur_rtde recorder layout (``timestamp``, ``actual_q_0..5``,
  ``actual_qd_0..5``; s, rad, rad/s; see :mod:`coboguider.io.traces`);
- ``bodies.csv``: body-part samples (``timestamp, part, x, y, z, vx, vy, vz, qx, qy, qz, qw``; s,
  m, m/s, the part's orientation as a unit quaternion, NaN when the sample had none; the
  controller's ``base`` frame; recordings made before orientations were have no ``q`` columns);
- ``assessment.csv``: one row per monitor step (see :func:`assessment_header`);
- ``session.json``: what was recorded, with which configuration, the frame of its positions
  and the (body, link) pairs of ``assessment.csv`` (see :mod:`coboguider.recording.session`).

Times are seconds on the monitor's clock (``time.monotonic()`` in a live run).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from coboguider.core.ur_models import BASE_LINK_AXES_IN_BASE
from coboguider.errors import UsageError

ROBOT_FILE, BODIES_FILE, ASSESSMENT_FILE, SESSION_FILE = "robot.csv", "bodies.csv", "assessment.csv", "session.json"

FRAME = "base"
"""The frame of every position a recording holds (written to ``session.json``)."""
LEGACY_FRAME = "base_link"
"""The frame of recordings made before ``session.json`` stated one (x and y mirrored)."""

VALUE_DECIMALS = 6
"""Numbers in ``assessment.csv``: fixed 6 decimals (µm, µm/s); times keep ``repr`` (exact)."""

REASON_KIND_COLUMN = "reason_kind"
"""The column of each reason's kind in ``assessment.csv`` and ``events.csv`` (absent from files
written before it was recorded: their reasons read back as ``"unrecorded"``)."""

Pair = tuple[str, str]
"""A (body name, link name) pair of the monitor's assessment."""


def pairs_of(body_names: Sequence[str], link_names: Sequence[str]) -> tuple[Pair, ...]:
    """Every (body, link) pair, body-major: the order of ``assessment.csv``'s per-pair columns."""
    return tuple((b, link) for b in body_names for link in link_names)


def pair_axes(pairs: Sequence[Pair]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The body names and link names of a body-major pair list (the inverse of :func:`pairs_of`).

    Raises:
        UsageError: the pairs are not every body with every link, body-major.
    """
    bodies = tuple(dict.fromkeys(b for b, _ in pairs))
    links = tuple(dict.fromkeys(link for _, link in pairs))
    if tuple(pairs) != pairs_of(bodies, links):
        raise UsageError(f"pairs {list(pairs)} are not every body with every link, body-major")
    return bodies, links


def assessment_header(body_names: Sequence[str], link_names: Sequence[str], worker_names: Sequence[str]) -> list[str]:
    """Columns of ``assessment.csv`` (units in the names): the step's time, level, reason and
    the reason's kind (:data:`~coboguider.core.reasons.ReasonKind`; not in files made before
    it was recorded), the most threatening pair and its numbers, the times of the samples it used
    (``robot_t_s``, ``t_<body>_s``), every pair's distance and ``d_ha``
    (:func:`pair_columns`), every pair's ``d_ps`` (:func:`psd_columns`), then each worker's own
    level (:func:`worker_columns`)."""
    return (
        [
            "t_s",
            "level",
            "reason",
            REASON_KIND_COLUMN,
            "body",
            "link",
            "distance_m",
            "d_ps_m",
            "d_ha_m",
            "v_approach_m_s",
        ]
        + ["intensity", "dir_x", "dir_y", "dir_z", "robot_t_s"]
        + [f"t_{b}_s" for b in body_names]
        + list(pair_columns(body_names, link_names))
        + list(psd_columns(body_names, link_names))
        + list(worker_columns(worker_names))
    )


def pair_columns(body_names: Sequence[str], link_names: Sequence[str]) -> tuple[str, ...]:
    """Per-pair distance and activation distance columns, body-major: every ``d_<body>_<link>_m``
    then every ``d_ha_<body>_<link>_m`` (m); every recording has them."""
    pairs = [f"{b}_{link}" for b, link in pairs_of(body_names, link_names)]
    return tuple([f"d_{p}_m" for p in pairs] + [f"d_ha_{p}_m" for p in pairs])


PSD_PREFIX = "d_ps_"


def psd_columns(body_names: Sequence[str], link_names: Sequence[str]) -> tuple[str, ...]:
    """Per-pair protective separation distance columns, body-major: ``d_ps_<body>_<link>_m`` (m),
    the PSD the decision used for that pair (``psd_m`` in ``"constant"`` mode, the pair's ``S_p``
    in ``"iso"`` mode). Recordings made before they were written have none."""
    return tuple(f"{PSD_PREFIX}{b}_{link}_m" for b, link in pairs_of(body_names, link_names))


WORKER_PREFIX = "level_"


def worker_columns(worker_names: Sequence[str]) -> tuple[str, ...]:
    """Each worker's own level column, ``level_<worker>`` (``CLEAR``, ``WARN`` or ``STOP``: the
    level of that worker's parts alone, what its bracelet says), in the configuration's order.
    Recordings made before they were written have none."""
    return tuple(f"{WORKER_PREFIX}{w}" for w in worker_names)


SCALAR_COLUMNS = tuple(assessment_header((), (), ()))
"""The fixed leading columns of ``assessment.csv``."""


def to_base(frame: str) -> np.ndarray:
    """Per-axis factors that bring vectors given in ``frame`` (``base`` or ``base_link``) into ``base``."""
    if frame == FRAME:
        return np.ones(3)
    if frame == LEGACY_FRAME:
        return BASE_LINK_AXES_IN_BASE
    raise UsageError(f"unknown recording frame {frame!r} (known: {FRAME}, {LEGACY_FRAME})")
