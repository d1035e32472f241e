"""The bridge's fixed-memory bookkeeping: timing percentiles against numpy's, the ring of
recent ticks, and the reference computed in blocks against the same reference computed for
the whole run at once."""

import math

import numpy as np
import pytest

from controller_service.trajectories import TRAJECTORY_1, arm_reference
from io_bridge.run.rig import ReferenceBlocks
from io_bridge.run.ticks import RING, RecentTicks, TimingStat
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


@pytest.mark.parametrize("block", [1, 7, 1000])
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
