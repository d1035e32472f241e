"""The Table 7.6 metrics of every bundled Stewart run config, as ``hil run`` prints them, under
the Stewart FMU's default solver and under the reference (RK4 at 1e-5 s): the same printed
digits, or a digit changed by a rounding boundary crossed within half a unit of the last digit;
the runs that follow the solver beyond their printed digits (SENSITIVE) with their RMSEs near
the reference's.

Each config's default is its real ``hil run`` at its full length: the session's one run of it,
which the other tests of that config share (conftest.bundled_run).  The reference run is the
same config with the controller called in the bridge's process, in the test's process
(tests/support/inprocess_runs.py): a lockstep run gives the same data on that link as over
zenoh, so the same metrics, for less CPU.  Each config's test is a unit of its own for the
session's workers (conftest.SPREAD)."""

from __future__ import annotations

import pytest
from inprocess_runs import metrics_in_process

from io_bridge.analysis.metrics import metrics_from_log
from io_bridge.config.toml import toml_literal
from plant_fmu.params import STEWART_REFERENCE
from testkit import CONFIGS

REFERENCE = [f"plant.parameters.{k}={toml_literal(v)}" for k, v in STEWART_REFERENCE.items()]
# the identification configs set solver = "rk4" themselves: their runs are RK4's already; a
# scheduled swap (a realtime run of two controllers, both here on their own) has no in-process run
STEWART_CONFIGS = sorted(p.stem for p in CONFIGS.glob("stewart_*.toml")
                         if not p.stem.startswith("stewart_ident") and "[run]" in p.read_text()
                         and "[[schedule]]" not in p.read_text())
# the printed metrics (io_bridge.analysis.metrics.format_stewart_row): key, scale, decimals
PRINTED = [("translation_rmse_m", 1e3, 2), ("translation_max_m", 1e3, 2), ("rotation_rmse_deg", 1, 3),
           ("rotation_max_deg", 1, 3), ("joint_rmse_m", 1e3, 2), ("joint_max_m", 1e3, 2), ("valve_min_v", 1, 2),
           ("valve_max_v", 1, 2)]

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


@pytest.mark.parametrize("config", STEWART_CONFIGS)
def test_table_7_6_digits_unchanged_by_the_solver(config, bundled_run, tmp_path):
    """Every printed figure beside the reference's; a changed printed digit is accepted only
    when the default's value is within half a unit of the last digit of the reference's."""
    default = metrics_from_log(bundled_run.log(config)[1])
    reference = metrics_in_process(config, REFERENCE, str(tmp_path))
    print(config)
    for key, scale, decimals in PRINTED:
        value, ref = default[key] * scale, reference[key] * scale
        shown, shown_ref = f"{value:.{decimals}f}", f"{ref:.{decimals}f}"
        print(f"  {key}: default {value:.{decimals + 3}f} (printed {shown}), reference {ref:.{decimals + 3}f} "
              f"(printed {shown_ref})")
        if config in SENSITIVE:
            assert key not in SENSITIVE_HELD or abs(value - ref) < SENSITIVE_TOLERANCE * abs(ref), key
        else:
            assert shown == shown_ref or abs(value - ref) < 0.5 * 10.0 ** -decimals, key
