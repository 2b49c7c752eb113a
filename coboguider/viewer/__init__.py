"""Seeing what the monitor sees: a meshcat scene of the cell, live or from a recording.

- :mod:`coboguider.viewer.scene`: the scene (UR10, body spheres, every link's PSD and HPF
  shells, witness segment, HUD) and how one instant is drawn.
- :mod:`coboguider.viewer.live`: a separate drawing process fed newest-wins by the monitor.
- :mod:`coboguider.viewer.playback`: a recording played in meshcat or exported as one HTML page.
- :mod:`coboguider.viewer.recording`: reading a recording directory.
- :mod:`coboguider.viewer.server`: the meshcat server, bound to one address (loopback).

This module only holds the level colours, so that plots can use them without importing meshcat.
"""

from coboguider.state import Level

LEVEL_RGB: dict[Level, tuple[int, int, int]] = {
    Level.CLEAR: (44, 160, 44),
    Level.WARN: (255, 176, 0),
    Level.STOP: (214, 39, 40),
}
"""Display colour of each level, 8-bit RGB: CLEAR green, WARN amber, STOP red."""


def level_hex(level: Level) -> int:
    """The level's colour as a 0xRRGGBB integer (meshcat materials)."""
    r, g, b = LEVEL_RGB[level]
    return (r << 16) | (g << 8) | b
