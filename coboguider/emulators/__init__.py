"""Protocol-level emulators of the cell hardware, for tests and the demo (run as separate processes)."""
