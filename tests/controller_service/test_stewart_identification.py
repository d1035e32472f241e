"""Identification on the Stewart plant (Vargas (2021), section 6.2;
docs/models/stewart-identification.md): the test-bench configuration of the FMU, the
open-loop signal generator, and the three experiments run through the bridge (real controller
processes over zenoh) and identified from the logged sensors and commands only.  True values
come from plant_fmu/stewart/model.toml.

Spans are shortened for CI (each shortening is stated where it is made); the full
experiments are the configs in hil_configs/stewart_ident_*.toml.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from testkit import hil

from controller_service.controllers.base import Rig, StewartMeasurement
from controller_service.controllers.stewart_openloop import StewartOpenLoop
from controller_service.identification import stewart as ident
from plant_fmu.params import StewartParams
from hil_configs import bundled
from io_bridge.analysis.metrics import SEED_TABLE_7_6, format_table, metrics_from_log
from io_bridge.config.toml import overlay_overrides
from io_bridge.experiments import identify_stewart as ids
from io_bridge.run.launch import run
from io_bridge.run.plant import PlantError, PlantFMU

# The plant of these tests: model.toml with the Stribeck levels and the dead zone moved off the
# seed's identified values (which model.toml's defaults equal), so that no seed value can pass
# for an estimate.  The flow runs are compensated with the identified dead zone.
PLANT = {"F_c_pos": 130.0, "F_s_pos": 310.0, "F_c_neg": 95.0, "F_s_neg": 200.0, "zmd": 0.12, "zme": 0.08}
PLANT_SET = [f"plant.parameters.{k}={v}" for k, v in PLANT.items()]
TRUE = StewartParams.defaults(**PLANT)  # the FMU's parameters in these tests
DAC_STEP = 20.0 / 2**16  # V, one step of the 16-bit DAC over +-10 V

# CI spans.  Dead zone: a 10 s period instead of 100 s (one period plus 0.5 s).  Measured with
# ideal I/O and the dead zone at 0.1 V: the full 100 s run and this one both give zmd and zme
# within 0.001 mV (a fit without the rod's displacement is 0.49 and 0.26 mV low).
DEADZONE_FAST = ["controller.parameters.omega=0.6283185307179586", "run.duration=10.5"]
FLOW_SHORT = ["run.duration=8.0"]  # 1.3 periods of the 1 rad/s sine
FRICTION_SHORT = ["controller.parameters.volts=[0.5, 1.0, 1.7, 3.0, 5.5]", "controller.parameters.segment_time=1.0",
                  "run.duration=10.0"]


def experiment(name: str, preset: str, log_dir, overrides=()) -> ids.Experiment:
    overrides = [*PLANT_SET, *overrides, f"run.log_dir={json.dumps(str(log_dir))}"]
    return ids.Experiment(ids.run_experiment(name, 1, preset, overrides=overrides), 1)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Where this module's experiments write their logs."""
    return tmp_path_factory.mktemp("identification")


def identified_dead_zone(result: dict) -> tuple[float, float, str]:
    return result["parameters"]["zmd"], result["parameters"]["zme"], "identified"


# ---------------------------------------------------------------- the FMU's test bench


def _bench(parameters: dict, volts, ticks: int):
    with PlantFMU("StewartHydraulic") as plant:
        plant.set_parameters({"test_bench_leg": 2, "friction_model": 2, "solver": "rk4", "step_size": 2.5e-5,
                              **parameters})  # as the hil_configs/stewart_ident_*.toml
        plant.initialize()
        first = plant.outputs()
        for k in range(ticks):
            plant.set_input("valve_voltage", volts)
            plant.step(k * 1e-3, 1e-3)
        return first, plant.outputs()


def test_bench_leg_moves_alone_and_the_others_hold():
    first, last = _bench({}, [3.0, 1.0, 3.0, -3.0, 3.0, 3.0], 300)
    np.testing.assert_allclose(first["leg_length"], TRUE.l_min + TRUE.stroke / 2, atol=5e-5)  # mid-stroke (home pose)
    # at rest the rod's weight is held: P1 A_1 - P2 A_2 = m_p g
    np.testing.assert_allclose(first["hydraulic_force"], TRUE.m_p * TRUE.g, rtol=1e-9)
    assert last["leg_length"][1] - first["leg_length"][1] > 0.005  # leg 2 extends at 1 V
    others = np.delete(np.arange(6), 1)
    np.testing.assert_allclose(last["leg_length"][others], first["leg_length"][others], atol=1e-9)
    np.testing.assert_allclose(last["P1"][others], first["P1"][others], rtol=1e-9)  # valves ignored: sealed
    assert abs(last["friction_force"][1]) == pytest.approx(TRUE.F_coulomb, rel=1e-3)  # Coulomb, sliding


