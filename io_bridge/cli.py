"""The ``hil`` command line."""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

DEFAULT_IDENTIFICATION = Path(__file__).resolve().parents[1] / "hil_configs" / "arm_identification.json"


def _fmu_export(args) -> int:
    from plant_fmu import PLANTS

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for plant in PLANTS.values():
        target = out / f"{plant.model}.fmu"
        shutil.copy(plant.fmu(), target)
        print(target)
    return 0


def _bench(args) -> int:
    from io_bridge import bench

    if args.what == "fmu":
        bench.bench_fmu(args.steps)
    elif args.what == "controller":
        bench.bench_controller(args.duration or 20.0)
    elif args.what == "design":
        bench.bench_design(args.samples)
    else:
        bench.bench_runtime(args.duration or 60.0)
    return 0


def _run(args) -> int:
    from io_bridge.config import ConfigError, overlay_overrides
    from io_bridge.run import RunSetupError, run

    try:
        overrides = [o for path in args.overlay or [] for o in overlay_overrides(path)] + list(args.set or [])
    except ConfigError as exc:
        print(f"hil run: {exc}", file=sys.stderr)
        return 2
    for key, value in (("run.mode", args.mode), ("run.duration", args.duration), ("run.log_dir", args.log_dir)):
        if value is not None:
            overrides.append(f"{key}={json.dumps(value)}")
    try:
        result = run(args.config, overrides, quiet=args.quiet)
    except (ConfigError, RunSetupError) as exc:
        print(f"hil run: {exc}", file=sys.stderr)
        return 2
    return 0 if result.ok else 1


def _metrics(args) -> int:
    from io_bridge.logreader import metrics_from_log
    from io_bridge.metrics import format_table

    def text() -> str:
        m = metrics_from_log(args.log)
        return json.dumps(m, indent=2) if args.json else format_table(Path(args.log).stem, m)

    return _from_logs("metrics", text)


def _controller(args) -> int:
    from controller_service.__main__ import run

    return run(args)


