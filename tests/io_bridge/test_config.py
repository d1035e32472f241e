"""Run configuration schema, validation and overrides."""

import ipaddress
import json
import math
import re
import tomllib

import pytest
from testkit import CONFIGS, ROOT

from io_bridge.config.docs import iter_fields
from io_bridge.config.load import RunConfig, apply_overrides, load_config, loads_config, validate_config
from io_bridge.config.schema import SCHEMA
from io_bridge.config.toml import parse_value
from io_bridge.errors import ConfigError
from controller_service.microlabbox import settings as sensors
from controller_service.microlabbox.rigs import make_io

CONFIGURATION_PAGE = ROOT / "docs" / "reference" / "configuration.md"  # the documented examples

MINIMAL = """
name = "t"
[plant]
model = "StewartHydraulic"
[controller]
name = "stewart-pi"
"""

MINIMAL_ARM = """
name = "arm-t"
[plant]
model = "PlanarArm2DOF"
[controller]
name = "arm-pd"
"""


def cfg(overrides=(), text=MINIMAL, **kw):
    return loads_config(text, overrides, **kw)


def error_of(overrides=(), text=MINIMAL, **kw) -> ConfigError:
    with pytest.raises(ConfigError) as ei:
        cfg(overrides, text, **kw)
    return ei.value


# ---------------------------------------------------------------- schema completeness
def test_every_key_has_a_default_or_is_required():
    fields = dict(iter_fields())
    assert fields, "empty schema"
    required = {k for k, f in fields.items() if f.required}
    assert required == {"name", "controller.name"}  # and plant.model or plant.fmu: test_the_plant_is_one_of_two
    for key, f in fields.items():
        assert f.required or f.default is not None or callable(f.default) or f.default_doc, key
        assert f.doc, key


def test_minimal_config_is_fully_defaulted():
    c = cfg()
    assert isinstance(c, RunConfig)
    d = c.to_dict()
    for key, f in iter_fields():
        if f.when and f.when[0] == "reference.kind" and "stewart_sine" not in f.when[1]:
            continue  # the arm's and a user FMU's reference keys
        if key == "plant.fmu" or f.when == ("plant.model", (None,)):
            continue  # a user FMU's plant and channels
        node = d
        for part in key.split("."):
            assert part in node, key
            node = node[part]
    # the brief's defaults, stated independently
    assert (c.run.mode, c.run.duration, c.run.period) == ("lockstep", 20.0, 0.001)
    assert (c.run.watchdog_timeout, c.run.start_timeout, c.run.log_dir) == (0.5, 30.0, "logs")
    assert c.reference.kind == "stewart_sine" and c.reference.trajectory == "trajectory1"
    assert c.io.preset == "microlabbox" and c.io.seed == 0
    assert c.zenoh.connect == [] and c.description == ""
    # every I/O setting is resolved into the config
    assert set(sensors.SETTINGS["stewart"]) <= set(d["io"])
    assert c.io_settings() == {"preset": "microlabbox", **sensors.STEWART_PRESETS["microlabbox"]}
    assert c.plant_kind == "stewart"


def test_defaults_are_loopback_only():
    c = cfg()
    proto, _, addr = c.zenoh.listen.partition("/")
    host, _, port = addr.rpartition(":")
    assert proto == "tcp" and port == "0"
    assert ipaddress.ip_address(host).is_loopback
    assert c.zenoh.connect == []


@pytest.mark.parametrize("missing", ["name", "plant.model", "controller.name"])
def test_required_keys(missing):
    raw = {"name": "t", "plant": {"model": "StewartHydraulic"}, "controller": {"name": "stewart-pi"}}
    table, _, key = missing.rpartition(".")
    (raw[table] if table else raw).pop(key)
    with pytest.raises(ConfigError) as ei:
        validate_config(raw)
    assert f"{missing}: required" in str(ei.value)


def test_arm_reference_defaults_and_kind_specific_keys():
    c = cfg(text=MINIMAL_ARM)
    assert c.plant_kind == "arm"
    assert c.reference.kind == "arm_step"
    assert c.reference.start == [0.0, 0.0] and c.reference.target == [1.0, 1.0]
    assert c.reference.step_time == 0.0
    assert "trajectory" not in c.reference and "move_time" not in c.reference
    assert set(sensors.SETTINGS["arm"]) <= set(c.io)
    q = cfg(["reference.kind=arm_quintic", "reference.move_time=3"], text=MINIMAL_ARM)
    assert q.reference.move_time == 3.0 and "step_time" not in q.reference
    e = error_of(["reference.trajectory=trajectory2"], text=MINIMAL_ARM)
    assert "reference.trajectory: not used when reference.kind = 'arm_step'" in str(e)


