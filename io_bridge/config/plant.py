"""What a run config (a RunConfig or a logged config's dict) says of its rig: the plant's kind,
the ``[io]`` the chain is made from, a built-in plant's parameter set, the channel map."""

from __future__ import annotations

from controller_service.microlabbox.channels import ChannelMap
from controller_service.microlabbox.rigs import channel_map
from plant_fmu import PLANTS


def plant_kind(config) -> str:
    """``"stewart"``, ``"arm"`` or ``"channels"`` (a user's FMU)."""
    model = config["plant"].get("model")
    return PLANTS[model].kind if model else "channels"


def io_of(config) -> dict:
    """The ``[io]`` a rig's chain is made from: the resolved settings without the seed."""
    return {k: v for k, v in config["io"].items() if k != "seed"}


def params_of(config):
    """A built-in plant's parameter set (None for a user's FMU)."""
    model = config["plant"].get("model")
    return PLANTS[model].params.of_plant(config["plant"]["parameters"]) if model else None


def channel_map_of(config) -> ChannelMap:
    """The run's channel map."""
    return channel_map(plant_kind(config), io_of(config), params_of(config))


def channel_units(config) -> dict[str, str]:
    """Channel name -> unit: a sensor's value, an actuator's plant input."""
    channels = channel_map_of(config)
    return {c.name: c.unit for c in (*channels.sensors, *channels.actuators)}


def tunable_parameters(config) -> set[str]:
    """The FMU parameters that may change between steps (variability tunable), read from the
    FMU file of a config whose plant is known."""
    from io_bridge.fmu_file import FmuFile
    from plant_fmu import plant

    model = config["plant"].get("model")
    file = FmuFile(plant(model).fmu(config["plant"].get("fmi_version", 2)) if model else config["plant"]["fmu"])
    params = [e for e in file.of_causality("parameter") if e.variability == "tunable"]
    return {e.name for e in params} | {e.variable for e in params}


#: the built-in plants' channels that have a reference, by their plant variable's array
REFERENCED = {"stewart": ("leg_length",), "arm": ("theta", "omega")}


def referenced_channels(config, channels: ChannelMap | None = None) -> set[str]:
    """The sensor channels that have a reference: a user FMU's ``[[reference.signal]]``
    sensors; the Stewart platform's legs; the arm's joint angles and velocities."""
    kind = plant_kind(config)
    if kind == "channels":
        return {s["sensor"] for s in config["reference"].get("signal", [])}
    channels = channels or channel_map_of(config)
    return {c.name for c in channels.sensors if c.variable and c.variable.split("[")[0] in REFERENCED[kind]}
