"""CoboGuider: a whole-arm Haptic Potential Field safety monitor for human-robot collaboration.

CoboGuider adds a human-side warning layer (touch on the worker's forearm) on top of
the robot's own certified safety functions. It is not a certified safety function.
"""

__version__ = "0.1.0"
