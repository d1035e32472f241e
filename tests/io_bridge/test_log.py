"""Run log: write, read back, truncated and killed files, Foxglove helpers, determinism."""

import contextlib
import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from testkit import ROOT
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_protobuf.decoder import DecoderFactory

from controller_service.protocol import messages as wire
from controller_service.protocol.measurement import StewartMeasurement, to_sensors
from io_bridge.log import log_pb2
from io_bridge.log import writer as writer_module
from io_bridge.log.writer import RunLogWriter
from io_bridge.log.reader import read_run_log
from io_bridge.log.scene import (force_colors, frame_transform, legs_scene_update,
                                pose_quaternion)

N_TICKS = 300
CONFIG = b'[run]\nplant = "stewart"\nmode = "lockstep"\n'


def _pose(k):
    t = k * 1e-3
    return [0.01 * math.sin(t), 0.02 * math.cos(t), 1.1 + 0.01 * t,
            0.1 * math.sin(3 * t), -0.2 * math.cos(2 * t), 0.3 * math.sin(t)]


def _tick_messages(k):
    """Deterministic messages of tick k: (topic, message) pairs."""
    rng = np.random.default_rng(k)
    r = lambda n=6: rng.normal(size=n).tolist()
    t = k * 1e-3
    out = [
        ("hil/sensors", to_sensors(StewartMeasurement(k, t, r(), r(), r(), r(), _pose(k), [], [], r(), [], [],
                                                      rng.normal(size=18).astype(np.float32).tolist()))),
        ("hil/command", wire.command("stewart", k, r(), 0, 1e-5 * (k % 7))),
        ("hil/truth", log_pb2.StewartTruth(
            seq=k, time=t, pose=_pose(k), pose_rate=r(), leg_length=r(), leg_velocity=r(),
            p1=r(), p2=r(), hydraulic_force=r(), friction_force=r(), end_stop=[0.0] * 6,
            valve_voltage=r())),
        ("hil/timing", log_pb2.TickTiming(seq=k, wall_time=t, step_duration=2e-5,
                                          tick_jitter=0.0, latency=math.nan if k == 0 else 1e-4,
                                          late=(k % 50 == 0), controller_compute=1e-5)),
    ]
    if k % 100 == 17:
        out.append(("hil/events", log_pb2.RunEvent(time=t, kind="end_stop", detail=f"leg {k % 6}",
                                                    seq=k)))
    return out


def _write_log(path, chunk_size=16 * 1024, n=N_TICKS, status="completed", wall="x", batches=False):
    """A log of ``n`` ticks; ``batches``: each tick's records handed over as one batch (as the
    bridge does), its second half in a nested one."""
    written = {}
    w = RunLogWriter(path, chunk_size=chunk_size)
    w.write_metadata("config", {"plant": "stewart", "wall_start": wall})
    for k in range(n):
        tns = k * 1_000_000
        with w.batch() if batches else contextlib.nullcontext():
            for topic, msg in _tick_messages(k):
                w.write(topic, msg, tns)
                written.setdefault(topic, []).append(msg)
            with w.batch() if batches else contextlib.nullcontext():
                for topic, msg, _ in _tick_records(k)[-2:]:  # the scene: /tf, /scene
                    w.write(topic, msg, tns)
                    written.setdefault(topic, []).append(msg)
    w.write_metadata("software", {"version": "0.1.0"})
    if status is not None:
        w.close(status, ticks=n)
    return written


def _same(decoded, original):
    return decoded.SerializeToString(deterministic=True) == original.SerializeToString(deterministic=True)


