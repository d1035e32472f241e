"""What the MicroLabBox is wired to: the run's channel map between the plant FMU and the
wire, through one compiled I/O chain, the reference, and the ground truth that goes to the
log (never to the controller).

:class:`Rig` is the same for every plant; a :class:`Profile` packs the chain's values into the
plant's messages: the built-in plants keep their own (``StewartSensors``, ``ArmSensors`` and
their truth records; the Stewart's end stops and 3D scene), a user's FMU uses the channel
messages (``ChannelSensors``, ``ChannelTruth``).
"""

from __future__ import annotations

import math

import numpy as np

from controller_service.controllers.base import Rig as ControllerRig
from controller_service.microlabbox import arm, stewart
from controller_service.microlabbox.rigs import make_io
from controller_service.protocol import messages
from controller_service.protocol.layout import Binding, channel, channel_layout
from controller_service.protocol.measurement import channel_sensors, sensors_message
from io_bridge.config.plant import channel_map_of, io_of, params_of, plant_kind
from io_bridge.log import log_pb2
from io_bridge.log.scene import SCENE_TOPIC, TF_TOPIC, frame_transform, legs_scene_update
from io_bridge.reference import reference_blocks
from plant_fmu.stewart.kinematics import base_joints, leg_vectors

LEG_FORCE_SCALE = 1000.0  # N: leg colour saturates at this hydraulic force (about -765..1028 N in the seed)


def applied_inputs(config: dict, volts) -> np.ndarray:
    """The plant inputs (valve volts, the arm's joint torques [N m], a user FMU's inputs) that a
    logged run's I/O chain made of its commanded ``volts`` (n, channels), tick by tick: command
    filter, saturation, DAC, scale.  What the rig knows it applied; ``config`` is the logged config."""
    chain = make_io(plant_kind(config), io_of(config), params=params_of(config), dt=config["run"]["period"])
    return np.array([chain.actuate(v) for v in volts])


def _split(out: np.ndarray, spans) -> list[list[float]]:
    # one tolist and list slices: lists of floats copy several times faster into protobuf than arrays
    flat = out.tolist()
    return [flat[a:b] for a, b in spans]


class Profile:
    """How a plant's values travel: its sensors message, its truth record, its events and its
    scene (none by default)."""

    def __init__(self, rig: "Rig"):
        self.rig = rig

    def read(self, plant) -> object:
        """The plant's outputs of this tick, kept for its truth record."""
        return plant.read_outputs().copy()

    def events(self, outputs) -> list[tuple[str, str]]:
        return []

    def scene(self, outputs, seq: int, t_ns: int):
        """The 3D scene's records of tick ``seq`` (none by default)."""
        return ()

    def where(self, i: int) -> tuple[str, int]:
        """(message field, index) of sensor channel ``i``'s value in the sensors message."""
        for name, (a, b) in self.arrays.items():
            if a <= i < b:
                return name, i - a
        raise IndexError(i)


class ChannelProfile(Profile):
    """A user's FMU: ``ChannelSensors`` (values, reference, raw) and ``ChannelTruth``."""

    def __init__(self, rig: "Rig"):
        super().__init__(rig)
        n = len(rig.map.sensors)
        self.spans = ((0, n), (n, n + len(rig.map.measured)))
        self.arrays = {"values": (0, n)}  # where each channel's value lies in the message

    def sensors(self, seq: int, time: float, out: np.ndarray, reference: list):
        values, raw = _split(out, self.spans)
        return channel_sensors(seq, time, values, reference[0], raw)

    def truth(self, seq: int, time: float, outputs: np.ndarray, applied) -> log_pb2.ChannelTruth:
        return log_pb2.ChannelTruth(seq=seq, time=time, outputs=outputs.tolist(), inputs=np.asarray(applied).tolist())


