"""FMUs built by third-party exporters in the loop under ``pid``: a DC motor (pythonfmu, FMI
2.0) and a mass-spring-damper (pythonfmu3, FMI 3.0), each in lockstep and realtime, with ideal
and MicroLabBox I/O, held to an independent computation of the same discrete loop: the plant
discretised with scipy (zero-order hold), the ADC and DAC as integer codes, the PID law written
again here.  Lockstep is the whole closed loop; realtime, where the tick a command lands on is
the machine's, the loop's parts one by one on what the log recorded (the controller's law on
the sensors it got, the plant on the inputs it got, the chain between them)."""

import numpy as np
import pytest
from scipy.signal import cont2discrete
from testkit import hil

from io_bridge.log.rundata import read_run
from io_bridge.run.launch import run

PERIOD = 1e-3
ADC_BITS, DAC_BITS, SPAN = 14, 16, (-10.0, 10.0)

PLANTS = {
    # model: (sensor variable, actuator variable, sensor scale [V/unit], the step's value, loop gains, duration [s])
    "DCMotor": ("w", "V", 1.0, 0.5, dict(kp=20.0, ki=50.0), 2.0),
    "MassSpringDamper": ("x", "F", 100.0, 0.01, dict(kp=100.0, ki=500.0, kd=20.0, tf=0.005), 1.0),
}


def state_space(model: str):
    """(A, B, C) of the FMU's model, with its default parameters; C picks the sensed state."""
    if model == "DCMotor":  # states i, w, theta (hil_configs/fmus/dc_motor.py)
        R, L, K, J, b = 1.0, 0.5, 0.01, 0.01, 0.1
        A = np.array([[-R / L, -K / L, 0.0], [K / J, -b / J, 0.0], [0.0, 1.0, 0.0]])
        return A, np.array([[1 / L], [0.0], [0.0]]), np.array([[0.0, 1.0, 0.0]])
    m, k, c = 1.0, 100.0, 4.0  # states x, v (tests/support/fmus/mass_spring_damper.py)
    return np.array([[0.0, 1.0], [-k / m, -c / m]]), np.array([[0.0], [1 / m]]), np.array([[1.0, 0.0]])


def discrete(model: str):
    A, B, C = state_space(model)
    Ad, Bd, Cd, _, _ = cont2discrete((A, B, C, np.zeros((1, 1))), PERIOD, method="zoh")
    return Ad, Bd[:, 0], Cd[0]


def quantized(v, bits):
    """An ADC's or DAC's level: lo + lsb round((v - lo) / lsb), codes 0 .. 2^bits - 1."""
    lsb = (SPAN[1] - SPAN[0]) / 2**bits
    return SPAN[0] + lsb * np.clip(np.round((v - SPAN[0]) / lsb), 0, 2**bits - 1)


class Law:
    """The PID law of the pid controller's documentation, written again: e = r - y,
    I += ki h e unless clamped, D on the measurement through a first-order lag tf."""

    def __init__(self, kp=0.0, ki=0.0, kd=0.0, tf=0.01, umin=-10.0, umax=10.0):
        self.kp, self.ki, self.kd, self.tf, self.umin, self.umax = kp, ki, kd, tf, umin, umax
        self.i = self.d = 0.0
        self.y = None

    def __call__(self, r, y):
        e = r - y
        dy = 0.0 if self.y is None else y - self.y
        self.y = y
        self.d = self.d + PERIOD / (self.tf + PERIOD) * (-dy / PERIOD - self.d)
        trial = self.kp * e + self.i + self.ki * PERIOD * e + self.kd * self.d
        clamped = (trial > self.umax and self.ki * e > 0) or (trial < self.umin and self.ki * e < 0)
        if not clamped:
            self.i += self.ki * PERIOD * e
        return float(np.clip(self.kp * e + self.i + self.kd * self.d, self.umin, self.umax))


