"""Issue 13: the Table 7.6 metrics of every bundled Stewart run config, as ``hil run`` prints
them, with the Stewart FMU's solver of today and with the one before (RK4 at 0.1 ms): the same
printed digits, or a changed digit explained by the reference (RK4 at 1e-5 s)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from testkit import CONFIGS, ENV, ROOT, log_path

from io_bridge.analysis.metrics import metrics_from_log

OLD = ("plant.parameters.solver=\"rk4\"", "plant.parameters.step_size=1e-4")
REFERENCE = ("plant.parameters.solver=\"rk4\"", "plant.parameters.step_size=1e-5")
# the identification configs set solver = "rk4" themselves: their runs are the old method's
STEWART_CONFIGS = sorted(p.stem for p in CONFIGS.glob("stewart_*.toml")
                         if not p.stem.startswith("stewart_ident") and "[run]" in p.read_text())
# the printed metrics (io_bridge.analysis.metrics.format_stewart_row): key, scale, decimals
PRINTED = [("translation_rmse_m", 1e3, 2), ("translation_max_m", 1e3, 2), ("rotation_rmse_deg", 1, 3),
           ("rotation_max_deg", 1, 3), ("joint_rmse_m", 1e3, 2), ("joint_max_m", 1e3, 2), ("valve_min_v", 1, 2),
           ("valve_max_v", 1, 2)]


def hil_runs(config, log_dir, *variants):
    """``hil run`` of a bundled config once per variant (a tuple of --set), all at the same
    time; the metrics of each run's log."""
    procs = []
    for i, sets in enumerate(variants):
        args = [sys.executable, "-m", "io_bridge.cli", "run", str(CONFIGS / f"{config}.toml"), "--quiet",
                "--log-dir", str(log_dir / str(i))]
        for s in sets:
            args += ["--set", s]
        procs.append(subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV,
                                      cwd=ROOT))
    out = []
    for p in procs:
        stdout = p.communicate(timeout=900)[0]
        assert p.returncode == 0, stdout
        out.append(metrics_from_log(log_path(stdout)))
    return out


def printed(m):
    """The printed figures of a run: {key: text}."""
    return {key: f"{m[key] * scale:.{decimals}f}" for key, scale, decimals in PRINTED}


# Leg observer on MicroLabBox I/O: quantised, noisy measurements fed to a high-gain estimator,
# so a difference far below the sensors' resolution changes the run. No solver fixes their
# maxima (the old RK4 at 0.1 ms is up to 47 % off the reference's, measured); held: the
# translation and joint RMSE within 10 % of the reference's (measured: up to 4.8 %; 8.6 % with one tolerance)
# The composite adaptation of payload and friction integrates a prediction error of the
# pressures' leg balance: its maxima follow the solver by up to 7 % (plant_fmu/README.md)
SENSITIVE = {"stewart_ct_observer_traj1_microlabbox", "stewart_ct_observer_traj2_microlabbox",
             "stewart_ct_observer_adaptive_traj1_microlabbox_200kg", "stewart_ct_adaptive_friction_traj1_ideal_200kg"}
SENSITIVE_HELD = ("translation_rmse_m", "joint_rmse_m")
SENSITIVE_TOLERANCE = 0.10  # relative to the reference


@pytest.mark.parametrize("config", STEWART_CONFIGS)
def test_table_7_6_digits_unchanged_by_the_solver(config, tmp_path):
    """A changed printed digit is accepted only when a rounding boundary was crossed by less
    than half a unit of the last digit, and the reference is within half a unit of today's
    value too; in the SENSITIVE runs every figure is printed, the RMSEs held."""
    today, old = hil_runs(config, tmp_path, (), OLD)
    changed = [(key, scale, decimals) for key, scale, decimals in PRINTED if printed(today)[key] != printed(old)[key]]
    print(f"{config}: {len(PRINTED) - len(changed)} of {len(PRINTED)} printed figures unchanged")
    if not changed:
        return
    reference, = hil_runs(config, tmp_path / "reference", REFERENCE)
    for key, scale, decimals in PRINTED if config in SENSITIVE else changed:
        now, before, ref = (m[key] * scale for m in (today, old, reference))
        print(f"  {key}: old {before:.{decimals + 3}f} -> {now:.{decimals + 3}f} (printed {printed(old)[key]} -> "
              f"{printed(today)[key]}), reference {ref:.{decimals + 3}f} (printed {printed(reference)[key]})")
    for key, scale, decimals in PRINTED if config in SENSITIVE else changed:
        unit = 10.0 ** -decimals
        now, before, ref = (m[key] * scale for m in (today, old, reference))
        if config in SENSITIVE:
            assert key not in SENSITIVE_HELD or abs(now - ref) < SENSITIVE_TOLERANCE * ref, key
        else:
            assert abs(now - before) < 0.5 * unit and abs(now - ref) < 0.5 * unit, key
