"""``hil identify stewart``: the open-loop identification experiments of Vargas (2021), section
6.2 (docs/models/stewart-identification.md; the equation, table and section numbers below are
those of Vargas (2021)), run on the plant FMU through the bridge, like ``hil run`` (a real controller process,
``stewart-openloop``, over zenoh), then identified from the run's MCAP log.

The identification reads only what the rig measures: the ``/sensors`` channel (leg length,
chamber pressures, after the I/O chain of the preset) and the ``/command`` channel (the
commanded volts, passed through the rig's own command filter, saturation and DAC as set in
the logged config). ``/truth`` is never read; the FMU's true parameters (from its model.toml
and the run's ``plant.parameters``) are printed beside the estimates, with the seed's
identified values.

Experiments (configs in hil_configs/):
  deadzone  stewart_ident_deadzone.toml  zmd, zme from the pressure jumps (section 6.2.1)
  flow      stewart_ident_flow.toml      beta_c, c1..c4 by least squares (eqs. (6.5) .. (6.10)), then
                                         the velocity law c_i = k_i min(|x_d|, v_sat_i) + c0_i
                                         (eqs. (6.11) .. (6.14)) fitted numerically
  friction  stewart_ident_friction.toml  F_a(v) from constant-velocity strokes, eq. (6.3) fitted

``main(args)``: args.experiment, args.leg (1..6), args.preset ("ideal" | "microlabbox"),
args.duration (s or None), args.log_dir (or None: the config's), args.json (path or None),
args.write_parameters (path or None).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import asdict
from pathlib import Path

import numpy as np

from controller_service.identification import stewart as ident
from hil_configs import bundled
from plant_fmu.stewart import actuator as act
from plant_fmu.params import FlowModel, StewartParams
from io_bridge.config.toml import overlay_toml
from io_bridge.errors import ExperimentError, LogError
from io_bridge.log.rundata import read_short_run
from io_bridge.run.launch import run
from io_bridge.run.rig import applied_inputs
from controller_service.microlabbox.signals import butter1


# The seed's identified values: Tables 6.3, 6.5 (one beta_c per chamber), eqs. (6.11) ..
# (6.14), (6.3), and the viscous estimate B of the CT controller (section 6.2.3).
SEED = {
    "zmd": 0.1, "zme": 0.1,
    "beta_c (chamber 1)": -2.2445e8, "beta_c (chamber 2)": 4.7143e8, "beta_c": 8e8,
    "c_const": [9.2764e-9, 4.4481e-9, 4.8028e-9, 2.3140e-9],
    "c_slope": [1.5e-7, 2.7e-7, 4.0e-8, 0.9e-7], "c_vsat": [0.06, 0.03, 0.07, 0.04],
    "c_zero": [3.0e-9, 0.6e-9, 3.0e-9, 0.8e-9],
    "F_c_pos": 115.0, "F_s_pos": 340.0, "F_c_neg": 80.0, "F_s_neg": 182.0, "v_stribeck": 0.015,
    "b_friction": 1500.0,
}
SEED_DEAD_ZONE = (SEED["zmd"], SEED["zme"], "Vargas (2021), Table 6.3")  # (zmd, zme, source) compensated without our own
B_FRICTION_SPEED = 0.08  # m/s: the seed linearises the friction here for the CT's B (section 6.2.3)


class Experiment:
    """One experiment's signals, read back from its log (sensors and commands only)."""

    def __init__(self, log_path: Path, leg: int):
        self.config, log = read_short_run(log_path, topics=("/sensors", "/command"))
        self.truth = StewartParams.of_plant(self.config["plant"]["parameters"])  # printed, never used
        self.dt = self.config["run"]["period"]
        sensors = log.arrays("/sensors", ["time", "leg_length", "p1", "p2"])
        commands = log.arrays("/command", ["seq", "valve_voltage"])
        n = min(len(sensors["time"]), len(commands["seq"]))
        if n == 0 or not np.array_equal(commands["seq"][:n], np.arange(n)):
            raise LogError(f"{log_path}: the log does not hold one command per tick")
        i = leg - 1
        # the measurable parameters (Table 6.4) are the experimenter's, equal to the FMU's here
        self.p = StewartParams.defaults()
        self.t = sensors["time"][:n]
        self.x = act.piston_position(sensors["leg_length"][:n, i], self.p)  # m
        self.p1 = sensors["p1"][:n, i]
        self.p2 = sensors["p2"][:n, i]
        self.u = applied_inputs(self.config, commands["valve_voltage"][:n])[:, i]  # V, applied
        io = self.config["io"]
        self.sensor_filter = butter1(io["pressure_cutoff"], self.dt) if io["filter_pressure"] else None


