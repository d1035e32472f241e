"""``hil identify arm``: the identification experiment of Costa (2016) through the bridge
(docs/models/arm.md#identification).

Each run is a real co-simulation (the bundled ``arm_identification`` config: the excitation of
eqs. (101), (102) tracked by computed torque with PD 400/40, MicroLabBox I/O); the estimate comes
from its MCAP log alone, from what the rig measures: encoder angles and noisy velocities
(/sensors) and the commanded volts through the rig's own DAC and amplifier (/command) — the ground truth is
read only to print the FMU's values beside the estimate.  ``--runs N`` repeats the run with
noise seeds 0 .. N-1, so that the scatter of the estimates can be set beside sigma%.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from controller_service.identification import arm as arm_id
from hil_configs import bundled
from controller_service.identification.arm import PARAMETERS, SEED_ESTIMATE, ArmEstimate
from plant_fmu import plant
from plant_fmu.params import ArmParams
from io_bridge.errors import ExperimentError, LogError
from io_bridge.log.rundata import read_short_run
from io_bridge.run.launch import run
from io_bridge.run.rig import applied_inputs

DEFAULT_CONFIG = bundled("arm_identification")


def estimate_from_log(path) -> tuple[ArmEstimate, np.ndarray]:
    """(estimate, the FMU's true PARAMETERS) of one excitation run's log, by
    :func:`controller_service.identification.arm.identify` with its defaults."""
    config, log = read_short_run(path, topics=("/sensors", "/command"))
    if plant(config["plant"]["model"]).kind != "arm":
        raise LogError(f"{path} is not an arm run")
    if config["run"]["mode"] != "lockstep":
        raise LogError(f"{path}: identification needs a lockstep run (command k held over tick k)")
    sensors = log.arrays("/sensors", ["seq", "time", "theta", "omega"])
    command = log.arrays("/command", ["seq", "voltage"])
    n = min(len(sensors["seq"]), len(command["seq"]))
    if n < 1000 or not np.array_equal(sensors["seq"][:n], command["seq"][:n]):
        raise LogError(f"{path}: needs an unbroken run of at least 1000 ticks with one command per tick")
    params = ArmParams.of_plant(config["plant"]["parameters"])
    torque = applied_inputs(config, command["voltage"][:n])  # N m, through the DAC and amplifier
    estimate = arm_id.identify(sensors["time"][:n], sensors["theta"][:n], sensors["omega"][:n], torque, params)
    return estimate, arm_id.true_values(params)


def identify(config=DEFAULT_CONFIG, overrides=(), runs: int = 1) -> dict:
    """Run the experiment ``runs`` times (io.seed = 0 .. runs-1) and identify each; returns the
    JSON document of ``hil identify arm --json`` (see :func:`format_table` for the fields)."""
    estimates, logs = [], []
    truth = None
    for seed in range(runs):
        result = run(config, [*overrides, f"io.seed={seed}"], quiet=True, out=None)
        if not result.ok:
            raise ExperimentError(f"identification run {seed} did not complete: {result.reason} (log {result.log})")
        estimate, truth = estimate_from_log(result.log)
        estimates.append(estimate)
        logs.append(str(result.log))
    values = np.array([e.value for e in estimates])
    first = estimates[0]
    doc = first.as_dict()
    for i, name in enumerate(PARAMETERS):
        doc[name]["true"] = float(truth[i])
        doc[name]["seed_value"], doc[name]["seed_sigma_percent"] = SEED_ESTIMATE[name]
        if runs > 1:
            doc[name]["mean_over_runs"] = float(values[:, i].mean())
            doc[name]["scatter_percent"] = float(100 * values[:, i].std(ddof=1) / abs(values[:, i].mean()))
            doc[name]["mean_sigma_percent"] = float(np.mean([e.sigma_percent[i] for e in estimates]))
    doc.update(runs=runs, logs=logs)
    return doc


def arm_model(doc: dict) -> dict:
    """The identified parameters of a ``hil identify arm --json`` document as ArmParams
    overrides (arm-robust's ``model``)."""
    value = {name: doc[name]["value"] for name in PARAMETERS}
    return {"m1": value["m1"], "m2": value["m2"], "c_coulomb": [value["c1"], value["c2"]],
            "v_viscous": [value["v1"], value["v2"]]}


def format_table(doc: dict) -> str:
    """Costa (2016), Tables 3, 4 side by side with ours (run 0) and the FMU's true values."""
    scatter = doc["runs"] > 1
    head = "| parameter | FMU true | identified | error % | sigma % | sigma % (eq. (38), white) | seed | seed sigma % |"
    rule = "|---|---|---|---|---|---|---|---|"
    if scatter:
        head += f" mean sigma % / scatter % over {doc['runs']} runs |"
        rule += "---|"
    lines = [head, rule]
    for name in PARAMETERS:
        d = doc[name]
        line = (f"| {name} | {d['true']:.4f} | {d['value']:.4f} | {100 * (d['value'] / d['true'] - 1):+.2f} "
                f"| {d['sigma_percent']:.4f} | {d['white_sigma_percent']:.4f} | {d['seed_value']:.4f} | {d['seed_sigma_percent']:.4f} |")
        if scatter:
            line += f" {d['mean_sigma_percent']:.4f} / {d['scatter_percent']:.4f} |"
        lines.append(line)
    lines.append(f"residual variance {doc['residual_variance']:.4g} N^2 m^2, {doc['rows']} equations "
                 f"({doc['dropped_rows']} dropped), cond(W) = {doc['condition_number']:.1f}; sigma %: Newey-West "
                 f"over {doc['lags']} lags (the filtered residuals are correlated), Costa (2016), eq. (38) assumes them white")
    return "\n".join(lines)


def main(args) -> int:
    overrides = [] if args.preset is None else [f"io.preset={json.dumps(args.preset)}"]
    if args.duration is not None:
        overrides.append(f"run.duration={args.duration}")
    if args.log_dir is not None:
        overrides.append(f"run.log_dir={json.dumps(args.log_dir)}")
    doc = identify(args.config or DEFAULT_CONFIG, overrides, runs=args.runs)
    print(format_table(doc))
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2))
        print(f"wrote {args.json}")
    return 0
