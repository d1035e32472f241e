"""FMI 3.0 beside FMI 2.0, both built from the same model.toml (docs/models/fmus.md#fmi3):
fmpy's validator passes both, the 3.0 FMUs have array variables, both versions simulate
identically (Co-Simulation and Model Exchange), and the bridge runs either (``[plant]
fmi_version``)."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from testkit import CONFIGS, hil, log_path

from io_bridge.config.load import load_config
from io_bridge.errors import ConfigError
from io_bridge.log.reader import read_run_log
from io_bridge.run.plant import PlantFMU
from plant_fmu import FMI_VERSIONS, PLANTS, plant

MODELS = list(PLANTS)


@pytest.mark.parametrize("fmi_version", FMI_VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validator_passes_both_versions(model, fmi_version):
    md = read_model_description(str(plant(model).fmu(fmi_version)))
    assert md.fmiVersion == f"{fmi_version}.0"
    assert validate_fmu(str(plant(model).fmu(fmi_version))) == []


def test_fmi3_arrays_are_array_variables():
    """valve_voltage[1..6] of FMI 2.0 is one variable of shape (6,) in FMI 3.0, and every
    element of 2.0 is an element of a 3.0 variable."""
    fmi2 = read_model_description(str(plant("StewartHydraulic").fmu(2))).modelVariables
    fmi3 = {v.name: v for v in read_model_description(str(plant("StewartHydraulic").fmu(3))).modelVariables}
    assert fmi3["valve_voltage"].shape == (6,) and fmi3["valve_voltage"].causality == "input"
    assert fmi3["c_slope"].shape == (4,) and fmi3["payload_mass"].shape in (None, ())
    sizes = {name: int(np.prod(v.shape)) if v.shape else 1 for name, v in fmi3.items() if name != "time"}
    assert sum(sizes.values()) == len(fmi2)


def sine_inputs(fmu: PlantFMU, steps: int) -> np.ndarray:
    name = fmu.input_names[0]
    n = fmu.input_size(name)
    return 1.5 * np.sin(3.1 * 1e-3 * np.arange(steps)[:, None] + np.arange(n))


def co_simulation(model: str, fmi_version: int, steps: int = 300) -> dict[str, np.ndarray]:
    """Every output at each 1 ms of a run under phase-shifted sine inputs."""
    parameters = {"payload_mass": 20.0, "pose_start[3]": 0.62} if model == "StewartHydraulic" else {"m2": 0.3}
    with PlantFMU(model, fmi_version=fmi_version) as fmu:
        fmu.set_parameters(parameters)
        fmu.initialize()
        u = sine_inputs(fmu, steps)
        rows = []
        for k in range(steps):
            fmu.set_input(fmu.input_names[0], u[k])
            fmu.step(k * 1e-3, 1e-3)
            rows.append(fmu.outputs())
    return {name: np.array([r[name] for r in rows]) for name in rows[0]}


@pytest.mark.parametrize("model", MODELS)
def test_fmi2_and_fmi3_co_simulate_identically(model):
    fmi2, fmi3 = co_simulation(model, 2), co_simulation(model, 3)
    assert fmi2.keys() == fmi3.keys()
    for name in fmi2:
        np.testing.assert_array_equal(fmi2[name], fmi3[name], err_msg=name)
    moved = max(np.ptp(v) for v in fmi2.values())
    print(f"{model}: {len(fmi2)} outputs bit-identical over 300 steps (largest excursion {moved:.3g})")
    assert moved > 0


@pytest.mark.parametrize("model", MODELS)
def test_fmi2_and_fmi3_model_exchange_identically(model):
    """fmpy's CVode on the derivatives of either version gives the same trajectory."""
    runs = [simulate_fmu(str(plant(model).fmu(v)), fmi_type="ModelExchange", stop_time=0.1, output_interval=1e-3)
            for v in FMI_VERSIONS]
    np.testing.assert_array_equal(runs[0]["time"], runs[1]["time"])
    for name in runs[1].dtype.names[1:]:
        fmi3 = runs[1][name].reshape(len(runs[1]), -1)
        fmi2 = np.column_stack([runs[0][n] for n in runs[0].dtype.names if n.split("[")[0] == name])
        np.testing.assert_array_equal(fmi2, fmi3, err_msg=name)


def test_fmi_version_is_a_checked_config_key():
    path = CONFIGS / "stewart_pi_traj1_ideal.toml"
    assert load_config(path).plant.fmi_version == 2
    assert load_config(path, ["plant.fmi_version=3"]).plant.fmi_version == 3
    with pytest.raises(ConfigError) as err:
        load_config(path, ["plant.fmi_version=4"])
    assert err.value.key == "plant.fmi_version"


def test_the_bridge_runs_the_fmi3_plant_as_the_fmi2_one(tmp_path):
    """A short lockstep run of each version: the same ground truth in the log, bit for bit."""
    truth = {}
    for version in FMI_VERSIONS:
        out = tmp_path / f"fmi{version}"
        done = hil("run", str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--quiet", "--log-dir", str(out),
                   "--set", "run.duration=0.3", "--set", f"plant.fmi_version={version}")
        assert done.returncode == 0, done.stderr
        log = read_run_log(log_path(done.stdout), topics=["/truth"])
        truth[version] = log.arrays("/truth", ["leg_length", "p1", "p2", "valve_voltage"])
    for name, values in truth[2].items():
        assert len(values) == 300
        np.testing.assert_array_equal(values, truth[3][name], err_msg=name)


def test_hil_fmu_export_writes_the_version_asked_for(tmp_path):
    for version in FMI_VERSIONS:
        done = hil("fmu", "export", "--fmi", str(version), "--out", str(tmp_path / str(version)))
        assert done.returncode == 0, done.stderr
        for model in MODELS:
            assert read_model_description(str(tmp_path / str(version) / f"{model}.fmu")).fmiVersion == f"{version}.0"
