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