# ---------------------------------------------------------------- errors name the dotted key
@pytest.mark.parametrize("key", ["frob", "run.frob", "plant.frob", "zenoh.frob", "io.frob", "reference.frob",
                                 "controller.frob"])
def test_unknown_keys_name_the_dotted_key(key):
    e = error_of([f"{key}=1"])
    assert re.search(rf"^{re.escape(key)}: unknown", str(e), re.M), str(e)
    assert e.key == key


def test_unknown_key_suggests_the_close_one():
    assert "did you mean 'duration'" in str(error_of(["run.durtion=5"]))
    assert "did you mean 'position_cutoff'" in str(error_of(["io.position_cutof=50"]))


@pytest.mark.parametrize(
    "override,message",
    [
        ("run.duration=-1", "run.duration: must be > 0, got -1"),
        ("run.duration=0", "run.duration: must be > 0, got 0"),
        ("run.period=0", "run.period: must be > 0"),
        ("run.mode=fast", "run.mode: must be one of 'lockstep', 'realtime', got 'fast'"),
        ("run.watchdog_timeout=false", "run.watchdog_timeout: must be a number"),
        ("run.duration=nan", "run.duration: must be finite"),
        ("run.log_dir=3", "run.log_dir: must be a string"),
        ("io.seed=-3", "io.seed: must be >= 0"),
        ("io.seed=1.5", "io.seed: must be an integer"),
        ("io.preset=dspace", "io.preset: must be one of"),
        ("io.adc=1", "io.adc: must be true or false"),
        ("io.position_noise_std=-1e-6", "io.position_noise_std: must be >= 0"),
        ("io.adc_span=[10,-10]", "io.adc_span: needs hi > lo"),
        ("io.velocity=true", "io.velocity: must be a string"),
        ("io.position_cutoff=4000", "io.position_cutoff: must be < pi / run.period"),
        ("plant.model=Hexapod", "plant.model: must be one of"),
        ("plant.parameters.payload_mass=nan", "plant.parameters.payload_mass: must be finite"),
        ("plant.parameters.payload_mass=[]", "plant.parameters.payload_mass: must be a number"),
        ("plant.parameters=3", "plant.parameters: must be a table"),
        ("reference.kind=arm_step", "reference.kind: 'arm_step' needs plant.model = 'PlanarArm2DOF'"),
        ("reference.trajectory=trajectory3", "reference.trajectory: must be one of"),
        ("controller.name='a b'", "controller.name: invalid value 'a b'"),
        ("controller.parameters=1", "controller.parameters: must be a table"),
        ("zenoh.listen=localhost", "zenoh.listen: invalid value 'localhost'"),
        ("zenoh.connect=[1]", "zenoh.connect: must be a list of strings"),
        ("zenoh.connect=['nowhere']", "zenoh.connect: invalid value 'nowhere', expected protocol/address"),
        ("name='has space'", "name: invalid value"),
        ("run=5", "run: must be a table"),
    ],
)
def test_bad_values_name_the_dotted_key(override, message):
    assert message in str(error_of([override]))


def test_arm_bad_values():
    assert "reference.target: must have 2 elements" in str(error_of(["reference.target=[1]"], MINIMAL_ARM))
    assert "reference.step_time: must be < run.duration" in str(
        error_of(["reference.step_time=30"], MINIMAL_ARM))
    assert "io.encoder_counts: must be an integer" in str(error_of(["io.encoder_counts=4096.0"], MINIMAL_ARM))
    # a Stewart-only setting is unknown for the arm
    assert "io.filter_position: unknown key" in str(error_of(["io.filter_position=true"], MINIMAL_ARM))


def test_all_problems_are_reported_at_once():
    e = error_of(["run.duration=-1", "run.mode=x", "zenoh.frob=1"])
    assert sorted(k for k, _ in e.errors) == ["run.duration", "run.mode", "zenoh.frob"]
    assert len(str(e).splitlines()) == 3


