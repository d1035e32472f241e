"""A user's FMU in a run config: every bad channel map and bad plant gets one line naming the
key, before any process starts; a good one is resolved completely (paths, units, tables).
The FMUs are built by third-party exporters (pythonfmu, pythonfmu3) in the session."""

import json
import os
import shutil
import subprocess
import sys
import zipfile

import fmpy
import pytest
from fmpy import supported_platforms
from testkit import SUPPORT, hil

from io_bridge.config.load import load_config
from io_bridge.errors import ConfigError, RunSetupError
from io_bridge.run.launch import check

DC_MOTOR = """
name = "motor"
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
"""


def write(tmp_path, text: str, **fmus) -> str:
    path = tmp_path / "run.toml"
    path.write_text(text.format(**fmus))
    return str(path)


def config_error(path, overrides=()) -> ConfigError:
    with pytest.raises(ConfigError) as caught:
        check(path, overrides)
    return caught.value


@pytest.fixture
def motor(tmp_path, third_party_fmus):
    """The documented config form beside a copy of the DC motor FMU (its path relative to the file)."""
    shutil.copy(third_party_fmus["DCMotor"], tmp_path / "DCMotor.fmu")
    return write(tmp_path, DC_MOTOR, fmu="DCMotor.fmu")


def test_the_form_as_written_resolves_completely(motor, tmp_path):
    """Every other key optional: defaults from io.preset (microlabbox: ADC and DAC on); the FMU's
    path is made absolute against the config's folder; the reference's kind is signals."""
    c = check(motor)
    assert c.plant_kind == "channels" and c.plant.fmu == str((tmp_path / "DCMotor.fmu").resolve())
    sensor, actuator = c.io.sensor[0], c.io.actuator[0]
    assert (sensor["name"], sensor["variable"], sensor["adc"], sensor["adc_bits"], sensor["scale"]) == \
        ("speed", "w", True, 14, 1.0)
    assert (actuator["dac"], actuator["dac_bits"], actuator["limit"], actuator["safe"]) == (True, 16, 10.0, 0.0)
    assert c.reference.kind == "signals" and c.reference.signal[0] == {"sensor": "speed", "kind": "step", "value": 0.5,
                                                                       "initial": 0.0, "time": 0.1}
    ideal = check(motor, ["io.preset=ideal"])
    assert not ideal.io.sensor[0]["adc"] and not ideal.io.actuator[0]["dac"]
    assert check(motor, ["io.sensor.speed.cutoff=50.0"]).io.sensor[0]["cutoff"] == 50.0  # an override by name


@pytest.mark.parametrize("override,key,says", [
    ('io.sensor.speed.variable="ww"', "io.sensor.speed.variable", "no variable 'ww' in DCMotor.fmu; did you mean 'w'?"),
    ('io.sensor.speed.variable="V"', "io.sensor.speed.variable",
     "V is an input of DCMotor; a sensor channel takes an output"),
    ('io.actuator.voltage.variable="w"', "io.actuator.voltage.variable", "w is an output of DCMotor; an actuator"),
    ('io.sensor.speed.variable="R"', "io.sensor.speed.variable", "R is a parameter of DCMotor"),
    ('io.sensor.speed.adc_bits=0', "io.sensor.speed.adc_bits", "must be >= 1"),
    ('io.sensor.speed.colour=1', "io.sensor.speed.colour", "unknown key of a sensor channel"),
    ('io.sensor.speed.cutoff=5000.0', "io.sensor.speed.cutoff", "must be < pi / run.period"),
    ('reference.signal=[{sensor = "sped", kind = "constant", value = 1.0}]', "reference.signal[1].sensor",
     "no sensor channel 'sped'; did you mean 'speed'?"),
    ('reference.signal=[{sensor = "speed", kind = "ramp"}]', "reference.signal[1].kind", "must be one of"),
    ('reference.signal=[{sensor = "speed", kind = "sine", amplitude = 1.0}]', "reference.signal[1].frequency",
     "required for kind = 'sine'"),
    ('reference.signal=[{sensor = "speed", kind = "table", file = "nope.csv"}]', "reference.signal[1].file",
     "cannot read"),
    ("plant.parameters.RR=2.0", "plant.parameters.RR", "unknown parameter of DCMotor; did you mean 'R'?"),
    ("io.adc=true", "io.adc", "a user FMU's I/O is its [[io.sensor]] and [[io.actuator]] channels"),
    ('plant.model="StewartHydraulic"', "plant.fmu", "not both"),
    ('controller.name="stewart-pi"', "controller.name", "stewart-pi controls the Stewart platform"),
    ('controller.parameters.loop=[{sensor = "sped", actuator = "voltage", kp = 1.0}]',
     "controller.parameters.loop[1].sensor", "no sensor channel 'sped'; did you mean 'speed'?"),
    ('controller.parameters.loop=[{sensor = "speed", actuator = "volt", kp = 1.0}]',
     "controller.parameters.loop[1].actuator", "no actuator channel 'volt'"),
    ('controller.parameters.loop=[{sensor = "speed", actuator = "voltage", kp = "x"}]',
     "controller.parameters.loop[1].kp", "must be a number"),
])
def test_a_bad_channel_map_names_its_key(motor, override, key, says):
    error = config_error(motor, [override])
    assert key in error.errors[0][0] or key in str(error), str(error)
    assert says in str(error)