def test_bench_leg_out_of_range_is_refused():
    with pytest.raises(PlantError, match="test_bench_leg = 7"):
        _bench({"test_bench_leg": 7}, np.zeros(6), 1)


# ---------------------------------------------------------------- the signal generator


def _measurement(t: float, leg_length) -> StewartMeasurement:
    z = np.zeros(6)
    return StewartMeasurement(0, t, np.asarray(leg_length, float), z, z, z, z, z, z, z, z, z)


def test_openloop_sine_on_one_leg():
    c = StewartOpenLoop({"leg": 3, "amplitude": 1.5, "omega": 1.0}, Rig())
    u = c.step(_measurement(0.5, np.full(6, 0.684))).volts
    assert u[2] == pytest.approx(1.5 * math.sin(0.5)) and np.count_nonzero(u) == 1


def test_openloop_shuttle_reverses_at_the_band_and_ends_closed():
    c = StewartOpenLoop({"waveform": "shuttle", "volts": [1.0, 2.0], "band": [0.1, 0.2], "segment_time": 5.0}, Rig())
    mid, high, low = 0.534 + 0.15, 0.534 + 0.21, 0.534 + 0.09
    assert c.step(_measurement(0.0, np.full(6, mid))).volts[0] == 1.0
    assert c.step(_measurement(0.1, np.full(6, high))).volts[0] == -1.0  # beyond x_hi: retract
    assert c.step(_measurement(0.2, np.full(6, low))).volts[0] == 2.0  # beyond x_lo: next opening
    assert c.step(_measurement(5.3, np.full(6, mid))).volts[0] == -2.0  # segment_time
    assert c.step(_measurement(10.4, np.full(6, mid))).volts[0] == 0.0  # done


@pytest.mark.parametrize("parameters, message", [
    ({"leg": 0}, "leg must be an integer 1..6"),
    ({"waveform": "square"}, "waveform must be one of"),
    ({"amplitude": 11.0}, "amplitude must be a number of volts"),
    ({"omega": -1.0}, "omega must be > 0"),
    ({"volts": 1.0}, "volts is only for"),
    ({"waveform": "constant", "omega": 1.0}, "omega is only for waveform = 'sine'"),
    ({"waveform": "shuttle"}, "non-empty list"),
    ({"waveform": "shuttle", "volts": [1.0], "band": [0.2, 0.1]}, "x_lo < x_hi"),
    ({"gain": 1.0}, "unknown parameter of stewart-openloop"),
])
def test_openloop_parameters_are_checked(parameters, message):
    with pytest.raises(ValueError, match=message):
        StewartOpenLoop(parameters, Rig())


# ---------------------------------------------------------------- experiments through the bridge


@pytest.fixture(scope="module")
def deadzone_ideal(logs):
    return ids.identify_deadzone(experiment("deadzone", "ideal", logs, DEADZONE_FAST))


@pytest.fixture(scope="module")
def deadzone_microlabbox(logs):
    return ids.identify_deadzone(experiment("deadzone", "microlabbox", logs, DEADZONE_FAST))


@pytest.fixture(scope="module")
def flow_ideal(deadzone_ideal, logs):
    return ids.identify_flow(experiment("flow", "ideal", logs, FLOW_SHORT), identified_dead_zone(deadzone_ideal))


@pytest.fixture(scope="module")
def flow_microlabbox(deadzone_microlabbox, logs):
    return ids.identify_flow(experiment("flow", "microlabbox", logs, FLOW_SHORT), identified_dead_zone(deadzone_microlabbox))


@pytest.fixture(scope="module")
def friction_microlabbox(logs):
    return ids.identify_friction(experiment("friction", "microlabbox", logs, FRICTION_SHORT))


@pytest.fixture(scope="module")
def friction_ideal(logs):
    return ids.identify_friction(experiment("friction", "ideal", logs, FRICTION_SHORT))


def test_dead_zone_ideal_within_one_dac_step(deadzone_ideal):
    # one DAC step is what is asked; with the rod's displacement in the fit it is exact to
    # about 1 uV (measured), so a thirtieth of a step is asserted
    assert abs(deadzone_ideal["parameters"]["zmd"] - TRUE.zmd) < DAC_STEP / 30
    assert abs(deadzone_ideal["parameters"]["zme"] - TRUE.zme) < DAC_STEP / 30