def config(tmp_path, fmus, model: str, preset: str, mode: str) -> str:
    sensor, actuator, scale, value, gains, duration = PLANTS[model]
    loop = "\n".join(f"{k} = {v}" for k, v in gains.items())
    text = f"""
name = "{model.lower()}_{preset}_{mode}"
[plant]
fmu = "{fmus[model]}"
[io]
preset = "{preset}"
[[io.sensor]]
name = "y"
variable = "{sensor}"
scale = {scale}
derivative = "y_rate"
[[io.actuator]]
name = "u"
variable = "{actuator}"
[[reference.signal]]
sensor = "y"
kind = "step"
value = {value}
time = 0.05
[controller]
name = "pid"
[[controller.parameters.loop]]
sensor = "y"
actuator = "u"
{loop}
[run]
mode = "{mode}"
duration = {duration}
log_dir = "{tmp_path / 'logs'}"
"""
    path = tmp_path / f"{model}_{preset}_{mode}.toml"
    path.write_text(text)
    return str(path)


CASES = [(model, preset) for model in PLANTS for preset in ("ideal", "microlabbox")]


def runs_in(mode: str, tmp_path_factory, fmus) -> dict:
    """Every case run once in ``mode``: (model, preset) -> RunData of its log."""
    out = {}
    for model, preset in CASES:
        folder = tmp_path_factory.mktemp(f"{model}_{preset}_{mode}")
        result = run(config(folder, fmus, model, preset, mode), quiet=True, out=None)
        assert result.ok, (model, preset, mode, result.reason)
        out[(model, preset)] = read_run(result.log, max_rows=None)
    return out


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory, third_party_fmus):
    return runs_in("lockstep", tmp_path_factory, third_party_fmus)


@pytest.fixture(scope="module")
def realtime_runs(tmp_path_factory, third_party_fmus):
    return runs_in("realtime", tmp_path_factory, third_party_fmus)


def _sensed(model, preset, x):
    """What the sensor channel reads of the plant state x: the variable, through the ADC."""
    _, _, scale, *_ = PLANTS[model]
    y = discrete(model)[2] @ x
    return quantized(y * scale, ADC_BITS) / scale if preset == "microlabbox" else y


def _applied(preset, u):
    return quantized(np.clip(u, -10.0, 10.0), DAC_BITS) if preset == "microlabbox" else float(np.clip(u, -10, 10))


