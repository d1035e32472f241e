"""``[[check]]``, ``hil test`` and ``hil check``: each check kind measured on a real run's log
against the same figure computed here from its arrays, passing with its bound and failing with
a bound just under the value (the message carries both); the JUnit file read back by
junitparser; the fault and checks of docs/guides/testing.md as written; bad checks and faults
named by key."""

import json
import re

import numpy as np
import pytest
from junitparser import Failure, JUnitXml
from testkit import hil

from io_bridge.analysis.metrics import run_with_metrics
from io_bridge.analysis.verdicts import verdict
from io_bridge.config.checks import Check
from io_bridge.errors import ConfigError
from io_bridge.run.launch import check

FORM = """
name = "motor_open_wire"
[plant]
fmu = "{fmu}"
[[io.sensor]]
name = "speed"
variable = "w"
[[io.actuator]]
name = "voltage"
variable = "V"
[[reference.signal]]
sensor = "speed"
kind = "step"
value = 0.5
time = 0.1
[controller]
name = "pid"
[[controller.parameters.loop]]
sensor = "speed"
actuator = "voltage"
kp = 20.0
ki = 50.0

[[fault]]
channel = "speed"     # a sensor or actuator channel of the channel map
kind = "value"        # forced to a value: here an open wire reading 0
value = 0.0
start = 3.0           # s; `end` optional

[[check]]
name = "tracks before the fault"
signal = "error.speed"   # a channel name (as the controller saw it, or as applied for an
kind = "max_abs"         # actuator), truth.NAME (the plant variable behind a sensor),
start = 2.0              # error.NAME (reference minus sensor)
end = 3.0
bound = 0.01

[[check]]
name = "the command stays below 8 V"
signal = "voltage"
kind = "max_abs"
start = 3.0
bound = 8.0
"""


@pytest.fixture(scope="module")
def form(tmp_path_factory, third_party_fmus):
    """motor_open_wire with the fault and checks of docs/guides/testing.md as written (plus a 4 s
    duration), run with ``hil test --junit``."""
    folder = tmp_path_factory.mktemp("form")
    path = folder / "motor_open_wire.toml"
    path.write_text(FORM.format(fmu=third_party_fmus["DCMotor"]) + "\n[run]\nduration = 4.0\n")
    done = hil("test", str(path), "--junit", str(folder / "out.xml"), "--out", str(folder / "logs"), timeout=600)
    return done, folder


def test_the_form_as_written_passes_its_first_check_and_fails_its_second(form):
    done, folder = form
    assert done.returncode == 1, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("| motor_open_wire |")]
    assert len(rows) == 2
    assert rows[0].startswith("| motor_open_wire | tracks before the fault |") and rows[0].endswith("| <= 0.01 | pass |")
    assert rows[1].startswith("| motor_open_wire | the command stays below 8 V | 10 |") and rows[1].endswith("| FAIL |")
    xml = JUnitXml.fromfile(str(folder / "out.xml"))
    (suite,) = list(xml)
    cases = {case.name: case for case in suite}
    assert set(cases) == {"tracks before the fault", "the command stays below 8 V"}
    assert cases["tracks before the fault"].is_passed
    (failure,) = cases["the command stays below 8 V"].result
    assert isinstance(failure, Failure)
    value = float(re.search(r"= ([0-9.e+-]+) > bound 8", failure.message).group(1))
    assert value == pytest.approx(10.0, abs=1e-3)  # the PI saturates at +10 V against an open speed wire
    assert suite.failures == 1 and suite.tests == 2


@pytest.fixture(scope="module")
def motor_log(form):
    return run_with_metrics(next((form[1] / "logs").glob("*.mcap")), max_rows=None)


def measured(run, signal, t0, t1):
    inside = (run.time >= t0 - 1e-9) & (run.time < t1 - 1e-9)
    head, _, name = signal.partition(".")
    if head == "error":
        return (run.reference_of(name) - run.sensor(name))[inside]
    if head == "truth":
        return run.truth_of(name)[inside]
    return run.sensor(signal)[inside]


