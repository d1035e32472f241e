"""What the MicroLabBox is wired to, per plant: which FMU outputs become which sensor
message, which command drives which FMU input, the run's reference, and the ground truth
that goes to the log (never to the controller).

``StewartRig`` (six valves, SPEC 2.6) and ``ArmRig`` (two motors, SPEC 3) share one shape:
``sensors(seq, t, outputs)``, ``actuate(volts)``, ``safe_input()``, ``truth(...)``,
``events(outputs)``.
"""

from __future__ import annotations

import numpy as np

from controller_service.protocol.measurement import sensors_message
from controller_service.protocol.messages import ArmSensors, StewartSensors
from controller_service.trajectories import TRAJECTORY_1, TRAJECTORY_2, arm_reference
from io_bridge.log import log_pb2
from controller_service.microlabbox.chain import make_io
from plant_fmu import plant
from plant_fmu.stewart.kinematics import base_joints, leg_vectors

TRAJECTORIES = {"trajectory1": TRAJECTORY_1, "trajectory2": TRAJECTORY_2}


def applied_inputs(config: dict, volts) -> np.ndarray:
    """The FMU inputs (valve volts, or the arm's joint torques [N m]) that a logged run's I/O
    chain made of its commanded ``volts`` (n, channels), tick by tick: command filter,
    saturation, DAC, amplifier.  What the rig knows it applied; ``config`` is the logged config."""
    row = plant(config["plant"]["model"])
    params = row.params.of_plant(config["plant"]["parameters"])
    io = {k: v for k, v in config["io"].items() if k != "seed"}
    chain = make_io(row.kind, io, params=params, dt=config["run"]["period"])
    return np.array([chain.actuate(v) for v in volts])


REFERENCE_BLOCK = 100  # ticks computed at once: Stewart 0.3 ms (0.6 on a slow minute), inside a tick's idle time


class ReferenceBlocks:
    """The reference at every tick, computed ``block`` ticks at a time by ``compute(times)``
    (a tuple of arrays, one row per time [s]) and kept as lists of floats, which copy into
    protobuf several times faster than arrays: memory independent of the run's length.  The
    bridge calls :meth:`prepare` for the next tick after each tick's command, so that the
    computation of a block (Stewart: 1000 ticks took 3.3-4 ms, and the four to five ticks after
    it came late in a realtime run) falls in a tick's idle time, not before its sensors go out."""

    def __init__(self, compute, period: float, block: int = REFERENCE_BLOCK):
        self.compute, self.period, self.block = compute, period, block
        self._first, self._rows = -1, ()

    def prepare(self, seq: int) -> None:
        """Have the block of tick ``seq`` at hand."""
        first = seq - seq % self.block
        if first != self._first:
            self._rows = [a.tolist() for a in self.compute((first + np.arange(self.block)) * self.period)]
            self._first = first

    def row(self, seq: int) -> list:
        """The reference at tick ``seq``: one row of each array, as lists."""
        self.prepare(seq)
        i = seq - self._first
        return [a[i] for a in self._rows]


def reference_blocks(config) -> ReferenceBlocks:
    """The run's reference, tick by tick, from its config (a RunConfig or the logged config's
    dict): what the bridge sends to the controller, and what a reader of a log recomputes
    (the log's /sensors records do not carry it)."""
    row, period = plant(config["plant"]["model"]), float(config["run"]["period"])
    reference = config["reference"]
    if row.kind == "stewart":
        trajectory, params = TRAJECTORIES[reference["trajectory"]], row.params.of_plant(config["plant"]["parameters"])
        return ReferenceBlocks(lambda t: (*trajectory.pose(t), *trajectory.legs(t, params)), period)
    return ReferenceBlocks(lambda t: arm_reference(reference, t), period)