def test_duplicate_channels_and_derived_names_are_refused(tmp_path, third_party_fmus):
    text = DC_MOTOR.replace('[[io.actuator]]', '[[io.sensor]]\nname = "speed"\nvariable = "i"\n[[io.actuator]]')
    error = config_error(write(tmp_path, text, fmu=third_party_fmus["DCMotor"]))
    assert "io.sensor.speed.name: a second sensor channel named 'speed'" in str(error)
    text = DC_MOTOR.replace('variable = "w"', 'variable = "w"\nderivative = "speed"')
    error = config_error(write(tmp_path, text, fmu=third_party_fmus["DCMotor"]))
    assert "io.sensor.speed.derivative: 'speed' is the name of a sensor channel already" in str(error)


def test_a_real_only_map_refuses_an_integer_variable(tmp_path, third_party_fmus):
    text = (DC_MOTOR.replace('"w"', '"steps"').replace('"V"', '"u"'))
    error = config_error(write(tmp_path, text, fmu=third_party_fmus["Faulty"]))
    assert ("io.sensor.speed.variable", "steps is an Integer variable; the channel map is Real-only: it takes Real "
            "(FMI 3.0: Float64) variables") == error.errors[0]


def test_fmi3_array_elements_and_the_structural_parameter_that_sizes_them(tmp_path, third_party_fmus):
    """y[2] (1-based) names an element of an FMI 3.0 array; an index past the array's size,
    as the structural parameter n sets it, is refused; n = 4 makes x[4] an element."""
    text = (DC_MOTOR.replace('"w"', '"x[3]"').replace('"V"', '"F[3]"').replace("[controller]", "[plant.parameters]\n"
            "c = 1.0\n[controller]"))
    path = write(tmp_path, text, fmu=third_party_fmus["Oscillators"])
    assert check(path).io.sensor[0]["variable"] == "x[3]"
    error = config_error(path, ['io.sensor.speed.variable="x[4]"'])
    assert "io.sensor.speed.variable: 'x[4]' is out of range: x has 3 elements (x[1] .. x[3])" in str(error)
    assert check(path, ['io.sensor.speed.variable="x[4]"', "plant.parameters.n=4"]).plant.parameters.n == 4
    with pytest.raises(RunSetupError, match=r"plant.parameters: parameter k takes 3 values, got \[1.0, 2.0\]"):
        check(path, ["plant.parameters.k=[1.0, 2.0]"])  # an array's size, as n sets it


def test_units_come_from_the_fmu_when_the_map_gives_none(tmp_path, third_party_fmus):
    text = DC_MOTOR.replace('"w"', '"x"').replace('"V"', '"F"').replace("kp = 20.0", "kp = 20.0\nsetpoint = 0.0")
    c = check(write(tmp_path, text, fmu=third_party_fmus["MassSpringDamper"]))
    assert (c.io.sensor[0]["unit"], c.io.actuator[0]["unit"]) == ("m", "N")


