"""The bridge's gate for controller commands (docs/reference/wire-protocol.md#refused):
malformed or non-finite commands are rejected, out-of-range ones clamped to the DAC's range,
and neither ever raises, so the bridge runs on with its last good command."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from controller_service.protocol.messages import KINDS, ArmCommand, StewartCommand, parse

DAC_LIMIT = 10.0  # V, the range of the MicroLabBox's analog outputs
Status = Literal["ok", "clamped", "rejected"]


@dataclass(frozen=True)
class CommandResult:
    """Outcome of :func:`decode_command`.

    ``command``: the message to apply (values clamped into +-limit), None when rejected.
    ``status``: "ok", "clamped" or "rejected"; ``reason``: empty when ok.
    ``values``: the voltages to apply as a float64 array (None when rejected).
    ``raw``: the message as parsed, before clamping (None when it did not parse).
    """

    command: StewartCommand | ArmCommand | None
    status: Status
    reason: str = ""
    values: np.ndarray | None = None
    raw: StewartCommand | ArmCommand | None = None

    @property
    def ok(self) -> bool:
        return self.status != "rejected"

    @property
    def seq(self) -> int | None:
        return None if self.raw is None else self.raw.seq


def decode_command(payload: bytes | bytearray | memoryview, kind: str, n_channels: int,
                   limit: float = DAC_LIMIT) -> CommandResult:
    """Parse and check a controller command of plant ``kind`` with ``n_channels`` voltages.

    Rejected (command None): the payload does not parse, is another schema, has a number of
    voltages other than ``n_channels``, or a NaN/inf voltage.  Clamped: finite voltages
    beyond +-``limit`` are set to +-``limit`` (1e9 V -> 10 V) and flagged.
    """
    _, cls, field = KINDS[kind]
    raw, why = parse(cls, payload)
    if why:
        return CommandResult(None, "rejected", why, raw=raw)
    vals = getattr(raw, field)[:]  # a list: slicing copies 3x faster than list()
    if len(vals) != n_channels:
        return CommandResult(None, "rejected", f"{field} has {len(vals)} channels, "
                             f"expected {n_channels}", raw=raw)
    if math.isfinite(sum(vals)) and -limit <= min(vals) and max(vals) <= limit:  # finite (the sum), in range
        return CommandResult(raw, "ok", "", np.array(vals, dtype=np.float64), raw)
    bad = [i for i, v in enumerate(vals) if not math.isfinite(v)]
    if bad:
        return CommandResult(None, "rejected", "non-finite " + ", ".join(
            f"{field}[{i}]={vals[i]!r}" for i in bad), raw=raw)
    # not empty: finite volts within +-limit would have passed the check above
    over = [i for i, v in enumerate(vals) if v > limit or v < -limit]
    reason = "clamped to +-%g V: " % limit + ", ".join(f"{field}[{i}]={vals[i]!r}" for i in over)
    for i in over:
        vals[i] = limit if vals[i] > 0 else -limit
    cmd = cls()
    cmd.CopyFrom(raw)
    del getattr(cmd, field)[:]
    getattr(cmd, field).extend(vals)
    return CommandResult(cmd, "clamped", reason, np.array(vals, dtype=np.float64), raw)
