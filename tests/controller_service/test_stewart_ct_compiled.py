"""The CT controller's compiled tick (backend = "compiled", native/ct.c with the FMU's
plant_fmu/stewart/platform.c) against the numpy reference: FK, L, J, J_dot, M, C, Mbar, Cbar,
Gbar over random poses and velocities, the laws' outputs tick by tick over the sensors of a
real run (every option), the failures, and lockstep runs with the same metrics."""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest
from testkit import hil_run

from controller_service.controllers.base import FLAG_FK_FAILED, Rig
from controller_service.controllers.native.build import BUILD_DIR, LIBRARY
from controller_service.controllers.native.ctwork import NativeCT, arrays
from controller_service.controllers.stewart_ct import StewartCT
from controller_service.protocol.measurement import from_sensors
from controller_service.protocol.messages import StewartSensors
from hil_configs import bundled
from io_bridge.analysis.metrics import metrics_of
from io_bridge.config.load import load_config
from io_bridge.log.rundata import sensors_as_sent
from plant_fmu.params import StewartParams
from plant_fmu.stewart import dynamics, kinematics

RTOL = 1e-12
PAYLOAD_SPAN = 500.0  # kg, the default payload_bounds' width


def close(compiled, reference, rtol=RTOL, scale=None):
    """max |compiled - reference| <= rtol * max |reference| (or rtol * scale)."""
    compiled, reference = np.asarray(compiled, float), np.asarray(reference, float)
    bound = rtol * (np.abs(reference).max() if scale is None else scale)
    err = np.abs(compiled - reference).max()
    assert err <= bound, f"{err:.3g} > {bound:.3g}"
    return err / max(np.abs(reference).max(), 1e-300)


def random_motion(rng, p: StewartParams, n: int):
    """n poses about the home pose within the workspace and pose rates (m, rad; m/s, rad/s)."""
    home = np.array(p.pose_start)
    X = home + rng.uniform(-1, 1, (n, 6)) * [0.15, 0.15, 0.1, 0.25, 0.25, 0.35]
    X_dot = rng.uniform(-1, 1, (n, 6)) * [0.5, 0.5, 0.5, 1.5, 1.5, 1.5]
    return X, X_dot


@pytest.fixture(scope="module")
def native():
    ct = StewartCT({}, Rig())
    assert ct.backend == "compiled"
    return ct._native, ct.model


def test_pieces_match_the_numpy_reference(native):
    """L, J, J_dot (Vargas (2021), eqs. (3.13) .. (3.32), Appendix D), M, C (eqs. (3.67), (3.51)),
    Mbar, Cbar, Gbar (eqs. (5.11) .. (5.13)) and FK (eq. (3.41): pose, iterations, convergence)
    at 2000 random motions."""
    n, p = native
    X, X_dot = random_motion(np.random.default_rng(12), p, 2000)
    worst = {}
    for x, xd in zip(X, X_dot):
        L, J, J_dot = n.leg_kinematics(x, xd)
        L_ref, _, J_ref, J_dot_ref = kinematics.leg_kinematics(x, xd, p)
        body = arrays(n.mass_coriolis(x, xd))
        bars = n.joint_space(x, xd, J_ref, J_dot_ref)
        bars_ref = dynamics.joint_space_dynamics(x, xd, p, J=J_ref, J_dot=J_dot_ref)
        pairs = {"L": (L, L_ref), "J": (J, J_ref), "J_dot": (J_dot, J_dot_ref), "M": (body["M"], dynamics.mass_matrix(x, p)),
                 "C": (body["C"], dynamics.coriolis_matrix(x, xd, p)), "Mbar": (bars[0], bars_ref[0]),
                 "Cbar": (bars[1], bars_ref[1]), "Gbar": (bars[2], bars_ref[2])}
        start = x + 0.01 * np.sin(np.arange(6.0) + x[0] * 100)  # a warm start about 1 cm / 10 mrad off
        ok, pose, J_fk, it = n.forward_kinematics(L_ref, start, 1e-11, 20)
        fk = kinematics.forward_kinematics(L_ref, start, p, tol=1e-11, max_iter=20)
        assert ok == fk.converged and it == fk.iterations
        pairs.update(FK=(pose, fk.pose), FK_J=(J_fk, fk.jacobian))
        for name, (a, b) in pairs.items():
            worst[name] = max(worst.get(name, 0.0), close(a, b))
    print({k: f"{v:.1e}" for k, v in worst.items()})


def test_fk_failures_match(native):
    """Unreachable legs, NaN and a non-finite start fail in both, after the same steps."""
    n, p = native
    home = np.array(p.pose_start)
    legs = kinematics.inverse_kinematics(home, p)
    for L, start in ((legs * [1, 1, 5, 1, 1, 1], home), (legs * [1, 1, np.nan, 1, 1, 1], home),
                     (legs, np.full(6, np.inf)), (legs * 0.2, home)):
        ok, _, _, it = n.forward_kinematics(L, start, 1e-6, 10)
        fk = kinematics.forward_kinematics(L, start, p, tol=1e-6, max_iter=10)
        assert ok == fk.converged is False
        assert it == fk.iterations


@pytest.fixture(scope="module")
def microlabbox_sensors(tmp_path_factory):
    """The /sensors of a real 4 s lockstep CT run, MicroLabBox I/O (noise, quantisation,
    the velocity filter), numpy backend: what the controller saw, tick by tick."""
    _, _, path = hil_run("stewart_ct_traj1_microlabbox", tmp_path_factory.mktemp("ct_np"), duration=4.0,
                         *['controller.parameters.backend="numpy"'])
    return [from_sensors(StewartSensors.FromString(m.SerializeToString())) for m in sensors_as_sent(path)]


