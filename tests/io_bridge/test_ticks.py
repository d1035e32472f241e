"""The bridge's fixed-memory bookkeeping: timing percentiles against numpy's, the ring of
recent ticks, and the reference computed in blocks against the same reference computed for
the whole run at once."""

import math

import numpy as np
import pytest

from controller_service.trajectories import TRAJECTORY_1, arm_reference
from io_bridge.reference import REFERENCE_BLOCK, ReferenceBlocks
from io_bridge.run.ticks import RING, RecentTicks, StageClock, TimingStat
from plant_fmu.params import StewartParams


@pytest.mark.parametrize("scale", [20e-6, 300e-6, 5e-3])
def test_timing_percentiles_are_numpys_within_one_percent(scale):
    values = np.random.default_rng(1).lognormal(np.log(scale), 0.8, 50_000)
    stat = TimingStat()
    for v in [*values, math.nan, math.nan]:  # NaN: not known for a tick, not counted
        stat.add(float(v))
    assert stat.n == len(values) and stat.max == values.max()
    for q in (50, 99):
        assert stat.percentile(q) == pytest.approx(np.percentile(values, q), rel=0.01), q
    assert math.isnan(TimingStat().percentile(50))


def test_the_ring_remembers_the_last_ticks_only():
    ticks = RecentTicks()
    for seq in range(RING + 10):
        ticks.start(seq, published=float(seq))
    assert ticks.slot(5) is None  # overwritten by tick RING + 5
    i = ticks.slot(RING + 5)
    assert i is not None and ticks.published[i] == RING + 5 and not ticks.answered[i]
    assert ticks.slot(RING + 10) is None  # not begun yet


@pytest.mark.parametrize("block", [1, 7, REFERENCE_BLOCK, 1000])
def test_the_reference_in_blocks_is_the_whole_runs(block):
    p = StewartParams.defaults()
    times = np.arange(2500) * 1e-3
    whole = (*TRAJECTORY_1.pose(times), *TRAJECTORY_1.legs(times, p))
    blocks = ReferenceBlocks(lambda t: (*TRAJECTORY_1.pose(t), *TRAJECTORY_1.legs(t, p)), 1e-3, block)
    for seq in (0, 1, 999, 1000, 1001, 2499):
        for got, want in zip(blocks.row(seq), whole):
            np.testing.assert_allclose(got, want[seq], rtol=0, atol=1e-15)
    arm = {"kind": "arm_quintic", "start": [0.0, 0.0], "target": [1.0, 1.0], "move_time": 2.0}
    arm_blocks = ReferenceBlocks(lambda t: arm_reference(arm, t), 1e-3, block)
    for seq, row in zip((0, 1500, 2499), zip(*(a[[0, 1500, 2499]] for a in arm_reference(arm, times)))):
        for got, want in zip(arm_blocks.row(seq), row):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)


def test_a_prepared_block_leaves_the_row_nothing_to_compute():
    """The bridge prepares the next tick's block after a tick's command; its sensors then only
    take the row (one compute per block, none in row())."""
    calls = []
    blocks = ReferenceBlocks(lambda t: calls.append(t.copy()) or (t * 2.0,), 1e-3, 200)
    for seq in range(450):
        blocks.prepare(seq + 1)
        before = len(calls)
        assert blocks.row(seq + 1)[0] == (seq + 1) * 2e-3
        assert len(calls) == before
    assert [c[0] for c in calls] == [0.0, 0.2, 0.4] and all(len(c) == 200 for c in calls)


def test_values_read_before_their_block_is_binned_count_once():
    """add() keeps values and bins them BLOCK at a time; a read in between bins what is kept,
    once: the counts, n and max then are those of binning every value at once."""
    values = np.random.default_rng(2).lognormal(np.log(50e-6), 0.5, TimingStat.BLOCK + 40)
    values[[3, 100]] = math.nan
    stat, whole = TimingStat(), TimingStat()
    whole.add_many(values)
    for k, v in enumerate(values):
        stat.add(float(v))
        if k in (5, TimingStat.BLOCK - 1, TimingStat.BLOCK + 7):
            assert stat.n == k + 1 - np.isnan(values[:k + 1]).sum() == stat.counts.sum()
            assert stat.max == np.nanmax(values[:k + 1])
    assert np.array_equal(stat.counts, whole.counts) and stat.n == whole.n == len(values) - 2
    assert stat.percentiles() == whole.percentiles()


def test_stage_clock_times_each_stage_and_the_work_outside_the_wait():
    clock = StageClock(("a", "wait", "b"), wait="wait")
    for k in range(StageClock.BLOCK + 10):  # one fold on the way, one at the end
        clock.begin(k * 1.0)
        clock.stamp(k + 1e-4)  # a: 100 us
        clock.stamp(k + 1e-4 + 5e-4)  # wait: 500 us
        clock.stamp(k + 1e-4 + 5e-4 + 2e-5)  # b: 20 us
        clock.end()
    clock.fold()
    stats = clock.stats
    assert stats["a"].n == stats["work"].n == StageClock.BLOCK + 10
    for name, expected in (("a", 1e-4), ("wait", 5e-4), ("b", 2e-5), ("work", 1.2e-4)):
        assert abs(stats[name].percentile(50) / expected - 1) < 0.01, name
