"""``hil run``, the one place that assembles a run: validate the config, set up plant and
log, start the controller, run the bridge, finalise the log and print metrics, timing and
``log: PATH``.

Nothing starts before the config, the controller name and the plant parameters are known
to be good; once the log is open it is finalised whatever happens (abort, FMU error,
Ctrl-C)."""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
import re
import shutil
import sys
from types import SimpleNamespace
from importlib import metadata as pkg_metadata
from pathlib import Path

from google.protobuf import json_format

from controller_service.controllers.registry import resolve
from io_bridge.analysis.metrics import format_table, metrics_from_log
from io_bridge.config.load import load_config
from io_bridge.config.plant import channel_units
from io_bridge.config.schedule import schedule_of
from io_bridge.errors import ConfigError, HilError, RunSetupError
from io_bridge.live import registry
from io_bridge.live.frames import FramePublisher
from io_bridge.live.tuning import LiveState, controller_error, plan
from io_bridge.live.view import ViewerProcess
from io_bridge.log.writer import LogWriteError, RunLogWriter
from io_bridge.run.bridge import Bridge, RunResult
from io_bridge.run.controller import ControllerProcess
from io_bridge.run.interrupts import Interrupts
from io_bridge.run.plant import PlantError, PlantFMU, parameter_names
from io_bridge.run.rig import Rig, make_rig


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist in ("hil-cosim", "fmpy", "eclipse-zenoh", "numpy", "scipy", "mcap", "protobuf"):
        try:
            out[dist] = pkg_metadata.version(dist)
        except pkg_metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


_PLANT_NAMES = {"stewart": "the Stewart platform (StewartHydraulic)", "arm": "the arm (PlanarArm2DOF)",
                "channels": "a user's FMU (plant.fmu, its channel messages)"}


def prepare(config_path: str | Path, overrides=()):
    """Validated config, controller class and an initialised plant; raises ConfigError or
    RunSetupError (before any process starts)."""
    config = load_config(config_path, overrides, known_parameters=parameter_names)
    _controller_class(config.controller.name, config.plant_kind, "controller.name")
    try:
        plant = PlantFMU(config.plant.get("model"), path=config.plant.get("fmu"),
                         fmi_version=config.plant.get("fmi_version", 2))
    except HilError:
        raise
    except Exception as exc:  # fmpy could not load or instantiate the binary
        raise RunSetupError(f"plant.fmu: the FMU does not load ({exc})") from None
    try:
        plant.set_parameters(dict(config.plant.parameters))
        plant.initialize()
    except (ValueError, PlantError) as exc:
        plant.close()
        raise RunSetupError(f"plant.parameters: {exc}") from None
    return config, plant


def _controller_class(name: str, kind: str, key: str):
    """The controller class ``name`` names, if it controls plants of ``kind`` (ConfigError at ``key``)."""
    try:
        controller = resolve(name)
    except ValueError as exc:
        raise ConfigError([(key, str(exc))]) from None
    if getattr(controller, "kind", None) != kind:
        raise ConfigError([(key, f"{name} controls {_PLANT_NAMES.get(controller.kind)}, not {_PLANT_NAMES[kind]}")])
    return controller


def _swap_states(config, rig, plant, live: LiveState) -> list[LiveState]:
    """Every scheduled change checked against the run as it will stand at its time
    (ConfigError naming its entry, the plant closed); the live state of each scheduled swap's
    controller, in time order."""
    run, state, swaps = SimpleNamespace(config=config, rig=rig, plant=plant), live, []
    try:
        for entry in schedule_of(config):
            if entry.swap is not None:
                _controller_class(entry.swap.controller, config.plant_kind, f"{entry.where}.swap.controller")
                try:
                    state = LiveState.of(entry.swap.controller, entry.swap.parameters, rig.controller_rig())
                except (ValueError, TypeError, KeyError) as exc:
                    key, message = controller_error(exc, "controller.parameters")
                    raise ConfigError([(f"{entry.where}.swap.{key.removeprefix('controller.')}", message)]) from None
                swaps.append(state)
            else:
                try:
                    state = plan(run, state, list(entry.settings)).state or state
                except ConfigError as exc:
                    key, message = exc.errors[0]
                    raise ConfigError([(f"{entry.where}.set.{key}", message)]) from None
    except ConfigError:
        plant.close()
        raise
    return swaps


def _live_state(config, rig, plant) -> LiveState:
    """The controller's own parameter checks, before its process starts (ConfigError, the
    plant closed); the run's live state, with the bridge's instance of the controller."""
    try:
        return LiveState.of(config.controller.name, config.controller.parameters.to_dict(), rig.controller_rig())
    except (ValueError, TypeError, KeyError) as exc:
        plant.close()
        raise ConfigError([controller_error(exc, "controller.parameters")]) from None


