"""The safety decision, one owner: pair geometry -> margins -> level (live, replay, simulator).

- :mod:`.decision`: the paper's equations over every (body, link) pair and the decision over
  the pairs (pure functions, any leading axes);
- :mod:`.level_filter`: the level's hysteresis;
- :mod:`.input_checks`: the live step's input checks (fail-safe: STOP);
- :mod:`.joint_accel`: the joints' accelerations from successive robot samples (the HPF's robot side);
- :mod:`.monitor`: :class:`Monitor`, the live step that puts them together.
"""

from coboguider.monitor.decision import (
    PairApproach,
    PairDecision,
    cue_intensity,
    decide,
    pair_approach,
    pair_limits,
    pair_reaction_times,
)
from coboguider.monitor.input_checks import InputChecks
from coboguider.monitor.level_filter import LevelFilter
from coboguider.monitor.monitor import Monitor

__all__ = [
    "InputChecks",
    "LevelFilter",
    "Monitor",
    "PairApproach",
    "PairDecision",
    "cue_intensity",
    "decide",
    "pair_approach",
    "pair_limits",
    "pair_reaction_times",
]
