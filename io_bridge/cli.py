"""The ``hil`` command: it parses the arguments and dispatches to the module that does the
work; a :class:`~io_bridge.errors.HilError` or an OSError is one line on stderr and exit 2.
The modules are imported by the command that needs them, so ``hil --help`` starts fast."""

from __future__ import annotations

import argparse
import json
import signal
import sys

from io_bridge.errors import HilError


def _fmu_export(args) -> int:
    from plant_fmu.export import export

    for path in export(args.out, args.fmi):
        print(path)
    return 0


def _bench(args) -> int:
    if args.what == "campaign":
        from io_bridge.bench.campaign import bench_campaign

        bench_campaign(args.duration or 5.0, args.workers)
    elif args.what == "fmu":
        from io_bridge.bench.fmu import bench_fmu

        bench_fmu(args.steps)
    elif args.what == "controller":
        from io_bridge.bench.controller import bench_controller

        bench_controller(args.duration or 20.0)
    elif args.what == "design":
        from io_bridge.bench.design import bench_design

        bench_design(args.samples)
    elif args.what == "io":
        from io_bridge.bench.io import bench_io

        bench_io(args.steps)
    elif args.what == "memory":
        from io_bridge.bench.memory import bench_memory

        bench_memory(args.duration or 600.0)
    elif args.what == "link":
        from io_bridge.bench.link import bench_link

        bench_link(args.round_trips)
    elif args.what == "log":
        from io_bridge.bench.log import bench_log

        bench_log(args.duration or 5.0)
    elif args.what == "transport":
        from io_bridge.bench.transport import bench_transport

        bench_transport(args.round_trips if args.round_trips != 20_000 else 5000)
    elif args.what == "swap":
        from io_bridge.bench.swap import bench_swap

        bench_swap(args.rounds)
    elif args.what == "view":
        from io_bridge.bench.view import bench_view

        bench_view(args.duration or 5.0, args.pairs)
    elif args.what == "scheduling":
        from io_bridge.bench.runtime import DURATION, bench_scheduling

        bench_scheduling(args.duration or DURATION)
    else:
        from io_bridge.bench.runtime import DURATION, bench_runtime

        bench_runtime(args.duration or DURATION)
    return 0


def _run(args) -> int:
    from io_bridge.config.load import config_path
    from io_bridge.config.toml import overlay_overrides, toml_literal
    from io_bridge.run.launch import run

    overrides = [o for path in args.overlay or [] for o in overlay_overrides(path)] + list(args.set or [])
    for key, value in (("run.mode", args.mode), ("run.duration", args.duration), ("run.log_dir", args.log_dir)):
        if value is not None:
            overrides.append(f"{key}={toml_literal(value)}")
    return 0 if run(config_path(args.config), overrides, quiet=args.quiet, view=_view_mode(args.view)).ok else 1


def _view_mode(mode: str | None) -> str | None:
    """``spawn`` or ``web``; ``--view`` or ``hil view`` alone: the native viewer with a display, else the web one."""
    if mode is None:
        return None
    from io_bridge.live.view import check_mode, default_mode

    return check_mode(default_mode() if mode == "auto" else mode)


def _mode(value: str) -> str:
    if value not in ("spawn", "web"):
        raise argparse.ArgumentTypeError(f"invalid view {value!r} (choose spawn or web)")
    return value


def _view(args) -> int:
    from io_bridge.live.view import main

    return main(args.run_id, _view_mode(args.mode))


def _test(args) -> int:
    from io_bridge.hiltest.run import run_tests

    return run_tests(args.configs, junit=args.junit, out=args.out)


def _check(args) -> int:
    from io_bridge.config.checks import read_checks
    from io_bridge.hiltest.run import check_log
    from io_bridge.hiltest.table import rows

    from pathlib import Path

    verdicts = check_log(Path(args.log), read_checks(args.checks) if args.checks else None)
    print("| log | check | value | bound | verdict |\n|---|---|---|---|---|")
    print("\n".join(rows(Path(args.log).stem, verdicts)))
    print(f"{sum(v.passed for v in verdicts)} of {len(verdicts)} checks passed")
    return 0 if all(v.passed for v in verdicts) else 1


def _tune(args) -> int:
    from io_bridge.live.client import connect, settings_of

    settings = dict(settings_of(args.settings))  # a bad one is named before anything connects
    with connect(args.run_id) as run:
        for change in run.tune(settings):
            print(f"{change.key}: {change.old} -> {change.new} at tick {change.tick}")
    return 0


