"""Real-time scheduling of the monitor's process (``coboguider.core.processes.realtime``, and its
loop's helper threads ahead of it: ``coboguider.live.scheduling.helpers_first``), on the real kernel."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading

import pytest

from coboguider.config import CellConfig, ConfigError, LiveConfig, validate
from coboguider.core.processes import RT_PRIORITY_MAX, realtime
from coboguider.live.scheduling import helpers_first


def _may_run_realtime() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


needs_cap_sys_nice = pytest.mark.skipif(not _may_run_realtime(), reason="needs CAP_SYS_NICE (root)")


def _policies(pid_or_tids) -> set[tuple[int, int]]:
    return {(os.sched_getscheduler(t), os.sched_getparam(t).sched_priority) for t in pid_or_tids}


def _threads() -> list[int]:
    return [int(t) for t in os.listdir("/proc/self/task")]


@needs_cap_sys_nice
def test_every_thread_and_every_child_runs_real_time_inside_the_block_and_normal_after():
    before = _policies(_threads())
    assert before == {(os.SCHED_OTHER, 0)}
    release = threading.Event()
    early = threading.Thread(target=release.wait)  # a thread that was there before the block
    late = threading.Thread(target=release.wait)  # one started inside inherits it
    early.start()
    try:
        with realtime(17) as applied:
            assert applied
            late.start()
            child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
            try:
                assert _policies(_threads()) == {(os.SCHED_FIFO, 17)}
                assert _policies([child.pid]) == {(os.SCHED_FIFO, 17)}
            finally:
                child.communicate(b"")
        assert _policies(_threads()) == before  # the late thread too
    finally:
        release.set()
        early.join()
        if late.ident is not None:
            late.join()


@needs_cap_sys_nice
@pytest.mark.parametrize("priority", [20, RT_PRIORITY_MAX])
def test_the_loops_helper_threads_run_one_priority_above_it_inside_the_block(priority):
    """A helper that wakes up preempts the loop (SCHED_FIFO threads of one priority never preempt
    each other); at the highest priority the loop steps one down instead. A thread that is not
    named (a viewer's, the caller's own work) never gets above the loop. Afterwards every thread
    has its own scheduling back, a helper that was at normal priority too."""
    release = threading.Event()
    helper, normal, bystander = (threading.Thread(target=release.wait) for _ in range(3))
    try:
        with realtime(priority):
            for thread in (helper, normal, bystander):
                thread.start()
            os.sched_setscheduler(normal.native_id, os.SCHED_OTHER, os.sched_param(0))
            loop = threading.get_native_id()
            with helpers_first([helper, normal]):
                above = (priority + 1, priority) if priority < RT_PRIORITY_MAX else (priority, priority - 1)
                assert _policies([helper.native_id, normal.native_id]) == {(os.SCHED_FIFO, above[0])}
                assert _policies([loop, bystander.native_id]) == {(os.SCHED_FIFO, above[1])}
            assert _policies([loop, helper.native_id, bystander.native_id]) == {(os.SCHED_FIFO, priority)}
            assert _policies([normal.native_id]) == {(os.SCHED_OTHER, 0)}
    finally:
        release.set()
        for thread in (helper, normal, bystander):
            if thread.ident is not None:
                thread.join()


def test_helpers_first_under_normal_scheduling_changes_nothing():
    release = threading.Event()
    helper = threading.Thread(target=release.wait)
    helper.start()
    try:
        before = _policies(_threads())
        with helpers_first([helper]):
            assert _policies(_threads()) == before == {(os.SCHED_OTHER, 0)}
    finally:
        release.set()
        helper.join()


def test_zero_leaves_the_scheduling_alone():
    before = _policies(_threads())
    with realtime(0) as applied:
        assert not applied and _policies(_threads()) == before


@needs_cap_sys_nice  # root with the capability, to drop it
@pytest.mark.skipif(shutil.which("capsh") is None, reason="needs capsh (libcap2-bin)")
def test_without_the_capability_it_warns_and_runs_at_normal_priority():
    """As a user without CAP_SYS_NICE (root with the capability dropped): a warning, not a crash."""
    script = (
        "import logging, os; logging.basicConfig(level=logging.INFO)\n"
        "from coboguider.core.processes import realtime\n"
        "with realtime(20) as applied: print(applied, os.sched_getscheduler(0) == os.SCHED_OTHER)\n"
    )
    out = subprocess.run(
        ["capsh", "--drop=cap_sys_nice", "--", "-c", f'exec "{sys.executable}" -c "$0"', script],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]
    assert "cannot run at real-time priority 20 (Operation not permitted)" in out.stderr


def test_a_polling_loop_may_not_run_real_time():
    """A thread that never sleeps is stalled by the kernel's real-time throttling (50 ms of every
    second): the configuration refuses the combination, and a priority out of range."""
    with pytest.raises(ConfigError, match="busy_poll: not with live.rt_priority"):
        validate(CellConfig(live=LiveConfig(cpus=(0,), busy_poll=True, rt_priority=20)))
    validate(CellConfig(live=LiveConfig(cpus=(0,), busy_poll=True, rt_priority=0)))
    for bad in (-1, 100):
        with pytest.raises(ConfigError, match=r"live.rt_priority: must be in \[0, 99\]"):
            validate(CellConfig(live=LiveConfig(rt_priority=bad)))