def _from_logs(command: str, make) -> int:
    """Run ``make()`` (which reads run logs), print what it returns; a log that cannot be
    read is a one-line error and exit code 2."""
    from mcap.exceptions import McapError

    try:
        out = make()
    except (OSError, ValueError, RuntimeError, McapError) as exc:
        print(f"hil {command}: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


def _review(args) -> int:
    from io_bridge.review import review

    return _from_logs("review", lambda: review(args.log, args.rrd, spawn=args.spawn))


def _report(args) -> int:
    from io_bridge.report import report

    return _from_logs("report", lambda: report(args.logs, args.out))


def _compare(args) -> int:
    from io_bridge.compare import compare

    return _from_logs("compare", lambda: compare(args.logs))


def _identify(args) -> int:
    from io_bridge.config import ConfigError
    from io_bridge.run import RunSetupError

    if args.plant == "arm":
        from io_bridge.identify_arm import main
    else:
        from io_bridge.identify_stewart import main
    try:
        return main(args)
    except (ConfigError, RunSetupError, RuntimeError, ValueError) as exc:
        print(f"hil identify {args.plant}: {exc}", file=sys.stderr)
        return 2


def _design(args) -> int:
    import numpy as np

    from controller_service.robust import DesignInfeasible, design, eta_bounds, identified_masses

    try:
        masses = identified_masses(args.identification)
    except (OSError, ValueError, KeyError) as exc:
        print(f"hil design: --identification {args.identification}: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    bounds = eta_bounds(args.samples, args.seed, **masses)
    mc_time = time.perf_counter() - t0
    try:
        r = design(args.method, bounds.vertices, alpha=args.alpha, rho=args.rho, eps=args.eps,
                   gamma_factor=args.gamma_factor)
    except DesignInfeasible as exc:
        print(f"hil design: {exc}", file=sys.stderr)
        return 2
    c = r.certificate
    with np.printoptions(precision=4, suppress=True):
        print(f"design arm --method {r.method}  (u = -K x, x = [e1, e2, e1_dot, e2_dot])")
        print(f"masses m_hat = {bounds.m_hat}, sigma % = {bounds.sigma_percent} ({args.identification}), "
              f"plant {bounds.m_true}")
        print(f"eta bounds ({bounds.samples} samples, seed {bounds.seed}, {bounds.n_sigma:g} sigma, "
              f"{len(bounds.vertices)} vertices, {mc_time:.3f} s):")
        for name, b in (("lower", bounds.lower), ("upper", bounds.upper)):
            print(f"  {name} [[{b[0, 0]:.4f}, {b[0, 1]:.4f}], [{b[1, 0]:.4f}, {b[1, 1]:.4f}]]")
        print(f"K =\n{r.K}")
        print("gamma = " + ("n/a" if r.gamma is None else f"{r.gamma:.6g} (gamma* = {r.gamma_star:.6g})"))
        print("weights: " + ", ".join(f"{k}={v:g}" for k, v in r.weights.items()))
        print(f"solve time: {r.solve_time:.3f} s ({r.solver})")
        print(f"certificate ok = {c['ok']}: " + ", ".join(f"{k}={v}" for k, v in c["checks"].items()))
        print(f"  X min eigenvalue {c['X_min_eigenvalue']:.4g}; max vertex-LMI eigenvalue "
              f"{max(c['vertex_lmi_max_eigenvalue']):.4g}")
        print(f"  spectral abscissa (max over vertices) {max(c['spectral_abscissa']):.4f} "
              f"(bound {c['spectral_abscissa_bound']:g})")
        print(f"  H-inf norm w -> z=[x; rho u] by frequency sweep (max over vertices) "
              f"{max(c['hinf_norm_w_to_z']):.6g}")
    if args.json:
        out = r.as_dict()
        out["eta_bounds"] = bounds.as_dict()
        out["monte_carlo_time_s"] = mc_time
        Path(args.json).write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")
    if args.write_overlay:
        _write_design_overlay(args, r)
    return 0 if c["ok"] else 1


def _write_design_overlay(args, r) -> None:
    """``--write-overlay FILE``: K and (from an identification file) the model for arm-robust,
    as a partial config for ``hil run CONFIG --overlay FILE``."""
    from io_bridge.config import overlay_toml
    from io_bridge.identify_arm import arm_model

    weights = " ".join(f"{k}={v:g}" for k, v in r.weights.items())
    comments = [f"hil design arm --method {r.method} ({weights}) over {args.identification}",
                "for arm-robust: hil run hil_configs/arm_*.toml --overlay THIS_FILE"]
    parameters = {"K": r.K.tolist()}
    if args.identification != "seed":
        parameters["model"] = arm_model(json.loads(Path(args.identification).read_text()))
    Path(args.write_overlay).write_text(overlay_toml(comments, {"controller": {"parameters": parameters}}))
    print(f"wrote {args.write_overlay}")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hil", description="Hardware-in-the-loop co-simulation of robot plants")
    sub = p.add_subparsers(dest="command", required=True)

    fmu = sub.add_parser("fmu", help="the plant FMUs").add_subparsers(dest="action", required=True)
    export = fmu.add_parser("export", help="write StewartHydraulic.fmu and PlanarArm2DOF.fmu (with sources/)")
    export.add_argument("--out", required=True, help="directory to write the .fmu files into")
    export.set_defaults(func=_fmu_export)

    bench = sub.add_parser("bench", help="benchmarks (print their figures)")
    bench.add_argument("what", choices=["fmu", "runtime", "controller", "design"])
    bench.add_argument("--samples", type=int, default=100_000, help="design: Monte Carlo samples of eta")
    bench.add_argument("--steps", type=int, default=5000, help="fmu: steps per case")
    bench.add_argument("--duration", type=float, help="runtime: realtime run length [s] (default 60); "
                                                       "controller: lockstep CT run length [s] (default 20)")
    bench.set_defaults(func=_bench)

    run = sub.add_parser("run", help="run a co-simulation from a config")
    run.add_argument("config", help="TOML run configuration (see hil_configs/)")
    run.add_argument("--mode", choices=["lockstep", "realtime"])
    run.add_argument("--duration", type=float, help="simulated seconds")
    run.add_argument("--log-dir", help="directory of the MCAP log")
    run.add_argument("--overlay", action="append", metavar="FILE.toml",
                     help="a partial config whose values override the config's (e.g. identified parameters)")
    run.add_argument("--set", action="append", metavar="dotted.key=value", help="override a config value (after --overlay)")
    run.add_argument("--quiet", action="store_true", help="no progress line")
    run.set_defaults(func=_run)

    metrics = sub.add_parser("metrics", help="recompute a run's metrics from its MCAP log")
    metrics.add_argument("log")
    metrics.add_argument("--json", action="store_true")
    metrics.set_defaults(func=_metrics)

    from controller_service.__main__ import add_arguments

    ctrl = sub.add_parser("controller", help="run one controller process against a run "
                                             "(an alias of python -m controller_service)")
    add_arguments(ctrl)
    ctrl.set_defaults(func=_controller)

    review = sub.add_parser("review", help="a rerun recording (.rrd) of a run, from its MCAP log")
    review.add_argument("log", help="the run's MCAP log")
    review.add_argument("--rrd", help="output .rrd (default: the log path with .rrd)")
    review.add_argument("--spawn", action="store_true", help="then open it in the rerun viewer")
    review.set_defaults(func=_review)

    rep = sub.add_parser("report", help="PNG figures and report.md of one or more runs, from their MCAP logs")
    rep.add_argument("logs", nargs="+", metavar="LOG.mcap")
    rep.add_argument("--out", required=True, help="directory to write report.md and the figures into")
    rep.set_defaults(func=_report)

    compare = sub.add_parser("compare", help="Stewart runs side by side with the seed's Table 7.6 (from their logs)")
    compare.add_argument("logs", nargs="+", metavar="LOG.mcap", help="run logs, shown in this order")
    compare.set_defaults(func=_compare)
    identify = sub.add_parser("identify", help="identification experiments through the bridge "
                                                "(arm: SPEC 3, A-34 .. A-45; Stewart: SPEC 2.7)")
    plants = identify.add_subparsers(dest="plant", required=True)
    arm = plants.add_parser("arm", help="least squares of [m1, m2, c1, v1, c2, v2] from the excitation A-101, A-102")
    arm.add_argument("--config", default=None, help="experiment run config (default hil_configs/arm_identification.toml)")
    arm.add_argument("--runs", type=int, default=1, help="repeat with noise seeds 0..N-1 and report the scatter")
    arm.add_argument("--log-dir", help="directory of the runs' MCAP logs")
    stewart = plants.add_parser("stewart", help="dead zone, flow coefficients and beta_c, friction (S-6)")
    stewart.add_argument("--experiment", required=True, choices=["deadzone", "flow", "friction"])
    stewart.add_argument("--leg", type=int, default=1, choices=range(1, 7), metavar="N", help="leg 1..6")
    stewart.add_argument("--write-parameters", metavar="FILE",
                         help="write the identified set as plant.parameters overrides and controller model parameters")
    for plant in (arm, stewart):
        plant.add_argument("--preset", choices=["ideal", "microlabbox"], help="I/O preset (default: the config's)")
        plant.add_argument("--duration", type=float, help="simulated seconds of each run")
        plant.add_argument("--json", metavar="OUT", help="write the result as JSON")
        plant.set_defaults(func=_identify)

    design = sub.add_parser("design", help="robust LMI designs (arm: SPEC 3, A-84 .. A-105)")
    design.add_argument("plant", choices=["arm"])
    design.add_argument("--method", required=True, choices=["polytopic", "hinf-polytopic", "hinf-decay"])
    design.add_argument("--alpha", type=float, help="decay rate [1/s] (default 0.4 for hinf-decay, 0 for polytopic; "
                                                    "not for hinf-polytopic)")
    design.add_argument("--rho", type=float, default=1.0, help="weight of u in z = [x; rho u]")
    design.add_argument("--eps", type=float, default=0.05, help="X >= eps I (and polytopic LMI margin)")
    design.add_argument("--gamma-factor", type=float, default=1.2, help="step 2: gamma = factor * gamma*")
    design.add_argument("--identification", default=str(DEFAULT_IDENTIFICATION),
                        help="`hil identify arm --json` output giving m_hat and sigma %% of the masses, or 'seed' "
                             "for the seed's Tables A-3, A-4 (default: the bundled hil_configs/arm_identification.json)")
    design.add_argument("--samples", type=int, default=100_000, help="Monte Carlo samples of eta")
    design.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    design.add_argument("--json", metavar="OUT", help="write K, gamma, weights, certificate as JSON")
    design.add_argument("--write-overlay", metavar="FILE.toml",
                        help="write K and the identified model for arm-robust, for hil run --overlay")
    design.set_defaults(func=_design)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