def test_write_and_read_back(tmp_path):
    path = tmp_path / "run.mcap"
    written = _write_log(path)
    log = read_run_log(path)
    assert log.complete and log.has_footer and not log.truncated and log.error is None
    assert log.status == "completed"
    assert log.metadata["run_status"] == {"status": "completed", "ticks": str(N_TICKS)}
    assert log.metadata["config"] == {"plant": "stewart", "wall_start": "x"}
    assert log.metadata["software"] == {"version": "0.1.0"}
    assert set(log.topics) == set(written)
    assert log.schemas["/tf"] == "foxglove.FrameTransform"
    assert log.schemas["/scene"] == "foxglove.SceneUpdate"
    assert log.schemas["hil/sensors"] == "hil.v1.StewartSensors"
    for topic, msgs in written.items():
        got = log.topics[topic]
        assert len(got) == len(msgs), topic
        assert all(_same(g, m) for g, m in zip(got, msgs)), topic
        assert np.all(np.diff(log.log_times[topic]) >= 0)
    np.testing.assert_array_equal(log.log_times["hil/sensors"], np.arange(N_TICKS) * 1_000_000)

    arr = log.arrays("hil/truth", ["seq", "time", "pose", "valve_voltage"])
    assert arr["pose"].shape == (N_TICKS, 6) and arr["valve_voltage"].shape == (N_TICKS, 6)
    np.testing.assert_array_equal(arr["seq"], np.arange(N_TICKS))
    np.testing.assert_allclose(arr["pose"], [_pose(k) for k in range(N_TICKS)])
    ref = log.arrays("hil/sensors", "reference.pose")
    np.testing.assert_allclose(ref, [_pose(k) for k in range(N_TICKS)])
    assert log.arrays("hil/sensors", "raw_volts").shape == (N_TICKS, 18)
    timing = log.arrays("hil/timing", ["late", "latency"])
    assert timing["late"].dtype == np.bool_ and timing["late"].sum() == 6
    assert math.isnan(timing["latency"][0])
    with pytest.raises(KeyError):
        log.arrays("hil/truth", "nope")
    with pytest.raises(KeyError):
        log.arrays("/nope", "seq")

    only = read_run_log(path, topics=["hil/command"])
    assert set(only.topics) == {"hil/command"} and len(only.topics["hil/command"]) == N_TICKS


def test_self_describing_with_the_mcap_library_alone(tmp_path):
    path = tmp_path / "run.mcap"
    _write_log(path, n=20)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == 20 * 6 + 1
        assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
        tfs = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/tf"])]
    assert len(tfs) == 20 and tfs[3].child_frame_id == "top" and tfs[3].parent_frame_id == "base"


def _chunks(data):
    """(start, end, n_messages, first message log_time) of every chunk, from the index."""
    with io.BytesIO(data) as f:
        summary = make_reader(f).get_summary()
    out = []
    for ci in summary.chunk_indexes:
        rec = next(StreamReader(io.BytesIO(data[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length]),
                                skip_magic=True, emit_chunks=True).records)
        assert isinstance(rec, Chunk)
        n = sum(isinstance(r, Message) for r in breakup_chunk(rec))
        out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, n))
    return out


@pytest.mark.parametrize("fraction", [0.5, 0.9, 0.999, 0.25, 0.02])
def test_truncated_file_reads_complete_chunks(tmp_path, fraction):
    path = tmp_path / "run.mcap"
    written = _write_log(path)
    data = path.read_bytes()
    chunks = _chunks(data)
    assert len(chunks) > 5
    cut = int(len(data) * fraction)
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(data[:cut])

    log = read_run_log(cut_path)  # no exception
    assert not log.complete and not log.has_footer and log.truncated
    assert log.metadata["config"]["plant"] == "stewart"  # written at the start
    expected = sum(n for _, end, n in chunks if end <= cut)
    if cut < chunks[-1][1]:
        assert "run_status" not in log.metadata and log.status is None
    else:  # cut inside the summary: all data and the run_status, but still no footer
        assert expected == sum(len(v) for v in written.values())
        assert log.status == "completed"
    assert sum(len(v) for v in log.topics.values()) == expected
    for topic, msgs in log.topics.items():  # a prefix of what was written, in order
        assert all(_same(g, m) for g, m in zip(msgs, written[topic])), topic


def test_truncated_at_tiny_offsets(tmp_path):
    path = tmp_path / "run.mcap"
    _write_log(path, n=5)
    data = path.read_bytes()
    for cut in (0, 3, 8, 9, 20):
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        log = read_run_log(p)
        assert not log.complete and not log.topics


def test_not_mcap_raises(tmp_path):
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(Exception):
        read_run_log(p)