class _Rig:
    """What both rigs share: the plant's row of the plant table (``plant``: kind, FMU input,
    channels), commands out through the I/O chain, and the watchdog's safe output, 0 V on
    every channel (valves closed centre, amplifiers off)."""

    def __init__(self, config):
        run = config.run
        self.plant = plant(config.plant.model)
        self.params = self.plant.params.of_plant(config.plant.parameters)
        self.io = make_io(self.plant.kind, config.io_settings(), params=self.params, seed=config.io.seed,
                          dt=run.period)

    def actuate(self, volts: np.ndarray) -> np.ndarray:
        """Command volts -> FMU input (filter, saturation, DAC; the arm's amplifier gain)."""
        return self.io.actuate(volts)

    def safe_input(self) -> np.ndarray:
        return np.zeros(self.plant.channels)

    def events(self, outputs: dict) -> list[tuple[str, str]]:
        return []


class StewartRig(_Rig):
    def __init__(self, config):
        super().__init__(config)
        self.reference = reference_blocks(config)
        self._in_stop = [False] * 6
        self.base = base_joints(self.params)

    def start(self, outputs: dict) -> None:
        """Initialise the filters from the plant at rest (no start-up transient)."""
        self.io.reset(outputs["leg_length"], outputs["leg_velocity"], outputs["P1"], outputs["P2"])

    def sensors(self, seq: int, time: float, outputs: dict) -> StewartSensors:
        arrays = self.io.sense_lists(outputs["leg_length"], outputs["leg_velocity"], outputs["P1"], outputs["P2"])
        return sensors_message(StewartSensors, seq, time, arrays, self.reference.row(seq))

    def truth(self, seq: int, time: float, outputs: dict, applied: np.ndarray) -> log_pb2.StewartTruth:
        o = {name: value.tolist() for name, value in outputs.items()}  # lists copy fast into protobuf
        return log_pb2.StewartTruth(
            seq=seq, time=time, pose=o["pose"], pose_rate=o["pose_rate"], leg_length=o["leg_length"],
            leg_velocity=o["leg_velocity"], p1=o["P1"], p2=o["P2"], hydraulic_force=o["hydraulic_force"],
            friction_force=o["friction_force"], end_stop=o["end_stop"], valve_voltage=np.asarray(applied).tolist())

    def legs(self, outputs: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Base joints, top joints (both (6, 3), base frame, m) and hydraulic forces [N] of
        the true pose, for the 3D scene."""
        S, _ = leg_vectors(outputs["pose"], self.params)
        return self.base, self.base + S, outputs["hydraulic_force"]

    def events(self, outputs: dict) -> list[tuple[str, str]]:
        """New end-stop contacts since the last call (SPEC 6: a piston at its stop is flagged)."""
        now = [flag > 0.5 for flag in outputs["end_stop"].tolist()]  # lists: 0.7 us a tick, numpy 1.9
        new = [i for i, (stop, was) in enumerate(zip(now, self._in_stop)) if stop and not was]
        self._in_stop = now
        return [("end_stop", f"leg {i + 1} at its end stop, L = {outputs['leg_length'][i]:.4f} m") for i in new]


class ArmRig(_Rig):
    def __init__(self, config):
        super().__init__(config)
        self.reference = reference_blocks(config)

    def start(self, outputs: dict) -> None:
        self.io.reset(outputs["theta"], outputs["omega"])

    def sensors(self, seq: int, time: float, outputs: dict) -> ArmSensors:
        arrays = self.io.sense_lists(outputs["theta"], outputs["omega"])
        return sensors_message(ArmSensors, seq, time, arrays, self.reference.row(seq))

    def truth(self, seq: int, time: float, outputs: dict, applied: np.ndarray) -> log_pb2.ArmTruth:
        return log_pb2.ArmTruth(seq=seq, time=time, theta=outputs["theta"].tolist(),
                                omega=outputs["omega"].tolist(), tip=outputs["tip"].tolist(),
                                torque=np.asarray(applied).tolist())


def make_rig(config) -> StewartRig | ArmRig:
    return {"stewart": StewartRig, "arm": ArmRig}[plant(config.plant.model).kind](config)