@pytest.mark.parametrize("kind,signal,t0,t1,figure", [
    ("max_abs", "error.speed", 2.0, 3.0, lambda v: np.abs(v).max()),
    ("rms", "truth.speed", 1.0, 2.5, lambda v: np.sqrt(np.mean(v ** 2))),
    ("max_abs", "speed", 0.0, 4.0, lambda v: np.abs(v).max()),
])
def test_max_abs_and_rms_are_the_figures_of_the_window(motor_log, kind, signal, t0, t1, figure):
    expected = float(figure(measured(motor_log, signal, t0, t1)))
    passes = verdict(motor_log, Check("c", kind, signal=signal, start=t0, end=t1, bound=expected))
    fails = verdict(motor_log, Check("c", kind, signal=signal, start=t0, end=t1, bound=expected * 0.999))
    assert passes.passed and passes.value == pytest.approx(expected, rel=1e-12)
    assert not fails.passed and f"= {expected:.6g} > bound" in fails.message


def test_within_is_the_largest_distance_from_the_reference(motor_log):
    inside = (motor_log.time >= 1.5) & (motor_log.time < 3.0)
    expected = np.abs(motor_log.truth_of("speed") - motor_log.reference_of("speed"))[inside].max()
    v = verdict(motor_log, Check("c", "within", signal="truth.speed", start=1.5, end=3.0, bound=0.01))
    assert v.value == pytest.approx(expected, rel=1e-12) and v.passed == (expected <= 0.01)


def test_settles_is_the_time_the_signal_last_entered_its_band(motor_log):
    """From 0.1 s (the step), the speed settles within 2 % of 0.5; the time it last crossed
    into the band, computed here, is the value; a bound under it fails."""
    t, speed = motor_log.time, motor_log.truth_of("speed")
    inside = (t >= 0.1 - 1e-9) & (t < 3.0 - 1e-9)
    outside = np.abs(speed[inside] - 0.5) > 0.01
    expected = t[inside][np.flatnonzero(outside)[-1] + 1] - 0.1
    check_ = Check("c", "settles", signal="truth.speed", start=0.1, end=3.0, bound=expected, tolerance=0.01)
    v = verdict(motor_log, check_)
    assert v.passed and v.value == pytest.approx(expected)
    assert not verdict(motor_log, Check("c", "settles", signal="truth.speed", start=0.1, end=3.0,
                                        bound=expected - 0.01, tolerance=0.01)).passed
    never = verdict(motor_log, Check("c", "settles", signal="speed", start=3.0, bound=1.0, tolerance=0.01))
    assert not never.passed and never.value == float("inf")  # the open wire reads 0 to the end


def test_event_and_never_count_the_runs_events(motor_log):
    assert verdict(motor_log, Check("c", "event", event="fault_start", bound=3.0)).value == pytest.approx(3.0)
    assert not verdict(motor_log, Check("c", "event", event="fault_start", bound=2.5)).passed
    assert verdict(motor_log, Check("c", "never", event="abort")).passed
    relative = verdict(motor_log, Check("c", "never", event="fault_start", after="fault_start", start=0.001))
    assert relative.passed  # the window counts from the first fault_start, past it
    missing = verdict(motor_log, Check("c", "never", event="late", after="abort"))
    assert not missing.passed and missing.message == "no abort event in the log"


def test_a_metric_check(motor_log):
    rmse = motor_log.metrics["speed.rmse"]
    assert verdict(motor_log, Check("c", "max_abs", signal="metric.speed.rmse", bound=rmse)).passed
    assert not verdict(motor_log, Check("c", "max_abs", signal="metric.speed.rmse", bound=rmse * 0.99)).passed


