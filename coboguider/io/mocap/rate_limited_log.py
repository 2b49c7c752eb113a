"""A warning log that cannot flood: the mocap receiver sees up to thousands of bad datagrams a
second, and logs each kind of trouble at most once a second with the count it left out."""

from __future__ import annotations

import logging
import math

logger = logging.getLogger(__name__)


class RateLimitedLog:
    """Logs the first occurrence of each key, then at most once per ``period_s`` (s, on the
    caller's clock) with a count of the ones left out.

    Args:
        period_s: shortest time between two lines of one key, s.
        log: where the lines go (default: this module's logger).
    """

    def __init__(self, period_s: float = 1.0, log: logging.Logger = logger) -> None:
        self.period_s = period_s
        self.log = log
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, key: str, now_s: float, msg: str, *args: object) -> None:
        """Log ``msg % args`` as a warning under ``key`` at caller time ``now_s`` (s), unless a
        line of ``key`` went out less than ``period_s`` ago (then it is counted)."""
        if now_s - self._last.get(key, -math.inf) >= self.period_s:
            n = self._suppressed.pop(key, 0)
            self.log.warning(msg + (" (%d more since last report)" if n else ""), *args, *((n,) if n else ()))
            self._last[key] = now_s
        else:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
