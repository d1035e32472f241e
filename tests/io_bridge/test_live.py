"""A live run, driven from other processes as a user drives it: ``hil tune``, ``hil swap`` and
``hil status`` (and the Python API they use, ``connect(run_id)``) against a realtime run;
``[[schedule]]`` changes in lockstep, the same run every time; swaps that must not happen."""

from __future__ import annotations

import os
import re
import signal

import numpy as np
import pytest
from testkit import CONFIGS, HilRun, data_messages, hil, hil_run, log_path

from io_bridge.live.client import LiveError, connect
from io_bridge.log.rundata import read_run

SCHEDULE = ('schedule=[{at=0.5, set={"controller.parameters.kp"=600, "plant.parameters.payload_mass"=50.0}}, '
            '{at=1.5, swap={controller="stewart-ct", shadow_ticks=100, blend_ticks=50}}, '
            '{at=2.5, set={"controller.parameters.k_d"=400}}]')
LIVE_TOPICS = ("/sensors", "/command", "/truth", "/events", "/shadow/command")


def events(run, kind: str) -> list[tuple[float, str, str]]:
    return [e for e in run.events if e[1] == kind]


def tick_of(run, kind: str) -> int:
    (event,) = events(run, kind)
    return int(round(event[0] / run.period))


def valve_steps(run, start: int, stop: int) -> np.ndarray:
    """The largest change of a leg's applied valve voltage [V] from one tick to the next, per
    tick of ticks start..stop (each against the tick before it)."""
    v = np.asarray(run.truth["valve_voltage"])
    return np.abs(np.diff(v[start - 1:stop + 1], axis=0)).max(axis=1)


