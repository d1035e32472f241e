"""The plants: FMUs compiled from C at install (FMI 2.0 and 3.0, Co-Simulation and Model
Exchange), and the same physics in Python.

``plants.PLANTS`` is the one table of plants (model name, kind, FMU input, channels,
parameter set); ``plant(name).fmu(fmi_version)`` gives an installed ``.fmu`` and
``plant_fmu.build`` rebuilds them.  ``plant_fmu.stewart`` and ``plant_fmu.arm`` hold each
plant's C model, its variable table ``model.toml`` and its Python physics.  This package
imports nothing of the controller service or the bridge.
"""

from plant_fmu.plants import BUILD_DIR, FMI_VERSIONS, KINDS, PLANTS, Plant, plant

__all__ = ["BUILD_DIR", "FMI_VERSIONS", "KINDS", "PLANTS", "Plant", "plant"]
