"""StewartCommand's optional estimates (wire.proto field 9): built from a dict, through the
bridge's command gate unchanged (also when the voltages are clamped), absent when not sent."""

from __future__ import annotations

import numpy as np
import pytest

from controller_service.protocol import messages as wire
from controller_service.protocol.measurement import StewartMeasurement, to_sensors
from io_bridge.run.commands import decode_command


def test_estimates_pass_the_command_gate():
    estimates = {"leg_velocity": np.linspace(-0.05, 0.05, 6), "payload_mass": 0.0}
    for volts, status in (([1.0] * 6, "ok"), ([12.0] + [1.0] * 5, "clamped")):
        payload = wire.encode(wire.command("stewart", 3, volts, estimates=estimates))
        result = decode_command(payload, "stewart", 6)
        assert result.status == status
        got = wire.estimates_of(result.command)
        assert list(got.leg_velocity) == estimates["leg_velocity"].tolist()
        assert got.HasField("payload_mass") and got.payload_mass == 0.0  # a real 0 kg, not "unset"
        assert len(got.leg_length) == 0


def test_no_estimates_unless_sent():
    plain = decode_command(wire.encode(wire.command("stewart", 3, [0.0] * 6)), "stewart", 6)
    assert wire.estimates_of(plain.command) is None
    arm = decode_command(wire.encode(wire.command("arm", 3, [0.0] * 2)), "arm", 2)
    assert wire.estimates_of(arm.command) is None
    with pytest.raises(ValueError, match="arm"):
        wire.command("arm", 3, [0.0] * 2, estimates={"payload_mass": 1.0})


def test_a_sensors_payload_still_does_not_parse_as_a_command():
    """Field 9 leaves 5..8 free: StewartSensors' packed arrays there keep clashing with the
    command's field 3 (flags), which is how the gate tells the schemas apart."""
    z = [0.0] * 6
    sensors = wire.encode(to_sensors(StewartMeasurement(1, 0.001, [0.6] * 6, z, [1e6] * 6, [2e6] * 6, z, z, z, z, z, z,
                                                        [1.0] * 18)))
    result = decode_command(sensors, "stewart", 6)
    assert result.status == "rejected" and "not a hil.v1.StewartCommand" in result.reason