def run_experiment(experiment: str, leg: int = 1, preset: str = "microlabbox", duration: float | None = None,
                   overrides=()) -> Path:
    """Run one experiment through the bridge (as ``hil run``) and return its log path."""
    overrides = [f"io.preset={preset}", f"plant.parameters.test_bench_leg={leg}", f"controller.parameters.leg={leg}",
                 *([f"run.duration={duration}"] if duration else []), *overrides]
    result = run(bundled(f"stewart_ident_{experiment}"), overrides, quiet=True, out=None)
    if not result.ok:
        raise ExperimentError(f"the {experiment} run did not complete: {result.reason}")
    return result.log


# ---------------------------------------------------------------- the three identifications


def identify_deadzone(e: Experiment) -> dict:
    """zmd, zme (section 6.2.1): mean over the edges found; confidence: spread over the edges (or
    the fit's rms where there is one edge)."""
    rise = 1e4 if e.sensor_filter is None else 2e5  # Pa: with the rig noise (~2 kPa filtered), fit a larger rise
    edges = ident.dead_zone_edges(e.u, e.p1, e.p2, e.dt, rise=rise, sensor_filter=e.sensor_filter, x=e.x)
    out = {"edges": [asdict(edge) for edge in edges], "parameters": {}, "rows": []}
    for side in ("zmd", "zme"):
        values = [edge.value for edge in edges if edge.side == side]
        if not values:
            raise ExperimentError(f"no {side} edge found: the sine must cross zero with the chamber sealed")
        value = float(np.mean(values))
        spread = f"+-{np.std(values) * 1e3:.2f} mV over {len(values)} edges" if len(values) > 1 else "1 edge only: no spread"
        out["parameters"][side] = value
        out["rows"].append((side, value, getattr(e.truth, side), SEED[side], spread, "V"))
    return out


def _previous_dead_zone(path) -> tuple[float, float, str]:
    """The dead zone to compensate (section 6.2.4): from an earlier ``--write-parameters`` file if
    it holds one, else the seed's Table 6.3."""
    if path and Path(path).exists():
        plant = tomllib.loads(Path(path).read_text()).get("plant", {}).get("parameters", {})
        if "zmd" in plant and "zme" in plant:
            return plant["zmd"], plant["zme"], f"identified, {path}"
    return SEED_DEAD_ZONE


