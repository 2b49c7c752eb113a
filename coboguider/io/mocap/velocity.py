"""The velocity filter of a mocap stream sent without velocity: a least-squares slope of position
against sender time (positions m, times s, velocities m/s, in whatever frame the positions are)."""

from __future__ import annotations

import numpy as np


class VelocityEstimator:
    """Velocity of one stream from its positions and sender timestamps.

    The estimate is the least-squares slope of position against sender time over the samples
    of the last ``window_s`` (at most ``max_samples``). For a constant velocity it is exact; it
    is a low-pass differentiator with a -3 dB point at ~0.58 / ``window_s`` (29 Hz for the
    default 20 ms) and a delay of ``window_s / 2`` (10 ms). With 0.1 mm position noise at
    2 kHz its noise is ~3 mm/s per axis (a raw finite difference: ~0.3 m/s).
    """

    def __init__(self, window_s: float = 0.02, max_samples: int = 64) -> None:
        if window_s <= 0 or max_samples < 2:
            raise ValueError("window_s must be > 0 and max_samples >= 2")
        self.window_s = window_s
        self._t = np.full(max_samples, -np.inf)
        self._p = np.zeros((max_samples, 3))
        self._next = 0

    def reset(self) -> None:
        """Forget all samples (after a sender restart or a gap)."""
        self._t[:] = -np.inf

    def update(self, t_s: float, p: np.ndarray) -> np.ndarray | None:
        """Add a sample (sender time, s; position, m) and return the velocity, or None
        while fewer than two samples lie in the window."""
        self._t[self._next] = t_s
        self._p[self._next] = p
        self._next = (self._next + 1) % len(self._t)
        mask = self._t >= t_s - self.window_s
        if np.count_nonzero(mask) < 2:
            return None
        tau = self._t[mask] - t_s
        tau -= tau.mean()
        pm = self._p[mask]
        return tau @ (pm - pm.mean(axis=0)) / (tau @ tau)