class StewartProfile(Profile):
    """The Stewart platform: ``StewartSensors``, ``StewartTruth``, end stops and the 3D scene."""

    SCENE_EVERY = 20  # ticks between /tf and /scene frames (50 Hz at 1 ms)

    def __init__(self, rig: "Rig"):
        super().__init__(rig)
        self.spans = tuple(stewart.SENSORS_SPANS.values())
        self.arrays = {k: v for k, v in stewart.SENSORS_SPANS.items() if k != "raw_volts"}
        self._in_stop = [False] * stewart.N_LEGS
        self.base = base_joints(rig.params)

    def read(self, plant) -> dict:
        return plant.outputs()

    def sensors(self, seq, time, out, reference):
        return sensors_message(messages.StewartSensors, seq, time, _split(out, self.spans), reference)

    def truth(self, seq: int, time: float, outputs: dict, applied) -> log_pb2.StewartTruth:
        o = {name: value.tolist() for name, value in outputs.items()}  # lists copy fast into protobuf
        return log_pb2.StewartTruth(
            seq=seq, time=time, pose=o["pose"], pose_rate=o["pose_rate"], leg_length=o["leg_length"],
            leg_velocity=o["leg_velocity"], p1=o["P1"], p2=o["P2"], hydraulic_force=o["hydraulic_force"],
            friction_force=o["friction_force"], end_stop=o["end_stop"], valve_voltage=np.asarray(applied).tolist())

    def legs(self, outputs: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Base joints, top joints (both (6, 3), base frame, m) and hydraulic forces [N] of
        the true pose, for the 3D scene."""
        S, _ = leg_vectors(outputs["pose"], self.rig.params)
        return self.base, self.base + S, outputs["hydraulic_force"]

    def events(self, outputs: dict) -> list[tuple[str, str]]:
        """New end-stop contacts since the last call (a piston at its stop is flagged)."""
        now = [flag > 0.5 for flag in outputs["end_stop"].tolist()]  # lists: 0.7 us a tick, numpy 1.9
        new = [i for i, (stop, was) in enumerate(zip(now, self._in_stop)) if stop and not was]
        self._in_stop = now
        return [("end_stop", f"leg {i + 1} at its end stop, L = {outputs['leg_length'][i]:.4f} m") for i in new]

    def scene(self, outputs: dict, seq: int, t_ns: int):
        if seq % self.SCENE_EVERY:
            return ()
        base, top, force = self.legs(outputs)
        return ((TF_TOPIC, frame_transform(outputs["pose"], t_ns), t_ns),
                (SCENE_TOPIC, legs_scene_update(base, top, force, t_ns, force_scale=LEG_FORCE_SCALE), t_ns))


class ArmProfile(Profile):
    """The 2-DOF arm: ``ArmSensors`` and ``ArmTruth``."""

    def __init__(self, rig: "Rig"):
        super().__init__(rig)
        self.spans = tuple(arm.SENSORS_SPANS.values())
        self.arrays = {k: v for k, v in arm.SENSORS_SPANS.items() if k != "raw_volts"}

    def read(self, plant) -> dict:
        return plant.outputs()

    def sensors(self, seq, time, out, reference):
        return sensors_message(messages.ArmSensors, seq, time, _split(out, self.spans), reference)

    def truth(self, seq: int, time: float, outputs: dict, applied) -> log_pb2.ArmTruth:
        return log_pb2.ArmTruth(seq=seq, time=time, theta=outputs["theta"].tolist(),
                                omega=outputs["omega"].tolist(), tip=outputs["tip"].tolist(),
                                torque=np.asarray(applied).tolist())


PROFILES = {"stewart": StewartProfile, "arm": ArmProfile, "channels": ChannelProfile}


class Rig:
    """The run's rig on an initialised ``plant`` (a :class:`~io_bridge.run.plant.PlantFMU`):
    ``sensors(seq, time)`` reads the plant's output buffer as last read, ``actuate(volts)``
    gives the plant inputs of a command, ``apply(inputs)`` sets them, ``read()`` the outputs
    of a tick for its truth, ``truth``, ``events`` and ``scene`` for the log."""

    def __init__(self, config, plant):
        self.config, self.plant = config, plant
        self.kind = plant_kind(config)
        self.params = params_of(config)
        self.map = channel_map_of(config)
        elements = {name: i for i, name in enumerate(plant.output_elements)}
        sources = [elements.get(c.variable, -1) if c.variable else -1 for c in self.map.sensors]
        self.io = make_io(self.kind, io_of(config), self.params, seed=config["io"]["seed"],
                          dt=config["run"]["period"], sources=sources)
        self.port = plant.input_port([a.variable for a in self.map.actuators])
        self.reference = reference_blocks(config)
        self.references = [s["sensor"] for s in config["reference"].get("signal", [])]
        self.profile = PROFILES[self.kind](self)
        self.channels = len(self.map.actuators)
        self._address = plant.output_address
        self.last_volts = np.zeros(self.channels)  # the last command actuated [V]
        self.last_inputs = self.io.safe_input()  # the plant inputs last applied

    def controller_rig(self) -> ControllerRig:
        """What the controller may know of the rig: period, ``[io]`` settings, channel names."""
        binding = Binding(tuple(c.name for c in self.map.sensors), tuple(a.name for a in self.map.actuators),
                          tuple(self.references))
        return ControllerRig(float(self.config["run"]["period"]), io_of(self.config), binding)

    def layout(self, run_id: str) -> messages.ChannelLayout:
        """The run's :class:`~controller_service.protocol.messages.ChannelLayout`."""
        sensors = []
        for c in self.map.sensors:
            lo, hi = -math.inf, math.inf
            if c.converter == "adc":
                lsb = (c.adc_span[1] - c.adc_span[0]) / (1 << c.adc_bits)
                lo, hi = sorted(((c.adc_span[0] - c.offset) / c.scale, (c.adc_span[1] - lsb - c.offset) / c.scale))
            sensors.append(channel(c.name, c.unit, lo, hi, c.variable or ""))
        actuators = [channel(a.name, "V", *a.volts_range, variable=a.variable, plant_unit=a.unit)
                     for a in self.map.actuators]
        sensors_type, command_type, _ = messages.KINDS[self.kind]
        return channel_layout(run_id, float(self.config["run"]["period"]), sensors, actuators, self.references,
                              [c.name for c in self.map.measured], sensors_type.DESCRIPTOR.full_name,
                              command_type.DESCRIPTOR.full_name)

    def start(self) -> None:
        """Initialise the filters from the plant at rest (no start-up transient)."""
        self.io.reset(self.plant.output_values)

    def read(self):
        """Read the plant's outputs after a step: what its truth record needs (the output
        buffer, which :meth:`sensors` reads, holds them too)."""
        return self.profile.read(self.plant)

    def sensors(self, seq: int, time: float):
        """The sensors message of tick ``seq`` from the plant outputs last read."""
        return self.profile.sensors(seq, time, self.io.sense_at(self._address), self.reference.row(seq))

    def actuate(self, volts) -> np.ndarray:
        """Command volts -> the plant inputs (filter, saturation, DAC, scale)."""
        self.last_volts = volts
        return self.io.actuate(volts)

    def apply(self, inputs) -> None:
        self.last_inputs = inputs
        self.port.set(inputs)

    def safe_input(self) -> np.ndarray:
        """The plant inputs of every actuator's safe command (valves closed centre, amplifiers off)."""
        return self.io.safe_input()

    def truth(self, seq: int, time: float, outputs, applied):
        return self.profile.truth(seq, time, outputs, applied)

    def events(self, outputs) -> list[tuple[str, str]]:
        return self.profile.events(outputs)

    def scene(self, outputs, seq: int, t_ns: int):
        return self.profile.scene(outputs, seq, t_ns)

    # ---- the values of a sensors message by channel (faults on the sensor path) ----

    def values_of(self, msg) -> list[float]:
        """Every sensor channel's value in ``msg``, in the map's order."""
        return [getattr(msg, f)[i] for f, i in map(self.profile.where, range(len(self.map.sensors)))]

    def set_value(self, msg, i: int, value: float) -> None:
        field_name, j = self.profile.where(i)
        getattr(msg, field_name)[j] = value

    def set_values(self, msg, values) -> None:
        for i, value in enumerate(values):
            self.set_value(msg, i, value)

    def describe(self) -> dict:
        """The channels and the chain's figures, for the log's "io" metadata."""
        return self.io.describe()

    def plant_metadata(self) -> dict:
        """The plant's file and the names of its truth record's values, for the log."""
        return {"fmu": str(self.plant.path), "model": self.plant.description.modelName,
                "fmi_version": str(self.plant.fmi_version), "outputs": ",".join(self.plant.output_elements),
                "inputs": ",".join(a.variable for a in self.map.actuators)}


def make_rig(config, plant) -> Rig:
    return Rig(config, plant)
