"""What importers no one here wrote need of the plant FMUs (docs/models/fmus.md#portability): a
rebuild from sources/ by fmpy's own build_platform_binary, only the FMI functions exported (two
FMUs in one process, even loaded RTLD_GLOBAL), the glibc symbol versions, output dependencies
as declared (checked numerically), state nominals, and saved states that reproduce a
continuation bit for bit."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from ctypes import POINTER, c_double

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.build import build_platform_binary
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from plant_fmu import FMI_VERSIONS, PLANTS, plant
from plant_fmu.build import binary_dir

MODELS = list(PLANTS)
CASES = [(model, version) for model in MODELS for version in FMI_VERSIONS]


def library(model: str, fmi_version: int, folder) -> str:
    with zipfile.ZipFile(plant(model).fmu(fmi_version)) as z:
        return z.extract(f"binaries/{binary_dir(fmi_version)}/{model}.so", folder)


@pytest.mark.parametrize("model,fmi_version", [("StewartHydraulic", 2), ("PlanarArm2DOF", 3)])  # both versions, both models
def test_fmpy_rebuilds_the_binary_from_the_listed_sources(model, fmi_version, tmp_path):
    """fmpy.build.build_platform_binary (CMake over the <SourceFiles> / buildDescription.xml)
    builds a binary that simulates as the installed one, bit for bit."""
    unpacked = tmp_path / "fmu"
    extract(str(plant(model).fmu(fmi_version)), unpacked)
    shutil.rmtree(unpacked / "binaries")
    (tmp_path / "build").mkdir()  # fmpy writes its CMakeCache.txt into an existing folder
    build_platform_binary(unpacked, build_dir=tmp_path / "build")
    assert validate_fmu(str(unpacked)) == []
    kwargs = dict(stop_time=0.05, output_interval=1e-3)
    installed = simulate_fmu(str(plant(model).fmu(fmi_version)), **kwargs)
    rebuilt = simulate_fmu(str(unpacked), **kwargs)
    for name in installed.dtype.names:
        np.testing.assert_array_equal(rebuilt[name], installed[name], err_msg=name)


@pytest.mark.parametrize("model,fmi_version", CASES)
def test_only_the_fmi_functions_are_exported(model, fmi_version, tmp_path):
    symbols = subprocess.run(["nm", "-D", "--defined-only", library(model, fmi_version, tmp_path)],
                             capture_output=True, text=True, check=True).stdout
    exported = [line.split()[-1] for line in symbols.splitlines() if line.split()[1] in "TtDdBbRr"]
    assert exported and all(name.startswith(f"fmi{fmi_version}") for name in exported), exported


def test_both_plants_run_in_one_process_with_their_libraries_global(tmp_path):
    """A host that loads one FMU's library with RTLD_GLOBAL must not make the other call into
    it (were the plants' internal functions exported, the arm would then fail in
    fmi2ExitInitializationMode)."""
    script = (
        "import ctypes, sys\n"
        "from fmpy import simulate_fmu\n"
        "from plant_fmu import plant\n"
        "ctypes.CDLL(sys.argv[1], mode=ctypes.RTLD_GLOBAL)\n"
        "r = simulate_fmu(str(plant(sys.argv[2]).fmu()), stop_time=0.05, output_interval=1e-3)\n"
        "print(repr(float(r[r.dtype.names[1]][-1])))\n"
    )
    for loaded, simulated in ((MODELS[0], MODELS[1]), (MODELS[1], MODELS[0])):
        done = subprocess.run([sys.executable, "-c", script, library(loaded, 2, tmp_path / loaded), simulated],
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        alone = simulate_fmu(str(plant(simulated).fmu()), stop_time=0.05, output_interval=1e-3)
        assert float(done.stdout) == float(alone[alone.dtype.names[1]][-1])


@pytest.mark.parametrize("model,fmi_version", CASES)
def test_glibc_symbol_versions(model, fmi_version, tmp_path):
    """No symbol newer than glibc 2.14 (memcpy); exp and pow of glibc 2.29 are avoided."""
    table = subprocess.run(["objdump", "-T", library(model, fmi_version, tmp_path)], capture_output=True, text=True,
                           check=True).stdout
    versions = {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", table)}
    print(f"{model} FMI {fmi_version}: glibc symbol versions {sorted(versions)}")
    assert max(versions) <= (2, 14)


def test_outputs_depend_on_the_declared_states_only():
    """At random states of Model Exchange: no output moves with an input (no direct
    feedthrough), and the outputs a state moves are exactly those whose declared
    dependencies name it."""
    md = read_model_description(str(plant("StewartHydraulic").fmu()))
    fmu = FMU2Model(guid=md.guid, unzipDirectory=extract(str(plant("StewartHydraulic").fmu())),
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="deps")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.enterContinuousTimeMode()
    states = [d.variable.derivative for d in md.derivatives]
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    outputs = [u.variable for u in md.outputs]
    out_refs = [v.valueReference for v in outputs]
    declared = {v.name: {k.name for k in u.dependencies} for v, u in zip(outputs, md.outputs)}
    found = {v.name: set() for v in outputs}
    rng = np.random.default_rng(3)
    x0 = np.zeros(len(states))
    fmu.getContinuousStates(x0.ctypes.data_as(POINTER(c_double)), len(states))

    def outputs_at(x, u):
        fmu.setReal([v.valueReference for v in inputs], list(u))
        fmu.setContinuousStates(np.ascontiguousarray(x).ctypes.data_as(POINTER(c_double)), len(states))
        return np.array(fmu.getReal(out_refs))

    for _ in range(3):
        x = x0 + np.r_[rng.normal(0, 0.02, 12), rng.normal(0, 3e5, 12), rng.normal(0, 1, 12), rng.uniform(0, 0.05, 6)]
        x[6:12] = rng.normal(0, 0.05, 6)  # a moving top: the friction slope is not flat
        u = rng.uniform(-5, 5, len(inputs))
        base = outputs_at(x, u)
        for i in range(len(inputs)):
            nudged = u.copy()
            nudged[i] += 1.0
            np.testing.assert_array_equal(outputs_at(x, nudged), base, err_msg=f"feedthrough from {inputs[i].name}")
        for j, state in enumerate(states):
            nudged = x.copy()
            nudged[j] += 1e-6 * max(1.0, abs(x[j]))
            for v, moved in zip(outputs, outputs_at(nudged, u) != base):
                if moved:
                    found[v.name].add(state.name)
    fmu.terminate()
    fmu.freeInstance()
    for name in declared:
        assert found[name] <= declared[name], name
        if not name.startswith("end_stop"):  # a 0/1 contact flag: it moves only at the stops
            assert found[name] == declared[name], name
    print(f"{len(outputs)} outputs: dependencies on {sum(map(len, declared.values()))} states as declared, none on inputs")


@pytest.mark.parametrize("fmi_version", FMI_VERSIONS)
def test_state_nominals_give_the_pressures_their_scale(fmi_version):
    md = read_model_description(str(plant("StewartHydraulic").fmu(fmi_version)))
    nominals = {d.variable.derivative.name: float(d.variable.derivative.nominal or 1.0) for d in md.derivatives}
    assert nominals["P1" if fmi_version == 3 else "P1[1]"] == 1e6
    fmu = FMU2Model(guid=md.guid, unzipDirectory=extract(str(plant("StewartHydraulic").fmu())),
                    modelIdentifier="StewartHydraulic", instanceName="nominals") if fmi_version == 2 else None
    if fmu is not None:  # what ME solvers read at run time agrees with the XML
        fmu.instantiate()
        x = np.zeros(len(nominals))
        fmu.getNominalsOfContinuousStates(x.ctypes.data_as(POINTER(c_double)), len(x))
        fmu.freeInstance()
        np.testing.assert_array_equal(x, list(nominals.values()))


def slave(model: str, fmi_version: int):
    """An fmpy Co-Simulation instance, initialized, and its input setter."""
    md = read_model_description(str(plant(model).fmu(fmi_version)))
    cls = FMU2Slave if fmi_version == 2 else FMU3Slave
    fmu = cls(guid=md.guid, unzipDirectory=extract(str(plant(model).fmu(fmi_version))),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="state")
    fmu.instantiate()
    if fmi_version == 2:
        fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    n_out = sum(int(np.prod(v.shape)) if v.shape else 1 for v in md.modelVariables if v.causality == "output")
    n_in = sum(int(np.prod(v.shape)) if v.shape else 1 for v in md.modelVariables if v.causality == "input")
    if fmi_version == 2:
        return fmu, (lambda u: fmu.setReal(inputs, list(u))), (lambda: fmu.getReal(outputs)), n_in
    return fmu, (lambda u: fmu.setFloat64(inputs, list(u))), (lambda: fmu.getFloat64(outputs, n_out)), n_in


def run(fmu, set_input, get_output, n_in, start, steps):
    rows = []
    for k in range(start, start + steps):
        set_input(1.5 * np.sin(3.1e-3 * k + np.arange(n_in)))
        fmu.doStep(k * 1e-3, 1e-3)
        rows.append(get_output())
    return np.array(rows)


@pytest.mark.parametrize("model,fmi_version", CASES)
def test_a_restored_state_reproduces_the_continuation_bit_for_bit(model, fmi_version):
    fmu, set_input, get_output, n_in = slave(model, fmi_version)
    get, put, serialize, deserialize = ((fmu.getFMUstate, fmu.setFMUstate, fmu.serializeFMUstate,
                                         fmu.deSerializeFMUstate) if fmi_version == 2 else
                                        (fmu.getFMUState, fmu.setFMUState, fmu.serializeFMUState,
                                         fmu.deserializeFMUState))
    run(fmu, set_input, get_output, n_in, 0, 200)
    saved = get()
    data = serialize(saved)
    first = run(fmu, set_input, get_output, n_in, 200, 200)
    put(saved)
    again = run(fmu, set_input, get_output, n_in, 200, 200)
    np.testing.assert_array_equal(again, first)
    other, set2, get2, _ = slave(model, fmi_version)  # a fresh instance, from the bytes
    (other.setFMUstate if fmi_version == 2 else other.setFMUState)(
        (other.deSerializeFMUstate if fmi_version == 2 else other.deserializeFMUState)(data))
    np.testing.assert_array_equal(run(other, set2, get2, n_in, 200, 200), first)
    assert np.ptp(first, axis=0).max() > 0  # it moved on
    print(f"{model} FMI {fmi_version}: {len(data)} bytes of state, continuation reproduced")
    with pytest.raises(Exception):
        deserialize(data[:-1])  # wrong size: refused
    with pytest.raises(Exception):
        deserialize(b"x" * len(data))  # not a state of this FMU: refused
    for f in (fmu, other):
        f.terminate()
        f.freeInstance()
