"""Where and how the monitor loop runs: its own CPUs, log lines written off its thread, and the
garbage collector's full passes kept short."""

from __future__ import annotations

import contextlib
import gc
import logging
import logging.handlers
import os
import queue
import time
from collections.abc import Iterator

log = logging.getLogger(__name__)


@contextlib.contextmanager
def logging_off_the_loop() -> Iterator[None]:
    """Inside the block, log records go through a queue to a thread that writes them: a log
    line (a level change, a robot command) then costs the monitor loop a few µs instead of a
    write to a terminal or journal at the very moment its cue is due. Flushed on exit."""
    root = logging.getLogger()
    handlers = list(root.handlers)
    if not handlers:
        yield
        return
    records: queue.SimpleQueue = queue.SimpleQueue()
    listener = logging.handlers.QueueListener(records, *handlers, respect_handler_level=True)
    enqueue = logging.handlers.QueueHandler(records)
    for handler in handlers:
        root.removeHandler(handler)
    root.addHandler(enqueue)
    listener.start()
    try:
        yield
    finally:
        root.removeHandler(enqueue)
        listener.stop()
        for handler in handlers:
            root.addHandler(handler)


@contextlib.contextmanager
def on_cpus(cpus: tuple[int, ...]) -> Iterator[None]:
    """Run every thread of this process on ``cpus`` (none: leave them) inside the block, and
    put them back where they were after it. Where that is not possible (CPUs absent, not
    permitted) a log line says so and the monitor runs where it is."""
    if not cpus:
        yield
        return
    threads = [int(t) for t in os.listdir(f"/proc/{os.getpid()}/task")]
    before = {}
    try:
        for tid in threads:
            before[tid] = os.sched_getaffinity(tid)
            os.sched_setaffinity(tid, set(cpus))
        log.info("monitor threads on CPU %s", ",".join(map(str, cpus)))
    except OSError as exc:
        log.warning("cannot run the monitor on CPU %s (%s): it runs on any CPU", list(cpus), exc)
    try:
        yield
    finally:
        for tid, mask in before.items():
            try:
                os.sched_setaffinity(tid, mask)
            except OSError:  # that thread has ended
                pass


@contextlib.contextmanager
def startup_heap_frozen() -> Iterator[None]:
    """Inside the block, what the process holds when it starts (the models, the libraries, the
    configuration: ~10^5 objects) is left out of the garbage collector's passes (``gc.freeze``,
    after one full collection), so a full pass scans only what the loop made since. A full pass
    over the whole heap stops every thread for 0.1-0.3 s on a loaded 2-core VM (measured in
    ``coboguider demo``'s process), longer than the stale limit: the samples it holds back would
    be stale, a STOP the worker did not cause. Objects are still freed by their reference counts;
    only cycles among the frozen ones wait for the exit, which unfreezes them."""
    started = time.perf_counter()
    gc.collect()
    gc.freeze()
    log.info(
        "%d objects left out of the garbage collector's passes (%.0f ms)",
        gc.get_freeze_count(),
        (time.perf_counter() - started) * 1e3,
    )
    try:
        yield
    finally:
        gc.unfreeze()
