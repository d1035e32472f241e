"""Every fault kind of ``[[fault]]``, applied by the bridge at tick boundaries, read back from
the log against what the fault says: on the third-party DC motor (pythonfmu) under pid, ideal
I/O, in lockstep, each fault from 0.5 s to 0.8 s of a 1 s run; the Stewart platform's named
channels for the plant's own channels; and lockstep runs with faults and a seed byte for byte
the same run to run."""

import json

import numpy as np
import pytest
from testkit import CONFIGS, data_messages

from io_bridge.log.rundata import read_run
from io_bridge.run.launch import run

START, END = 0.5, 0.8
MOTOR = """
name = "motor_fault"
[plant]
fmu = "{fmu}"
[io]
preset = "{preset}"
seed = 3
[[io.sensor]]
name = "speed"
variable = "w"
scale = 2.0
offset = 1.0
[[io.sensor]]
name = "current"
variable = "i"
[[io.actuator]]
name = "voltage"
variable = "V"
scale = 1.5
[[reference.signal]]
sensor = "speed"
kind = "constant"
value = 0.3
[controller]
name = "pid"
[[controller.parameters.loop]]
sensor = "speed"
actuator = "voltage"
kp = 20.0
ki = 50.0
[run]
duration = 1.0
log_dir = {log_dir}
"""


def motor_run(tmp_path, fmus, faults: str, preset: str = "ideal", name: str = "run", overrides=()):
    folder = tmp_path / name
    path = tmp_path / f"{name}.toml"
    path.write_text(MOTOR.format(fmu=fmus["DCMotor"], preset=preset, log_dir=json.dumps(str(folder))) + faults)
    result = run(str(path), list(overrides), quiet=True, out=None)
    return result, read_run(result.log, max_rows=None)


def fault(kind: str, channel: str = "speed", **keys) -> str:
    text = "".join(f"{k} = {json.dumps(v)}\n" for k, v in {"kind": kind, "channel": channel, "start": START,
                                                              "end": END, **keys}.items() if v is not None)
    return "\n[[fault]]\n" + text


def window(data):
    t = data.time
    return (t >= START - 1e-9) & (t < END - 1e-9), t < START - 1e-9


def volts(data, name="speed", scale=2.0, offset=1.0):
    """A sensor channel's value as the volts at its converter (the conditioning: scale, offset)."""
    return data.truth_of(name) * scale + offset


@pytest.mark.parametrize("kind,keys,expected", [
    ("value", {"value": 0.0}, lambda v, t: np.zeros_like(v)),
    ("offset", {"value": 0.25}, lambda v, t: v + 0.25),
    ("gain", {"value": 0.5}, lambda v, t: 0.5 * v),
    ("drift", {"value": 2.0}, lambda v, t: v + 2.0 * (t - START)),
])
def test_a_sensor_signal_fault_changes_its_volts_from_start_to_end(tmp_path, third_party_fmus, kind, keys, expected):
    result, data = motor_run(tmp_path, third_party_fmus, fault(kind, **keys))
    assert result.ok
    during, before = window(data)
    seen_volts = data.sensor("speed") * 2.0 + 1.0
    np.testing.assert_allclose(seen_volts[during], expected(volts(data)[during], data.time[during]), atol=1e-9)
    np.testing.assert_allclose(data.sensor("speed")[before], data.truth_of("speed")[before], atol=1e-12)
    after = data.time >= END
    np.testing.assert_allclose(data.sensor("speed")[after], data.truth_of("speed")[after], atol=1e-9)
    kinds = [(round(t, 6), k) for t, k, _ in data.events if k.startswith("fault")]
    assert kinds == [(START, "fault_start"), (END, "fault_end")]


def test_stuck_holds_the_reading_it_had_and_noise_adds_its_rms(tmp_path, third_party_fmus):
    result, data = motor_run(tmp_path, third_party_fmus, fault("stuck") + fault("noise", channel="current", value=0.05))
    assert result.ok
    during, before = window(data)
    held = data.sensor("speed")[during]
    assert np.all(held == held[0])  # held: the volts of the tick before, read back through the conditioning
    assert held[0] == pytest.approx(data.sensor("speed")[np.flatnonzero(before)[-1]], abs=1e-12)
    extra = data.sensor("current")[during] - data.truth_of("current")[during]
    assert np.std(extra) == pytest.approx(0.05, rel=0.15) and abs(np.mean(extra)) < 0.015