@pytest.mark.parametrize("model,preset", CASES)
def test_lockstep_closed_loop_is_the_discrete_loop_computed_with_scipy(lockstep_runs, model, preset):
    """Tick by tick the logged plant, sensor and command are the independent discrete loop's."""
    data = lockstep_runs[(model, preset)]
    Ad, Bd, C = discrete(model)
    _, _, _, value, gains, _ = PLANTS[model]
    law, x = Law(**gains), np.zeros(len(Bd))
    sensed, commands, plant = [], [], []
    for k in range(data.ticks):
        y = _sensed(model, preset, x)
        u = law(value if k * PERIOD >= 0.05 else 0.0, float(y))
        sensed.append(y)
        commands.append(u)
        plant.append(C @ x)  # the truth of tick k: the plant at t_k, then the step with u_k
        x = Ad @ x + Bd * _applied(preset, u)
    np.testing.assert_allclose(data.sensor("y"), sensed, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(data.command("u"), commands, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(data.truth_of("y"), plant, rtol=1e-8, atol=1e-12)
    rate = np.diff(data.sensor("y"), prepend=data.sensor("y")[0]) / PERIOD  # the derived channel
    np.testing.assert_allclose(data.sensor("y_rate"), rate, rtol=1e-9, atol=1e-9)
    assert abs(data.truth_of("y")[-1] - value) < 0.02 * value  # and it tracks


@pytest.mark.whole_machine  # realtime runs
@pytest.mark.parametrize("model,preset", CASES)
def test_realtime_loop_is_the_discrete_loop_part_by_part(realtime_runs, model, preset):
    data = realtime_runs[(model, preset)]
    Ad, Bd, C = discrete(model)
    _, _, scale, value, gains, _ = PLANTS[model]
    # the plant: the inputs it got, through the zero-order-hold model, give the outputs logged
    x, plant = np.zeros(len(Bd)), []
    for u in data.truth_of("u"):
        plant.append(C @ x)
        x = Ad @ x + Bd * u
    np.testing.assert_allclose(data.truth_of("y"), plant, rtol=1e-8, atol=1e-12)
    # the chain: each tick's sensor reads the plant at the tick's time
    truth = data.truth_of("y")
    expected = quantized(truth * scale, ADC_BITS) / scale if preset == "microlabbox" else truth
    np.testing.assert_allclose(data.sensor("y"), expected, rtol=1e-9, atol=1e-12)
    # the controller: its law on the sensors it got gives the commands it sent
    law = Law(**gains)
    sent = np.array([law(value if k * PERIOD >= 0.05 else 0.0, y) for k, y in enumerate(data.sensor("y"))])
    seqs = np.round(data.commands["time"] / PERIOD).astype(int)  # the answers applied (the newest of a tick)
    assert len(seqs) > 0.9 * data.ticks
    np.testing.assert_allclose(data.command("u"), sent[seqs], rtol=1e-9, atol=1e-9)
    # and the DAC: every input applied is a command that was sent, as the DAC makes it
    applied = data.truth_of("u")
    made = {_applied(preset, u) for u in data.command("u")} | {0.0}
    assert all(min(abs(a - m) for m in made) < 1e-9 for a in applied[::25])


def test_an_fmi3_fmu_with_array_variables_sized_by_its_structural_parameter(tmp_path, third_party_fmus):
    """Four oscillators (n = 4, a structural parameter set in configuration mode), two of them in
    the loop by their array elements: each tracks its own setpoint."""
    text = f"""
name = "oscillators"
[plant]
fmu = "{third_party_fmus['Oscillators']}"
[plant.parameters]
n = 4
k = [100.0, 200.0, 300.0, 400.0]
[io]
preset = "ideal"
[[io.sensor]]
name = "x2"
variable = "x[2]"
[[io.sensor]]
name = "x4"
variable = "x[4]"
[[io.actuator]]
name = "f2"
variable = "F[2]"
[[io.actuator]]
name = "f4"
variable = "F[4]"
[controller]
name = "pid"
[[controller.parameters.loop]]
sensor = "x2"
actuator = "f2"
setpoint = 0.01
kp = 500.0
ki = 2000.0
kd = 40.0
[[controller.parameters.loop]]
sensor = "x4"
actuator = "f4"
setpoint = -0.02
kp = 500.0
ki = 2000.0
kd = 40.0
[run]
duration = 2.0
log_dir = "{tmp_path}"
"""
    path = tmp_path / "oscillators.toml"
    path.write_text(text)
    result = run(str(path), quiet=True, out=None)
    assert result.ok, result.reason
    data = read_run(result.log, max_rows=None)
    outputs = data.info.metadata["plant"]["outputs"].split(",")
    assert outputs == [f"x[{i}]" for i in range(1, 5)] + [f"v[{i}]" for i in range(1, 5)]
    assert data.truth_of("x2")[-1] == pytest.approx(0.01, abs=2e-4)
    assert data.truth_of("x4")[-1] == pytest.approx(-0.02, abs=4e-4)
    others = data.truth["outputs"][:, [0, 2]]  # x[1], x[3]: no force, at rest
    assert np.all(others == 0.0)


def test_the_bundled_example_runs_by_name_on_its_defaults(tmp_path):
    """``hil run dc_motor_pid`` as a user runs it after the install: the third-party-built DC
    motor under pid, its default 3 s, every tick answered, the speed on its setpoint."""
    done = hil("run", "dc_motor_pid", "--log-dir", str(tmp_path), timeout=300)
    assert done.returncode == 0, done.stderr
    assert "| dc_motor_pid-" in done.stdout and "| speed |" in done.stdout and "| voltage |" in done.stdout
    assert "late 0, missing 0, rejected 0" in done.stdout
    data = read_run(next(tmp_path.glob("dc_motor_pid-*.mcap")), max_rows=None)
    assert data.ticks == 3000 and data.info.complete
    assert data.truth_of("speed")[-1] == pytest.approx(0.5, abs=0.005)