@pytest.mark.whole_machine
def test_a_realtime_run_is_tuned_read_and_swapped_from_other_processes(tmp_path):
    """The realtime PI run of the README's main job, while it runs: its status and a tune
    through the Python API in this process, ``hil tune``, ``hil swap`` and ``hil status`` as
    a second shell types them; each acknowledged with its tick and in the log's /events.  The
    run is long enough for a loaded machine, and ended with a Ctrl-C once all is done."""
    live = HilRun(str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--mode", "realtime", "--duration", "300",
                  "--log-dir", str(tmp_path), "--quiet")
    run_id = live.run_id()
    with connect(run_id) as run:
        status = run.status()
        assert status["run_id"] == run_id and status["controller"] == "stewart-pi" and status["mode"] == "realtime"
        assert status["tunable"]["controller.parameters.kp"] == 500.0 and 0 <= status["tick"] < 20_000
        assert status["tunable"]["plant.parameters.payload_mass"] == 0.0
        (kp,) = run.tune({"controller.parameters.kp": 600})
        assert (kp.key, kp.old, kp.new) == ("controller.parameters.kp", "500.0", "600.0") and kp.tick > status["tick"]
        with pytest.raises(LiveError, match=r"^controller\.parameters\.kq: not a tunable parameter of stewart-pi; "
                                            r"tunable: ki, kp, l_c$"):
            run.tune(["controller.parameters.kq=1", "controller.parameters.ki=7"])
        with pytest.raises(LiveError, match=r"^io\.position_cutoff: changes nothing: io\.filter_position is off in this run$"):
            run.tune({"io.position_cutoff": 80})
        with pytest.raises(LiveError, match=r"^plant\.parameters\.payload_mass: must be a number"):
            run.tune({"plant.parameters.payload_mass": "heavy"})
        after = run.status()["tunable"]
        assert after["controller.parameters.kp"] == 600.0 and after["controller.parameters.ki"] == 5.0
    tuned = hil("tune", run_id, "plant.parameters.payload_mass=20")
    assert tuned.returncode == 0, tuned.stderr
    payload_tick = int(re.fullmatch(r"plant\.parameters\.payload_mass: 0\.0 -> 20 at tick (\d+)\n", tuned.stdout)[1])
    swapped = hil("swap", run_id, "stewart-ct", "--parameters", "{k_d = 500.0, lam = 300.0}")
    assert swapped.returncode == 0, swapped.stderr
    took, alone = map(int, re.fullmatch(r"stewart-ct in control from tick (\d+), alone from tick (\d+)\n",
                                        swapped.stdout).groups())
    assert alone == took + 100
    with connect(run_id) as run:
        with pytest.raises(LiveError, match=r"^controller\.parameters\.k_d: must be finite and >= 0, got -1$"):
            run.tune({"controller.parameters.k_d": -1})
    shown = hil("status", run_id)
    assert shown.returncode == 0, shown.stderr
    assert "controller: stewart-ct\n" in shown.stdout
    assert "  controller.parameters.k_d = [500.0, 500.0, 500.0" in shown.stdout
    os.killpg(live.process.pid, signal.SIGINT)
    code, stdout, stderr = live.finish()
    assert code == 1 and "run aborted: interrupted (Ctrl-C, SIGINT)" in stdout, stdout + stderr
    run = read_run(log_path(stdout), max_rows=None)
    print(f"kp at tick {kp.tick}, payload at {payload_tick}, swap at {took}; late commands "
          f"{run.info.metadata['run_status']['late_commands']}")
    tunes = {detail: round(t / run.period) for t, _, detail in events(run, "tune")}
    assert tunes == {"controller.parameters.kp: 500.0 -> 600.0": kp.tick,
                     "plant.parameters.payload_mass: 0.0 -> 20": payload_tick}
    assert [e[1] for e in run.events if e[1].startswith("swap")] == ["swap_start", "swap_shadow", "swap", "swap_done"]
    assert tick_of(run, "swap") == took and events(run, "abort")[0][2] == "interrupted (Ctrl-C, SIGINT)"
    # the controllers' commands around the swap: the new one's in shadow and the old one's in the blend
    shadow = sorted(seq for seq, _ in run_commands(log_path(stdout), "/shadow/command"))
    assert shadow[0] >= tick_of(run, "swap_shadow") - 1 and shadow[-1] >= took and len(shadow) >= 200
    # bumpless as far as a shared machine lets a realtime run be: a late answer holds a command and
    # the next one catches up, so the per-tick bound (0.2 V) is the lockstep swap's below; here the
    # median step of the blend, the machine's late ticks in it printed
    steps = valve_steps(run, took, alone)
    late = np.asarray(run.timing["late"], bool)[took:alone].sum()
    print(f"blend: largest step {steps.max():.3f} V, median {np.median(steps):.4f} V, {late} of {alone - took} late")
    assert np.median(steps) <= 0.05


def run_commands(path, topic: str) -> list[tuple[int, list[float]]]:
    """(seq, volts) of every record of a command topic of a log."""
    from controller_service.protocol import messages

    out = []
    for _, data in data_messages(path, (topic,)).get(topic, []):
        msg = messages.StewartCommand.FromString(data)
        out.append((msg.seq, list(msg.valve_voltage)))
    return out


@pytest.fixture(scope="module")
def scheduled(tmp_path_factory):
    """The same lockstep run with a scheduled tune, swap and tune, twice, and once without the
    schedule: 3 s of PI on Trajectory 1, ideal I/O."""
    root = tmp_path_factory.mktemp("scheduled")
    first, second = (hil_run("stewart_pi_traj1_ideal", root / name, SCHEDULE, duration=3.0)[2] for name in "ab")
    plain = hil_run("stewart_pi_traj1_ideal", root / "plain", duration=3.0)[2]
    return first, second, plain


def test_a_scheduled_tune_and_swap_in_lockstep_are_byte_identical_run_to_run(scheduled):
    first, second, _ = scheduled
    a, b = data_messages(first, LIVE_TOPICS), data_messages(second, LIVE_TOPICS)
    assert set(a) == set(LIVE_TOPICS) and len(a["/shadow/command"]) == 150
    assert a == b
    run = read_run(first)
    assert [(round(t / run.period), d) for t, _, d in events(run, "tune")] == [
        (500, "controller.parameters.kp: 500.0 -> 600.0"), (500, "plant.parameters.payload_mass: 0.0 -> 50.0"),
        (2500, "controller.parameters.k_d: [500.0, 500.0, 500.0, 500.0, 500.0, 500.0] -> "
               "[400.0, 400.0, 400.0, 400.0, 400.0, 400.0]")]
    assert (tick_of(run, "swap_shadow"), tick_of(run, "swap"), tick_of(run, "swap_done")) == (1400, 1500, 1549)