def test_quantize_puts_the_reading_on_the_coarser_adc(tmp_path, third_party_fmus):
    result, data = motor_run(tmp_path, third_party_fmus, fault("quantize", bits=6), preset="microlabbox")
    assert result.ok
    during, before = window(data)
    lsb6, lsb14 = 20.0 / 2**6, 20.0 / 2**14
    code = (data.sensor("speed")[during] * 2.0 + 1.0) / lsb6
    np.testing.assert_allclose(code, np.round(code), atol=1e-9)
    code = (data.sensor("speed")[before] * 2.0 + 1.0) / lsb14
    np.testing.assert_allclose(code, np.round(code), atol=1e-6)


@pytest.mark.parametrize("kind,keys,expected", [
    ("value", {"value": -2.0}, lambda v: np.full_like(v, -2.0)),
    ("offset", {"value": 0.5}, lambda v: v + 0.5),
    ("gain", {"value": 0.0}, lambda v: 0.0 * v),
])
def test_an_actuator_signal_fault_changes_the_volts_that_reach_the_plant(tmp_path, third_party_fmus, kind, keys,
                                                                         expected):
    result, data = motor_run(tmp_path, third_party_fmus, fault(kind, channel="voltage", **keys))
    assert result.ok
    during, before = window(data)
    commanded = np.interp(data.time, data.commands["time"], data.command("voltage"))  # one command a tick
    reached = data.truth_of("voltage") / 1.5  # the plant input back to volts (scale 1.5)
    np.testing.assert_allclose(reached[during], expected(np.clip(commanded[during], -10, 10)), atol=1e-9)
    np.testing.assert_allclose(reached[before], np.clip(commanded[before], -10, 10), atol=1e-9)


def test_stuck_actuator_holds_its_volts(tmp_path, third_party_fmus):
    result, data = motor_run(tmp_path, third_party_fmus, fault("stuck", channel="voltage"))
    during, before = window(data)
    reached = data.truth_of("voltage")
    assert np.all(reached[during] == reached[np.flatnonzero(before)[-1]])


@pytest.mark.parametrize("path,channel", [("sensor", None), ("sensor", "speed"), ("command", None),
                                          ("command", "voltage")])
def test_dropped_frames_follow_their_probability_and_the_seed(tmp_path, third_party_fmus, path, channel):
    """Frames dropped with probability 0.3: a dropped sensors message is not sent (in lockstep
    the bridge holds the last command; its /sensors record is what the sensors read), a dropped
    channel keeps its last delivered value, a dropped command is not applied; the same seed
    drops the same ticks."""
    spec = fault("dropped", channel=channel, path=path, probability=0.3)
    result, data = motor_run(tmp_path, third_party_fmus, spec, name="a")
    assert result.ok
    during, before = window(data)
    n = during.sum()
    if path == "sensor" and channel is None:
        answered = set(np.round(data.commands["time"] / 1e-3).astype(int))
        missing = [k for k in np.flatnonzero(during) if k not in answered]
        assert 0.2 * n < len(missing) < 0.4 * n and all(k in answered for k in np.flatnonzero(before))
    elif path == "sensor":
        stale = np.flatnonzero(during)[np.flatnonzero(data.sensor("speed")[during] != data.truth_of("speed")[during])]
        assert 0.2 * n < len(stale) < 0.4 * n
        for k in stale:  # the last delivered value
            assert data.sensor("speed")[k] == data.sensor("speed")[k - 1]
    else:
        applied = data.truth_of("voltage")
        held = [k for k in np.flatnonzero(during) if applied[k] == applied[k - 1]]
        assert 0.2 * n < len(held) < 0.4 * n
    _, again = motor_run(tmp_path, third_party_fmus, spec, name="b")
    np.testing.assert_array_equal(again.sensor("speed"), data.sensor("speed"))
    np.testing.assert_array_equal(again.truth_of("voltage"), data.truth_of("voltage"))


