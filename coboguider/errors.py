"""The errors a user can cause, under one base.

Every error that comes from outside the code (a file, a configuration, a command's arguments, a
device or a service that does not answer) derives from :class:`CoboGuiderError`; the command
line prints those as one line and exits with 2. Anything else is a bug in CoboGuider and
surfaces with its traceback. Each class also derives from the built-in exception it refines
(``ValueError`` for bad input, ``RuntimeError`` for a device), so ``except ValueError`` keeps working.
"""

from __future__ import annotations


class CoboGuiderError(Exception):
    """Base of every error a user can cause or fix."""


class UsageError(CoboGuiderError, ValueError):
    """A command's arguments, files or configuration do not fit together (a recording without
    its session file, a body part without a trace, an output folder that exists)."""


class DeviceError(CoboGuiderError, RuntimeError):
    """A device or service the command needs did not answer or refused: the robot controller,
    the bracelet, an emulator, the viewer's server."""