@pytest.fixture
def broken(tmp_path, third_party_fmus):
    """Files that are no plant: text, a zip without a modelDescription, a Model Exchange FMU,
    an FMU with no binary for this platform."""
    (tmp_path / "text.fmu").write_text("not a zip")
    with zipfile.ZipFile(tmp_path / "empty.fmu", "w") as z:
        z.writestr("readme.txt", "nothing")
    with zipfile.ZipFile(third_party_fmus["DCMotor"]) as src, zipfile.ZipFile(tmp_path / "windows.fmu", "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/linux"):
                dst.writestr(item, src.read(item))
    with zipfile.ZipFile(third_party_fmus["DCMotor"]) as src, zipfile.ZipFile(tmp_path / "me.fmu", "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b"<CoSimulation", b"<ModelExchange").replace(b"</CoSimulation", b"</ModelExchange")
            dst.writestr(item, data)
    return tmp_path


@pytest.mark.parametrize("name,says", [
    ("missing.fmu", "missing.fmu: no such file"),
    ("text.fmu", "text.fmu: not an FMU (an FMU is a zip archive with a modelDescription.xml)"),
    ("empty.fmu", "empty.fmu: not an FMU (the archive has no modelDescription.xml)"),
    ("me.fmu", "me.fmu: the FMU has Model Exchange only; hil steps Co-Simulation FMUs"),
    ("windows.fmu", "windows.fmu: the FMU has no binary for this platform (linux64); it has: win64"),
])
def test_a_bad_plant_file_gets_one_line(broken, name, says):
    error = config_error(write(broken, DC_MOTOR, fmu=name))
    assert error.errors[0][0] == "plant.fmu" and says in error.errors[0][1], str(error)


def test_the_command_line_prints_one_line_and_starts_nothing(broken, tmp_path):
    done = hil("run", write(broken, DC_MOTOR, fmu="windows.fmu"), "--log-dir", str(tmp_path / "logs"))
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "plant.fmu:" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "logs").exists()


def test_the_logged_config_is_complete_and_reads_back(motor, tmp_path):
    """The validated config names the FMU by its absolute path and carries a table signal's
    rows, so that the log alone reproduces the reference."""
    (tmp_path / "speed.csv").write_text("time,value\n0.0,0.0\n0.5,1.0\n1.0,1.0\n")
    c = check(motor, ['reference.signal=[{sensor = "speed", kind = "table", file = "speed.csv"}]'])
    signal = c.reference.signal[0]
    assert (signal["times"], signal["values"]) == ([0.0, 0.5, 1.0], [0.0, 1.0, 1.0])
    assert load_config(motor).to_dict() == json.loads(json.dumps(load_config(motor).to_dict()))


def test_the_test_fmus_build_whole_after_a_pythonfmu_fmu_ran_in_the_process(third_party_fmus, tmp_path):
    """A pythonfmu FMU stepped in a process before pythonfmu is imported leaves the FMU's own
    pythonfmu, which carries no binaries, first on sys.path; the session's FMUs are built by
    the exporters' own commands and carry this platform's binary even so."""
    script = (f"from io_bridge.run.plant import PlantFMU\n"
              f"with PlantFMU(path={str(third_party_fmus['DCMotor'])!r}) as fmu:\n"
              f"    fmu.initialize(); fmu.step(0.0, 1e-3)\n"
              f"from testkit import build_third_party_fmus; from pathlib import Path\n"
              f"print('\\n'.join(map(str, build_third_party_fmus(Path({str(tmp_path)!r})).values())))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(SUPPORT)}, timeout=300)
    assert done.returncode == 0, done.stderr
    built = done.stdout.split()
    assert len(built) == len(third_party_fmus)
    for path in built:
        assert fmpy.platform in supported_platforms(path) or fmpy.platform_tuple in supported_platforms(path), path
