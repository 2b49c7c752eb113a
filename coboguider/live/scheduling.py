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
from collections.abc import Iterable, Iterator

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


def threads_since(before: Iterable[threading.Thread]) -> list[threading.Thread]:
    """The threads of this process alive now that are not in ``before`` (a
    ``threading.enumerate()`` taken earlier): those started since."""
    earlier = set(before)
    return [t for t in threading.enumerate() if t not in earlier]


@contextlib.contextmanager
def helpers_first(helpers: Iterable[threading.Thread]) -> Iterator[None]:
    """Inside the block, when the calling thread (the monitor loop) runs at real-time priority
    ``p`` (SCHED_FIFO), the ``helpers`` (the cell's own threads) run at ``p + 1``; at the highest
    ``p`` they stay there and the loop, with every other thread of the process at ``p``, steps
    one down instead. After it, each thread gets its own back.

    The helpers (the robot link's receiver, each bracelet's port thread, the robot reactions,
    the log writer) wake up for a little work and sleep again, while the loop at 6000
    datagrams/s hardly ever blocks. At one priority, SCHED_FIFO threads never preempt each
    other (``man 7 sched``: a SCHED_FIFO thread runs until it blocks, yields or a thread of
    higher priority is ready), so on the loop's own CPU they waited for it to block: measured
    (``bench --live``, monitor on CPU 1 at real-time priority) 100-170 ms at p99 between a wake-up
    and running, robot samples aged past the stale limit (STOP) and the bracelet's heartbeats came
    late enough for its watchdog to fire. One priority above the loop each runs when it wakes;
    the interpreter's lock comes to it within ``sys.getswitchinterval()`` and goes back when it
    sleeps.

    Only the named threads: any other thread of the process (a viewer's copier, work of the
    program that opened the cell) keeps the loop's priority or below, because a thread above
    the loop that computes holds the loop's CPU for as long as it computes. Threads started
    inside the block inherit their creator's priority (the loop's, for one the loop starts).
    Under normal scheduling nothing changes."""
    if os.sched_getscheduler(0) != os.SCHED_FIFO:
        yield
        return
    loop_tid, priority = threading.get_native_id(), os.sched_getparam(0).sched_priority
    named = {t.native_id for t in helpers if t.is_alive() and t.native_id is not None} - {loop_tid}
    loop_level = priority if priority < RT_PRIORITY_MAX else priority - 1
    before: dict[int, tuple[int, os.sched_param]] = {}
    for tid in map(int, os.listdir("/proc/self/task")):
        try:
            policy, param = os.sched_getscheduler(tid), os.sched_getparam(tid)
            if tid in named:
                level = min(priority + 1, RT_PRIORITY_MAX)
            elif policy == os.SCHED_FIFO and param.sched_priority == priority and loop_level != priority:
                level = loop_level  # the loop, and the others that share its priority
            else:
                continue
            before[tid] = policy, param
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(level))
        except ProcessLookupError:  # that thread has ended
            before.pop(tid, None)
    try:
        yield
    finally:
        for tid, (policy, param) in before.items():
            try:
                os.sched_setscheduler(tid, policy, param)
            except ProcessLookupError:
                pass