def test_known_parameters_set_and_callable():
    names = {"payload_mass", "P_s", "m"}
    c = cfg(["plant.parameters.payload_mass=100", "plant.parameters.P_s=5e6"], known_parameters=names)
    assert c.plant.parameters["payload_mass"] == 100 and c.plant.parameters["P_s"] == 5e6
    seen = []

    def known(model):
        seen.append(model)
        return names

    e = error_of(["plant.parameters.payload_mas=100"], known_parameters=known)
    assert seen == ["StewartHydraulic"]
    assert "plant.parameters.payload_mas: unknown parameter of StewartHydraulic; did you mean 'payload_mass'" in str(e)


# ---------------------------------------------------------------- overrides
def test_override_values_parse_as_toml_literals():
    raw = apply_overrides({}, [
        "a.int=5", "a.float=5.0", "a.exp=1e3", "a.bool=true", 'a.quoted="x y"', "a.bare=word",
        "a.list=[1, 2]", "a.table={x = 1}", "a.endpoint=tcp/127.0.0.1:7447", "a.neg=-1",
    ])
    a = raw["a"]
    assert a["int"] == 5 and type(a["int"]) is int
    assert a["float"] == 5.0 and type(a["float"]) is float
    assert a["exp"] == 1000.0 and type(a["exp"]) is float
    assert a["bool"] is True
    assert a["quoted"] == "x y" and a["bare"] == "word"
    assert a["list"] == [1, 2] and a["table"] == {"x": 1}
    assert a["endpoint"] == "tcp/127.0.0.1:7447" and a["neg"] == -1
    assert parse_value("false") is False and parse_value("inf") == math.inf


def test_overrides_copy_create_and_replace():
    raw = {"run": {"duration": 20}, "name": "x"}
    out = apply_overrides(raw, ["run.duration=5", "plant.parameters.payload_mass=100", "name=y"])
    assert raw == {"run": {"duration": 20}, "name": "x"}  # input untouched
    assert out["run"]["duration"] == 5 and out["name"] == "y"
    assert out["plant"] == {"parameters": {"payload_mass": 100}}


@pytest.mark.parametrize("bad,key", [("run.duration", "run.duration"), ("=5", "=5"), ("run..x=1", "run..x"),
                                     ("name.sub=1", "name"), ("run.duration=", "run.duration")])
def test_malformed_overrides(bad, key):
    with pytest.raises(ConfigError) as ei:
        apply_overrides({"name": "x"}, [bad])
    assert ei.value.key == key


def test_a_quoted_part_names_a_table_with_spaces():
    raw = {"check": [{"name": "leg 1 tracks", "bound": 0.01}, {"name": "calm", "bound": 1.0}]}
    out = apply_overrides(raw, ['check."leg 1 tracks".bound=0.02', "check.'calm'.end = 3.0"])
    assert out["check"] == [{"name": "leg 1 tracks", "bound": 0.02}, {"name": "calm", "bound": 1.0, "end": 3.0}]
    with pytest.raises(ConfigError) as ei:
        apply_overrides(raw, ['check."leg 2 tracks".bound=0.02'])
    assert ei.value.key == "check.leg 2 tracks" and "no [[check]] table named 'leg 2 tracks'" in str(ei.value)


def test_overrides_are_validated_with_their_types():
    c = cfg(["run.duration=5", "plant.parameters.payload_mass=100", "io.preset=ideal", "io.adc=true",
             "io.seed=3", "run.mode=realtime", "controller.parameters.gains=[1, 2]"])
    assert c.run.duration == 5.0 and type(c.run.duration) is float
    assert c.plant.parameters.payload_mass == 100
    assert c.io.preset == "ideal" and c.io.adc is True and c.io.noise is False and c.io.seed == 3
    assert c.controller.parameters.to_dict() == {"gains": [1, 2]}
    assert c.overrides[0] == "run.duration=5"
    io = make_io(c.plant_kind, c.io_settings(), seed=c.io.seed, dt=c.run.period)
    assert {s.converter for s in io.channels.measured[:18]} == {"adc"} and not any(a.dac for a in io.channels.actuators)


