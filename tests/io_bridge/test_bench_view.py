"""``hil bench view``'s last table: what the view's frames cost the log's writer thread, a short
lockstep run's records written again with no tap, with frames nobody watches and with frames a
subscriber on another session watches over loopback."""

from __future__ import annotations

from io_bridge.bench.view import TAPS, writer_cost


def test_the_writer_cost_is_timed_for_every_tap():
    cost = writer_cost(duration=0.3, rounds=2)
    print(cost)
    assert list(cost) == list(TAPS)
    for label, values in cost.items():  # us of the writer's wall time per tick of 300 ticks
        assert len(values) == 2 and all(0.0 < v < 20_000.0 for v in values), label