def _swap(args) -> int:
    from io_bridge.config.toml import parse_value
    from io_bridge.live.client import LiveError, connect

    try:
        parameters = json.loads(args.parameters)
    except json.JSONDecodeError:
        parameters = parse_value(args.parameters)
    if not isinstance(parameters, dict):
        raise LiveError(f"--parameters {args.parameters!r}: a JSON object or a TOML inline table, e.g. '{{k_d = 600}}'")
    with connect(args.run_id) as run:
        print(run.swap(args.controller, parameters, args.shadow_ticks or 0, args.blend_ticks or 0))
    return 0


def _status(args) -> int:
    from io_bridge.config.toml import toml_literal
    from io_bridge.live.client import connect

    with connect(args.run_id) as run:
        status = run.status()
    if args.json:
        print(json.dumps(status, indent=2))
        return 0
    c, swap = status["counters"], status["swap"]
    print(f"run {status['run_id']}: tick {status['tick']} of {status['ticks']} (t = {status['time']:.3f} s, "
          f"{status['mode']})")
    swapping = f"; swapping to {swap['controller']} ({swap['phase']})" if swap else ""
    print(f"controller: {status['controller']}{swapping}")
    print(f"late {c['late_commands']}, missing {c['missing_commands']}, rejected {c['rejected_commands']}, clamped "
          f"{c['clamped_commands']} commands; {c['overrun_ticks']} overrun ticks")
    print("tunable:")
    for key, value in status["tunable"].items():
        print(f"  {key} = {toml_literal(value, exact=False) if value is not None else 'none'}")
    return 0


def _campaign(args) -> int:
    from io_bridge.campaign.driver import run_campaign

    return run_campaign(args.campaign, args.out, args.workers, args.address, args.resume, args.dry_run)


def _metrics(args) -> int:
    from pathlib import Path

    from io_bridge.analysis.metrics import format_table, run_with_metrics, metrics_of
    from io_bridge.config.plant import channel_units

    run = run_with_metrics(args.log, max_rows=0)
    m = metrics_of(run)
    print(json.dumps(m, indent=2) if args.json else format_table(Path(args.log).stem, m, channel_units(run.config)))
    return 0


def _controller(args) -> int:
    from controller_service.__main__ import run

    return run(args)


def _review(args) -> int:
    from io_bridge.analysis.review import review

    path, status = review(args.log, args.rrd, spawn=args.spawn)
    print(path)
    if status.incomplete:
        print(status.headline)
    return 0


def _report(args) -> int:
    from io_bridge.analysis.report import report

    print(report(args.logs, args.out))
    return 0


def _compare(args) -> int:
    from io_bridge.analysis.compare import compare

    print(compare(args.logs))
    return 0


def _identify(args) -> int:
    if args.plant == "arm":
        from io_bridge.experiments.identify_arm import main
    else:
        from io_bridge.experiments.identify_stewart import main
    return main(args)


def _design(args) -> int:
    from io_bridge.experiments.design_arm import main

    return main(args)


