"""The computed-torque controller with a corrupted leg sensor, for tests/test_ct.py.  It runs
in its own real process (named as ``ct_faults:CorruptsOneLeg``, with tests/ on PYTHONPATH)."""

from __future__ import annotations

import dataclasses

import numpy as np

from controller_service.controllers.stewart_ct import StewartCT

UNREACHABLE_TICKS = range(1000, 1020)  # leg 3 reads 5 m: no pose has it (the legs span < 2.5 m)
NAN_TICKS = range(1500, 1505)  # leg 3 reads NaN


class CorruptsOneLeg(StewartCT):
    """stewart-ct, unchanged, fed a corrupted reading of leg 3 at some ticks."""

    def step(self, m):
        if m.seq in UNREACHABLE_TICKS or m.seq in NAN_TICKS:
            legs = np.array(m.leg_length, dtype=float)
            legs[2] = 5.0 if m.seq in UNREACHABLE_TICKS else np.nan
            m = dataclasses.replace(m, leg_length=legs)
        return super().step(m)
