"""Body parts placed by their tracker's pose: one tracker sample -> one sample of each part it carries.

A part placed at ``r`` (its centre, in the tracker frame, m) with orientation ``q_r`` on a tracker
at position ``p``, orientation ``q`` (rotation ``R``), linear velocity ``v`` and angular velocity
``ω`` (all in the robot base frame) is, at the tracker sample's time:

    position    = p + R r
    velocity    = v + ω × (R r)
    orientation = q ⊗ q_r

(the velocity of a point fixed to a rigid body). An unknown ``ω`` counts as 0, as an unknown
linear velocity does at a stream's start. A part away from its tracker (or a capsule) needs the
tracker's orientation: without it the part is not placed, its sample goes stale and the monitor
says STOP (fail safe), with one log line per tracker saying why.

Units: m, m/s, rad/s. Frames: the robot base frame, and the tracker frame of
:class:`~coboguider.config.BodyPart` (``+x`` along the forearm, elbow to hand).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from coboguider.config import BodyPart
from coboguider.core.quaternions import multiply_floats, rotate_vector_floats
from coboguider.core.state import BodyState

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PartPlacement:
    """Where a part sits on its tracker.

    Attributes:
        name: the part's name.
        offset_m: the part's centre in the tracker frame, m, shape (3,).
        orientation_xyzw: the part's orientation in the tracker frame, unit quaternion (x, y, z, w).
        on_tracker: a sphere centred on the tracker (placed without the tracker's orientation).
    """

    name: str
    offset_m: np.ndarray
    orientation_xyzw: np.ndarray
    on_tracker: bool


def part_placement(part: BodyPart) -> PartPlacement:
    """The placement of a configured part."""
    rotation = pin.rpy.rpyToMatrix(np.asarray(part.rpy_rad, dtype=float))
    return PartPlacement(
        part.name, np.asarray(part.xyz_m, dtype=float), pin.Quaternion(rotation).coeffs().copy(), part.on_tracker
    )


def place_part(tracker: BodyState, part: PartPlacement) -> BodyState | None:
    """The sample of one part from its tracker's sample; None when the part needs the tracker's
    orientation and the sample has none."""
    return place_parts(tracker, (part,))[0]


def place_parts(tracker: BodyState, parts: Sequence[PartPlacement]) -> list[BodyState | None]:
    """The samples of ``parts`` from their tracker's sample, in order (None for a part that needs
    the tracker's orientation when the sample has none).

    Python floats, the tracker's unpacked once, and a direct constructor: the loop places every
    part of every datagram (2 kHz per tracker), where numpy's per-call cost and
    ``dataclasses.replace`` would be most of it (tests/test_body_parts.py checks these against scipy).
    """
    q, omega = tracker.orientation, tracker.angular_velocity
    if q is not None:
        x, y, z, w = q.tolist()
        px, py, pz = tracker.position.tolist()
        vx, vy, vz = tracker.velocity.tolist()
        ox, oy, oz = (0.0, 0.0, 0.0) if omega is None else omega.tolist()
    placed: list[BodyState | None] = []
    for part in parts:
        if part.on_tracker:
            position, velocity, orientation = tracker.position, tracker.velocity, q
        elif q is None:
            placed.append(None)
            continue
        else:
            ax, ay, az = rotate_vector_floats(x, y, z, w, *part.offset_m.tolist())
            position = np.array((px + ax, py + ay, pz + az))
            velocity = (
                tracker.velocity
                if omega is None
                else np.array((vx + (oy * az - oz * ay), vy + (oz * ax - ox * az), vz + (ox * ay - oy * ax)))
            )
            orientation = np.array(multiply_floats(x, y, z, w, *part.orientation_xyzw.tolist()))
        placed.append(
            BodyState(part.name, tracker.t, position, velocity, orientation, tracker.optical, tracker.conflict, omega)
        )
    return placed


class BodyPartPlacer:
    """Places the configured parts from tracker samples (the live loop, the simulator).

    Args:
        parts: the configured body parts (``CellConfig.bodies``).
    """

    def __init__(self, parts: Sequence[BodyPart]):
        self._parts: dict[str, list[PartPlacement]] = {}
        for part in parts:
            self._parts.setdefault(part.tracker_name, []).append(part_placement(part))
        self._unplaced: set[str] = set()

    def place(self, tracker: BodyState) -> list[BodyState]:
        """The samples of the parts ``tracker`` carries (none for a tracker carrying no part);
        a part that cannot be placed is left out, logged once until it is placed again."""
        parts = self._parts.get(tracker.name, ())
        placed = [state for state in place_parts(tracker, parts) if state is not None]
        missing = len(placed) < len(parts)
        if missing and tracker.name not in self._unplaced:
            self._unplaced.add(tracker.name)
            logger.warning(
                "tracker %r sent no orientation: its parts away from the tracker are not placed "
                "(their samples go stale: STOP)",
                tracker.name,
            )
        elif not missing and tracker.name in self._unplaced:
            self._unplaced.discard(tracker.name)
            logger.info("tracker %r: orientation back, every part placed", tracker.name)
        return placed
