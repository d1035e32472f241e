"""The compiled I/O chains (io_chain.c) against the numpy reference (StewartIO, ArmIO), bit
for bit, tick by tick: every element on and off from both presets, the quantizer's two
paths, and long sequences of a real closed-loop run's plant outputs and commands and of
random inputs beyond every range."""

import math

import numpy as np
import pytest

from controller_service.controllers.base import Rig
from controller_service.controllers.stewart_ct import StewartCT
from controller_service.microlabbox.arm import ArmIO
from controller_service.microlabbox.chain import make_io
from controller_service.microlabbox.compiled import CompiledArmIO, CompiledStewartIO
from controller_service.microlabbox.stewart import StewartIO
from controller_service.protocol.measurement import ArmMeasurement, StewartMeasurement, to_sensors
from controller_service.trajectories import arm_excitation
from hil_configs import bundled, names
from io_bridge.config.load import load_config
from io_bridge.run.rig import make_rig

BAR = 1e5
L_MIN, L_MAX = 0.534, 0.834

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


def _drive_both(reference, compiled, inputs, commands, sense_args, resets=()):
    """Sense and actuate both chains tick by tick; ``resets``: {tick: reset arguments}.
    Returns each chain's (values, raw, applied) stacked over the ticks."""
    out = []
    for io in (reference, compiled):
        rows, raws, applied = [], [], []
        for k, (x, u) in enumerate(zip(inputs, commands)):
            if k in resets:
                args, kwargs = resets[k]
                io.reset(*args, **kwargs)
            values, raw = io.sense(*sense_args(x))
            rows.append(np.concatenate(list(values.values())))
            raws.append(raw)
            applied.append(io.actuate(u))
        out.append((np.array(rows), np.array(raws), np.array(applied)))
    return out


# ---------------------------------------------------------------- Stewart


@pytest.fixture(scope="module")
def stewart_sequence(pi_traj1_ideal):
    """Plant outputs (L, v, p1, p2: 24 per tick) and valve commands (6) of 12 s: 8 s of the
    README's PI run (its true plant outputs; its applied volts, with +-3 V of noise to reach
    the saturation), then 4 s of random values across and beyond every range (positions
    outside the stroke, pressures below 0 and above full scale, commands over +-10 V, exact
    zeros)."""
    truth = pi_traj1_ideal[1].truth
    n_run = 8000
    run = np.hstack([truth[k][:n_run] for k in ("leg_length", "leg_velocity", "p1", "p2")])
    rng = np.random.default_rng(12)
    run_u = truth["valve_voltage"][:n_run] + rng.uniform(-3.0, 3.0, (n_run, 6))
    n = 4000
    rand = np.hstack([rng.uniform(L_MIN - 0.05, L_MAX + 0.05, (n, 6)), rng.uniform(-0.6, 0.6, (n, 6)),
                      rng.uniform(-10 * BAR, 120 * BAR, (n, 12))])
    rand_u = rng.uniform(-15.0, 15.0, (n, 6))
    rand[::97] = 0.0
    rand_u[::89] = 0.0
    return np.vstack([run, rand]), np.vstack([run_u, rand_u])


@pytest.mark.parametrize("settings", STEWART_CASES, ids=_case_id)
def test_compiled_stewart_chain_is_the_reference_bit_for_bit(settings, stewart_sequence):
    inputs, commands = stewart_sequence
    reference, compiled = (cls(settings, l_min=L_MIN, l_max=L_MAX, seed=7) for cls in (StewartIO, CompiledStewartIO))
    first = inputs[5000]
    resets = {  # tick 0 starts in sense (no reset); then both reset forms the rig and the observer use
        3000: ((first[:6], first[6:12], first[12:18], first[18:]), {"command": np.linspace(-2.0, 2.0, 6)}),
        9000: ((np.full(6, 0.5 * (L_MIN + L_MAX)),), {}),
    }
    ref, com = _drive_both(reference, compiled, inputs, commands,
                           lambda x: (x[:6], x[6:12], x[12:18], x[18:]), resets)
    for name, a, b in zip(("values", "raw volts", "applied volts"), ref, com):
        _same_bits(name, a, b)
    assert compiled.describe() == reference.describe()


