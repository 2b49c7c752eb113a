"""``bench.step_cost`` (``coboguider bench``): every variant timed on the same samples, and the
table's ratios computed from the timings."""

from coboguider.bench.step_cost import format_report, run_bench
from coboguider.bench.timing import Timing

VARIANTS = ["TCP-only step (paper)", "whole-arm step, 1 body", "whole-arm step, 4 bodies", "pin.computeDistances only"]


def test_each_variant_is_timed():
    timings = run_bench(n=30, seed=1)
    assert [t.name for t in timings][:4] == VARIANTS
    assert all(0.0 < t.median_us <= t.p99_us for t in timings)


def test_report_states_the_ratios_of_its_timings():
    timings = [Timing(VARIANTS[0], 5.0, 9.0), Timing(VARIANTS[1], 20.0, 60.0), Timing(VARIANTS[2], 50.0, 90.0),
               Timing(VARIANTS[3], 8.0, 10.0)]
    report = format_report(timings).splitlines()
    assert report[1].split() == ["TCP-only", "step", "(paper)", "5.00", "9.00"]
    assert "whole-arm / TCP-only (median):             4.00x" in report
    assert "whole-arm / bare computeDistances:         2.50x" in report
    assert "4 bodies / 1 body (target <= 3x):           2.50x" in report
    assert report[-1] == "whole-arm step targets: median <= 25 µs (20.0), p99 <= 80 µs (60.0)"
    assert not any("pybullet" in line for line in report)