@pytest.mark.parametrize("path,channel", [("sensor", None), ("sensor", "speed"), ("command", None),
                                          ("command", "voltage")])
def test_delayed_frames_arrive_n_ticks_late(tmp_path, third_party_fmus, path, channel):
    """Delayed by 5 ticks: the controller sees the sensors of five ticks before, or the plant
    gets the command the controller sent five ticks before (the log's /command records what the
    controller sent)."""
    result, data = motor_run(tmp_path, third_party_fmus, fault("delayed", channel=channel, path=path, ticks=5))
    assert result.ok
    during, _ = window(data)
    ticks = np.flatnonzero(during)[5:]  # from the fifth tick of the fault on
    if path == "sensor":
        np.testing.assert_array_equal(data.sensor("speed")[ticks], data.truth_of("speed")[ticks - 5])
    else:
        sent = dict(zip(np.round(data.commands["time"] / 1e-3).astype(int), data.command("voltage")))
        reached = data.truth_of("voltage") / 1.5
        np.testing.assert_allclose(reached[ticks], [np.clip(sent[k - 5], -10, 10) for k in ticks], atol=1e-9)
        before = np.flatnonzero(data.time < START - 1e-9)
        np.testing.assert_allclose(reached[before], [np.clip(sent[k], -10, 10) for k in before], atol=1e-9)


def test_a_parameter_fault_changes_the_plant_between_steps(tmp_path, third_party_fmus):
    """The armature resistance doubled from 0.5 to 0.8 s: the current the motor draws changes at
    once, where the same run without it goes on smoothly; a fixed parameter is refused."""
    spec = "\n[[fault]]\nkind = \"parameter\"\nparameter = \"R\"\nvalue = 4.0\nstart = 0.5\nend = 0.8\n"
    result, faulty = motor_run(tmp_path, third_party_fmus, spec, name="faulty")
    _, plain = motor_run(tmp_path, third_party_fmus, "", name="plain")
    during, before = window(faulty)
    np.testing.assert_array_equal(faulty.truth_of("current")[before], plain.truth_of("current")[before])
    assert np.abs(faulty.truth_of("current")[during] - plain.truth_of("current")[during]).max() > 0.05
    with pytest.raises(Exception, match="fault\\[1\\].parameter: no tunable FMU parameter 'substeps'"):
        motor_run(tmp_path, third_party_fmus, spec.replace('"R"', '"substeps"'), name="fixed")


def test_killed_controller_trips_the_watchdog_at_once_and_the_outputs_go_safe(tmp_path, third_party_fmus):
    """Lockstep: killed at 0.5 s, the run aborts at that very tick, the actuator at its safe
    value from the abort on, the plant logged on for run.hold_after_abort."""
    spec = "\n[[fault]]\nkind = \"killed\"\nstart = 0.5\n"
    result, data = motor_run(tmp_path, third_party_fmus, spec, overrides=["run.hold_after_abort=0.3",
                                                                          "io.actuator.voltage.safe=-1.0"])
    assert result.status == "aborted" and "controller process exited" in result.reason
    assert [t for t, k, _ in data.events if k == "abort"] == [pytest.approx(0.5)]
    after = data.time >= 0.5 - 1e-9
    assert data.ticks == 500 and after.sum() == 300  # the hold: truth only, its sensors not sent
    np.testing.assert_array_equal(data.truth_of("voltage")[after], -1.0 * 1.5)
    assert np.all(np.isnan(data.sensor("speed")[after]))


def test_a_stopped_controller_is_held_through_and_the_run_goes_on(tmp_path, third_party_fmus):
    """Stopped (SIGSTOP) for 0.3 s, less than the watchdog's 0.5 s: in lockstep the bridge holds
    the last command without waiting, then carries on with the continued controller."""
    spec = "\n[[fault]]\nkind = \"stopped\"\nstart = 0.5\nend = 0.8\n"
    result, data = motor_run(tmp_path, third_party_fmus, spec)
    assert result.ok, result.reason
    during, before = window(data)
    answered = set(np.round(data.commands["time"] / 1e-3).astype(int))
    assert not any(k in answered for k in np.flatnonzero(during))
    assert all(k in answered for k in np.flatnonzero(data.time >= END + 0.01))
    applied = data.truth_of("voltage")
    assert np.all(applied[during] == applied[np.flatnonzero(before)[-1]])