# ---------------------------------------------------------------- files, round trip, docs
def test_load_minimal_toml_file(tmp_path):
    p = tmp_path / "run.toml"
    p.write_text(MINIMAL + '\n[run]\nduration = 2.5\n[zenoh]\nconnect = ["tcp/127.0.0.1:7447"]\n')
    c = load_config(p, ["run.mode=realtime"])
    assert c.name == "t" and c.run.duration == 2.5 and c.run.mode == "realtime"
    assert c.zenoh.connect == ["tcp/127.0.0.1:7447"]
    assert c.source == str(p)
    with pytest.raises(AttributeError):
        c.run.duration = 3


def test_round_trip_and_json(tmp_path):
    c = cfg(["io.adc=false", "plant.parameters.payload_mass=100"])
    d = c.to_dict()
    json.dumps(d)  # loggable
    again = validate_config(d).to_dict()
    assert again == d
    d["run"]["duration"] = 1.0  # to_dict is a copy
    assert c.run.duration == 20.0


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    p = tmp_path / "bad.toml"
    p.write_text("name = \n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(p)


def test_the_documented_examples_load():
    """The TOML examples of the configuration reference (every key on that page:
    tests/test_docs.py)."""
    blocks = re.findall(r"```toml\n(.*?)```", CONFIGURATION_PAGE.read_text(), re.S)
    assert len(blocks) >= 2
    for block in blocks:
        loads_config(block)


def test_schema_tables_are_the_documented_ones():
    assert list(SCHEMA.fields) == ["name", "description", "plant", "io", "reference", "controller", "run", "fault", "check",
                                   "schedule", "zenoh"]


def test_overlay_file_becomes_exact_overrides(tmp_path):
    from io_bridge.config.toml import overlay_overrides

    path = tmp_path / "identified.toml"
    path.write_text('[controller.parameters]\nfriction_compensation = "stribeck"\n'
                    '[controller.parameters.model]\nzmd = 0.09974123456789\nc_slope = [1.5e-7, 2.7e-7, 4e-8, 9e-8]\n')
    overrides = overlay_overrides(path)
    cfg = load_config(CONFIGS / "stewart_ct_traj1_ideal.toml", overrides)
    params = cfg.controller.parameters.to_dict()
    assert params["friction_compensation"] == "stribeck"
    assert params["model"]["zmd"] == 0.09974123456789  # not rounded on the way
    assert params["model"]["c_slope"] == [1.5e-7, 2.7e-7, 4e-8, 9e-8]


def test_overlay_toml_reads_back_as_the_same_tables(tmp_path):
    from io_bridge.config.toml import overlay_toml

    tables = {"plant": {"parameters": {"zmd": 0.1 + 3e-17, "friction_model": "stribeck", "valve_dynamics": False,
                                       "seed": 3}},
              "controller": {"parameters": {"K": [[369.606, -113.112, 1e-300, 4.0], [1.0, 2.0, 3.0, 4.0]],
                                            "model": {"c_slope": [1.5e-7, 2.7e-7], "odd key": float("inf")}}},
              "empty": {}}
    text = overlay_toml(["a note", "another"], tables)
    assert text.startswith("# a note\n# another\n\n[plant.parameters]\n")  # no bare [plant] header
    assert tomllib.loads(text) == tables  # every float in full, the empty table kept


def test_hil_run_overlay_that_cannot_be_read_fails_cleanly(tmp_path, capsys):
    from io_bridge.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[controller.parameters\n")
    assert main(["run", str(CONFIGS / "stewart_ct_traj1_ideal.toml"), "--overlay", str(bad)]) == 2
    assert "cannot read the overlay" in capsys.readouterr().err


@pytest.mark.parametrize("override, message", [
    ('zenoh.connect=["udp/10.0.0.1:7447"]', "zenoh.connect: invalid zenoh endpoint"),
    ('zenoh.connect=["tcp/10.0.0.1:7447"]', "zenoh.connect: zenoh endpoint 'tcp/10.0.0.1:7447' is not on 127.0.0.1"),
    ('zenoh.listen="tcp/0.0.0.0:7447"', "zenoh.listen: zenoh endpoint 'tcp/0.0.0.0:7447' is not on 127.0.0.1"),
])
def test_non_loopback_endpoints_are_refused_by_the_config(override, message):
    """The transport's loopback rule applies before any log or socket exists."""
    assert message in str(error_of([override]))