KILLED = textwrap.dedent("""
    import sys, time
    from controller_service.protocol import messages as wire
    from io_bridge.log.writer import RunLogWriter
    w = RunLogWriter(sys.argv[1], chunk_size=8 * 1024)
    w.write_metadata("config", {"plant": "stewart"})
    for k in range(2000):
        w.write("hil/command", wire.command("stewart", k, [0.1 * k] * 6), k * 1_000_000)
    time.sleep(0.5)  # the writer thread takes them (within a tick, in a run)
    print(w.message_count, flush=True)
    time.sleep(60)
""")


def test_killed_writer_leaves_a_readable_log(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", KILLED, str(path)], cwd=ROOT,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert int(child.stdout.readline()) == 2000
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    log = read_run_log(path)
    assert not log.complete and log.truncated
    assert log.bytes_read == path.stat().st_size  # every byte written was a whole record
    cmds = log.topics["hil/command"]
    # only the chunk in progress (< 8 kB of ~80-byte records) is lost
    assert 2000 - 120 < len(cmds) < 2000
    assert [c.seq for c in cmds] == list(range(len(cmds)))


def test_lockstep_runs_have_identical_data(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    _write_log(a, wall="2026-01-01T00:00:00Z")
    _write_log(b, wall="2026-06-30T12:34:56Z")

    def chunk_records(p):
        with open(p, "rb") as f:
            return [(r.message_start_time, r.message_end_time, r.uncompressed_crc, r.data)
                    for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]

    ca, cb = chunk_records(a), chunk_records(b)
    assert len(ca) > 5 and ca == cb
    assert read_run_log(a).metadata["config"] != read_run_log(b).metadata["config"]


def test_batches_write_the_same_bytes_as_single_writes(tmp_path):
    """The writer thread takes a tick's records as one hand-over or one by one: the same file."""
    single, batched = tmp_path / "single.mcap", tmp_path / "batched.mcap"
    _write_log(single)
    _write_log(batched, batches=True)
    assert single.read_bytes() == batched.read_bytes()


def test_a_writer_thread_behind_makes_writes_wait_and_loses_nothing(tmp_path, monkeypatch):
    """A thread slowed to 5 ms a record (a stalled disk): the queue never holds more than
    MAX_BACKLOG hand-overs, the writes wait for it, and every record is in the file in order."""
    monkeypatch.setattr(writer_module, "MAX_BACKLOG", 3)
    w = RunLogWriter(tmp_path / "slow.mcap")
    add_message = w._writer.add_message
    w._writer.add_message = lambda *args, **kw: (time.sleep(5e-3), add_message(*args, **kw))
    peak, began = 0, time.perf_counter()
    for k in range(40):
        w.write("hil/command", wire.command("stewart", k, [0.01 * k] * 6), k * 1_000_000)
        peak = max(peak, w._queue.qsize())
    waited = time.perf_counter() - began
    w.close()
    print(f"peak backlog {peak}, 40 writes took {waited * 1e3:.0f} ms")
    assert peak <= 3 and waited > (40 - 4) * 5e-3
    assert [c.seq for c in read_run_log(w.path).topics["hil/command"]] == list(range(40))


def _tick_records(k):
    """Tick k's records as _write_log writes them: (topic, message, log time [ns])."""
    tns = k * 1_000_000
    scene = legs_scene_update(np.eye(6, 3), np.eye(6, 3) + [0, 0, 1], np.linspace(-2e4, 2e4, 6), tns,
                              force_scale=2e4)
    return [*((topic, msg, tns) for topic, msg in _tick_messages(k)),
            ("/tf", frame_transform(_pose(k), tns), tns), ("/scene", scene, tns)]


def test_records_built_on_the_writer_thread_are_the_same_file(tmp_path):
    """write_later: the records built by a function on the writer thread give the same bytes
    as written in place; a function that fails makes the next write raise with its reason,
    and the file still ends whole with the records before it."""
    reference, later = tmp_path / "reference.mcap", tmp_path / "later.mcap"
    _write_log(reference)
    w = RunLogWriter(later, chunk_size=16 * 1024)
    w.write_metadata("config", {"plant": "stewart", "wall_start": "x"})
    for k in range(N_TICKS):
        w.write_later(_tick_records, k)
    w.write_metadata("software", {"version": "0.1.0"})
    w.close("completed", ticks=N_TICKS)
    assert later.read_bytes() == reference.read_bytes()

    broken = RunLogWriter(tmp_path / "broken.mcap")
    broken.write("hil/command", wire.command("stewart", 0, [0.0] * 6), 0)
    broken.write_later(lambda: [("hil/command", wire.command("arm", 1, [0.0, 0.0]), 1)])
    broken.close("completed")
    print(broken.error)
    assert "a record could not be built" in str(broken.error) and "cannot write a hil.v1.ArmCommand" in str(broken.error)
    with pytest.raises(writer_module.LogWriteError):
        broken.write("hil/command", wire.command("stewart", 2, [0.0] * 6), 2)
    log = read_run_log(broken.path)
    assert log.has_footer and log.status == "completed" and [c.seq for c in log.topics["hil/command"]] == [0]


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(b):
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(g):
    c, s = math.cos(g), math.sin(g)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _quat_to_matrix(x, y, z, w):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize("angles", [(0.3, -0.5, 1.2), (0.0, 0.0, 0.0), (1.5, 0.2, -2.9),
                                    (-0.05, 0.07, 0.01)])
def test_frame_transform_quaternion_is_rx_ry_rz(angles):
    pose = [0.1, -0.2, 1.05, *angles]
    ft = frame_transform(pose, 1_500_000_123)
    assert (ft.parent_frame_id, ft.child_frame_id) == ("base", "top")
    assert (ft.timestamp.seconds, ft.timestamp.nanos) == (1, 500_000_123)
    assert (ft.translation.x, ft.translation.y, ft.translation.z) == (0.1, -0.2, 1.05)
    q = ft.rotation
    assert math.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0, rel_tol=1e-12)
    expected = _rx(angles[0]) @ _ry(angles[1]) @ _rz(angles[2])
    np.testing.assert_allclose(_quat_to_matrix(q.x, q.y, q.z, q.w), expected, atol=1e-12)
    # and it is not the extrinsic order Rz Ry Rx (unless trivially)
    if angles == (0.3, -0.5, 1.2):
        other = _rz(angles[2]) @ _ry(angles[1]) @ _rx(angles[0])
        assert not np.allclose(_quat_to_matrix(*pose_quaternion(pose)), other, atol=1e-3)


def test_scene_update_legs():
    base = np.array([[math.cos(a), math.sin(a), 0.0] for a in np.linspace(0, 5, 6)])
    top = base * 0.6 + [0, 0, 1.0]
    forces = [-3e4, -1e4, 0.0, 1e4, 3e4, math.nan]
    su = legs_scene_update(base, top, forces, 2_000_000, force_scale=2e4)
    (entity,) = su.entities
    assert entity.frame_id == "base" and entity.id == "legs" and len(entity.lines) == 6
    for line, b, t in zip(entity.lines, base, top):
        assert len(line.points) == 2
        np.testing.assert_allclose([[p.x, p.y, p.z] for p in line.points], [b, t])
    c = [(l.color.r, l.color.g, l.color.b) for l in entity.lines]
    assert c[0][2] > 0.85 and c[0][0] < 0.2       # saturated blue (clipped at -scale)
    assert c[4][0] > 0.8 and c[4][2] < 0.2        # saturated red
    assert c[2] == pytest.approx((0.75, 0.75, 0.75))  # zero force: grey
    assert c[5] == (1.0, 0.0, 1.0)                # NaN: magenta
    assert force_colors(1e4, 2e4)[0] > force_colors(0.0, 2e4)[0]
    with pytest.raises(ValueError):
        legs_scene_update(base[:5], top, forces, 0, force_scale=1.0)


def test_writer_errors(tmp_path):
    w = RunLogWriter(tmp_path / "t.mcap")
    w.write("hil/command", wire.command("stewart", 0, [0] * 6), 0)
    with pytest.raises(ValueError):  # one type per topic
        w.write("hil/command", wire.command("arm", 0, [0, 0]), 1)
    w.close("aborted", reason="plant exploded")
    with pytest.raises(ValueError):
        w.write("hil/command", wire.command("stewart", 1, [0] * 6), 1)
    w.close("completed")  # a second close does nothing
    log = read_run_log(tmp_path / "t.mcap")
    assert log.complete and log.status == "aborted" and log.metadata["run_status"]["reason"] == "plant exploded"


FULL = textwrap.dedent("""
    import json, resource, sys, time
    from controller_service.protocol import messages as wire
    from io_bridge.log.writer import LogWriteError, RunLogWriter
    resource.setrlimit(resource.RLIMIT_FSIZE, (30_000, 30_000))  # the file cannot grow past 30 kB
    w = RunLogWriter(sys.argv[1], chunk_size=4 * 1024)
    w.write_metadata("config", {"plant": "stewart"})
    errors = []
    for k in range(2000):  # ticks of 0.2 ms: the writer thread refuses one, the next write says so
        try:
            with w.batch():
                w.write("hil/command", wire.command("stewart", k, [0.1 * k] * 6), k * 1_000_000)
        except LogWriteError as exc:
            errors.append((k, str(exc)))
        time.sleep(2e-4)
    w.close("completed")  # never raises
    print(json.dumps({"errors": len(errors), "first": errors[0][0], "message": errors[0][1],
                      "all_the_same": all(e == errors[0][1] for _, e in errors), "status": w.status,
                      "kept": str(w.error) == errors[0][1]}))
""")


def test_a_file_that_cannot_grow_breaks_the_writer_once_and_stays_readable(tmp_path):
    """A full disk, here as a file-size limit: the write after the writer thread's refused
    one raises LogWriteError, every later one the same error without touching the file,
    close() does not raise, and the file reads back to its last complete record."""
    path = tmp_path / "full.mcap"
    done = subprocess.run([sys.executable, "-c", FULL, str(path)], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    print(out)
    assert out["errors"] == 2000 - out["first"] and "File too large" in out["message"] and out["all_the_same"]
    assert out["status"] == "completed" and out["kept"] and path.stat().st_size <= 30_000
    log = read_run_log(path)
    assert not log.complete and not log.has_footer
    seqs = [c.seq for c in log.topics["hil/command"]]
    assert seqs == list(range(len(seqs))) and 0 < len(seqs) <= out["first"] + 1  # a prefix, up to the refused write


def test_a_message_that_does_not_decode_is_counted_not_raised(tmp_path):
    """A valid MCAP file (CRCs, footer) with a /timing record whose bytes are not a
    TickTiming: the reader counts it, keeps the rest, and calls the log incomplete."""
    from mcap.writer import Writer
    from mcap_protobuf.schema import build_file_descriptor_set

    path = tmp_path / "bad.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("hil.v1.TickTiming", "protobuf",
                                   build_file_descriptor_set(log_pb2.TickTiming).SerializeToString())
        channel = w.register_channel("/timing", "protobuf", schema)
        good = log_pb2.TickTiming(seq=1, latency=1e-4).SerializeToString()
        for k, data in enumerate([good, b"\x0a\xff\xff\xff\xff garbage", good]):
            w.add_message(channel, log_time=k, data=data, publish_time=k)
        w.add_metadata("run_status", {"status": "completed"})
        w.finish()
    log = read_run_log(path)
    assert log.has_footer and log.error is None and log.undecodable == {"/timing": 1}
    assert not log.complete and "1 /timing message(s) do not decode" in log.problem
    assert len(log.topics["/timing"]) == 2


def test_an_existing_log_is_never_overwritten(tmp_path):
    from io_bridge.run.launch import _new_log

    first = _new_log(tmp_path, "run-20260101T000000Z")
    first.close("completed")
    size = first.path.stat().st_size
    with pytest.raises(FileExistsError):
        RunLogWriter(first.path)
    second = _new_log(tmp_path, "run-20260101T000000Z")  # a second run started in the same second
    second.close("completed")
    assert second.path.name == "run-20260101T000000Z-2.mcap"
    assert first.path.stat().st_size == size and read_run_log(first.path).status == "completed"


def test_pose_quaternion_is_scipys_intrinsic_xyz():
    """The closed form used in the bridge loop against scipy's Rotation (an independent code)."""
    from scipy.spatial.transform import Rotation

    for angles in np.random.default_rng(0).uniform(-3.0, 3.0, size=(200, 3)):
        q, ref = pose_quaternion([0.0, 0.0, 0.6, *angles]), Rotation.from_euler("XYZ", angles).as_quat()
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-12