def test_hil_check_gives_the_verdicts_of_a_log_and_of_a_checks_file(form, tmp_path):
    log = next((form[1] / "logs").glob("*.mcap"))
    done = hil("check", str(log))
    assert done.returncode == 1 and "1 of 2 checks passed" in done.stdout
    (tmp_path / "checks.toml").write_text('[[check]]\nname = "no abort"\nkind = "never"\nevent = "abort"\n')
    done = hil("check", str(log), "--checks", str(tmp_path / "checks.toml"))
    assert done.returncode == 0 and "| no abort | 0 | <= 0 | pass |" in done.stdout


@pytest.mark.parametrize("table,key,says", [
    ('{name = "x", kind = "max_abs", signal = "sped", bound = 1.0}', "check[1].signal",
     "no channel 'sped'; did you mean 'speed'?"),
    ('{name = "x", kind = "max_abs", signal = "speed"}', "check[1].bound", "required"),
    ('{name = "x", kind = "settles", signal = "speed", bound = 1.0}', "check[1].tolerance", "required"),
    ('{name = "x", kind = "never", signal = "speed"}', "check[1].event", "required"),
    ('{name = "x", kind = "max_abs", signal = "metric.speed.rsme", bound = 1.0}', "check[1].signal",
     "no metric 'speed.rsme'; did you mean 'speed.rmse'?"),
    ('{name = "x", kind = "lower", signal = "speed", bound = 1.0}', "check[1].kind", "must be one of"),
    ('{name = "x", kind = "max_abs", signal = "speed", bound = 1.0, start = 2.0, end = 1.0}', "check[1].end",
     "must be > start"),
])
def test_a_bad_check_is_named_by_its_key(form, table, key, says):
    path = form[1] / "motor_open_wire.toml"
    with pytest.raises(ConfigError) as caught:
        check(path, [f"check=[{table}]"])
    assert any(k == key and says in m for k, m in caught.value.errors), caught.value.errors


@pytest.mark.parametrize("table,key,says", [
    ('{kind = "stuck", channel = "sped", start = 1.0}', "fault[1].channel", "no channel 'sped'; did you mean 'speed'?"),
    ('{kind = "value", channel = "speed", start = 1.0}', "fault[1].value", "required for kind = 'value'"),
    ('{kind = "dropped", path = "sensor", start = 1.0}', "fault[1].probability", "required"),
    ('{kind = "stopped", start = 1.0}', "fault[1].end", "required for kind = 'stopped'"),
    ('{kind = "killed", start = 9.0}', "fault[1].start", "must be < run.duration"),
    ('{kind = "stuck", channel = "speed", start = 1.0, bits = 3}', "fault[1].bits", "not used by kind = 'stuck'"),
    ('{kind = "quantize", channel = "speed", start = 1.0, bits = 3}', "fault[1].kind", None),
    ('{kind = "parameter", parameter = "substeps", value = 2.0, start = 1.0}', "fault[1].parameter",
     "no tunable FMU parameter 'substeps'"),
])
def test_a_bad_fault_is_named_by_its_key(form, table, key, says):
    path = form[1] / "motor_open_wire.toml"
    overrides = [f"fault=[{table}]", "run.duration=4.0"] + (['io.preset="ideal"'] if key == "fault[1].kind" else [])
    with pytest.raises(ConfigError) as caught:
        check(path, overrides)
    assert any(k == key and (says is None or says in m) for k, m in caught.value.errors), caught.value.errors


def test_a_config_that_cannot_run_is_an_error_testcase(tmp_path):
    (tmp_path / "bad.toml").write_text('name = "bad"\n[plant]\nmodel = "StewartHydraulic"\n[controller]\n'
                                       'name = "stewart-pi"\n[run]\nduration = -1\n')
    done = hil("test", str(tmp_path / "bad.toml"), "--junit", str(tmp_path / "j.xml"), "--out", str(tmp_path / "l"))
    assert done.returncode == 1 and "ERROR: run.duration: must be > 0" in done.stdout
    (suite,) = list(JUnitXml.fromfile(str(tmp_path / "j.xml")))
    assert suite.errors == 1 and json.dumps(list(suite)[0].result[0].message).count("run.duration") == 1
