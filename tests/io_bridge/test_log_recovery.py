"""Every value a controller saw comes back exactly from the run log, although the log's
/sensors records leave out the reference (readers recompute it, io_bridge.reference.reference_blocks).

The sensors payloads are captured where the bridge publishes them, on the in-process link: the
bridge puts the same bytes whatever the link (zenoh in every other run test)."""

from __future__ import annotations

import json

import pytest
from testkit import CONFIGS

from controller_service.protocol import messages
from io_bridge.run.inprocess import InProcessController, InProcessSession
from io_bridge.log.reader import read_run_log
from io_bridge.log.rundata import sensors_as_sent
from io_bridge.run.launch import run


class _Recording(InProcessSession):
    """The in-process link, keeping every sensors payload the bridge publishes."""

    def __init__(self):
        super().__init__()
        self.sensors: list[bytes] = []

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        if key.endswith("/sensors"):
            self.sensors.append(bytes(payload))
        super().put(key, payload, attachment)


class _RecordingController(InProcessController):
    def start(self, config, rig, run_id):
        real = super().start(config, rig, run_id)
        self.session = _Recording()
        self.session._subscribers = real._subscribers  # the node subscribed on the link it was given
        return self.session


@pytest.mark.parametrize("config", ["stewart_pi_traj1_microlabbox", "stewart_ct_traj1_ideal", "arm_pd_step"])
def test_the_log_gives_back_every_sensors_message_the_controller_got(tmp_path, config):
    controller = _RecordingController()
    result = run(CONFIGS / f"{config}.toml", ["run.duration=1.2", f"run.log_dir={json.dumps(str(tmp_path))}"],
                 quiet=True, out=None, controller=controller)
    assert result.ok and len(controller.session.sensors) == result.ticks == 1200
    raw = read_run_log(result.log, topics=["/sensors"]).topics["/sensors"]
    assert not any(m.HasField("reference") for m in raw)  # the log does not carry it ...
    got = sensors_as_sent(result.log)
    assert len(got) == 1200
    kind = "arm" if config.startswith("arm") else "stewart"
    for payload, logged in zip(controller.session.sensors, got):  # ... and gives it back bit for bit
        sent = messages.decode_sensors(payload, kind)
        assert sent.reference.ListFields()  # the reference went over the wire
        assert logged.SerializeToString(deterministic=True) == sent.SerializeToString(deterministic=True)