def identify_flow(e: Experiment, dead_zone=None) -> dict:
    """beta_c and c1..c4 by Sohl-Bobrow (eqs. (6.5) .. (6.10)), then the velocity law (eqs. (6.11)
    .. (6.14)) at the combined beta_c, and the residuals of both flow models."""
    zmd, zme, dz_source = dead_zone or SEED_DEAD_ZONE
    window = 31 if e.sensor_filter is None else 101  # samples: longer against the sensor noise
    data = ident.flow_data(e.x, e.p1, e.p2, e.u, e.dt, e.p, zmd, zme, window=window, sensor_filter=e.sensor_filter)
    ls = ident.flow_least_squares(data, e.p)
    rows = []
    for r, names in zip(ls, (("c1", "c2"), ("c3", "c4"))):
        key = f"beta_c (chamber {r.chamber})"
        rows.append((key, r.beta_c, e.truth.beta_c, SEED[key],
                     f"+-{r.rel_std[0] * 100:.1f} %, cond {r.condition_scaled:.1f} (scaled), {r.condition:.2g} (raw)",
                     "Pa"))
        for j, name in enumerate(names):
            idx = int(name[1]) - 1
            true = e.truth.c_const[idx] if e.truth.flow_model == FlowModel.CONSTANT else float("nan")
            rows.append((f"{name} (constant)", r.c[j], true, SEED["c_const"][idx],
                         f"+-{r.rel_std[j + 1] * 100:.2f} %", "m3/(s V Pa^0.5)"))
    inv_var = [1.0 / (r.rel_std[0] ** 2) for r in ls]
    beta = float(np.average([r.beta_c for r in ls], weights=inv_var))
    beta_ok = all(r.beta_c > 0 and r.rel_std[0] < 0.2 for r in ls)
    beta_used = beta if beta_ok else SEED["beta_c"]
    rows.append(("beta_c", beta_used, e.truth.beta_c, SEED["beta_c"],
                 "inverse-variance mean of the chambers" if beta_ok else
                 "chamber estimates unreliable: the seed's fixed 8e8 Pa is kept (Vargas (2021), section 6.2.5)", "Pa"))
    laws = ident.fit_velocity_law(data, e.p, beta_used)
    for idx, law in enumerate(laws):
        n = idx + 1
        rows.append((f"c{n} slope", law.slope, e.truth.c_slope[idx], SEED["c_slope"][idx], f"{law.rows} rows",
                     "m2/(V Pa^0.5)"))
        rows.append((f"c{n} v_sat", law.v_sat, e.truth.c_vsat[idx], SEED["c_vsat"][idx],
                     "seen in the data" if law.saturated else f"not reached: |x_d| <= {law.v_max:.3f} m/s, a lower bound",
                     "m/s"))
        rows.append((f"c{n} at rest", law.c0, e.truth.c_zero[idx], SEED["c_zero"][idx], "", "m3/(s V Pa^0.5)"))
    c_const = [ls[0].c[0], ls[0].c[1], ls[1].c[0], ls[1].c[1]]
    residuals = ident.flow_residuals(data, e.p, beta_used, c_const, laws)
    parameters = {"beta_c": beta_used, "c_const": c_const, "c_slope": [law.slope for law in laws],
                  "c_vsat": [law.v_sat if law.saturated else seed for law, seed in zip(laws, SEED["c_vsat"])],
                  "c_zero": [law.c0 for law in laws]}  # a v_sat the run does not reach keeps the seed's value
    return {"dead_zone": {"zmd": zmd, "zme": zme, "source": dz_source},
            "least_squares": [asdict(r) for r in ls], "velocity_law": [asdict(law) for law in laws],
            "residuals": residuals, "parameters": parameters, "rows": rows, "window": window}


def identify_friction(e: Experiment) -> dict:
    """F_a(v) from the constant-velocity strokes (section 6.2.3): F_a = F_h - m_p g at constant
    velocity on the vertical bench piston, F_h = P1 A_1 - P2 A_2 from the measured pressures;
    eq. (6.3) fitted to the points above 5 mm/s (below, the stick region); B for the CT controller
    as the seed's secant of the curve at 0.08 m/s."""
    force = act.hydraulic_force(e.p1, e.p2, e.p) - e.p.m_p * e.p.g
    segments = ident.constant_velocity_segments(e.t, e.x, force, e.u)
    v = np.array([s[1] for s in segments])
    f = np.array([s[2] for s in segments])
    fit = ident.fit_stribeck(v, f, min_speed=0.005)
    parameters = {name: getattr(fit, name) for name in ident.STRIBECK_PARAMETERS}
    rows = [(name, value, getattr(e.truth, name), SEED[name], f"+-{fit.rel_std[name] * 100:.1f} %",
             "m/s" if name == "v_stribeck" else "N") for name, value in parameters.items()]
    b = float(ident.stribeck(B_FRICTION_SPEED, *parameters.values()) / B_FRICTION_SPEED)
    rows.append(("b_friction (CT)", b, float("nan"), SEED["b_friction"], "secant of the fit at 0.08 m/s", "N s/m"))
    return {"segments": [{"volts": s[0], "velocity": s[1], "friction": s[2]} for s in segments],
            "fit": asdict(fit), "parameters": parameters, "b_friction": b, "rows": rows}


IDENTIFY = {"deadzone": identify_deadzone, "flow": identify_flow, "friction": identify_friction}


# ---------------------------------------------------------------- output


