"""The Table 7.6 metrics of every bundled Stewart run config, as ``hil run`` prints them, with
the Stewart FMU's default solver and with RK4 at 0.1 ms: the same printed
digits, or a changed digit explained by the reference (RK4 at 1e-5 s); the runs that follow
the solver beyond their printed digits (SENSITIVE) with their RMSEs near the reference's.

Each config's default is its real ``hil run`` at its full length: the session's one run of it,
which the other tests of that config share (conftest.bundled_run).  The runs under the other
two solvers are the same configs with the controller called in the bridge's process, in the
test's process (tests/support/inprocess_runs.py): a lockstep run gives the same data on that
link as over zenoh, so the same metrics, for less CPU (tests/support/inprocess_runs.py).  Each config's test is a
unit of its own for the session's workers (conftest.SPREAD)."""

from __future__ import annotations

import pytest
from inprocess_runs import metrics_in_process

from io_bridge.analysis.metrics import metrics_from_log
from io_bridge.config.toml import toml_literal
from plant_fmu.params import STEWART_REFERENCE, STEWART_RK4
from testkit import CONFIGS

RK4 = tuple(f"plant.parameters.{k}={toml_literal(v)}" for k, v in STEWART_RK4.items())
REFERENCE = tuple(f"plant.parameters.{k}={toml_literal(v)}" for k, v in STEWART_REFERENCE.items())
# the identification configs set solver = "rk4" themselves: their runs are RK4's already; a
# scheduled swap (a realtime run of two controllers, both here on their own) has no in-process run
STEWART_CONFIGS = sorted(p.stem for p in CONFIGS.glob("stewart_*.toml")
                         if not p.stem.startswith("stewart_ident") and "[run]" in p.read_text()
                         and "[[schedule]]" not in p.read_text())
# the printed metrics (io_bridge.analysis.metrics.format_stewart_row): key, scale, decimals
PRINTED = [("translation_rmse_m", 1e3, 2), ("translation_max_m", 1e3, 2), ("rotation_rmse_deg", 1, 3),
           ("rotation_max_deg", 1, 3), ("joint_rmse_m", 1e3, 2), ("joint_max_m", 1e3, 2), ("valve_min_v", 1, 2),
           ("valve_max_v", 1, 2)]


def printed(m):
    """The printed figures of a run: {key: text}."""
    return {key: f"{m[key] * scale:.{decimals}f}" for key, scale, decimals in PRINTED}


# Leg observer on MicroLabBox I/O: quantised, noisy measurements fed to a high-gain estimator,
# so a difference far below the sensors' resolution changes the run. No solver fixes their
# maxima (RK4 at 0.1 ms is up to 47 % off the reference's, measured); held: the
# translation and joint RMSE within 10 % of the reference's (measured: up to 4.8 %; 8.6 % with one tolerance)
# The composite adaptation of payload and friction integrates a prediction error of the
# pressures' leg balance: its maxima follow the solver by up to 7 % (plant_fmu/README.md)
SENSITIVE = {"stewart_ct_observer_traj1_microlabbox", "stewart_ct_observer_traj2_microlabbox",
             "stewart_ct_observer_adaptive_traj1_microlabbox_200kg", "stewart_ct_adaptive_friction_traj1_ideal_200kg"}
SENSITIVE_HELD = ("translation_rmse_m", "joint_rmse_m")
SENSITIVE_TOLERANCE = 0.10  # relative to the reference


def solver_metrics(config: str, solver: str, tmp_path) -> dict:
    """The metrics of ``config``'s run under ``solver`` ("rk4": RK4 at 0.1 ms, "reference")."""
    sets = {"rk4": RK4, "reference": REFERENCE}[solver]
    return metrics_in_process(config, list(sets), str(tmp_path / solver))


@pytest.mark.parametrize("config", STEWART_CONFIGS)
def test_table_7_6_digits_unchanged_by_the_solver(config, bundled_run, tmp_path):
    """A changed printed digit is accepted only when a rounding boundary was crossed by less
    than half a unit of the last digit, and the reference is within half a unit of the default's
    value too.  A SENSITIVE run is held to the reference alone (no RK4 at 0.1 ms run): every
    figure printed, the RMSEs held."""
    default = metrics_from_log(bundled_run.log(config)[1])
    if config in SENSITIVE:
        reference = solver_metrics(config, "reference", tmp_path)
        print(f"{config}: the default solver beside the reference")
        for key, scale, decimals in PRINTED:
            value, ref = default[key] * scale, reference[key] * scale
            print(f"  {key}: default {value:.{decimals + 3}f}, reference {ref:.{decimals + 3}f} "
                  f"({(value - ref) / ref:+.1%})")
        for key in SENSITIVE_HELD:
            assert abs(default[key] - reference[key]) < SENSITIVE_TOLERANCE * reference[key], key
        return
    rk4 = solver_metrics(config, "rk4", tmp_path)
    changed = [(key, scale, decimals) for key, scale, decimals in PRINTED if printed(default)[key] != printed(rk4)[key]]
    print(f"{config}: {len(PRINTED) - len(changed)} of {len(PRINTED)} printed figures unchanged")
    if not changed:
        return
    reference = solver_metrics(config, "reference", tmp_path)
    for key, scale, decimals in changed:
        unit = 10.0 ** -decimals
        value, rk4_value, ref = (m[key] * scale for m in (default, rk4, reference))
        print(f"  {key}: RK4 at 0.1 ms {rk4_value:.{decimals + 3}f}, default {value:.{decimals + 3}f} (printed {printed(rk4)[key]}, "
              f"{printed(default)[key]}), reference {ref:.{decimals + 3}f} (printed {printed(reference)[key]})")
        assert abs(value - rk4_value) < 0.5 * unit and abs(value - ref) < 0.5 * unit, key