def test_stewart_sequence_reaches_every_limit(stewart_sequence):
    """The inputs above drive the ADC into both of its clips (the top one over 100 bar, the
    bottom one below 0 bar with the 0..10 V span) and the commands past the saturation."""
    inputs, commands = stewart_sequence
    for span, clipped in (([-10.0, 10.0], lambda v, adc: v > adc.max_level), ([0.0, 10.0], lambda v, adc: v < adc.lo)):
        io = StewartIO({"preset": "microlabbox", "adc_span": span})
        assert clipped(inputs[:, 12:] * io.pressure_gain, io.adc).mean() > 0.02
    assert (np.abs(commands) > 10.0).mean() > 0.05


# ---------------------------------------------------------------- arm


@pytest.fixture(scope="module")
def arm_sequence():
    """Joint angles and velocities (4 per tick) and commands (2) of 14 s: 10 s of the seed's
    identification excitation (A-101, A-102; up to about 5 rad/s), then 4 s of random values
    beyond the ADC's range (+-20 rad/s at 0.5 V per rad/s) and commands over +-10 V."""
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
    reference, compiled = ArmIO(settings, seed=7), CompiledArmIO(settings, seed=7)
    ref, com = _drive_both(reference, compiled, inputs, commands, lambda x: (x[:2], x[2:]))
    for name, a, b in zip(("values", "raw", "torques"), ref, com):
        _same_bits(name, a, b)
    assert compiled.describe() == reference.describe()


# ---------------------------------------------------------------- who runs it


def test_runs_use_the_compiled_chain():
    """make_io, which the rig, the log readers and the leg observer build their chains with,
    gives the compiled chain."""
    assert type(make_io("stewart", {"preset": "ideal"})) is CompiledStewartIO
    assert type(make_io("StewartHydraulic")) is CompiledStewartIO
    assert type(make_io("arm")) is CompiledArmIO


def test_every_bundled_rig_and_the_leg_observer_run_the_compiled_chain():
    """The bridge's rig of every bundled config, and stewart-ct's leg observer built as the
    controller process builds it (its parameters and the rig's I/O settings), run the
    compiled chain, not the numpy reference."""
    for name in set(names()) - {"stewart_identified"}:  # that one is an overlay, not a run
        config = load_config(bundled(name))
        assert type(make_rig(config).io) in (CompiledStewartIO, CompiledArmIO), name
    config = load_config(bundled("stewart_ct_observer_traj1_microlabbox"))
    ct = StewartCT(config.controller.parameters.to_dict(), Rig(config.run.period, config.io_settings()))
    assert type(ct._observer._io) is CompiledStewartIO


@pytest.mark.parametrize("name", ["stewart_pi_traj1_microlabbox", "stewart_pi_traj1_ideal", "arm_pd_step"])
def test_the_rigs_sensors_are_to_sensors_of_the_measurement(name, stewart_sequence, arm_sequence):
    """The bridge's per-tick sensors (``sense_lists`` into ``sensors_message``, the reference
    as lists) are the message that ``to_sensors`` makes of a twin chain's ``sense`` and the
    reference row, field for field, tick by tick."""
    config = load_config(bundled(name))
    rig = make_rig(config)
    twin = make_io(rig.plant.kind, config.io_settings(), params=rig.params, seed=config.io.seed, dt=config.run.period)
    stewart = rig.plant.kind == "stewart"
    inputs = stewart_sequence[0] if stewart else arm_sequence[0]
    for k in range(0, len(inputs), 7):  # every 7th row: 1700-2000 ticks, past a block of noise
        x = inputs[k]
        if stewart:
            outputs = {"leg_length": x[:6], "leg_velocity": x[6:12], "P1": x[12:18], "P2": x[18:]}
            values, raw = twin.sense(x[:6], x[6:12], x[12:18], x[18:])
            m = StewartMeasurement(k, k * 1e-3, values["leg_length"], values["leg_velocity"], values["p1"],
                                   values["p2"], *rig.reference.row(k), raw)
        else:
            outputs = {"theta": x[:2], "omega": x[2:]}
            values, raw = twin.sense(x[:2], x[2:])
            m = ArmMeasurement(k, k * 1e-3, values["theta"], values["theta_dot"], *rig.reference.row(k), raw)
        assert rig.sensors(k, k * 1e-3, outputs) == to_sensors(m), k