def _rig(config, plant) -> Rig:
    try:
        return make_rig(config, plant)
    except (ValueError, LookupError) as exc:
        plant.close()
        raise RunSetupError(f"io: {exc}") from None


def check(config_path: str | Path, overrides=()):
    """Every check :func:`run` makes before anything starts (config, controller, plant and
    controller parameters), starting nothing; the validated config."""
    config, plant = prepare(config_path, overrides)
    rig = _rig(config, plant)
    _swap_states(config, rig, plant, _live_state(config, rig, plant))
    plant.close()
    return config


#: s that a run with a view waits, before tick 0, for its viewer to subscribe (the viewer
#: imports rerun and starts its viewer first: 2-10 s measured at load 5-7); then it starts anyway
VIEW_WAIT = 30.0


def run(config_path: str | Path, overrides=(), quiet: bool = False, out=print, controller=None,
        view: str | None = None, view_linger: bool = True) -> RunResult:
    """One run.  ``controller``: the controller side (default :class:`ControllerProcess`, the
    configured controller in its own process).  ``out`` receives the report (metrics read back
    from the log, timing, log path); ``out=None``: no report, the log is not read back.
    ``view``: ``spawn`` or ``web`` watches the run live (``hil view RUN_ID`` in a process of its
    own, started before tick 0, its lines to ``out``); a web viewer stays up after the report
    until Ctrl-C, or goes once it has the run's summary (``view_linger=False``).  A run with a
    link of its own offers its view frames to any viewer (``io_bridge.live.frames``).

    From just before the log exists until the report is out, SIGINT and SIGTERM only set a flag
    (``Interrupts``): the bridge ends the run as an abort, and the log is finalised.  Before,
    a SIGINT is a KeyboardInterrupt (``hil`` prints one line), and nothing has been written."""
    config, plant = prepare(config_path, overrides)
    rig = _rig(config, plant)
    live = _live_state(config, rig, plant)
    swap_states = _swap_states(config, rig, plant, live)
    controller = controller or ControllerProcess()
    if swap_states and not hasattr(controller, "spawn"):
        plant.close()
        raise ConfigError([("schedule", "a scheduled swap starts a controller process: this run's controller "
                                        "side has none")])
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    result = viewer = None
    with Interrupts() as interrupts:  # from before the log exists: a signal cannot leave it unfinalised
        try:
            log = _new_log(Path(config.run.log_dir), f"{config.name}-{stamp}",
                           int(round(config.run.duration / config.run.period)))
        except RunSetupError:
            plant.close()
            raise
        run_id = re.sub(r"[^A-Za-z0-9_-]", "_", log.path.stem)
        try:
            log.write_metadata("config", {"json": json.dumps(config.to_dict()), "source": str(config_path),
                                          "overrides": json.dumps(list(overrides))})
            log.write_metadata("versions", versions())
            log.write_metadata("io", {"json": json.dumps(rig.describe(), default=str)})
            log.write_metadata("plant", rig.plant_metadata())
            if interrupts.reason:  # before the controller started: no run
                result = RunResult("aborted", interrupts.reason, 0, 0.0, 0.0)
            else:
                session = controller.start(config, rig, run_id)
                log.write_metadata("run", {"run_id": run_id, "endpoint": controller.endpoint, "started_utc": stamp})
                progress = None if quiet else _progress(config.run.period)
                bridge = Bridge(config, rig, plant, log, session, run_id, controller_alive=controller.alive,
                                progress=progress, interrupts=interrupts, controller=controller, live=live,
                                swap_states=swap_states)  # from here it answers hil status, tune and swap
                log.write_metadata("layout", {"json": json_format.MessageToJson(bridge.layout, indent=None)})
                if getattr(controller, "credentials", None) is not None:  # hil tune, swap, status, view find it
                    registry.publish(run_id, controller.endpoint, controller.credentials.operator, log.path)
                    log.tap = frames = FramePublisher(session, run_id, config.run.period)
                    viewer = ViewerProcess(run_id, view, out) if view else None
                if out is not None:
                    out(f"run id: {run_id}")
                    sys.stdout.flush()
                why = viewer and viewer.wait_until_watching(frames, VIEW_WAIT, lambda: interrupts.reason)
                if why and out is not None:
                    out(f"{why}: the run starts without its view")
                result = bridge.run()
                if progress:
                    print(file=sys.stderr)
        except LogWriteError as exc:  # the metadata, before the bridge ran
            result = RunResult("aborted", f"the log could not be written ({exc})", 0, 0.0, 0.0)
        finally:
            registry.withdraw(run_id)
            controller.stop(wait=result is None or (result.ticks > 0 and not result.controller_hung))
            plant.close()
            if result is None:  # the bridge itself failed: the exception goes on after the log is closed
                log.close("failed", reason="bridge error")
            else:
                log.close(result.status, reason=result.reason, **result.counters)
        result.log = log.path
        if out is not None:
            _report(result, log, config, out)
    if viewer is not None:  # a signal after the last tick (the report) was the run's flag: it ends the viewer
        viewer.finish(view_linger, interrupted=interrupts.reason is not None and result.status == "completed")
    return result


