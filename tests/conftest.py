"""Fixtures shared by several test modules (defined next to their helpers)."""

from bracelets import bracelet, firmware_host  # noqa: F401 (the haptic tests' device fixtures)
