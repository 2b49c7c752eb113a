"""How the monitor loop runs (coboguider.live.scheduling): the start-up heap left out of the
garbage collector's passes, and log lines written off the loop's thread."""

from __future__ import annotations

import gc
import logging

from coboguider.live.scheduling import logging_off_the_loop, startup_heap_frozen


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_the_startup_heap_is_left_out_of_full_passes_and_new_cycles_are_still_collected():
    held = [_Cycle() for _ in range(1000)]  # alive at the start: frozen
    gc.collect()
    assert gc.get_freeze_count() == 0
    with startup_heap_frozen():
        frozen = gc.get_freeze_count()
        assert frozen >= len(held)
        assert len(gc.get_objects()) < frozen  # a full pass looks only at what came after
        for _ in range(100):
            _Cycle()  # garbage made by the loop: a cycle, freed only by the collector
        assert gc.collect() >= 100
    assert gc.get_freeze_count() == 0  # the exit unfreezes: cycles among them can be freed again
    del held
    assert gc.collect() >= 1000


def test_log_lines_inside_the_block_reach_the_handlers_by_the_exit(caplog):
    with caplog.at_level(logging.INFO, logger="coboguider.test"), logging_off_the_loop():
        logging.getLogger("coboguider.test").info("from the loop")
    assert "from the loop" in caplog.text
