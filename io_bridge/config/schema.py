"""The run configuration's schema: every key of a run's TOML file as a :class:`Field`
(``controller_service.settings``) inside nested :class:`Table` s, with its default, its
rules, its unit and a one-line doc (the configuration reference prints them)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller_service.settings import Field
from controller_service.trajectories import REFERENCES, SIGNAL_KINDS
from plant_fmu import PLANTS


@dataclass(frozen=True)
class Table:
    """A TOML table: fixed ``fields`` (in validation order); ``extra`` names a validator for
    keys not in ``fields`` (``"io"``: the plant's I/O settings), else they are unknown."""

    fields: dict
    doc: str = ""
    extra: str | None = None


_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"
_CONTROLLER = (r"^(?:[A-Za-z0-9][A-Za-z0-9_.-]*"  # a registered name, e.g. stewart-pi
               r"|[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*)$")  # module:Class
ENDPOINT = r"^[a-z][a-z0-9-]*/\S+$"


def _default_reference(root: dict) -> str | None:
    """The first reference of the plant's kind (``REFERENCES``), or None for an unknown plant."""
    plant = root.get("plant", {})
    model = plant.get("model")
    kind = PLANTS[model].kind if model in PLANTS else "channels" if "fmu" in plant else None
    return next((ref for ref, of in REFERENCES.items() if of == kind), None)


_ARM_REFS = ("arm_step", "arm_quintic")

SCHEMA = Table({
    "name": Field("str", "run name, used in the log file name LOG_DIR/NAME-UTCTIME.mcap "
                         "(letters, digits, _ . -)", pattern=_NAME,
                 pattern_doc="letters, digits, '_', '.', '-', starting with a letter or digit"),
    "description": Field("str", "free text, stored in the log", ""),
    "plant": Table({
        "model": Field("str", "a built-in plant FMU (give this or plant.fmu)", None, choices=tuple(PLANTS),
                       default_doc="**required** unless plant.fmu"),
        "fmu": Field("str", "a user's FMU file, FMI 2.0 or 3.0 Co-Simulation: a path relative to the config "
                            "file's folder, or absolute (give this or plant.model); its channels are "
                            "[[io.sensor]] and [[io.actuator]]", None, default_doc="none"),
        "fmi_version": Field("int", "FMI version of the built-in plant FMU: 2 (FMI 2.0) or 3 (FMI 3.0, array "
                                    "variables); both are built at install and simulate identically", 2, ge=2, le=3,
                             when=("plant.model", tuple(PLANTS))),
        "parameters": Field("params", "FMU parameter overrides, name = number | bool | enumeration item "
                                      "| list of numbers (an array); FMI 3.0 structural parameters too; names "
                                      "are checked against the FMU's modelDescription, values by the FMU at "
                                      "initialisation", {}),
    }, "the plant FMU"),
    "io": Table({
        "preset": Field("str", "I/O preset: 'ideal' (no noise, quantization or filters: the seeds' "
                               "simulations) or 'microlabbox' (the seed's experiments)", "microlabbox",
                        choices=("ideal", "microlabbox")),
        "seed": Field("int", "seed of every noise sample and sensor offset", 0, ge=0),
        "sensor": Field("tables", "a user FMU's sensor channels, [[io.sensor]] (keys below)", [],
                        when=("plant.model", (None,))),
        "actuator": Field("tables", "a user FMU's actuator channels, [[io.actuator]] (keys below)", [],
                          when=("plant.model", (None,))),
    }, "the MicroLabBox stand-in; a built-in plant takes any key of its I/O settings (below), which "
       "override the preset; a user's FMU takes its channels", extra="io"),
    "reference": Table({
        "kind": Field("str", "reference: stewart_sine (Stewart, the sines of Vargas (2021), section 7.1), "
                              "arm_step, arm_quintic or arm_excitation (arm; the last is the identification "
                              "trajectory of Costa (2016), eqs. (101), (102)), "
                              "signals (a user's FMU: its [[reference.signal]] tables)",
                      _default_reference, choices=tuple(REFERENCES),
                      default_doc="stewart_sine for StewartHydraulic, arm_step for PlanarArm2DOF, signals for "
                                  "plant.fmu"),
        "signal": Field("tables", "a user FMU's reference, one [[reference.signal]] per sensor channel that "
                                  "has one (keys below)", [], when=("reference.kind", ("signals",))),
        "trajectory": Field("str", "which sine table: Trajectory 1 or 2 of Vargas (2021), section 7.1", "trajectory1",
                            choices=("trajectory1", "trajectory2"), when=("reference.kind", ("stewart_sine",))),
        "start": Field("floats", "joint angles before the step / at the start of the move", [0.0, 0.0],
                       length=2, unit="rad", when=("reference.kind", _ARM_REFS)),
        "target": Field("floats", "joint angles after the step / at the end of the move (the seed "
                                  "steps from 0 to 1)", [1.0, 1.0], length=2, unit="rad",
                        when=("reference.kind", _ARM_REFS)),
        "step_time": Field("float", "time of the step", 0.0, ge=0, unit="s",
                           when=("reference.kind", ("arm_step",))),
        "move_time": Field("float", "duration of the quintic move, which starts at t = 0", 2.0, gt=0,
                           unit="s", when=("reference.kind", ("arm_quintic",))),
        "theta_max": Field("float", "theta_max of the excitation of Costa (2016), eqs. (101), (102), which "
                                    "does not give it: each joint swings over +-0.95 theta_max", math.pi / 2,
                           gt=0, le=math.pi,
                           unit="rad", when=("reference.kind", ("arm_excitation",))),
    }, "the reference trajectory"),
    "controller": Table({
        "name": Field("str", "a registered controller name (e.g. 'stewart-pi') or 'module:Class'",
                      pattern=_CONTROLLER, pattern_doc="a registered name or module.path:ClassName"),
        "parameters": Field("table", "free-form, passed to the controller", {}),
    }, "the controller process"),
    "run": Table({
        "mode": Field("str", "lockstep (deterministic, as fast as possible) or realtime (1 ms wall "
                             "clock ticks, zero-order hold, watchdog)", "lockstep",
                      choices=("lockstep", "realtime")),
        "duration": Field("float", "simulated time", 20.0, gt=0, unit="s"),
        "period": Field("float", "loop period (FMU communication step, filter sample time)", 0.001,
                        gt=0, le=1.0, unit="s"),
        "watchdog_timeout": Field("float", "no valid command for this long of the run's clock (realtime: wall "
                                           "clock; lockstep: simulated time): valves to 0 V, run aborted", 0.5,
                                  gt=0, unit="s"),
        "stall_timeout": Field("float", "lockstep: no answer to a tick for this long of wall clock (a hung "
                                        "controller; the simulated clock waits meanwhile): valves to 0 V, run aborted",
                               10.0, gt=0, unit="s"),
        "scheduling": Field("strs", "what the loop's two processes get: pin (bridge and controller on different "
                                    "cores, the bridge's zenoh threads on the controller's), fifo (SCHED_FIFO in "
                                    "realtime runs, where permitted; lockstep keeps normal priority), gc (frozen "
                                    "after set-up, off in the loop), spin (realtime: sleep to 150 us before a "
                                    "deadline, then spin), poll_idle (idle cores poll instead of halting while the "
                                    "run lasts, where permitted); [] for none",
                            ["pin", "fifo", "gc", "spin", "poll_idle"], pattern=r"^(pin|fifo|gc|spin|poll_idle)$",
                            pattern_doc="pin, fifo, gc, spin or poll_idle"),
        "start_timeout": Field("float", "wait this long for the controller to come up", 30.0, gt=0, unit="s"),
        "hold_after_abort": Field("float", "after an abort the plant runs on at safe outputs, logged, for this long "
                                           "(within run.duration)", 0.2, ge=0, unit="s"),
        "log_dir": Field("str", "directory of the MCAP logs (relative to the working directory)", "logs"),
    }, "clock and run"),
    "fault": Field("tables", "faults applied at tick boundaries, [[fault]] (keys: the Testing page)", []),
    "check": Field("tables", "the run's checks, [[check]]: what `hil test` asserts of it (keys: the Testing page)",
                   []),
    "schedule": Field("tables", "changes the run makes to itself at set times, [[schedule]]: at, and set or swap "
                                "(keys: the page Working with a live run)", []),
    "zenoh": Table({
        "listen": Field("str", "endpoint the bridge listens on; port 0 = a free port", "tcp/127.0.0.1:0",
                        pattern=ENDPOINT, pattern_doc="protocol/address, e.g. tcp/127.0.0.1:7447"),
        "connect": Field("strs", "endpoints to connect to (routers, remote controllers)", [], pattern=ENDPOINT,
                         pattern_doc="protocol/address, e.g. tcp/127.0.0.1:7447"),
    }, "transport; defaults are loopback only, multicast scouting is always off"),
})

#: the keys of a ``[[reference.signal]]`` table, and the kinds that use each
SIGNAL = {
    "sensor": (Field("str", "the sensor channel this signal is the reference of"), SIGNAL_KINDS),
    "kind": (Field("str", "constant | step | sine | table", choices=SIGNAL_KINDS), SIGNAL_KINDS),
    "value": (Field("float", "the value (step: after the step)", unit="unit"), ("constant", "step")),
    "initial": (Field("float", "step: the value before the step", 0.0, unit="unit"), ("step",)),
    "time": (Field("float", "step: when it steps", 0.0, ge=0, unit="s"), ("step",)),
    "amplitude": (Field("float", "sine: amplitude", unit="unit"), ("sine",)),
    "frequency": (Field("float", "sine: frequency", ge=0, unit="Hz"), ("sine",)),
    "phase": (Field("float", "sine: phase at t = 0", 0.0, unit="rad"), ("sine",)),
    "offset": (Field("float", "sine: its mean", 0.0, unit="unit"), ("sine",)),
    "file": (Field("str", "table: a CSV file of time [s], value rows (a header line is allowed), relative to "
                          "the config file's folder; linear between rows, held beyond the ends"), ("table",)),
}