def test_a_tune_reaches_the_controller_with_the_sensors_of_its_tick(scheduled):
    """The run is the plain one up to tick 499; the sensors of tick 500 carry kp = 600, and the
    command answering them is the one a PI controller fed the logged sensors gives with kp set
    to 600 just before its step 500 (and not at 499 or 501)."""
    from controller_service.controllers.base import Rig
    from controller_service.controllers.stewart_pi import StewartPI
    from controller_service.protocol import messages
    from controller_service.protocol.measurement import from_sensors

    first, _, plain = scheduled
    tuned, untuned = data_messages(first), data_messages(plain)
    assert tuned["/command"][:500] == untuned["/command"][:500]
    reference = read_run(first).reference["leg"]
    sensors = [messages.StewartSensors.FromString(data) for _, data in tuned["/sensors"][:502]]
    for k, msg in enumerate(sensors):
        msg.reference.leg.extend(reference[k])  # the log leaves the reference out; readers recompute it
    assert [(s.key, s.value_json) for s in sensors[500].tune] == [("kp", "600.0")]
    assert not sensors[499].tune and not sensors[501].tune
    logged = [messages.StewartCommand.FromString(data).valve_voltage for _, data in tuned["/command"][:502]]

    def commands(tune_at: int) -> list:
        pi, out = StewartPI({"kp": 500.0, "ki": 5.0}, Rig(period=1e-3)), []
        for k, msg in enumerate(sensors):
            if k == tune_at:
                pi.tune("kp", 600.0)
            out.append(pi.step(from_sensors(msg)).volts)
        return out

    np.testing.assert_allclose(commands(500), logged, rtol=1e-6)
    assert not np.allclose(commands(499)[499], logged[499], rtol=1e-6)  # a tick early: 499 with kp = 600
    assert not np.allclose(commands(501)[500], logged[500], rtol=1e-6)  # a tick late: 500 with kp = 500


def test_the_blend_applies_the_two_controllers_commands_in_proportion(scheduled):
    """Ticks T .. T + 49 of the swap (ideal I/O: the command reaches the plant unchanged):
    applied = a u_new + (1 - a) u_old, a = (j + 1) / 50, u_new on /command, u_old on /shadow/command."""
    first, _, _ = scheduled
    run = read_run(first)
    new, old = dict(run_commands(first, "/command")), dict(run_commands(first, "/shadow/command"))
    applied = np.asarray(run.truth["valve_voltage"])
    for j in range(50):
        k = 1500 + j
        a = (j + 1) / 50
        np.testing.assert_allclose(applied[k], a * np.asarray(new[k]) + (1 - a) * np.asarray(old[k]), rtol=1e-12)
    assert 1550 not in old and min(old) == 1400  # the new one's shadow from 1400, the old one's blend to 1549


def test_review_shows_the_swap_and_the_commands_not_applied_beside_the_applied_ones(scheduled, tmp_path):
    """``hil review`` of the scheduled run: ``valves/not_applied`` holds every /shadow/command
    record (the new controller's in its shadow, the old one's in the blend) at its tick, and
    the event log has the tunes and the swap's steps."""
    from rrd import Rrd

    first, _, _ = scheduled
    done = hil("review", str(first), "--rrd", str(tmp_path / "run.rrd"))
    assert done.returncode == 0, done.stderr
    rrd = Rrd(tmp_path / "run.rrd")
    shadow = run_commands(first, "/shadow/command")
    np.testing.assert_allclose(rrd.times("/valves/not_applied"), [seq * 1e-3 for seq, _ in shadow], atol=1e-9)
    np.testing.assert_allclose(np.array(rrd.column("/valves/not_applied", "Scalars:scalars")),
                               [volts for _, volts in shadow])
    logged = "\n".join(" ".join(map(str, text)) for text in rrd.column("/events", "TextLog:text"))
    for kind in ("tune", "swap_shadow", "swap", "swap_done"):
        assert re.search(rf"\b{kind}\b", logged), kind