def test_dead_zone_microlabbox_within_stated_bound(deadzone_microlabbox):
    # measured on this 10 s sine over io.seed 1..6 and dead zones 0.12 / 0.08 and 0.1 / 0.1 V
    # (README): zmd and zme (one edge each) within 20 mV
    assert abs(deadzone_microlabbox["parameters"]["zmd"] - TRUE.zmd) < 0.020
    assert abs(deadzone_microlabbox["parameters"]["zme"] - TRUE.zme) < 0.020
    # one period: one edge per side (the crossing from rest at t = 0 is not one), and it says so
    assert [e["side"] for e in deadzone_microlabbox["edges"]] == ["zme", "zmd"]
    assert all(row[4] == "1 edge only: no spread" for row in deadzone_microlabbox["rows"])


def test_the_default_dead_zone_command_finds_the_dead_zone(tmp_path):
    """``hil identify stewart --experiment deadzone --leg 3`` as a user runs it: the seed's 100 s
    sine with MicroLabBox I/O, the config's 210 s.  An edge at the crossing from rest (t = 0.003 s)
    would give zmd 0.0395 V here (true 0.1 V): the four edges held are the sine's.  All six legs:
    docs/results/identification.md."""
    out = tmp_path / "deadzone.json"
    done = hil("identify", "stewart", "--experiment", "deadzone", "--leg", "3", "--log-dir", str(tmp_path),
               "--json", str(out), timeout=1800)
    assert done.returncode == 0, done.stdout + done.stderr
    print(done.stdout)
    result = json.loads(out.read_text())
    true = StewartParams.defaults()
    assert abs(result["parameters"]["zmd"] - true.zmd) < 0.020
    assert abs(result["parameters"]["zme"] - true.zme) < 0.020
    assert sorted((e["side"], round(e["time"])) for e in result["edges"]) == [("zmd", 100), ("zmd", 200),
                                                                               ("zme", 50), ("zme", 150)]


def test_least_squares_recovers_constant_coefficients_and_beta(logs):
    """On a plant with constant coefficients (flow_model = constant) the Sohl-Bobrow least
    squares of Vargas (2021), eqs. (6.5) .. (6.10) recovers c1..c4 within 2 % and beta_c, well
    conditioned."""
    e = experiment("flow", "ideal", logs, [*FLOW_SHORT, 'plant.parameters.flow_model="constant"'])
    data = ident.flow_data(e.x, e.p1, e.p2, e.u, e.dt, e.p, TRUE.zmd, TRUE.zme)
    (ls1, ls2) = ident.flow_least_squares(data, e.p)
    np.testing.assert_allclose([*ls1.c, *ls2.c], TRUE.c_const, rtol=0.02)
    for ls in (ls1, ls2):
        assert ls.beta_c == pytest.approx(TRUE.beta_c, rel=0.05)
        assert ls.condition_scaled < 10 and max(ls.rel_std) < 0.05


def test_velocity_law_recovers_the_flow_coefficients(flow_ideal):
    """c_i(|x_d|) within 2 % of the FMU's law over the speeds the experiment reaches."""
    for i, law in enumerate(flow_ideal["velocity_law"]):
        speeds = np.linspace(0.0, law["v_max"], 50)
        true = TRUE.c_slope[i] * np.minimum(speeds, TRUE.c_vsat[i]) + TRUE.c_zero[i]
        fitted = law["slope"] * np.minimum(speeds, law["v_sat"]) + law["c0"]
        np.testing.assert_allclose(fitted, true, rtol=0.02)


def test_velocity_law_microlabbox_within_stated_bound(flow_microlabbox):
    """MicroLabBox I/O: c_i(|x_d|) within 3 % of the FMU's law (measured on this 8 s run: 0.3,
    0.9, 1.1 and 2.2 % for c1..c4; the ADC, noise and filters of the pressures and positions)."""
    for i, law in enumerate(flow_microlabbox["velocity_law"]):
        speeds = np.linspace(0.0, law["v_max"], 50)
        true = TRUE.c_slope[i] * np.minimum(speeds, TRUE.c_vsat[i]) + TRUE.c_zero[i]
        fitted = law["slope"] * np.minimum(speeds, law["v_sat"]) + law["c0"]
        np.testing.assert_allclose(fitted, true, rtol=0.03)


@pytest.mark.parametrize("preset", ["ideal", "microlabbox"])
def test_velocity_law_explains_the_flows_better_than_constants(preset, flow_ideal, flow_microlabbox):
    result = flow_ideal if preset == "ideal" else flow_microlabbox
    for chamber, r in result["residuals"].items():
        print(f"{preset}, {chamber}: rms flow residual, constant c_i {r['constant'] * 1e6:.3f} cm^3/s, "
              f"velocity law {r['velocity_law'] * 1e6:.3f} cm^3/s")
        assert r["velocity_law"] < 0.5 * r["constant"], chamber


