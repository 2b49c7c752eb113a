"""Small helpers shared by the tests."""

import time


def wait_for(predicate, timeout_s: float, poll_s: float = 0.001) -> bool:
    """Poll ``predicate`` until it holds or ``timeout_s`` passes; its final value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def _shared_folder():
    """``shared/`` beside the repository (as CI lays it), else the session's /work/shared."""
    from pathlib import Path

    for candidate in (Path(__file__).resolve().parents[2] / "shared", Path("/work/shared")):
        if candidate.is_dir():
            return candidate
    return Path(__file__).resolve().parents[2] / "shared"


REAL_TRACE = _shared_folder() / "data" / "ur3e_real" / "trayectoria_011_result.csv"
"""The real UR3e joint trace of shared/data (see its README)."""
