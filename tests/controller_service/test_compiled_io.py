"""The compiled I/O chain (io_chain.c) against the numpy reference (IOChain), bit for bit,
tick by tick: the built-in plants' channel maps with every element on and off from both
presets and the quantizer's two paths, random channel maps of a user's FMU (encoders, derived
channels, errors, noise on some channels), and long sequences of a real closed-loop run's
plant outputs and commands and of random inputs beyond every range."""

import math

import numpy as np
import pytest
from chains import ARM_SOURCES, L_MAX, L_MIN, STEWART_SOURCES

from controller_service.controllers.base import Rig
from controller_service.controllers.stewart_ct import StewartCT
from controller_service.microlabbox.arm import arm_map
from controller_service.microlabbox.chain import IOChain
from controller_service.microlabbox.channels import ActuatorChannel, ChannelMap, SensorChannel
from controller_service.microlabbox.compiled import CompiledChain
from controller_service.microlabbox.rigs import make_io
from controller_service.microlabbox.stewart import stewart_map
from controller_service.protocol.measurement import ArmMeasurement, StewartMeasurement, to_sensors
from controller_service.trajectories import arm_excitation
from hil_configs import bundled, names
from io_bridge.config.load import load_config
from io_bridge.run.launch import prepare
from io_bridge.run.rig import make_rig

BAR = 1e5
# one element flipped from each preset, and the figures that choose a different code path
STEWART_SWITCHES = ["adc", "dac", "noise", "sensor_errors", "filter_position", "filter_pressure", "filter_command",
                    "saturation"]
STEWART_CASES = (
    [{"preset": "ideal"}, {"preset": "microlabbox"}]
    + [{"preset": "ideal", s: True} for s in STEWART_SWITCHES]
    + [{"preset": "microlabbox", s: False} for s in STEWART_SWITCHES]
    + [{"preset": "ideal", "velocity": "estimator"},
       {"preset": "ideal", "velocity": "estimator", "filter_velocity": True},
       {"preset": "microlabbox", "velocity": "plant"},
       {"preset": "microlabbox", "filter_velocity": False},
       {"preset": "microlabbox", "velocity_deadband": 0.0},
       {"preset": "microlabbox", "adc_span": [-5.0, 10.0], "dac_span": [-10.0, 5.0]},  # lo not on the lsb grid
       {"preset": "microlabbox", "adc_span": [0.0, 10.0], "dac_span": [0.0, 10.0]},  # codes from 0 V = lo
       {"preset": "microlabbox", "adc_bits": 12, "dac_bits": 10, "saturation_limit": 4.0},
       {"preset": "microlabbox", "pressure_noise_std": 0.0, "pressure_offset_max": 0.0},
       {"preset": "microlabbox", "position_noise_std": 0.0, "filter_pressure": False},
       {"preset": "ideal", "noise": True, "pressure_noise_std": 0.0}]
)
ARM_SWITCHES = ["encoder", "noise", "adc", "dac", "saturation"]
ARM_CASES = (
    [{"preset": "ideal"}, {"preset": "microlabbox"}]
    + [{"preset": "ideal", s: True} for s in ARM_SWITCHES]
    + [{"preset": "microlabbox", s: False} for s in ARM_SWITCHES]
    + [{"preset": "microlabbox", "adc_span": [-5.0, 10.0], "dac_span": [-10.0, 5.0]},
       {"preset": "microlabbox", "adc_span": [0.0, 10.0], "dac_span": [0.0, 10.0], "encoder_counts": 1000},
       {"preset": "microlabbox", "velocity_noise_std": 0.0, "tacho_gain": 0.25, "amplifier_gain": 0.5}]
)


def _case_id(settings):
    return ",".join(f"{k}={v}" for k, v in settings.items())


def _same_bits(name, reference, compiled):
    reference, compiled = np.asarray(reference), np.asarray(compiled)
    if reference.tobytes() != compiled.tobytes():
        diff = np.abs(reference - compiled)
        tick = int(np.argmax(diff.max(axis=tuple(range(1, diff.ndim))))) if diff.ndim > 1 else 0
        raise AssertionError(f"{name}: compiled differs from the reference, first at row {tick}, "
                             f"largest difference {np.nanmax(diff):.3g}, signs of zero or NaN {np.isnan(diff).any()}")