def parser() -> argparse.ArgumentParser:
    from controller_service.__main__ import add_arguments
    from hil_configs import ARM_IDENTIFICATION

    p = argparse.ArgumentParser(prog="hil", description="Hardware-in-the-loop co-simulation of robot plants")
    sub = p.add_subparsers(dest="command", required=True)

    fmu = sub.add_parser("fmu", help="the plant FMUs").add_subparsers(dest="action", required=True)
    export = fmu.add_parser("export", help="write StewartHydraulic.fmu and PlanarArm2DOF.fmu (with sources/)")
    export.add_argument("--out", required=True, help="directory to write the .fmu files into")
    export.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    export.set_defaults(func=_fmu_export)

    bench = sub.add_parser("bench", help="benchmarks (print their figures)")
    bench.add_argument("what", choices=["fmu", "runtime", "controller", "design", "memory", "campaign", "link",
                                        "log", "io", "transport", "scheduling", "swap", "view"])
    bench.add_argument("--samples", type=int, default=100_000, help="design: Monte Carlo samples of eta")
    bench.add_argument("--steps", type=int, default=5000, help="fmu: steps per case; io: ticks per pass")
    bench.add_argument("--round-trips", type=int, default=20_000,
                       help="link: zenoh round trips per link (transport: per variant, default 5000)")
    bench.add_argument("--duration", type=float, help="runtime, scheduling: each run's length [s] (default 5; "
                                                       "runtime takes about 2-4 min); log: the run [s] (default 5); "
                                                       "controller: lockstep CT run length [s] (default 20); "
                                                       "memory: lockstep run length [s] (default 600); "
                                                       "campaign: each run's length [s] (default 5); "
                                                       "view: each realtime run's length [s] (default 5)")
    bench.add_argument("--workers", type=int, help="campaign: the N of 1 and N workers (default: the core count)")
    bench.add_argument("--rounds", type=int, default=1, help="swap: rounds of the swap and the CT run in turn")
    bench.add_argument("--pairs", type=int, default=3, help="view: pairs of runs, with and without the view")
    bench.set_defaults(func=_bench)

    run = sub.add_parser("run", help="run a co-simulation from a config")
    run.add_argument("config", help="TOML run configuration: a path, or the name of a bundled config "
                                    "(e.g. stewart_pi_traj1_ideal; see hil_configs/)")
    run.add_argument("--mode", choices=["lockstep", "realtime"])
    run.add_argument("--duration", type=float, help="simulated seconds")
    run.add_argument("--log-dir", help="directory of the MCAP log")
    run.add_argument("--overlay", action="append", metavar="FILE.toml",
                     help="a partial config whose values override the config's (e.g. identified parameters)")
    run.add_argument("--set", action="append", metavar="dotted.key=value", help="override a config value (after --overlay)")
    run.add_argument("--quiet", action="store_true", help="no progress line")
    run.add_argument("--view", nargs="?", const="auto", type=_mode, metavar="spawn|web",
                     help="watch the run live in rerun: spawn (the native viewer) or web (a web viewer on 127.0.0.1, "
                          "its URL printed, up until Ctrl-C after the run); alone: spawn with a display, else web")
    run.set_defaults(func=_run)

    tune = sub.add_parser("tune", help="change settings of a live run at its next tick boundary: controller "
                                       "parameters it declares tunable, tunable FMU parameters, I/O cutoffs, noise "
                                       "and saturation limits")
    tune.add_argument("run_id", metavar="RUN_ID", help="the run's id (hil run prints it: run id: ID)")
    tune.add_argument("settings", nargs="+", metavar="KEY=VALUE",
                      help="keys as --set writes them, e.g. controller.parameters.kp=600 "
                           "plant.parameters.payload_mass=100 io.position_cutoff=80")
    tune.set_defaults(func=_tune)

    swap = sub.add_parser("swap", help="swap a live run's controller: the new one in shadow, then in control, "
                                       "its command blended in")
    swap.add_argument("run_id", metavar="RUN_ID")
    swap.add_argument("controller", metavar="NAME", help="registered controller name or module:Class")
    swap.add_argument("--parameters", default="{}", help="its [controller.parameters]: a JSON object or a TOML "
                                                         "inline table, e.g. '{k_d = 600}'")
    swap.add_argument("--shadow-ticks", type=int, help="ticks it answers in shadow first (default 200)")
    swap.add_argument("--blend-ticks", type=int, help="ticks its command blends in over (default 100)")
    swap.set_defaults(func=_swap)

    status = sub.add_parser("status", help="a live run's tick, late ticks, controller and tunable values")
    status.add_argument("run_id", metavar="RUN_ID")
    status.add_argument("--json", action="store_true")
    status.set_defaults(func=_status)

    view = sub.add_parser("view", help="watch a live run in rerun (from another shell; hil run prints its id)")
    view.add_argument("run_id", metavar="RUN_ID", help="the run's id, as hil run printed it (run id: ...)")
    how = view.add_mutually_exclusive_group()
    how.add_argument("--web", dest="mode", action="store_const", const="web",
                     help="a web viewer on 127.0.0.1, its URL printed; it stays up after the run until Ctrl-C")
    how.add_argument("--spawn", dest="mode", action="store_const", const="spawn",
                     help="the native rerun viewer (needs a display)")
    view.set_defaults(func=_view, mode="auto")

    campaign = sub.add_parser("campaign", help="many lockstep runs of a sweep on Ray, into one results table and a report")
    campaign.add_argument("campaign", help="campaign TOML file: a path, or the name of a bundled campaign "
                                           "(e.g. stewart_payload; see hil_configs/campaigns/)")
    campaign.add_argument("--out", help="folder of the results, logs and report (default logs/NAME-UTCTIME)")
    campaign.add_argument("--workers", type=int, help="runs at a time (default: the core count, or the "
                                                      "cluster's CPUs with --address)")
    campaign.add_argument("--address", help="join a Ray cluster: auto (the one on this machine) or HOST:PORT "
                                            "(default: start a local Ray on loopback)")
    campaign.add_argument("--resume", action="store_true", help="go on with --out: skip the points it has a row for "
                                                                "(failed ones run again)")
    campaign.add_argument("--dry-run", action="store_true", help="check every point and print them; run nothing")
    campaign.set_defaults(func=_campaign)

    test = sub.add_parser("test", help="run configs, evaluate their [[check]]s, print the verdicts and write JUnit XML; "
                                       "exit 0 only if every check passed")
    test.add_argument("configs", nargs="+", metavar="CONFIG|DIR",
                      help="run configs (paths or bundled names) or folders of them (every *.toml)")
    test.add_argument("--junit", metavar="FILE", help="write the verdicts as JUnit XML (one testcase per check)")
    test.add_argument("--out", metavar="DIR", help="folder of the runs' logs (default logs/test-UTCTIME)")
    test.set_defaults(func=_test)

    check = sub.add_parser("check", help="the verdicts of a run's checks from its MCAP log, without running it again")
    check.add_argument("log", metavar="LOG.mcap")
    check.add_argument("--checks", metavar="FILE", help="a TOML file of [[check]] tables (default: the logged config's)")
    check.set_defaults(func=_check)

    metrics = sub.add_parser("metrics", help="recompute a run's metrics from its MCAP log")
    metrics.add_argument("log")
    metrics.add_argument("--json", action="store_true")
    metrics.set_defaults(func=_metrics)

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

    compare = sub.add_parser("compare", help="Stewart runs side by side with Vargas (2021), Table 7.6 (from their logs)")
    compare.add_argument("logs", nargs="+", metavar="LOG.mcap", help="run logs, shown in this order")
    compare.set_defaults(func=_compare)

    identify = sub.add_parser("identify", help="identification experiments through the bridge (arm: Costa (2016), "
                                                "eqs. (34) .. (45); Stewart: Vargas (2021), section 6.2)")
    plants = identify.add_subparsers(dest="plant", required=True)
    arm = plants.add_parser("arm", help="least squares of [m1, m2, c1, v1, c2, v2] from the excitation of "
                                        "Costa (2016), eqs. (101), (102)")
    arm.add_argument("--config", default=None, help="experiment run config (default: the bundled arm_identification)")
    arm.add_argument("--runs", type=int, default=1, help="repeat with noise seeds 0..N-1 and report the scatter")
    stewart = plants.add_parser("stewart", help="dead zone, flow coefficients and beta_c, friction (Vargas (2021), section 6.2)")
    stewart.add_argument("--experiment", required=True, choices=["deadzone", "flow", "friction"])
    stewart.add_argument("--leg", type=int, default=1, choices=range(1, 7), metavar="N", help="leg 1..6")
    stewart.add_argument("--write-parameters", metavar="FILE",
                         help="write the identified set as plant.parameters overrides and controller model parameters")
    for plant in (arm, stewart):
        plant.add_argument("--log-dir", help="directory of the runs' MCAP logs")
        plant.add_argument("--preset", choices=["ideal", "microlabbox"], help="I/O preset (default: the config's)")
        plant.add_argument("--duration", type=float, help="simulated seconds of each run")
        plant.add_argument("--json", metavar="OUT", help="write the result as JSON")
        plant.set_defaults(func=_identify)

    design = sub.add_parser("design", help="robust LMI designs (arm: Costa (2016), eqs. (84) .. (105))")
    design.add_argument("plant", choices=["arm"])
    design.add_argument("--method", required=True, choices=["polytopic", "hinf-polytopic", "hinf-decay"])
    design.add_argument("--alpha", type=float, help="decay rate [1/s] (default 0.4 for hinf-decay, 0 for polytopic; "
                                                    "not for hinf-polytopic)")
    design.add_argument("--rho", type=float, default=1.0, help="weight of u in z = [x; rho u]")
    design.add_argument("--eps", type=float, default=0.05, help="X >= eps I (and polytopic LMI margin)")
    design.add_argument("--gamma-factor", type=float, default=1.2, help="step 2: gamma = factor * gamma*")
    design.add_argument("--identification", default=str(ARM_IDENTIFICATION),
                        help="`hil identify arm --json` output giving m_hat and sigma %% of the masses, or 'seed' "
                             "for Costa (2016), Tables 3, 4 (default: the bundled arm_identification.json)")
    design.add_argument("--samples", type=int, default=100_000, help="Monte Carlo samples of eta")
    design.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    design.add_argument("--json", metavar="OUT", help="write K, gamma, weights, certificate as JSON (- for stdout)")
    design.add_argument("--write-overlay", metavar="FILE.toml",
                        help="write K and the identified model for arm-robust, for hil run --overlay")
    design.set_defaults(func=_design)
    return p


def main(argv=None) -> int:
    """``hil ARGS``: the exit code.  A Ctrl-C is one line (exit 130) from the parser on; a run
    takes it as a flag and ends as an abort instead (io_bridge.run.interrupts)."""
    name = "hil"
    try:
        args = parser().parse_args(argv)
        name = "hil " + " ".join(str(getattr(args, k)) for k in ("command", "plant", "action") if getattr(args, k, None))
        return args.func(args)
    except (HilError, OSError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130


def command() -> None:
    """``hil`` as a process (the console script, ``python -m io_bridge.cli``): :func:`main`,
    then exit with its code.  Once the command is done, a Ctrl-C changes nothing: it is
    ignored while the process exits, where it would be a traceback."""
    try:
        code = main()
    except KeyboardInterrupt:  # in the instant between the command's end and here
        code = 130
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(code)


if __name__ == "__main__":
    command()
