"""What a live change may touch, checked before anything changes (io_bridge.live.tuning),
``[[schedule]]`` tables as the config reads them, and the operator credentials a live run
leaves for its user (io_bridge.live.registry)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from types import SimpleNamespace

import pytest
from testkit import CONFIGS

from controller_service.microlabbox.signals import butter1
from io_bridge.config.load import load_config
from io_bridge.config.schedule import Entry, SwapSpec, schedule_of
from io_bridge.errors import ConfigError, HilError
from io_bridge.live import registry
from io_bridge.live.tuning import LiveState, plan
from io_bridge.run.launch import check, prepare
from io_bridge.run.rig import make_rig


@pytest.fixture
def live_run():
    """A Stewart run's parts as the bridge holds them (MicroLabBox I/O: filters and noise on),
    and its live state under computed torque."""
    config, plant = prepare(CONFIGS / "stewart_ct_traj1_microlabbox.toml")
    rig = make_rig(config, plant)
    state = LiveState.of("stewart-ct", config.controller.parameters.to_dict(), rig.controller_rig())
    yield SimpleNamespace(config=config, rig=rig, plant=plant), state
    plant.close()


def message(exc: pytest.ExceptionInfo) -> str:
    key, text = exc.value.errors[0]
    return f"{key}: {text}"


def test_a_controller_change_is_checked_by_the_controller_and_changes_nothing_until_applied(live_run):
    run, state = live_run
    checked = plan(run, state, [("controller.parameters.k_d", [400.0] * 5 + [410.0])])
    (change,) = checked.changes
    assert change.controller == ("k_d", [400.0] * 5 + [410.0]) and change.new.endswith("410.0]")
    assert checked.state.parameters["k_d"][5] == 410.0 and checked.state.twin.tunables()["k_d"][5] == 410.0
    assert state.tunables()["k_d"] == [500.0] * 6 and "k_d" in state.parameters  # the state it started from
    assert change.apply() == [500.0] * 6  # the old value, for the event
    with pytest.raises(ConfigError) as exc:
        plan(run, state, [("controller.parameters.k_d", -3.0)])
    assert message(exc) == "controller.parameters.k_d: must be finite and >= 0, got -3.0"
    with pytest.raises(ConfigError) as exc:
        plan(run, state, [("controller.parameters.k_t", 100.0), ("controller.parameters.backend", "numpy")])
    assert message(exc).startswith("controller.parameters.backend: not a tunable parameter of stewart-ct")


def test_a_plant_change_names_a_tunable_fmu_parameter_and_a_number(live_run):
    run, state = live_run
    (change,) = plan(run, state, [("plant.parameters.payload_mass", 80)]).changes
    assert run.plant.get_parameter("payload_mass") == 0.0  # checked, not applied
    assert change.apply() == 0.0 and run.plant.get_parameter("payload_mass") == 80.0
    for key, value, why in (("plant.parameters.m", 100.0, "plant.parameters.m: not a tunable parameter of "
                                                           "StewartHydraulic"),
                            ("plant.parameters.payload_mass", True, "plant.parameters.payload_mass: must be a number"),
                            ("run.period", 0.002, "run.period: not tunable while the run runs")):
        with pytest.raises(ConfigError) as exc:
            plan(run, state, [(key, value)])
        assert message(exc).startswith(why)


def test_an_io_change_touches_only_what_may_change_live(live_run):
    run, state = live_run
    checked = plan(run, state, [("io.position_cutoff", 80.0)])
    assert [c.key for c in checked.changes] == [f"io.sensor.leg_length_{i}.cutoff" for i in range(1, 7)]
    assert checked.state.io_overrides == ["io.position_cutoff=80.0"]
    assert checked.changes[0].apply() == 100.0
    channel = run.rig.io._sensors[0].filter  # the compiled chain's first leg filter now has the new coefficients
    (b0, b1), (_, a1) = butter1(80.0, run.config.run.period)
    assert (channel.b0, channel.b1, channel.a1) == (b0, b1, a1)
    again = plan(run, checked.state, [("io.position_cutoff", 60.0)])  # from the state with the first change
    assert again.changes[0].apply() == 80.0
    for setting, why in ((("io.adc_bits", 12), "io.adc_bits: changes io.sensor."),
                         (("io.filter_pressure", False), "io.filter_pressure: would switch io.sensor."),
                         (("io.position_cutoff", 1e9), "io.position_cutoff: must be < pi / run.period"),
                         (("io.position_cutoff", 100.0), "io.position_cutoff: changes nothing: the run has this value already")):
        with pytest.raises(ConfigError) as exc:
            plan(run, state, [setting])
        assert message(exc).startswith(why), message(exc)


def test_a_request_is_all_or_nothing(live_run):
    run, state = live_run
    with pytest.raises(ConfigError) as exc:
        plan(run, state, [("controller.parameters.k_d", 400.0), ("plant.parameters.payload_mass", 50.0),
                          ("io.adc_bits", 12)])
    assert message(exc).startswith("io.adc_bits")
    assert run.plant.get_parameter("payload_mass") == 0.0 and state.tunables()["k_d"] == [500.0] * 6


def schedule_errors_of(*tables: str) -> list[tuple[str, str]]:
    with pytest.raises(ConfigError) as exc:
        load_config(CONFIGS / "stewart_pi_traj1_ideal.toml", [f"schedule=[{', '.join(tables)}]"])
    return exc.value.errors


def test_schedule_tables_read_nested_and_quoted_keys_in_time_order():
    config = load_config(CONFIGS / "stewart_pi_traj1_ideal.toml", [
        'schedule=[{at=9.0, swap={controller="stewart-ct", blend_ticks=20}}, '
        '{at=2.0, set={controller={parameters={kp=600}}, "io.saturation_limit"=8.0}}]'])
    assert schedule_of(config) == [
        Entry(2.0, (("controller.parameters.kp", 600), ("io.saturation_limit", 8.0)), None, "schedule[2]"),
        Entry(9.0, (), SwapSpec("stewart-ct", {}, 200, 20), "schedule[1]")]


def test_schedule_tables_that_cannot_work_are_named_before_anything_starts(tmp_path):
    assert schedule_errors_of("{at=1.0}") == [("schedule[1]", "give one of set = {...} or swap = {...}")]
    assert schedule_errors_of('{at=25.0, set={"controller.parameters.kp"=1}}') == [
        ("schedule[1].at", "must be < run.duration (20), got 25")]
    assert schedule_errors_of('{at=1.0, swap={controler="stewart-ct"}}') == [
        ("schedule[1].swap.controler", "unknown key of a swap; did you mean 'controller'?"),
        ("schedule[1].swap.controller", "required")]
    assert schedule_errors_of('{at=1.0, set={"plant.parameters.payload"=3}}') == [
        ("schedule[1].set.plant.parameters.payload", "no tunable FMU parameter 'payload'; did you mean "
                                                      "'payload_mass'?")]
    # what only the run's controller and I/O can tell: checked as hil run starts, before any process
    path = tmp_path / "scheduled.toml"
    path.write_text((CONFIGS / "stewart_pi_traj1_ideal.toml").read_text()
                    + '\n[[schedule]]\nat = 1.0\nswap = {controller = "stewart-ct"}\n'
                      '\n[[schedule]]\nat = 2.0\nset = {"controller.parameters.kp" = 600}\n')
    with pytest.raises(ConfigError) as exc:
        check(path)
    assert exc.value.errors == [("schedule[2].set.controller.parameters.kp",
                                 "not a tunable parameter of stewart-ct; tunable: k_a, k_d, k_t, lam")]
    with pytest.raises(ConfigError) as exc:
        check(CONFIGS / "stewart_pi_traj1_ideal.toml", ['schedule=[{at=1.0, swap={controller="arm-pd"}}]'])
    assert exc.value.errors[0][0] == "schedule[1].swap.controller" and "controls the arm" in exc.value.errors[0][1]


def test_a_live_runs_access_is_its_users_alone_and_goes_with_the_run(tmp_path, monkeypatch):
    monkeypatch.setenv("HIL_RUNS_DIR", str(tmp_path / "runs"))
    from controller_service.protocol.access import new_credentials

    credentials = new_credentials("operator")
    path = registry.publish("r1", "tcp/127.0.0.1:7447", credentials, tmp_path / "r1.mcap")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    access = registry.lookup("r1")
    assert (access.endpoint, access.credentials, access.pid, access.log) == (
        "tcp/127.0.0.1:7447", credentials, os.getpid(), tmp_path / "r1.mcap")
    with pytest.raises(HilError, match=r"^no live run 'r2' on this machine for this user; live: r1$"):
        registry.lookup("r2")
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    data = json.loads(path.read_text())
    path.write_text(json.dumps({**data, "pid": int(ended.stdout)}))  # a bridge that has exited
    with pytest.raises(HilError, match=r"^run 'r1' has ended$"):
        registry.lookup("r1")
    assert not path.exists()
    registry.withdraw("r1")  # nothing left: no error
    registry.publish("r3", "tcp/127.0.0.1:7447", credentials, tmp_path / "r3.mcap")
    killed = registry.publish("r4", "tcp/127.0.0.1:7447", credentials, tmp_path / "r4.mcap")
    killed.write_text(json.dumps({**json.loads(killed.read_text()), "pid": int(ended.stdout)}))  # killed, not withdrawn
    assert registry.live_runs() == ["r3"] and not killed.exists()