def _drive_both(channels, sources, inputs, commands, resets=()):
    """Sense and actuate the reference and the compiled chain of ``channels`` tick by tick;
    ``resets``: {tick: (plant vector, command)}.  Returns each chain's (values, raw, applied)
    stacked over the ticks, and the two chains."""
    chains = [cls(channels, seed=7, sources=sources) for cls in (IOChain, CompiledChain)]
    out = []
    for io in chains:
        rows, raws, applied = [], [], []
        for k, (x, u) in enumerate(zip(inputs, commands)):
            if k in resets:
                io.reset(*resets[k])
            values, raw = io.sense(x)
            rows.append(values)
            raws.append(raw)
            applied.append(io.actuate(u))
        out.append((np.array(rows), np.array(raws), np.array(applied)))
    return out, chains


# ---------------------------------------------------------------- Stewart


@pytest.fixture(scope="module")
def stewart_sequence(pi_traj1_ideal):
    """Plant outputs (L, v, p1, p2: 24 per tick) and valve commands (6) of 4.5 s: 3 s of the
    README's PI run (its true plant outputs; its applied volts, with +-3 V of noise to reach
    the saturation), then 1.5 s of random values across and beyond every range (positions
    outside the stroke, pressures below 0 and above full scale, commands over +-10 V, exact
    zeros)."""
    truth = pi_traj1_ideal[1].truth
    n_run = 3000
    run = np.hstack([truth[k][:n_run] for k in ("leg_length", "leg_velocity", "p1", "p2")])
    rng = np.random.default_rng(12)
    run_u = truth["valve_voltage"][:n_run] + rng.uniform(-3.0, 3.0, (n_run, 6))
    n = 1500
    rand = np.hstack([rng.uniform(L_MIN - 0.05, L_MAX + 0.05, (n, 6)), rng.uniform(-0.6, 0.6, (n, 6)),
                      rng.uniform(-10 * BAR, 120 * BAR, (n, 12))])
    rand_u = rng.uniform(-15.0, 15.0, (n, 6))
    rand[::97] = 0.0
    rand_u[::89] = 0.0
    return np.vstack([run, rand]), np.vstack([run_u, rand_u])


@pytest.mark.parametrize("settings", STEWART_CASES, ids=_case_id)
def test_compiled_stewart_chain_is_the_reference_bit_for_bit(settings, stewart_sequence):
    inputs, commands = stewart_sequence
    resets = {1200: (inputs[2000], np.linspace(-2.0, 2.0, 6))}  # tick 0 starts in sense (no reset); then the rig's
    ref, com = _drive_both(stewart_map(settings, L_MIN, L_MAX), STEWART_SOURCES, inputs, commands, resets)[0]
    for name, a, b in zip(("values", "raw volts", "applied volts"), ref, com):
        _same_bits(name, a, b)


def test_stewart_sequence_reaches_every_limit(stewart_sequence):
    """The inputs above drive the ADC into both of its clips (the top one over 100 bar, the
    bottom one below 0 bar with the 0..10 V span) and the commands past the saturation."""
    inputs, commands = stewart_sequence
    for span, clipped in (([-10.0, 10.0], lambda v, hi, lo: v > hi), ([0.0, 10.0], lambda v, hi, lo: v < lo)):
        c = stewart_map({"preset": "microlabbox", "adc_span": span}).sensor("p1_1")
        top = span[1] - (span[1] - span[0]) / 2**c.adc_bits
        assert clipped(inputs[:, 12:] * c.scale + c.offset, top, span[0]).mean() > 0.02
    assert (np.abs(commands) > 10.0).mean() > 0.05


def test_the_observer_reset_starts_the_command_filter_alike(stewart_sequence):
    """A chain that only actuates (the leg observer's model of the rig) resets its command
    filter alike in both."""
    _, commands = stewart_sequence
    chains = [cls(stewart_map(), seed=7) for cls in (IOChain, CompiledChain)]
    applied = []
    for io in chains:
        io.reset_command(np.linspace(-1.0, 1.0, 6))
        applied.append(np.array([io.actuate(u) for u in commands[:500]]))
    _same_bits("applied volts", *applied)


