"""Where and how the monitor loop runs: its own CPUs, its helper threads ahead of it, log lines
written off its thread, and the garbage collector's full passes kept short."""

from __future__ import annotations

import contextlib
import gc
import logging
import logging.handlers
import os
import queue
import threading
import time
from collections.abc import Iterator

from coboguider.core.processes import RT_PRIORITY_MAX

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


@contextlib.contextmanager
def helpers_first() -> Iterator[None]:
    """Inside the block, when the calling thread (the monitor loop) runs at real-time priority
    ``p`` (SCHED_FIFO), every other thread of this process runs at ``p + 1`` (the loop at
    ``p - 1`` instead when ``p`` is the highest); after it, each thread gets its own back.

    The other threads (the robot link's receiver, each bracelet's port thread, the robot
    reactions, the log writer) wake up for a little work and sleep again, while the loop at 6000
    datagrams/s hardly ever blocks. At one priority, SCHED_FIFO threads never preempt each
    other (``man 7 sched``: a SCHED_FIFO thread runs until it blocks, yields or a thread of
    higher priority is ready), so on the loop's own CPU they waited for it to block: measured
    (``bench --live``, monitor on CPU 1 at real-time priority) 100-170 ms at p99 between a wake-up
    and running, robot samples aged past the stale limit (STOP) and the bracelet's heartbeats came
    late enough for its watchdog to fire. One priority above the loop each runs when it wakes;
    the interpreter's lock comes to it within ``sys.getswitchinterval()`` and goes back when it
    sleeps. Under normal scheduling nothing changes. Threads started inside the block inherit
    their creator's priority."""
    if os.sched_getscheduler(0) != os.SCHED_FIFO:
        yield
        return
    loop_tid, priority = threading.get_native_id(), os.sched_getparam(0).sched_priority
    before: dict[int, tuple[int, os.sched_param]] = {}
    for tid in map(int, os.listdir("/proc/self/task")):
        try:
            before[tid] = os.sched_getscheduler(tid), os.sched_getparam(tid)
            if tid != loop_tid:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(min(priority + 1, RT_PRIORITY_MAX)))
        except ProcessLookupError:  # that thread has ended
            before.pop(tid, None)
    if priority == RT_PRIORITY_MAX:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority - 1))
    try:
        yield
    finally:
        for tid, (policy, param) in before.items():
            try:
                os.sched_setscheduler(tid, policy, param)
            except ProcessLookupError:
                pass