@pytest.mark.parametrize("controller, why", [
    ("fault_controllers:DiesAtStart", "its process ended before its hello"),
    ("fault_controllers:SendsOnlyBadValues", "its command was rejected in shadow: non-finite"),
    ("fault_controllers:DiesMidRun", "its process ended in shadow|no answer to tick"),
])
def test_a_new_controller_that_fails_is_never_switched_in(tmp_path, scheduled, controller, why):
    """A scheduled swap at 1.0 s to a controller whose process dies before its hello, that
    answers NaN in shadow, or that dies in shadow (all from 0.5 s): the swap fails with the
    reason, the PI keeps control, and the plant's run is the plain run's, tick for tick."""
    _, _, plain = scheduled
    swap = f'schedule=[{{at=1.0, swap={{controller="{controller}"}}}}]'
    _, run, path = hil_run("stewart_pi_traj1_ideal", tmp_path, swap, duration=3.0)
    (failed,) = events(run, "swap_failed")
    assert re.search(why, failed[2]) and failed[2].endswith("; stewart-pi keeps control")
    assert not events(run, "swap")
    assert data_messages(path, ("/truth", "/command")) == data_messages(plain, ("/truth", "/command"))


def test_live_commands_name_what_they_cannot_do_in_one_line(tmp_path):
    for args, message in ((("tune", "no_such_run", "controller.parameters.kp=1"),
                           "hil tune: no live run 'no_such_run' on this machine for this user"),
                          (("tune", "no_such_run", "kp"), "hil tune: 'kp': a setting looks like KEY=VALUE"),
                          (("status", "no_such_run"), "hil status: no live run 'no_such_run'"),
                          (("swap", "no_such_run", "stewart-ct", "--parameters", "[1]"),
                           "hil swap: --parameters '[1]': a JSON object or a TOML inline table")):
        done = hil(*args)
        assert done.returncode == 2 and done.stderr.startswith(message) and done.stderr.count("\n") == 1, done.stderr


def test_the_bundled_swap_example_swaps_bumplessly_and_then_tracks_as_computed_torque(tmp_path, bundled_run):
    """``stewart_pi_to_ct_swap`` as bundled (PI on Trajectory 1, MicroLabBox I/O, computed torque
    in control at 10 s, 20 s), in lockstep so that its figures hold on any machine (realtime:
    ``hil bench swap``): every leg's applied valve command steps by at most 0.2 V from the tick
    before the swap to the blend's end, and the joints RMSE after the blend is within 10 % of
    the computed-torque run's over the same span."""
    _, swap, _ = hil_run("stewart_pi_to_ct_swap", tmp_path, 'run.mode="lockstep"')
    _, ct, _ = bundled_run("stewart_ct_traj1_microlabbox")
    assert (tick_of(swap, "swap_shadow"), tick_of(swap, "swap"), tick_of(swap, "swap_done")) == (9800, 10000, 10099)
    steps = np.abs(np.diff(np.asarray(swap.truth["valve_voltage"])[9999:10101], axis=0)).max(axis=0)

    def rmse_after(run) -> float:
        error = np.asarray(run.reference["leg"]) - np.asarray(run.truth["leg_length"])
        return float(np.sqrt(np.mean(error[10100:] ** 2)))

    ratio = rmse_after(swap) / rmse_after(ct)
    print(f"largest valve steps at the swap {np.round(steps, 4)} V; joints RMSE after it {rmse_after(swap) * 1e3:.4f} "
          f"mm, computed torque from the start {rmse_after(ct) * 1e3:.4f} mm (ratio {ratio:.3f})")
    assert np.all(steps <= 0.2) and 0.9 <= ratio <= 1.1