# ---------------------------------------------------------------- arm


@pytest.fixture(scope="module")
def arm_sequence():
    """Joint angles and velocities (4 per tick) and commands (2) of 14 s: 10 s of the seed's
    identification excitation (up to about 5 rad/s), then 4 s of random values beyond the
    ADC's range (+-20 rad/s at 0.5 V per rad/s) and commands over +-10 V."""
    t = np.arange(10000) * 1e-3
    theta, omega, _ = arm_excitation(t, math.pi / 2)
    rng = np.random.default_rng(13)
    excitation = np.hstack([theta, omega])
    excitation_u = rng.uniform(-12.0, 12.0, (len(t), 2))
    rand = np.hstack([rng.uniform(-7.0, 7.0, (4000, 2)), rng.uniform(-30.0, 30.0, (4000, 2))])
    rand_u = rng.uniform(-15.0, 15.0, (4000, 2))
    rand[::97] = 0.0
    rand_u[::89] = 0.0
    return np.vstack([excitation, rand]), np.vstack([excitation_u, rand_u])


@pytest.mark.parametrize("settings", ARM_CASES, ids=_case_id)
def test_compiled_arm_chain_is_the_reference_bit_for_bit(settings, arm_sequence):
    inputs, commands = arm_sequence
    ref, com = _drive_both(arm_map(settings), ARM_SOURCES, inputs, commands)[0]
    for name, a, b in zip(("values", "raw", "torques"), ref, com):
        _same_bits(name, a, b)


# ---------------------------------------------------------------- a user's channel maps


def _random_map(rng) -> ChannelMap:
    """A channel map with every element drawn: ADC (spans on and off the lsb grid), encoder or
    no converter, errors, noise on some channels only, filters, derived channels after some,
    actuators with filters, DACs, scales and offsets."""
    sensors = []
    for i in range(int(rng.integers(1, 6))):
        converter = str(rng.choice(["adc", "encoder", "none"]))
        span = (float(rng.choice([-10.0, -5.0, 0.0, -7.3])), float(rng.choice([5.0, 10.0])))
        sensors.append(SensorChannel(
            f"s{i}", f"x[{i + 1}]", scale=float(rng.uniform(0.1, 100.0)) * rng.choice([1, -1]),
            offset=float(rng.uniform(-2, 2)), errors=bool(rng.random() < 0.8),
            gain_error=float(rng.choice([0.0, 0.01])), offset_error=float(rng.choice([0.0, 0.02])),
            offset_max=None if rng.random() < 0.3 else float(rng.uniform(0, 0.1)),
            noise_std=None if rng.random() < 0.3 else float(rng.choice([0.0, 0.01])),
            noise_truncation=None if rng.random() < 0.5 else 3.0, converter=converter,
            adc_bits=int(rng.choice([10, 14])), adc_span=span,
            cutoff=None if rng.random() < 0.5 else float(rng.uniform(5, 300))))
        if rng.random() < 0.5:
            sensors.append(SensorChannel(f"d{i}", None, derivative_of=f"s{i}",
                                         derivative_cutoff=None if rng.random() < 0.5 else 20.0,
                                         derivative_deadband=float(rng.choice([0.0, 0.01])),
                                         derivative_cutoff_2=None if rng.random() < 0.5 else 150.0))
    actuators = [ActuatorChannel(f"a{j}", f"u[{j + 1}]", cutoff=None if rng.random() < 0.5 else 50.0,
                                 saturation=bool(rng.random() < 0.8), limit=float(rng.uniform(1, 10)),
                                 dac=bool(rng.random() < 0.7), dac_bits=int(rng.choice([12, 16])),
                                 dac_span=(float(rng.choice([-10.0, 0.0, -3.1])), 10.0),
                                 scale=float(rng.uniform(0.1, 5)), offset=float(rng.uniform(-1, 1)))
                 for j in range(int(rng.integers(1, 4)))]
    return ChannelMap(tuple(sensors), tuple(actuators), noise=bool(rng.random() < 0.8))


