"""``bench.loop_cost``: the live loop's pieces in the fleet scenario on a real socket: every
datagram of an answered challenge accepted, every part sample, robot sample and assessment
recorded, each piece timed once per iteration."""

from coboguider.tools.bench.live_fleet import ARM_PARTS, WORKERS
from coboguider.tools.bench.loop_cost import PIECES, WARM_UP, format_loop_cost, run_loop_cost


def test_every_iteration_times_each_piece_and_records_every_row():
    iterations = 60
    cost = run_loop_cost(iterations)
    assert set(cost.pieces) == {*PIECES, "total"} and all(s.n == iterations for s in cost.pieces.values())
    assert all(cost.means_s[piece] > 0.0 for piece in PIECES)
    assert abs(sum(cost.means_s[piece] for piece in PIECES) - cost.means_s["total"]) < 1e-9
    steps = WARM_UP + iterations
    # the first datagram of each bridge echoes no challenge yet (refused); every later one is accepted
    assert WORKERS * (steps - 2) <= cost.datagrams <= WORKERS * steps
    assert cost.rows == {"robot": steps, "body": len(ARM_PARTS) * cost.datagrams, "assessment": steps}
    assert cost.not_recorded == 0
    report = format_loop_cost(cost)
    assert all(f"  {piece}" in report for piece in (*PIECES, "total")) and "0 rows not recorded" in report
