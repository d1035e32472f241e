"""``hil bench log``'s account of where a log's bytes go (``bytes_per_tick``), checked against
what compression can and cannot do: uniform random doubles keep at least their 52 random
mantissa bits, a constant compresses to nearly nothing, and a topic's records take at least
what their noisiest field takes."""

import numpy as np

from controller_service.protocol import messages
from io_bridge.bench.log import bytes_per_tick
from io_bridge.log import log_pb2
from io_bridge.log.writer import RunLogWriter

TICKS = 3000


def test_bytes_per_tick_counts_noise_as_noise_and_constants_as_nothing(tmp_path):
    rng = np.random.default_rng(5)
    path = tmp_path / "synthetic.mcap"
    writer = RunLogWriter(path)
    for k in range(TICKS):
        t_ns = k * 1_000_000
        writer.write("/sensors", messages.StewartSensors(seq=k, time=k * 1e-3, leg_length=rng.random(6).tolist(),
                                                         p1=[1e6] * 6), t_ns)
        writer.write("/truth", log_pb2.StewartTruth(seq=k, time=k * 1e-3, pose=rng.random(6).tolist(),
                                                    pose_rate=[0.25] * 6), t_ns)
    writer.close()
    size = bytes_per_tick(path)
    print({k: round(v, 1) for k, v in size.items()})
    for field in ("/truth.pose", "/sensors.leg_length"):  # 6 doubles in [0, 1): 52 random bits each
        assert 6 * 52 / 8 <= size[field] <= 2 + 6 * 8 + 1, field  # at most the field's 50 bytes raw
    for field in ("/truth.pose_rate", "/truth.end_stop", "/sensors.p1", "/sensors.leg_velocity"):
        assert size[field] < 1.0, field  # the same six doubles every tick, or nothing
    assert size["/truth"] >= size["/truth.pose"] and size["/sensors"] >= size["/sensors.leg_length"]
    assert size["/truth"] < size["/truth.pose"] + 8.0  # seq, time and the constants add little