@pytest.mark.parametrize("seed", range(12))
def test_compiled_chain_is_the_reference_bit_for_bit_on_any_map(seed):
    rng = np.random.default_rng(seed)
    channels = _random_map(rng)
    n_plant = 8
    sources = [int(rng.integers(0, n_plant)) if not c.derived else int(rng.choice([-1, 0])) for c in channels.sensors]
    inputs = np.cumsum(rng.normal(0, 0.02, (3000, n_plant)), axis=0) + rng.uniform(-0.2, 0.2, n_plant)
    inputs[::101] = 0.0
    commands = rng.uniform(-12, 12, (3000, len(channels.actuators)))
    resets = {1500: (inputs[2000], 0.5)}
    ref, com = _drive_both(channels, sources, inputs, commands, resets)[0]
    for name, a, b in zip(("values", "raw", "applied"), ref, com):
        _same_bits(name, a, b)


# ---------------------------------------------------------------- who runs it


def test_runs_use_the_compiled_chain():
    """make_io, which the rig, the log readers and the leg observer build their chains with,
    gives the compiled chain, for every kind of plant."""
    assert type(make_io("stewart", {"preset": "ideal"})) is CompiledChain
    assert type(make_io("StewartHydraulic")) is CompiledChain
    assert type(make_io("arm")) is CompiledChain


def test_every_bundled_rig_and_the_leg_observer_run_the_compiled_chain():
    """The bridge's rig of every bundled config, and stewart-ct's leg observer built as the
    controller process builds it (its parameters and the rig's I/O settings), run the
    compiled chain, not the numpy reference."""
    for name in set(names()) - {"stewart_identified"}:  # that one is an overlay, not a run
        config, plant = prepare(bundled(name))
        try:
            assert type(make_rig(config, plant).io) is CompiledChain, name
        finally:
            plant.close()
    config = load_config(bundled("stewart_ct_observer_traj1_microlabbox"))
    ct = StewartCT(config.controller.parameters.to_dict(), Rig(config.run.period, config.io_settings()))
    assert type(ct._observer._io) is CompiledChain


@pytest.mark.parametrize("name", ["stewart_pi_traj1_microlabbox", "stewart_pi_traj1_ideal", "arm_pd_step"])
def test_the_rigs_sensors_are_to_sensors_of_the_measurement(name, stewart_sequence, arm_sequence):
    """The bridge's per-tick sensors (the compiled chain reading the FMU's output buffer, its
    values sliced into the message, the reference as lists) are the message that ``to_sensors``
    makes of a twin reference chain's ``sense`` and the reference row, field for field, tick by
    tick."""
    config, plant = prepare(bundled(name))
    try:
        rig = make_rig(config, plant)
        stewart = rig.kind == "stewart"
        elements = plant.output_elements
        twin = IOChain(rig.map, dt=config.run.period, seed=config.io.seed, sources=rig.io.sources)
        inputs = stewart_sequence[0] if stewart else arm_sequence[0]
        names = ([f"leg_length[{i}]" for i in range(1, 7)] + [f"leg_velocity[{i}]" for i in range(1, 7)]
                 + [f"P1[{i}]" for i in range(1, 7)] + [f"P2[{i}]" for i in range(1, 7)]) if stewart else \
            ["theta[1]", "theta[2]", "omega[1]", "omega[2]"]
        where = [elements.index(n) for n in names]
        buffer = plant.output_values
        for k in range(0, len(inputs), 7):  # every 7th row: 1700-2000 ticks, past a block of noise
            buffer[where] = inputs[k]
            values, raw = twin.sense(buffer.copy())
            if stewart:
                m = StewartMeasurement(k, k * 1e-3, values[:6], values[18:24], values[6:12], values[12:18],
                                       *rig.reference.row(k), raw[:18])
            else:
                m = ArmMeasurement(k, k * 1e-3, values[:2], values[2:4], *rig.reference.row(k), raw)
            assert rig.sensors(k, k * 1e-3) == to_sensors(m), k
    finally:
        plant.close()
