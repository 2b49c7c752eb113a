"""``coboguider bench``: what the monitor and its paths cost, each against a baseline measured
in the same run (median and p99, and their ratios).

One module per measurement: :mod:`.step_cost` (the monitor's step), :mod:`.replay_throughput`,
:mod:`.loop_cost` (the live loop's CPU by piece), :mod:`.live_latency` and :mod:`.stop_time` (the emulated cell), :mod:`.mocap_signing` and
:mod:`.haptic_round_trip`, :mod:`.viewer_cost` (the live viewer); :mod:`.timing` times a call.
``coboguider bench --audit`` lives beside what it measures (:mod:`coboguider.tools.bench.audit`).
"""

from coboguider.tools.bench.live_latency import run_live_bench
from coboguider.tools.bench.replay_throughput import run_replay_bench, write_long_trace
from coboguider.tools.bench.step_cost import BENCH_TOOL, format_report, run_bench
from coboguider.tools.bench.stop_time import STOP_BENCH_MODES, run_stop_bench, sweep_program
from coboguider.tools.bench.timing import Timing, time_calls

__all__ = [
    "BENCH_TOOL",
    "STOP_BENCH_MODES",
    "Timing",
    "format_report",
    "run_bench",
    "run_live_bench",
    "run_replay_bench",
    "run_stop_bench",
    "sweep_program",
    "time_calls",
    "write_long_trace",
]
