"""Controllers that misbehave on purpose, for the runtime's fault tests.  Each runs in its
own real process (named as ``fault_controllers:Class``, with tests/ on PYTHONPATH)."""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from controller_service.controllers.base import Command
from controller_service.controllers.stewart_pi import StewartPI

FAULT_TIME = 0.5  # s of simulated time at which the fault starts


class DiesAtStart(StewartPI):
    """The PI controller, whose process exits before it says hello (reset runs in it only)."""

    def reset(self):
        os._exit(3)


class DiesMidRun(StewartPI):
    """The PI controller, whose process exits abruptly at FAULT_TIME."""

    def step(self, m):
        if m.time >= FAULT_TIME:
            os._exit(3)
        return super().step(m)


class StallsMidRun(StewartPI):
    """The PI controller, which stops answering (hangs) at FAULT_TIME."""

    def step(self, m):
        if m.time >= FAULT_TIME:
            time.sleep(3600)
        return super().step(m)


class SendsOnlyBadValues(StewartPI):
    """The PI controller, which from FAULT_TIME on answers every tick with NaN volts."""

    def step(self, m):
        good = super().step(m)
        return Command(np.full(6, np.nan)) if m.time >= FAULT_TIME else good


class SendsBadValues(StewartPI):
    """The PI controller, but every 50th tick sends a bad command in turn: NaN, inf,
    1e9 V, and the wrong number of channels."""

    BAD = (np.full(6, np.nan), np.full(6, np.inf), np.full(6, 1e9), np.zeros(5))

    def step(self, m):
        good = super().step(m)
        if m.seq % 50 == 49:
            return Command(self.BAD[(m.seq // 50) % len(self.BAD)])
        return good


class KillsItsRun(StewartPI):
    """The PI controller, which at FAULT_TIME kills the process running its bridge (its
    parent; in a campaign, the Ray worker) with SIGKILL, then exits."""

    def step(self, m):
        if m.time >= FAULT_TIME:
            os.kill(os.getppid(), signal.SIGKILL)
            os._exit(3)
        return super().step(m)