#: every tick logs at least its /sensors, /truth and /timing records, which take well over
#: this many bytes even compressed (measured: about 940 per tick for the Stewart platform)
LOG_BYTES_PER_TICK_AT_LEAST = 100


def _new_log(log_dir: Path, stem: str, ticks: int = 0) -> RunLogWriter:
    """A new log STEM.mcap, or STEM-2.mcap, ... if that exists (two runs started in the same
    second never write into one file), in ``log_dir`` (created); RunSetupError naming
    ``run.log_dir`` when the folder cannot hold it, or cannot hold ``ticks`` ticks at all."""
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise RunSetupError(f"run.log_dir {log_dir}: is a file, not a folder") from None
    except OSError as exc:
        raise RunSetupError(f"run.log_dir {log_dir}: cannot create the folder ({exc.strerror})") from None
    if not os.access(log_dir, os.W_OK | os.X_OK):
        raise RunSetupError(f"run.log_dir {log_dir}: not writable")
    free = shutil.disk_usage(log_dir).free
    if ticks * LOG_BYTES_PER_TICK_AT_LEAST > free:
        raise RunSetupError(f"run.duration: {ticks} ticks need at least {ticks * LOG_BYTES_PER_TICK_AT_LEAST / 1e9:.3g} GB "
                            f"of log, and {log_dir} has {free / 1e9:.3g} GB free")
    for n in range(1, 1000):
        try:
            return RunLogWriter(log_dir / (f"{stem}.mcap" if n == 1 else f"{stem}-{n}.mcap"))
        except FileExistsError:
            continue
        except OSError as exc:
            raise RunSetupError(f"run.log_dir {log_dir}: cannot create a log there ({exc.strerror})") from None
    raise RunSetupError(f"run.log_dir {log_dir}: 999 logs named {stem}*.mcap exist")


def _progress(period: float):
    def show(tick: int, total: int) -> None:
        print(f"\r  t = {tick * period:6.1f} / {total * period:.1f} s", end="", file=sys.stderr, flush=True)

    return show


def timing_summary(result: RunResult, mode: str, period: float) -> list[str]:
    lines = []
    sim = result.ticks * period
    if result.wall_time > 0:
        lines.append(f"simulated {sim:.2f} s in {result.wall_time:.2f} s wall ({sim / result.wall_time:.2f}x real time; "
                     f"the controller came up in {result.startup_time:.2f} s before)")
    for name, label in (("jitter", "tick jitter"), ("latency", "sensor-to-command latency"),
                        ("step", "FMU step"), ("compute", "controller compute")):
        if result.ticks > 0 and name in result.timing and (name != "jitter" or mode == "realtime"):
            p = result.timing[name].percentiles()
            lines.append(f"{label}: p50 {p['p50'] * 1e6:.0f} us, p99 {p['p99'] * 1e6:.0f} us, max {p['max'] * 1e6:.0f} us")
    c = result.counters
    if c:
        lines.append(f"late {c['late_commands']}, missing {c['missing_commands']}, rejected {c['rejected_commands']}, "
                     f"clamped {c['clamped_commands']}, ahead {c['ahead_commands']} commands of {result.ticks} ticks"
                     + (f"; {c['overrun_ticks']} ticks began a period or more after their deadline"
                        if mode == "realtime" else ""))
    return lines


def _report(result: RunResult, log: RunLogWriter, config, out) -> None:
    out(f"run {result.status}: {result.reason}")
    if log.error is not None:
        out(f"the log is cut short ({log.error}): it reads up to its last complete record")
    try:
        out(format_table(log.path.stem, metrics_from_log(log.path), channel_units(config)))
    except HilError as exc:
        out(str(exc))
    for line in timing_summary(result, config.run.mode, config.run.period):
        out(line)
    out(f"log: {log.path}")
