"""How a run on a user's FMU ends when the FMU misbehaves (an FMU built by pythonfmu that fails
on purpose, tests/support/fmus/faulty.py), how a process that freed a third-party FMU exits,
and a controller in another language that learns the run's channels from the hello exchange
alone."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from testkit import SUPPORT, hil, log_path

from controller_service.protocol import messages
from io_bridge.log.reader import read_run_log
from io_bridge.log.rundata import read_run
from io_bridge.run.controller import ControllerProcess
from io_bridge.run.launch import run

FAULTY = """
name = "faulty"
[plant]
fmu = "{fmu}"
[plant.parameters]
mode = {mode}
fail_at = {fail_at}
[io]
preset = "ideal"
[[io.sensor]]
name = "y"
variable = "y"
[[io.actuator]]
name = "u"
variable = "u"
safe = -2.5
[controller]
name = "pid"
[[controller.parameters.loop]]
sensor = "y"
actuator = "u"
setpoint = 1.0
kp = 2.0
ki = 1.0
[run]
mode = "{run_mode}"
duration = {duration}
"""


def faulty(tmp_path, fmus, mode: int, fail_at: float = 0.3, run_mode: str = "lockstep", duration: float = 1.0) -> str:
    path = tmp_path / f"faulty_{mode}.toml"
    path.write_text(FAULTY.format(fmu=fmus["Faulty"], mode=mode, fail_at=fail_at, run_mode=run_mode,
                                  duration=duration))
    return str(path)


@pytest.mark.parametrize("mode,status", [(1, "FATAL"), (2, "DISCARD")])
def test_a_failing_dostep_ends_the_run_with_safe_inputs_and_a_whole_log(tmp_path, third_party_fmus, mode, status):
    """A doStep that returns an error or discards: the run fails with one line naming the FMU's
    status, exit 1, the inputs set to their safe values, the log finalised with the event."""
    done = hil("run", faulty(tmp_path, third_party_fmus, mode), "--log-dir", str(tmp_path), "--quiet")
    assert done.returncode == 1, done.stderr
    assert f"run failed: Faulty: doStep at t = 0.300000 s failed: status {status}" in done.stdout
    assert "Traceback" not in done.stdout + done.stderr
    log = read_run_log(log_path(done.stdout))
    assert log.complete and log.metadata["run_status"]["status"] == "failed"
    assert [e.kind for e in log.topics["/events"]] == ["fmu_error"]
    truth = log.topics["/truth"]
    assert len(truth) == 300 and truth[-1].seq == 299  # every tick before the failure, logged


@pytest.mark.whole_machine
def test_a_dostep_slower_than_the_period_counts_late_ticks_in_realtime(tmp_path, third_party_fmus):
    """From 0.2 s on each doStep sleeps 2 ms, twice the period: the bridge runs on behind the
    wall clock and counts the ticks that began a period or more late (the controller still
    answers each tick before the next begins, and the watchdog's 0.5 s never passes)."""
    done = hil("run", faulty(tmp_path, third_party_fmus, 3, fail_at=0.2, run_mode="realtime", duration=0.6),
               "--log-dir", str(tmp_path), "--quiet")
    assert done.returncode == 0, done.stdout + done.stderr
    counters = read_run_log(log_path(done.stdout)).metadata["run_status"]
    overrun = int(counters["overrun_ticks"])
    steps = np.array([t.step_duration for t in read_run_log(log_path(done.stdout)).topics["/timing"]])
    assert np.median(steps[250:]) > 1.5e-3 and np.median(steps[:150]) < 1e-3
    assert overrun > 300  # nearly every tick after 0.2 s
    assert "ticks began a period or more after their deadline" in done.stdout


def test_an_fmu_that_crashes_the_process_leaves_a_log_readable_to_its_last_chunk(tmp_path, third_party_fmus):
    """A segmentation fault inside doStep at 0.5 s kills the bridge; the log reads up to its
    last complete chunk (most of the first half second), and the controller process ends."""
    done = hil("run", faulty(tmp_path, third_party_fmus, 4, fail_at=0.5), "--log-dir", str(tmp_path), "--quiet")
    assert done.returncode < 0 or done.returncode > 128  # killed by SIGSEGV
    log = next(tmp_path.glob("faulty-*.mcap"))
    data = read_run(log, max_rows=None)
    assert not data.info.complete and data.info.problem
    assert 100 < data.ticks <= 500
    assert np.all(np.diff(data.time) > 0)


FREED_AND_EXITED = """
import sys
from io_bridge.run.plant import PlantFMU
for path in sys.argv[1:]:
    with PlantFMU(path=path) as fmu:
        fmu.initialize()
        fmu.step(0.0, 1e-3)
"""


def test_a_pythonfmu_fmu_freed_leaves_no_memory_error_at_process_exit(tmp_path, third_party_fmus):
    """A process that loads, steps and frees an FMU of each exporter (pythonfmu's DC motor, FMI
    2.0; pythonfmu3's mass-spring-damper, FMI 3.0), then exits, under valgrind: no error whose
    stack passes through the FMU's library.  Their libraries stay loaded to the end, and at exit
    their unload hook resets a Python state already freed, unless PlantFMU.close has reset it."""
    fmus = [third_party_fmus["DCMotor"], third_party_fmus["MassSpringDamper"]]
    report = tmp_path / "valgrind.txt"
    done = subprocess.run(["valgrind", f"--log-file={report}", sys.executable, "-c", FREED_AND_EXITED,
                           *map(str, fmus)], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONMALLOC": "malloc"})
    assert done.returncode == 0, done.stderr
    text = report.read_text()
    records = re.split(r"\n==\d+== \n", text)  # valgrind ends each error record with an empty line
    in_the_fmus = [r for r in records if any(f"/{fmu.stem}.so" in r for fmu in fmus)]
    assert "ERROR SUMMARY" in text and not in_the_fmus, "\n\n".join(in_the_fmus)


def _motor_for_the_peer(tmp_path, fmus):
    path = tmp_path / "motor.toml"
    path.write_text(f"""
name = "motor_peer"
[plant]
fmu = "{fmus['DCMotor']}"
[io]
preset = "ideal"
[[io.sensor]]
name = "current"
variable = "i"
[[io.sensor]]
name = "speed"
variable = "w"
[[io.actuator]]
name = "voltage"
variable = "V"
[[reference.signal]]
sensor = "speed"
kind = "constant"
value = 0.4
[controller]
name = "pid"
[[controller.parameters.loop]]
sensor = "speed"
actuator = "voltage"
kp = 1.0
[run]
duration = 2.0
log_dir = {json.dumps(str(tmp_path))}
""")
    return str(path)


def _peer(*protocol: str) -> ControllerProcess:
    peer = SUPPORT / "channel_peer.py"
    return ControllerProcess(lambda config, rig, run_id, endpoint: [sys.executable, str(peer), run_id, endpoint,
                                                                   "speed", "voltage", "200.0", *protocol])


def test_a_controller_in_another_language_learns_the_channels_from_the_hello_exchange(tmp_path, third_party_fmus):
    """tests/support/channel_peer.py gets nothing on its command line but the run id, the
    endpoint and the channel names it wants: it binds them in the announced layout, says hello
    with its id, and drives the DC motor to its setpoint with a proportional law."""
    result = run(_motor_for_the_peer(tmp_path, third_party_fmus), quiet=True, out=None, controller=_peer())
    assert result.ok, result.reason
    assert result.counters["missing_commands"] == 0 and result.counters["rejected_commands"] == 0
    data = read_run(result.log, max_rows=None)
    layout = json.loads(data.info.metadata["layout"]["json"])
    assert [c["name"] for c in layout["sensors"]] == ["current", "speed"] and layout["references"] == ["speed"]
    assert data.info.metadata["controller"]["name"] == "channel_peer"
    # a proportional loop with gain 200 V/(rad/s) on a motor of DC gain 0.0999 rad/s/V: 95 % of 0.4
    gain = 200.0 * 0.01 / (0.1 * 1.0 + 0.01 ** 2)
    assert data.truth_of("speed")[-1] == pytest.approx(0.4 * gain / (1 + gain), rel=1e-3)


def test_a_hello_of_another_major_version_is_refused(tmp_path, third_party_fmus):
    """A controller that speaks hil.v2 is refused at the hello: the run aborts before tick 0,
    saying which protocols the two speak."""
    result = run(_motor_for_the_peer(tmp_path, third_party_fmus), quiet=True, out=None,
                 controller=_peer("hil.v2.0"))
    assert result.status == "aborted" and result.ticks == 0
    assert result.reason == "the controller speaks protocol 'hil.v2.0'; this bridge speaks " + messages.PROTOCOL_REVISION
