"""The running monitor on a cell: sources -> monitor -> sinks.

- :mod:`.loop`: :class:`LiveLoop`, the monitor loop (one ``select()`` on its sources, the
  monitor step, the sinks), and its statistics;
- :mod:`.sources`, :mod:`.sinks`: the protocols a source and a sink implement (robot, mocap;
  haptic, reactions, viewer, samples);
- :mod:`.reaction_policy`: what the robot does about the level (a pure function);
- :mod:`.reactions`: :class:`RobotReactions`, the sink that carries the policy out;
- :mod:`.scheduling`: the loop's CPUs and its log lines off its thread;
- :mod:`.cell`: :class:`Cell`, the whole live stack of one cell as a context manager.
"""

from coboguider.live.cell import Cell, RobotRefused, check_robot
from coboguider.live.loop import LevelChange, LiveLoop, LoopStats
from coboguider.live.reactions import RobotReactions
from coboguider.live.sinks import HapticSink, ReactionSink, SampleSink, ViewerSink
from coboguider.live.sources import MocapSource, RobotSource

__all__ = [
    "Cell",
    "HapticSink",
    "LevelChange",
    "LiveLoop",
    "LoopStats",
    "MocapSource",
    "ReactionSink",
    "RobotReactions",
    "RobotRefused",
    "RobotSource",
    "SampleSink",
    "ViewerSink",
    "check_robot",
]
