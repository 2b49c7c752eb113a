"""The robot's joint accelerations, measured from the joint speeds of successive robot samples.

The HPF's robot side (``[safety] robot_accel_m_s2``, :func:`~coboguider.core.field.haptic_radius`)
needs how fast each link speeds up towards a body part. A robot sample carries joint positions and
speeds only (RTDE ``actual_q``, ``actual_qd``), so the monitor differences the speeds of the newest
sample and the one before it: ``q̈ = (q̇_k - q̇_(k-1)) / (t_k - t_(k-1))``, rad/s^2. A first sample, a
repeated one, a gap longer than the stale limit (or a clock going back) and a sample the input
checks would refuse give zeros (the paper's HPF for that step): the term only ever widens the
warning, and the decision never waits for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coboguider.core.state import RobotState


@dataclass
class JointAccel:
    """The newest robot sample's joint accelerations (:meth:`update`), rad/s^2.

    Attributes:
        max_gap_s: the longest time between two samples that are differenced, s (the stale limit).
        qdd: the accelerations at the newest sample, rad/s^2, (n,); zeros until two samples came.
    """

    max_gap_s: float
    qdd: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _t: float = field(default=math.nan, repr=False)
    _qd: np.ndarray | None = field(default=None, repr=False)

    def update(self, robot: RobotState | None) -> np.ndarray:
        """The joint accelerations at ``robot`` (a new sample is differenced with the previous one; the
        same sample again keeps its value), rad/s^2. Never raises: a malformed sample gives zeros."""
        t = getattr(robot, "t", None)
        qd = getattr(robot, "qd", None)
        usable = (
            isinstance(t, float)
            and math.isfinite(t)
            and isinstance(qd, np.ndarray)
            and qd.dtype == np.float64
            and qd.shape == self.qdd.shape
            and bool(np.isfinite(qd).all())
        )
        if not usable:
            self._t, self._qd, self.qdd = math.nan, None, np.zeros_like(self.qdd)
            return self.qdd
        assert isinstance(t, float) and isinstance(qd, np.ndarray)
        if t == self._t:
            return self.qdd
        dt = t - self._t
        if self._qd is not None and 0.0 < dt <= self.max_gap_s:
            self.qdd = (qd - self._qd) / dt
        else:
            self.qdd = np.zeros_like(self.qdd)
        self._t, self._qd = t, qd.copy()
        return self.qdd