def write_parameters(path: str | Path, result: dict, note: str) -> None:
    """Write (or update) ``path``: the identified parameters as ``[plant.parameters]`` and as
    the controller's model, ``[controller.parameters.model]`` (plus, from the friction
    experiment, stewart-ct's ``friction_compensation = "stribeck"`` and the seed's viscous
    ``b_friction`` in ``[controller.parameters]``). An existing file
    of this kind keeps the parameters the new run does not identify, so the three
    experiments build one set."""
    path = Path(path)
    old = tomllib.loads(path.read_text()) if path.exists() else {}
    plant = dict(old.get("plant", {}).get("parameters", {}))
    controller = {k: v for k, v in old.get("controller", {}).get("parameters", {}).items() if k != "model"}
    plant.update(result["parameters"])
    if "b_friction" in result:  # the friction experiment: compensate the identified Stribeck curve
        controller["b_friction"] = result["b_friction"]
        controller["friction_compensation"] = "stribeck"
    comments = [f"Identified Stewart actuator parameters ({note}).",
                "As the stewart-ct model (and the plant's values): hil run CONFIG --overlay THIS_FILE;",
                "delete [plant.parameters] to keep the plant's own."]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(overlay_toml(comments, {"plant": {"parameters": plant},
                                            "controller": {"parameters": {**controller, "model": plant}}}))


def _fmt(v) -> str:
    if isinstance(v, float) and not np.isfinite(v):
        return "-"
    return f"{v:.5g}" if isinstance(v, float) else str(v)


def format_rows(rows) -> str:
    header = ("parameter", "identified", "FMU true", "seed", "unit", "confidence")
    body = [(r[0], _fmt(r[1]), _fmt(float(r[2])), _fmt(float(r[3])), r[5], r[4]) for r in rows]
    widths = [max(len(x[i]) for x in [header, *body]) for i in range(5)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line[:5], widths)) + "  " + line[5]
                     for line in [header, *body])


def _print_extra(experiment: str, result: dict) -> None:
    if experiment == "flow":
        print(f"dead zone compensated: zmd {result['dead_zone']['zmd']:.4g} V, zme {result['dead_zone']['zme']:.4g} V "
              f"({result['dead_zone']['source']}); derivatives: Savitzky-Golay, cubic, {result['window']} samples")
        print("rms flow residual [cm3/s], constant c (form of Vargas (2021), Table 6.5) vs velocity law "
              "(eqs. (6.11) .. (6.14)):")
        for chamber, r in result["residuals"].items():
            print(f"  {chamber}: constant {r['constant'] * 1e6:.3f}, velocity law {r['velocity_law'] * 1e6:.3f} "
                  f"(rms flow {r['flow_rms'] * 1e6:.2f})")
    if experiment == "friction":
        print("constant-velocity strokes: opening [V], velocity [mm/s], friction [N]")
        for s in result["segments"]:
            print(f"  {s['volts']:6.2f}  {s['velocity'] * 1e3:9.2f}  {s['friction']:8.1f}")


def main(args) -> int:
    """``hil identify stewart``: run args.experiment and print/write its identification."""
    leg, preset = args.leg, args.preset or "microlabbox"
    log_dir = [] if args.log_dir is None else [f"run.log_dir={json.dumps(args.log_dir)}"]
    log_path = run_experiment(args.experiment, leg, preset, args.duration, log_dir)
    e = Experiment(log_path, leg)
    if args.experiment == "flow":
        result = identify_flow(e, _previous_dead_zone(args.write_parameters))
    else:
        result = IDENTIFY[args.experiment](e)
    print(f"identification '{args.experiment}', leg {leg}, preset {preset}, {e.t[-1] + e.dt:.1f} s, log: {log_path}")
    print(format_rows(result["rows"]))
    _print_extra(args.experiment, result)
    if args.json:
        out = {k: v for k, v in result.items() if k != "rows"}
        out.update(experiment=args.experiment, leg=leg, preset=preset, log=str(log_path),
                   table=[dict(zip(("parameter", "identified", "true", "seed", "confidence", "unit"), r))
                          for r in result["rows"]])
        Path(args.json).write_text(json.dumps(out, indent=2, default=float))
    if args.write_parameters:
        write_parameters(args.write_parameters, result, f"{args.experiment}, leg {leg}, preset {preset}, "
                                                        f"log {log_path.name}")
        print(f"parameters: {args.write_parameters}")
    return 0