def test_least_squares_beta_is_ill_posed_on_the_velocity_dependent_plant(flow_ideal):
    """The finding of Vargas (2021), section 6.2.5: with constant coefficients fitted to a valve
    whose coefficients vary with the speed, beta_c comes out wrong (the thesis' was negative)."""
    betas = [r["beta_c"] for r in flow_ideal["least_squares"]]
    assert any(b < 0 or abs(b / TRUE.beta_c - 1) > 0.3 for b in betas)
    assert flow_ideal["parameters"]["beta_c"] == ids.SEED["beta_c"]  # then the seed's 8e8 Pa is kept


def test_friction_levels_ideal_within_5_percent(friction_ideal):
    for name in ("F_c_pos", "F_s_pos", "F_c_neg", "F_s_neg", "v_stribeck"):
        assert friction_ideal["parameters"][name] == pytest.approx(getattr(TRUE, name), rel=0.05), name


def test_friction_levels_microlabbox_within_the_pressure_offset_bound(friction_microlabbox):
    """MicroLabBox I/O: every level within 5 % plus the force the pressure-sensor offsets can
    fake, 0.5 bar (A_1 + A_2) = 36 N (measured: +18, +16, -18, -23 N, one common force offset);
    the Stribeck speed, which no offset moves, within 5 %."""
    offset = 0.5e5 * (TRUE.A_1 + TRUE.A_2)
    for name in ("F_c_pos", "F_s_pos", "F_c_neg", "F_s_neg"):
        got, true = friction_microlabbox["parameters"][name], getattr(TRUE, name)
        print(f"{name}: identified {got:.1f} N, true {true:.1f} N")
        assert abs(got - true) < 0.05 * true + offset, name
    assert friction_microlabbox["parameters"]["v_stribeck"] == pytest.approx(TRUE.v_stribeck, rel=0.05)


# ---------------------------------------------------------------- identify, then control


def test_ct_with_identified_parameters_tracks_at_least_as_well_as_the_seeds_ct_simulation(
        tmp_path, deadzone_ideal, flow_ideal, friction_ideal):
    """CT (Trajectory 1, ideal I/O, the seed's 20 s) with the identified set in its model,
    compensating the identified Stribeck curve (``hil run --overlay FILE``), against the
    seed's CT simulation column of Table 7.6 (translation, rotation, joints: RMSE and EMA)."""
    path = tmp_path / "identified.toml"
    for result in (deadzone_ideal, flow_ideal, friction_ideal):
        ids.write_parameters(path, result, "test")
    overlay = [o for o in overlay_overrides(path) if o.startswith("controller.")]  # the plant keeps its truth
    assert 'controller.parameters.friction_compensation="stribeck"' in overlay
    result = run(bundled("stewart_ct_traj1_ideal"), [f'run.log_dir="{tmp_path}"', *PLANT_SET, *overlay],
                 quiet=True, out=None)
    assert result.ok
    m = metrics_from_log(result.log)
    (t_rmse, t_ema), (r_rmse, r_ema), (j_rmse, j_ema) = SEED_TABLE_7_6["CT, Trajectory 1, simulation"]
    print(format_table("CT, identified model, Stribeck compensation", m))
    assert m["translation_rmse_m"] * 1e3 <= t_rmse and m["translation_max_m"] * 1e3 <= t_ema
    assert m["rotation_rmse_deg"] <= r_rmse and m["rotation_max_deg"] <= r_ema
    assert m["joint_rmse_m"] * 1e3 <= j_rmse and m["joint_max_m"] * 1e3 <= j_ema


def test_hil_identify_stewart_writes_json_and_a_parameter_overlay(tmp_path, capsys):
    from io_bridge.cli import main

    out, params = tmp_path / "flow.json", tmp_path / "identified.toml"
    assert main(["identify", "stewart", "--experiment", "flow", "--preset", "ideal", "--duration", "4",
                 "--log-dir", str(tmp_path), "--json", str(out), "--write-parameters", str(params)]) == 0
    printed = capsys.readouterr().out
    assert "c_slope" in printed or "c1" in printed
    doc = json.loads(out.read_text())
    assert doc["experiment"] == "flow" and doc["preset"] == "ideal"
    overlay = overlay_overrides(params)
    assert any(o.startswith("controller.parameters.model.c_slope=") for o in overlay)
    assert any(o.startswith("plant.parameters.c_slope=") for o in overlay)
