"""Arm identification, the arm-robust controller and its closed-loop runs (docs/models/arm.md,
docs/results/arm.md).

Every closed-loop figure comes from real runs: the arm FMU stepped by the bridge, the
controller in its own process over zenoh, the estimates and metrics read back from the MCAP
logs.  Runs go out one per core the test may use (``hil run`` subprocesses).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
from inprocess_runs import InProcessRuns
from testkit import CONFIGS

from controller_service.controllers.arm_robust import ArmRobust
from controller_service.controllers.base import ArmMeasurement, Rig
from controller_service.identification.arm import PARAMETERS, least_squares, regressor, true_values
from plant_fmu.arm.dynamics import forward_dynamics, inverse_dynamics
from plant_fmu.params import ArmParams
from controller_service.robust import design, eta_bounds, identified_masses
from controller_service.robust.lmi import closed_loop
from controller_service.trajectories import arm_excitation
from hil_configs import ARM_IDENTIFICATION as DEFAULT_IDENTIFICATION
from io_bridge.analysis.compare import compare
from io_bridge.analysis.metrics import metrics_from_log
from io_bridge.cli import main
from io_bridge.experiments.identify_arm import arm_model, estimate_from_log, identify
from io_bridge.log.rundata import read_run
from io_bridge.run.launch import run

DESIGNS = {"polytopic": {"alpha": 10.0, "eps": 1e-3},  # the weights the configs state (hil_configs/README.md)
           "hinf-polytopic": {"rho": 0.03, "eps": 0.01},
           "hinf-decay": {"rho": 0.03, "eps": 0.01}}
IDENT_RUNS, IDENT_SECONDS = 4, 8.0


def _hil_runs(jobs: list[tuple[str, list[str]]], log_root: Path) -> dict[str, Path]:
    """Run ``hil run CONFIG --set ...`` for each (label, [config, *sets]), one per core at a
    time, each into its own log directory; the label -> log path of the completed runs."""
    logs, pending, parallel = {}, list(jobs), len(os.sched_getaffinity(0))
    while pending:
        batch, pending = pending[:parallel], pending[parallel:]
        procs = []
        for label, (config, *sets) in batch:
            out = log_root / label
            cmd = [sys.executable, "-m", "io_bridge.cli", "run", str(config), "--quiet", "--log-dir", str(out)]
            for s in sets:
                cmd += ["--set", s]
            procs.append((label, out, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)))
        for label, out, proc in procs:
            text = proc.communicate(timeout=600)[0]
            assert proc.returncode == 0, f"{label}: hil run failed:\n{text}"
            (log,) = out.glob("*.mcap")
            logs[label] = log
    return logs


# --- identification --------------------------------------------------------------------------


def test_excitation_derivatives_match_finite_differences():
    t = np.linspace(0.0, 3.0, 30001)
    th, w, a = arm_excitation(t, np.pi / 2)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(th, dt, axis=0)[1:-1], w[1:-1], atol=2e-5 * np.abs(w).max())
    np.testing.assert_allclose(np.gradient(w, dt, axis=0)[1:-1], a[1:-1], atol=2e-5 * np.abs(a).max())
    assert np.allclose(th[0], 0.95 * np.pi / 2) and np.allclose(w[0], 0.0)  # starts at rest at 0.95 theta_max


def test_regressor_with_errata_is_the_inverse_dynamics():
    p = ArmParams.defaults(m1=0.31, m2=0.17, c_coulomb=[0.7, 1.3], v_viscous=[0.9, 1.2])
    th, w, a = np.random.default_rng(2).normal(size=(3, 500, 2)) * 2.0
    W = regressor(th, w, a, p.l1, p.l2, p.a_g)
    np.testing.assert_allclose(W @ true_values(p), inverse_dynamics(th, w, a, p, regularised=False), atol=1e-12)


def test_least_squares_is_exact_on_noise_free_equations_and_its_sigma_matches_white_noise():
    p = ArmParams.defaults()
    t = np.arange(0.0, 10.0, 1e-3)
    th, w, a = arm_excitation(t, np.pi / 2)
    W = regressor(th, w, a, p.l1, p.l2, p.a_g)
    tau = W @ true_values(p)
    exact = least_squares(W, tau)
    np.testing.assert_allclose(exact.value, true_values(p), rtol=1e-10)
    # white torque noise: the scatter over 200 draws matches Costa (2016), eq. (38), and Newey-West alike
    rng = np.random.default_rng(0)
    draws = [least_squares(W, tau + rng.normal(0, 0.05, tau.shape), lags=20) for _ in range(200)]
    scatter = np.std([d.value for d in draws], axis=0)
    for name in ("white_covariance", "covariance"):
        sigma = np.mean([np.sqrt(np.diag(getattr(d, name))) for d in draws], axis=0)
        np.testing.assert_allclose(sigma, scatter, rtol=0.25)


@pytest.fixture(scope="module")
def identification(tmp_path_factory):
    """IDENT_RUNS noisy excitation runs (microlabbox, seeds 0..3) through the bridge."""
    log_dir = tmp_path_factory.mktemp("ident")
    return identify(overrides=[f"run.duration={IDENT_SECONDS}", f'run.log_dir="{log_dir}"'], runs=IDENT_RUNS)


def test_identification_recovers_the_fmu_masses_and_frictions(identification):
    for name in PARAMETERS:
        d = identification[name]
        error = abs(d["value"] / d["true"] - 1)
        print(f"{name}: identified {d['value']:.5f}, true {d['true']:.5f}, error {100 * error:.2f} %, "
              f"sigma {d['sigma_percent']:.3f} %")
        assert error < (0.01 if name.startswith("m") else 0.05), name
        assert abs(d["mean_over_runs"] / d["true"] - 1) < (0.01 if name.startswith("m") else 0.05), name


def test_sigma_percent_is_small_and_consistent_with_the_scatter_over_noisy_runs(identification):
    ratios, white = [], []
    for name in PARAMETERS:
        d = identification[name]
        assert d["sigma_percent"] < 1.0, name
        ratios.append(d["scatter_percent"] / d["mean_sigma_percent"])
        white.append(d["scatter_percent"] / d["white_sigma_percent"])
        print(f"{name}: sigma {d['mean_sigma_percent']:.4f} % (eq. (38), white {d['white_sigma_percent']:.4f} %), "
              f"scatter over {IDENT_RUNS} runs {d['scatter_percent']:.4f} %")
    ratios = np.array(ratios)
    # a standard deviation from 4 runs is itself uncertain by ~40 %: each within 3x, all within 2x on average
    assert np.all((ratios > 1 / 3) & (ratios < 3)), ratios
    assert 0.5 < np.exp(np.mean(np.log(ratios))) < 2.0, ratios
    # Costa (2016), eq. (38) alone (white residuals) understates the scatter of filtered equations
    assert np.exp(np.mean(np.log(white))) > 2.0, white


def test_hil_identify_arm_json(tmp_path):
    out = tmp_path / "ident.json"
    assert main(["identify", "arm", "--duration", "3", "--log-dir", str(tmp_path), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    for name in PARAMETERS:
        assert set(doc[name]) >= {"value", "sigma_percent", "true", "seed_value"}
    assert abs(doc["m1"]["value"] / 0.25 - 1) < 0.02


def test_identify_refuses_a_realtime_log(tmp_path):
    result = run(CONFIGS / "arm_identification.toml", ['run.mode="realtime"', "run.duration=1.5",
                                                       f'run.log_dir="{tmp_path}"'], quiet=True, out=None)
    with pytest.raises(ValueError, match="lockstep"):
        estimate_from_log(result.log)


# --- controller and designs --------------------------------------------------------------------


def test_arm_robust_with_the_true_model_gives_the_designed_error_dynamics():
    """tau = M (theta_d_dd - u) + n with u = -K x makes e_dd = u exactly (Costa (2016), eqs. (49) .. (53))."""
    p = ArmParams.defaults()
    K = np.array([[5.0, 0.3, 9.0, 0.1], [0.2, 4.0, 0.4, 8.0]])
    ctrl = ArmRobust({"K": K.tolist()}, Rig(io={"amplifier_gain": 2.0}))
    rng = np.random.default_rng(4)
    for _ in range(20):
        th, w, thd, wd, ad = rng.normal(size=(5, 2))
        m = ArmMeasurement(0, 0.0, th, w, thd, wd, ad)
        tau = 2.0 * ctrl.step(m).volts
        if np.any(np.abs(tau) >= 20.0):
            continue  # saturated: the law does not hold
        x = np.concatenate([thd - th, wd - w])
        e_dd = ad - forward_dynamics(th, w, tau, p)
        np.testing.assert_allclose(e_dd, -K @ x, atol=1e-9)


def test_arm_robust_rejects_bad_parameters():
    rig = Rig(io={"amplifier_gain": 2.0})
    for bad, match in (({}, "K is required"), ({"K": [[1, 2], [3, 4]]}, "2 x 4"), ({"K": [[1, 2, 3, "x"]] * 2}, "2 x 4"),
                       ({"K": [[1, 0, 1, 0]] * 2, "model": {"w_stick": 0}}, "w_stick"),
                       ({"K": [[1, 0, 1, 0]] * 2, "friction_speed": 0.02}, "unknown parameter")):
        with pytest.raises(ValueError, match=match):
            ArmRobust(bad, rig)


@pytest.fixture(scope="module")
def identified_bounds():
    """eta bounds over the bundled identification: {samples: EtaBounds} for 1e5 and 2e4 samples."""
    masses = identified_masses(DEFAULT_IDENTIFICATION)
    return {n: eta_bounds(n, 0, **masses) for n in (100_000, 20_000)}


def test_shipped_configs_carry_the_bundled_identification_and_a_fresh_design(identified_bounds):
    ident = json.loads(DEFAULT_IDENTIFICATION.read_text())
    bounds = identified_bounds[100_000]
    for method, weights in DESIGNS.items():
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an inaccurate solve is a status, not cvxpy's warning
            r = design(method, bounds.vertices, **weights)
        assert r.certificate["ok"], method
        assert len(r.solver_status) == (1 if method == "polytopic" else 2)
        assert set(r.solver_status) <= {"optimal", "optimal_inaccurate"}
        for reference in ("step", "quintic"):
            cfg = tomllib.loads((CONFIGS / f"arm_{method.replace('-', '_')}_{reference}.toml").read_text())
            params = cfg["controller"]["parameters"]
            np.testing.assert_allclose(params["K"], r.K, rtol=2e-3, atol=2e-3 * np.abs(r.K).max())
            for name, want in arm_model(ident).items():
                np.testing.assert_allclose(params["model"][name], want, rtol=1e-5)


def test_design_overlay_runs_arm_robust_with_the_designed_gain(tmp_path, identified_bounds):
    """identify -> design -> run without copying numbers: --write-overlay then --overlay."""
    overlay = tmp_path / "design.toml"
    assert main(["design", "arm", "--method", "hinf-decay", "--rho", "0.03", "--eps", "0.01", "--samples", "20000",
                 "--write-overlay", str(overlay)]) == 0
    doc = tomllib.loads(overlay.read_text())
    bounds = identified_bounds[20_000]
    np.testing.assert_allclose(doc["controller"]["parameters"]["K"],
                               design("hinf-decay", bounds.vertices, rho=0.03, eps=0.01).K, rtol=1e-9)
    assert doc["controller"]["parameters"]["model"] == arm_model(json.loads(DEFAULT_IDENTIFICATION.read_text()))
    assert main(["run", str(CONFIGS / "arm_polytopic_quintic.toml"), "--overlay", str(overlay), "--duration", "3",
                 "--log-dir", str(tmp_path), "--quiet"]) == 0
    (log,) = tmp_path.glob("*.mcap")
    config = read_run(log, max_rows=0).config
    np.testing.assert_allclose(config["controller"]["parameters"]["K"], doc["controller"]["parameters"]["K"])


def test_default_weights_are_too_soft_for_the_friction_but_certified(identified_bounds):
    """The seed-like weights (rho = 1) certify, yet their position gain is below the 80 rad/s^2
    per rad that the friction error needs (hil_configs/README.md)."""
    bounds = identified_bounds[20_000]
    for method in DESIGNS:
        r = design(method, bounds.vertices)
        assert r.certificate["ok"]
        assert np.abs(np.diag(r.K[:, :2])).max() < 10.0
    for method, weights in DESIGNS.items():
        assert np.diag(design(method, bounds.vertices, **weights).K[:, :2]).min() > 80.0


# --- closed-loop runs ---------------------------------------------------------------------------

SETTLE_SECONDS = 30.0


@pytest.fixture(scope="module")
def closed_loop_logs(tmp_path_factory):
    """The six shipped configs, their full 30 s (the slowest design settles at about 25 s)."""
    root = tmp_path_factory.mktemp("arm_runs")
    jobs = [(f"{m}_{r}", [CONFIGS / f"arm_{m.replace('-', '_')}_{r}.toml"]) for m in DESIGNS for r in ("step", "quintic")]
    return _hil_runs(jobs, root)


def test_step_and_quintic_runs_settle_and_report_errors_and_effort(closed_loop_logs):
    print()
    print(compare(list(closed_loop_logs.values())))
    for label, log in closed_loop_logs.items():
        m = metrics_from_log(log)
        assert m["settling_time_s"] is not None and m["settling_time_s"] < SETTLE_SECONDS - 1.0, label
        assert m["final_error_rad"] < 0.02, label  # inside the 2 % band of the 1 rad move
        assert 0 < m["torque_rms_nm"] <= m["torque_max_nm"] <= 20.0 + 1e-9, label


def test_compare_ranks_the_designs_on_the_quintic_as_the_seed(closed_loop_logs):
    rmse = {label: metrics_from_log(log)["joint_rmse_rad"] for label, log in closed_loop_logs.items()}
    # the seed: design 3 best, then 2, then 1; both H-infinity designs beat the polytopic one here
    assert rmse["hinf-decay_quintic"] < rmse["polytopic_quintic"]
    assert rmse["hinf-polytopic_quintic"] < rmse["polytopic_quintic"]
    text = compare([closed_loop_logs[k] for k in ("polytopic_quintic", "hinf-polytopic_quintic", "hinf-decay_quintic")])
    ranked = [line for line in text.splitlines() if line.startswith("ranked by joint RMSE, arm_quintic")]
    assert len(ranked) == 1 and ranked[0].endswith("< arm_polytopic_quintic")


def test_robust_stability_with_plant_masses_at_the_polytope_extremes(tmp_path):
    """Each design on plants with m_i = m_hat_i +- 3 sigma_i (the corners of the mass box the
    polytope was drawn from): every run stays stable, and the error decays like the nominal.
    The twelve lockstep runs call the controller in-process, one per core at a time
    (tests/support/inprocess_runs.py: the same runs as hil run's, without two processes to
    start for each)."""
    ident = json.loads(DEFAULT_IDENTIFICATION.read_text())
    corners = [(s1, s2) for s1 in (-1, 1) for s2 in (-1, 1)]
    runs = InProcessRuns()
    try:
        logs = {}
        for method in DESIGNS:
            config = f"arm_{method.replace('-', '_')}_step"
            for s1, s2 in corners:
                masses = [ident[n]["value"] * (1 + s * 3 * ident[n]["sigma_percent"] / 100)
                          for n, s in (("m1", s1), ("m2", s2))]
                label = f"{method}_{s1:+d}{s2:+d}"
                logs[label] = runs.log(config, ["run.duration=4", f"plant.parameters.m1={masses[0]}",
                                                f"plant.parameters.m2={masses[1]}"], tmp_path / label)
        logs = {label: Path(future.result(timeout=1800)) for label, future in logs.items()}
    finally:
        runs.close()
    for label, log in logs.items():
        run = read_run(log)
        error = np.abs(run.reference["theta"] - run.truth["theta"]).max(axis=1)
        first, last = error[: len(error) // 6].max(), error[-len(error) // 6:].max()
        print(f"{label}: max error first second {first:.4f} rad, last second {last:.4f} rad")
        assert np.all(np.isfinite(error)) and last < 0.8 * first, label


def test_closed_loop_poles_of_the_shipped_gains_at_every_vertex(identified_bounds):
    bounds = identified_bounds[100_000]
    for method in DESIGNS:
        cfg = tomllib.loads((CONFIGS / f"arm_{method.replace('-', '_')}_step.toml").read_text())
        K = np.array(cfg["controller"]["parameters"]["K"])
        for eta in bounds.vertices:
            A, _, _ = closed_loop(K, eta, 1.0)
            assert np.linalg.eigvals(A).real.max() < 0, method
