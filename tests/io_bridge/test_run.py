"""The co-simulation runtime end to end: real bridge, real controller processes over zenoh
on loopback, real MCAP logs read back; the controller called in the bridge's process held to
the same runs."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from testkit import (CONFIGS, ENV, ROOT, SUPPORT, cpu_latency_limit, data_messages, hil, hil_run_log, log_path,
                     process_tree, wait_until_ticking)

from io_bridge.analysis.metrics import SEED_TABLE_7_6, metrics_from_log
from io_bridge.run.machine import machine, machine_floor
from io_bridge.log.reader import read_run_log
from controller_service.controllers.base import Rig
from controller_service.controllers.registry import CONTROLLERS
from io_bridge.run.controller import END_GRACE, ControllerProcess
from io_bridge.run.launch import run
from fault_controllers import FAULT_TIME

def test_pi_trajectory1_ideal_stands_beside_the_seed(pi_traj1_ideal):
    stdout, _, path = pi_traj1_ideal
    print(stdout)
    m = metrics_from_log(path)
    seed = SEED_TABLE_7_6["PI, Trajectory 1, simulation"]
    ours = ((m["translation_rmse_m"] * 1e3, m["translation_max_m"] * 1e3), (m["rotation_rmse_deg"], m["rotation_max_deg"]),
            (m["joint_rmse_m"] * 1e3, m["joint_max_m"] * 1e3))
    for (rmse, ema), (seed_rmse, seed_ema) in zip(ours, seed):
        assert rmse == pytest.approx(seed_rmse, rel=0.10)
        assert ema == pytest.approx(seed_ema, rel=0.15)
    # the PI simulation of Vargas (2021): valve voltages between about -4.9 V and 2.6 V
    assert m["valve_min_v"] == pytest.approx(-4.9, abs=0.3) and m["valve_max_v"] == pytest.approx(2.6, abs=0.3)


def test_hil_metrics_gives_exactly_what_the_run_printed(pi_traj1_ideal):
    stdout, _, path = pi_traj1_ideal
    table = hil("metrics", str(path))
    assert table.returncode == 0
    printed = [line for line in stdout.splitlines() if line.startswith(f"| {path.stem} ")]
    assert printed and printed[0] in table.stdout
    as_json = json.loads(hil("metrics", str(path), "--json").stdout)
    for key in ("translation_rmse_m", "translation_max_m", "rotation_rmse_deg", "rotation_max_deg", "joint_rmse_m",
                "joint_max_m"):
        assert as_json[key] == metrics_from_log(path)[key]


def test_two_lockstep_runs_give_identical_data_channels(tmp_path):
    args = ["run.duration=1.0", f"run.log_dir={json.dumps(str(tmp_path))}"]
    for preset in ("ideal", "microlabbox"):
        first = run(CONFIGS / "stewart_pi_traj1_ideal.toml", args + [f"io.preset={json.dumps(preset)}"], quiet=True,
                    out=None)
        logs_before = set(tmp_path.glob("*.mcap"))
        second = run(CONFIGS / "stewart_pi_traj1_ideal.toml", args + [f"io.preset={json.dumps(preset)}"], quiet=True,
                     out=None)
        assert first.ok and second.ok
        new = sorted(set(tmp_path.glob("*.mcap")) - logs_before)
        older = sorted(logs_before)[-1]
        a, b = data_messages(older), data_messages(new[-1])
        assert set(a) >= {"/sensors", "/command", "/truth"}
        assert len(a["/truth"]) == 1000
        assert a == b, f"{preset}: lockstep runs differ"


@pytest.mark.parametrize("config,duration", [("stewart_pi_traj1_ideal", None),
                                             ("stewart_ct_observer_adaptive_traj1_microlabbox_200kg", 2.0),
                                             ("arm_hinf_decay_quintic", 2.0)])
def test_the_controller_called_in_process_gives_the_run_of_hil_run(config, duration, bundled_run, tmp_path):
    """A lockstep run with the controller called in the bridge's process (io_bridge.run.inprocess)
    and no run.scheduling gives the data channels of ``hil run`` at its defaults, with the
    controller in its own process over zenoh, pinned: the main job over its full 20 s (the
    session's run of it), the leg observer with payload adaptation on MicroLabBox I/O (noise,
    quantisation) and an arm run."""
    from inprocess_runs import run_in_process

    if duration is None:
        _, real = bundled_run.log(config)
    else:
        _, real = hil_run_log(config, tmp_path / "hil", duration=duration)
    in_process = Path(run_in_process(config, [] if duration is None else [f"run.duration={duration}"],
                                     str(tmp_path / "in_process")))
    a, b = data_messages(real), data_messages(in_process)
    assert set(a) >= {"/sensors", "/command", "/truth"} and len(a["/truth"]) == round((duration or 20.0) * 1e3)
    assert read_run_log(in_process).metadata["run"]["endpoint"] == "in-process"
    assert a == b


@pytest.mark.parametrize("fault", ["DiesMidRun", "StallsMidRun", "SendsOnlyBadValues"])
def test_lost_controller_trips_watchdog_and_log_is_complete(tmp_path, fault):
    """Lockstep: a dead controller is seen at once, a hung one after run.stall_timeout (wall
    clock), one sending only unusable commands after run.watchdog_timeout of simulated time.
    The stall timeout is shortened only where a stall is the fault: on a loaded machine a
    controller starved of the CPU for 0.4 s is common (seen once in 5 rounds)."""
    stall = 2.0 if fault == "StallsMidRun" else 10.0
    done = hil("run", str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--duration", "3", "--log-dir", str(tmp_path),
               "--quiet", "--set", f'controller.name="fault_controllers:{fault}"', "--set", "run.watchdog_timeout=0.3",
               "--set", f"run.stall_timeout={stall}")
    print(done.stdout)
    assert done.returncode == 1
    log = read_run_log(log_path(done.stdout))
    assert log.complete and log.status == "aborted"
    abort = [e for e in log.topics["/events"] if e.kind == "abort"]
    assert abort and "watchdog" in abort[0].detail
    fault_tick = int(FAULT_TIME / 1e-3)
    if fault == "SendsOnlyBadValues":  # 0.3 s of simulated time after the last valid command (tick 499)
        assert abs(abort[0].seq - (fault_tick + 300)) <= 1
        assert int(log.metadata["run_status"]["rejected_commands"]) == abort[0].seq - fault_tick + 1
    else:
        assert abort[0].seq == fault_tick  # the tick whose answer never came
        assert ("exited" in abort[0].detail) == (fault == "DiesMidRun")
    # after the abort the valves are at 0 V (closed centre) and the platform holds
    hold = [t for t in log.topics["/truth"] if t.seq >= abort[0].seq]
    assert len(hold) >= 100
    assert all(list(t.valve_voltage) == [0.0] * 6 for t in hold)
    legs = np.array([t.leg_length for t in hold])
    assert np.abs(legs - legs[0]).max() < 1e-3


class _TimedStop(ControllerProcess):
    """The real controller process; how long its stop took [s], and whether it waited."""

    def stop(self, wait: bool = True) -> None:
        began = time.perf_counter()
        super().stop(wait)
        self.waited, self.stop_seconds = wait, time.perf_counter() - began


@pytest.mark.parametrize("fault, hung", [("StallsMidRun", True), ("SendsOnlyBadValues", False)])
def test_a_hung_controller_is_terminated_at_once_and_an_answering_one_ends_on_its_own(tmp_path, monkeypatch,
                                                                                    fault, hung):
    """A controller alive that stopped answering never sees the run's end: the run says it hung
    and terminates it without the END_GRACE s an answering one is given (it would sleep through
    them); one that answers, with unusable commands, ends on its own when the run ends.  The
    stall timeout as in test_lost_controller_trips_watchdog_and_log_is_complete."""
    monkeypatch.setenv("PYTHONPATH", ENV["PYTHONPATH"])  # the controller process imports fault_controllers
    controller = _TimedStop()
    result = run(CONFIGS / "stewart_pi_traj1_ideal.toml",
                 ["run.duration=1.5", f'controller.name="fault_controllers:{fault}"', "run.watchdog_timeout=0.3",
                  f"run.stall_timeout={2.0 if hung else 10.0}", f"run.log_dir={json.dumps(str(tmp_path))}"],
                 quiet=True, out=None, controller=controller)
    print(f"{fault}: {result.reason}; stop took {controller.stop_seconds:.3f} s")
    assert result.status == "aborted" and result.controller_hung is hung
    assert controller.waited is not hung
    assert controller.stop_seconds < END_GRACE
    assert read_run_log(result.log).complete


def test_a_run_aborted_before_the_metric_window_says_where_its_ticks_end(tmp_path):
    """A 10 s run (metric window from 1 s) whose controller dies at FAULT_TIME: no metrics, and
    the line says the ticks end at the abort, not at the configured 10 s."""
    done = hil("run", str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--duration", "10", "--log-dir", str(tmp_path),
               "--quiet", "--set", 'controller.name="fault_controllers:DiesMidRun"')
    assert done.returncode == 1
    assert (f"no metrics: the log's ticks end at {FAULT_TIME:.3f} s, before the metric window starts at 1 s"
            in done.stdout), done.stdout


def test_controller_dying_before_hello_aborts_the_run_with_a_complete_log(tmp_path):
    done = hil("run", str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--duration", "1", "--log-dir", str(tmp_path),
               "--quiet", "--set", 'controller.name="fault_controllers:DiesAtStart"')
    print(done.stdout)
    assert done.returncode == 1
    assert "the controller process exited before saying hello" in done.stdout
    assert "nan" not in done.stdout  # no timing lines without ticks
    log = read_run_log(log_path(done.stdout))
    assert log.complete and log.status == "aborted"
    assert "/sensors" not in log.topics  # no tick ran


def test_malformed_command_values_are_rejected_or_clamped_and_counted(tmp_path):
    done = hil("run", str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--duration", "2", "--log-dir", str(tmp_path),
               "--quiet", "--set", 'controller.name="fault_controllers:SendsBadValues"')
    print(done.stdout)
    assert done.returncode == 0, done.stderr
    log = read_run_log(log_path(done.stdout))
    status = log.metadata["run_status"]
    bad_ticks = [k for k in range(2000) if k % 50 == 49]
    kinds = [(k // 50) % 4 for k in bad_ticks]  # NaN, inf, 1e9 V, wrong size
    assert int(status["rejected_commands"]) == sum(1 for c in kinds if c in (0, 1, 3))
    assert int(status["clamped_commands"]) == sum(1 for c in kinds if c == 2)
    applied = np.array([t.valve_voltage for t in log.topics["/truth"]])
    assert np.all(np.isfinite(applied)) and np.abs(applied).max() <= 10.0
    assert len(log.topics["/sensors"]) == 2000  # the bridge ran on


def test_payloads_of_wrong_schema_are_rejected_and_counted(tmp_path):
    peer = SUPPORT / "raw_command_peer.py"
    result = run(CONFIGS / "stewart_pi_traj1_ideal.toml", ["run.duration=1.0", f"run.log_dir={json.dumps(str(tmp_path))}"],
                 quiet=True, out=None,
                 controller=ControllerProcess(lambda config, rig, run_id, endpoint: [sys.executable, str(peer), run_id,
                                                                                  endpoint]))
    assert result.ok
    assert result.counters["rejected_commands"] == 1000 // 25
    assert result.counters["missing_commands"] == 0


@pytest.mark.parametrize("override,key", [
    ("run.duration=-1", "run.duration"),
    ("run.colour=1", "run.colour"),
    ('io.preset="lab"', "io.preset"),
    ("plant.parameters.no_such=1", "plant.parameters.no_such"),
    ("plant.parameters.payload_mass=-5", "payload_mass"),
    ('controller.name="no-such-controller"', "controller.name"),
    ('controller.name="arm-pd"', "controller.name"),
    ("controller.parameters.kp=\"fast\"", "controller.parameters"),
    ("controller.parameters.k_i=5", "controller.parameters.k_i: unknown parameter of stewart-pi; did you mean 'ki'?"),
])
def test_bad_config_fails_before_any_process_starts_naming_the_key(tmp_path, override, key):
    """Nothing starts, and the error names the key (a misspelt controller parameter too)."""
    done = hil("run", str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--log-dir", str(tmp_path), "--set", override)
    assert done.returncode == 2
    assert key in done.stderr
    assert not list(tmp_path.iterdir())  # no log: nothing was started


@pytest.mark.whole_machine
def test_realtime_run_holds_its_ticks(tmp_path):
    """CI timing test: 3 s of CT at 1 kHz wall clock, between two 2 s floors (a bare 1 ms
    sleep loop, io_bridge.run.machine, with idle cores polling as the run's default
    ``poll_idle`` has them) measured on the same machine right before and after.
    Asserted: the late-tick fraction against the worse floor with a margin a loaded shared
    2-core machine meets (load 3-8 from other jobs here); the cores let halt again after."""
    idle_before = cpu_latency_limit()
    before = machine_floor(2.0, busy=False, poll_idle=True)
    result = run(CONFIGS / "stewart_ct_traj1_ideal.toml",
                 ["run.mode=\"realtime\"", "run.duration=3.0", f"run.log_dir={json.dumps(str(tmp_path))}"], quiet=True)
    after = machine_floor(2.0, busy=False, poll_idle=True)
    jitter, latency = result.timing["jitter"], result.timing["latency"]
    late = result.counters["late_commands"] / result.ticks
    floor = max(before["overrun_fraction"], after["overrun_fraction"])
    print(f"realtime CT 3 s ({machine()}): late {late:.2%}, floor's overruns {before['overrun_fraction']:.2%} before, "
          f"{after['overrun_fraction']:.2%} after; jitter p50 {jitter.percentile(50) * 1e6:.0f} us, p99 "
          f"{jitter.percentile(99) * 1e6:.0f} us (floor's p99 {before['sleep_jitter_us']['p99']:.0f} / "
          f"{after['sleep_jitter_us']['p99']:.0f} us); latency p50 {latency.percentile(50) * 1e6:.0f} us, p99 "
          f"{latency.percentile(99) * 1e6:.0f} us; scheduling {result.scheduling}")
    assert result.ok
    assert late <= floor + LATE_MARGIN
    assert "poll_idle" in result.scheduling and cpu_latency_limit() == idle_before
    # the log marks exactly the ticks counted late, and times the loop from tick 0; every tick
    # is there once, in order, though realtime hands them to the log's writer ten at a time
    topics = read_run_log(result.log).topics
    timing = topics["/timing"]
    for topic in ("/timing", "/truth", "/sensors"):
        assert [m.seq for m in topics[topic]] == list(range(result.ticks)), topic
    assert sum(t.late for t in timing) == result.counters["late_commands"]
    assert 0.0 <= timing[0].wall_time < timing[-1].wall_time <= result.wall_time
    assert abs(result.wall_time - result.ticks * 1e-3) < 1.0  # on schedule, startup not counted


#: late ticks the CI timing test allows above the floor's overruns: generous, for a shared
#: 2-core machine with other jobs' load; the README's bench table has what a run measures
LATE_MARGIN = 0.10


def test_ctrl_c_finalises_the_log(tmp_path):
    import signal

    proc = subprocess.Popen([sys.executable, "-m", "io_bridge.cli", "run", str(CONFIGS / "stewart_pi_traj1_ideal.toml"),
                             "--log-dir", str(tmp_path), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV, cwd=ROOT)
    wait_until_ticking(tmp_path)
    time.sleep(0.5)  # well into the run
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 1, stderr
    log = read_run_log(log_path(stdout))
    assert log.complete and log.status == "aborted"
    assert "Ctrl-C" in log.metadata["run_status"]["reason"]
    assert 0 < len(log.topics["/sensors"]) < 20000


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_refuses_a_parameter_it_does_not_know(name):
    cls = CONTROLLERS[name]
    with pytest.raises(ValueError, match=rf"controller.parameters.gian: unknown parameter of {name}; .*known: "):
        cls({"gian": 1.0}, Rig())


def test_arm_pd_refuses_a_gravity_compensation_that_is_not_a_boolean():
    with pytest.raises(ValueError, match="gravity_compensation must be true or false, got 'no'"):
        CONTROLLERS["arm-pd"]({"gravity_compensation": "no"}, Rig())



def test_a_machine_that_stops_both_processes_is_not_a_hung_controller(tmp_path):
    """Lockstep: the controller, then the bridge waiting on it, stopped for longer than
    run.stall_timeout (SIGSTOP, as a loaded VM does to both) and resumed, three times: the run
    goes on and completes with the metrics of a run never stopped.  A controller stopped alone
    for that long is a hung one (test_lost_controller_trips_watchdog_and_log_is_complete)."""
    import os
    import signal

    cmd = [sys.executable, "-m", "io_bridge.cli", "run", str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--duration", "6",
           "--quiet", "--set", "run.stall_timeout=2"]
    run_dir = tmp_path / "stopped"
    bridge = subprocess.Popen([*cmd, "--log-dir", str(run_dir)], stdout=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
    wait_until_ticking(run_dir)
    (controller,) = process_tree(bridge.pid) - {bridge.pid}
    stops = 0
    try:
        for stops in range(1, 4):
            os.kill(controller, signal.SIGSTOP)
            time.sleep(0.05)  # the bridge now waits for the stopped controller's answer
            os.kill(bridge.pid, signal.SIGSTOP)
            time.sleep(3.0)  # past the stall timeout: a wait that counted the stopped time would trip
            os.kill(bridge.pid, signal.SIGCONT)
            time.sleep(0.01)
            os.kill(controller, signal.SIGCONT)
            time.sleep(0.3)
    except ProcessLookupError:
        pass  # the run has ended: its exit code and output tell how
    out, _ = bridge.communicate(timeout=300)
    assert bridge.returncode == 0, out
    assert stops == 3, "the run ended before it was stopped three times"
    never = hil(*cmd[3:], "--log-dir", str(tmp_path / "never"))
    assert metrics_from_log(log_path(out)) == metrics_from_log(log_path(never.stdout))