OPTIONS = [{}, {"velocity_estimator": "observer"}, {"payload": "adaptive"},
           {"friction_compensation": "stribeck", "lam": [300, 280, 260, 300, 320, 300]},
           {"actuator_velocity": "reference", "tau_d_dot_cutoff": 0.0},
           {"velocity_estimator": "observer", "payload": "adaptive"}, {"friction_compensation": "adaptive"},
           {"friction_compensation": "adaptive", "payload": "adaptive"}]


@pytest.mark.parametrize("options", OPTIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "plain")
def test_the_tick_matches_the_numpy_reference_over_a_real_run(microlabbox_sensors, options):
    """Every tick: the same flags, Newton steps, volts, tau_d, u_d, F_h, u_hat, h_hat, pose, pose
    rate and J_dot to 1e-12 of the vector's largest entry, and the estimates (m_hat to 1e-12 of its
    500 kg range: it starts at 0 and integrates gamma Y^T s, s a small difference of the
    observer's q_dot and nu, so with the observer rounding reaches it at ~2e-11 relative);
    observer + adaptive to 2e-11 (below); tau_d_dot, a difference quotient, to 1e-12 of max |tau_d|
    / h (its rounding scale)."""
    base = load_config(bundled("stewart_ct_traj1_microlabbox"))
    rig = Rig(base.run.period, base.io_settings())
    parameters = {**dict(base.controller.parameters), **options}
    ref, com = (StewartCT({**parameters, "backend": b}, rig) for b in ("numpy", "compiled"))
    # observer + adaptive: two recursions on the controller's own outputs (the observer learns the
    # commands, m_hat integrates Y^T s) carry the rounding from tick to tick: 5e-12 after 4 s
    rtol = 2e-11 if options.get("velocity_estimator") == "observer" and "payload" in options else RTOL
    worst = {}
    for m in microlabbox_sensors:
        a, b = ref.step(m), com.step(m)
        assert a.flags == b.flags
        worst["volts"] = max(worst.get("volts", 0.0), close(b.volts, a.volts, rtol))
        if a.flags:
            continue
        assert ref.last["fk_iterations"] == com.last["fk_iterations"]
        for name in ("pose", "pose_rate", "tau_d", "u_d", "F_h", "u_hat", "h_hat", "J_dot"):
            worst[name] = max(worst.get(name, 0.0), close(com.last[name], ref.last[name], rtol))
        close(com.last["tau_d_dot"], ref.last["tau_d_dot"], rtol, scale=np.abs(ref.last["tau_d"]).max() / rig.period)
        assert (a.estimates is None) == (b.estimates is None)
        for name, value in (a.estimates or {}).items():
            close(b.estimates[name], value, rtol, scale=PAYLOAD_SPAN if name == "payload_mass" else None)
    print(options, {k: f"{v:.1e}" for k, v in worst.items()})


def test_failures_and_recovery_match(microlabbox_sensors):
    """Unreachable and NaN legs, a NaN reference, a leg beyond the stroke: the same safe
    commands (FLAG_FK_FAILED, 0 V), then the same re-acquisition, as the numpy path."""
    import dataclasses

    rig = Rig()
    ref, com = StewartCT({"backend": "numpy"}, rig), StewartCT({}, rig)
    failures = 0
    for k, m in enumerate(microlabbox_sensors[:1500]):
        legs, ref_leg_accel = np.array(m.leg_length), np.array(m.ref_leg_accel)
        if 300 <= k < 310:
            legs[2] = 5.0
        elif 400 <= k < 403:
            legs[4] = np.nan
        elif 500 <= k < 505:
            ref_leg_accel[1] = np.nan
        elif 600 <= k < 602:
            legs[0] = 0.1
        m = dataclasses.replace(m, leg_length=legs, ref_leg_accel=ref_leg_accel)
        a, b = ref.step(m), com.step(m)
        assert a.flags == b.flags, k
        failures += a.flags == FLAG_FK_FAILED
        close(b.volts, a.volts)
    assert failures == 10 + 3 + 5 + 2


def test_the_library_exports_only_its_entry_points():
    """The shipped library is built (at install), its layout is CtWork's, and platform.c's
    functions stay hidden."""
    path = BUILD_DIR / LIBRARY
    assert path.exists()
    NativeCT()  # checks sizeof and offsets
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True, text=True).stdout
    names = {line.split()[-1] for line in symbols.splitlines() if " T " in line}
    assert names and all(name.startswith("ct_") for name in names), names
    assert not hasattr(ctypes.CDLL(str(path)), "platform_kinematics")


@pytest.mark.parametrize("config", ["stewart_ct_traj1_ideal", "stewart_ct_traj1_microlabbox"])
def test_lockstep_runs_give_the_same_metrics(tmp_path, config):
    """A lockstep run with the compiled tick gives the numpy path's metrics to 1e-9
    (relative; the printed digits are 3 or 4)."""
    runs = {b: hil_run(config, tmp_path / b, f'controller.parameters.backend="{b}"', duration=6.0)
            for b in ("numpy", "compiled")}
    m_np, m_c = (metrics_of(runs[b][1]) for b in ("numpy", "compiled"))
    print({k: (m_np[k], m_c[k]) for k in m_np if isinstance(m_np[k], float)})
    for key, value in m_np.items():
        if isinstance(value, float):
            assert m_c[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key
        else:
            assert m_c[key] == value, key