def test_the_stewart_platforms_channels_take_faults_by_name(tmp_path):
    """A stuck leg sensor on the built-in plant, named by its channel: the controller sees the
    leg's length held while the leg moves."""
    result = run(CONFIGS / "stewart_pi_traj1_ideal.toml",
                 ["run.duration=1.0", f"run.log_dir={json.dumps(str(tmp_path))}",
                  'fault=[{kind = "stuck", channel = "leg_length_3", start = 0.5}]'], quiet=True, out=None)
    assert result.ok
    data = read_run(result.log, max_rows=None)
    after = data.time >= 0.5
    seen = data.sensor("leg_length_3")[after]
    assert np.all(seen == seen[0]) and np.ptp(data.truth_of("leg_length_3")[after]) > 1e-3
    np.testing.assert_array_equal(data.sensor("leg_length_2"), data.truth_of("leg_length_2"))


def test_lockstep_runs_with_faults_and_a_seed_are_byte_identical(tmp_path, third_party_fmus):
    spec = (fault("noise", value=0.05) + fault("dropped", channel=None, path="sensor", probability=0.1)
            + fault("delayed", channel="voltage", path="command", ticks=3))
    first, _ = motor_run(tmp_path, third_party_fmus, spec, preset="microlabbox", name="first")
    second, _ = motor_run(tmp_path, third_party_fmus, spec, preset="microlabbox", name="second")
    a, b = data_messages(first.log), data_messages(second.log)
    assert set(a) >= {"/sensors", "/command", "/truth", "/events"}
    assert a == b


def test_a_faulted_runs_log_passes_metrics_review_and_report_with_its_faults_marked(tmp_path, third_party_fmus):
    """A fault from 0.5 s to 0.8 s and one from 0.5 s to the end: ``hil metrics``, ``hil review``
    and ``hil report`` read the log; the review has each fault's series, 1 while it is active
    (edges at its start and end, to the run's end for the one that does not end), and the
    report lists them among its events (its figures draw them as red lines)."""
    from rrd import Rrd
    from testkit import hil

    spec = fault("value", value=0.0) + fault("offset", channel="current", value=0.1, end=None)
    result, data = motor_run(tmp_path, third_party_fmus, spec)
    assert result.status == "completed"
    log = str(result.log)
    metrics = hil("metrics", log, "--json")
    assert metrics.returncode == 0 and json.loads(metrics.stdout)["complete"], metrics.stderr
    assert hil("review", log, "--rrd", str(tmp_path / "run.rrd")).returncode == 0
    rrd = Rrd(tmp_path / "run.rrd")
    starts = {d: t for t, k, d in data.events if k == "fault_start"}
    assert len(starts) == 2 and set(starts.values()) == {START}
    for entity, ends in (("/faults/1", [END, END]), ("/faults/2", [1.0])):
        np.testing.assert_allclose(rrd.times(entity), [START, START, *ends], atol=1e-9)
    assert [v for (v,) in rrd.column("/faults/1", "Scalars:scalars")] == [0.0, 1.0, 1.0, 0.0]
    assert [v for (v,) in rrd.column("/faults/2", "Scalars:scalars")] == [0.0, 1.0, 1.0]
    assert sorted(rrd.static[e]["SeriesLines:names"][0] for e in ("/faults/1", "/faults/2")) == sorted(starts)
    report = hil("report", log, "--out", str(tmp_path / "report"))
    assert report.returncode == 0, report.stderr
    text = (tmp_path / "report" / "report.md").read_text()
    for detail in starts:
        assert f"| 0.500 | fault_start | {detail} |" in text
    assert "| 0.800 | fault_end | speed value at 0 V, 0.5 .. 0.8 s |" in text
    assert {p.name for p in (tmp_path / "report").glob("*/*.png")} >= {"sensors.png", "actuators.png"}
