"""A plant FMU in Co-Simulation, loaded with fmpy: parameters by name, vector inputs and
outputs by their array names (``valve_voltage`` -> ``valve_voltage[1..6]``), and the FMU's
own log messages kept so that an error says what the FMU said."""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real,
                       fmi2ValueReference)

from plant_fmu import plant

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


class PlantError(RuntimeError):
    """The FMU refused a call; the message carries the FMU's own log text."""


def _array_name(name: str) -> str:
    return name.split("[", 1)[0]


class _RealBuffer:
    """Value references and a value array for one fmi2GetReal / fmi2SetReal call, built once:
    fmpy's getReal / setReal build both per call, which is most of a 1 ms tick's FMU I/O."""

    def __init__(self, refs: list[int]):
        self.refs = (fmi2ValueReference * len(refs))(*refs)
        self.values = (fmi2Real * len(refs))()
        self.array = np.ctypeslib.as_array(self.values)  # the same memory, as numpy


class PlantFMU:
    """One Co-Simulation instance of a plant FMU.

    ``model`` is "StewartHydraulic" or "PlanarArm2DOF" (the installed FMU) unless ``path``
    names another .fmu file.
    """

    def __init__(self, model: str, path: str | Path | None = None, instance_name: str = "plant"):
        self.path = Path(path) if path else plant(model).fmu()
        self.description = read_model_description(str(self.path))
        self.variables = {v.name: v for v in self.description.modelVariables}
        self._arrays: dict[str, list] = {}
        for v in self.description.modelVariables:
            self._arrays.setdefault(_array_name(v.name), []).append(v)
        self.outputs_names = [n for n, vs in self._arrays.items() if vs[0].causality == "output"]
        self.input_names = [n for n, vs in self._arrays.items() if vs[0].causality == "input"]
        self.messages: list[tuple[str, str]] = []  # (status, text) as logged by the FMU
        self._unzipped = extract(str(self.path))
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        self._fmu = FMU2Slave(
            guid=self.description.guid,
            unzipDirectory=self._unzipped,
            modelIdentifier=self.description.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self._fmu.instantiate(callbacks=self._callbacks)
        self._outputs = _RealBuffer([v.valueReference for n in self.outputs_names for v in self._arrays[n]])
        self._inputs = {n: _RealBuffer(self.array_refs(n)) for n in self.input_names}
        self._output_slices = {}
        start = 0
        for n in self.outputs_names:
            size = len(self._arrays[n])
            self._output_slices[n] = slice(start, start + size)
            start += size
        self._initialized = False

    def _log(self, env, instance_name, status, category, message):
        self.messages.append((STATUS[status], message.decode("utf-8", "replace")))

    def _call(self, what: str, fn, *args):
        before = len(self.messages)
        try:
            return fn(*args)
        except FMICallException as exc:
            said = "; ".join(text for _, text in self.messages[before:]) or str(exc)
            raise PlantError(f"{self.description.modelName}: {what} failed: {said}") from None

    # ---- parameters ----

    def set_parameters(self, parameters: Mapping[str, object]) -> None:
        """Set parameters by name before initialization; an array name takes a sequence.
        Enumerations take their item number or item name."""
        for name, value in parameters.items():
            if name in self._arrays and name not in self.variables:
                values = list(value) if isinstance(value, (list, tuple, np.ndarray)) else None
                elements = self._arrays[name]
                if values is None or len(values) != len(elements):
                    raise ValueError(f"parameter {name} takes {len(elements)} values, got {value!r}")
                for v, x in zip(elements, values):
                    self._set_one(v, x)
            elif name in self.variables and self.variables[name].causality == "parameter":
                self._set_one(self.variables[name], value)
            else:
                raise ValueError(f"{self.description.modelName} has no parameter {name!r}")

    def _set_one(self, v, value) -> None:
        vr = [v.valueReference]
        if v.type == "Real":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"parameter {v.name} is a number, got {value!r}")
            self._call(f"setting {v.name}", self._fmu.setReal, vr, [float(value)])
        elif v.type == "Boolean":
            if not isinstance(value, bool):
                raise ValueError(f"parameter {v.name} is true or false, got {value!r}")
            self._call(f"setting {v.name}", self._fmu.setBoolean, vr, [value])
        else:  # Integer or Enumeration
            if isinstance(value, str) and v.declaredType is not None:
                items = [item.name for item in v.declaredType.items]
                if value not in items:
                    raise ValueError(f"parameter {v.name} is one of {items}, got {value!r}")
                value = items.index(value) + 1
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"parameter {v.name} is an integer, got {value!r}")
            self._call(f"setting {v.name}", self._fmu.setInteger, vr, [value])

    # ---- simulation ----

    def initialize(self, start_time: float = 0.0) -> None:
        """End initialization: the FMU checks its parameters and computes its initial state."""
        self._call("setupExperiment", self._fmu.setupExperiment, None, start_time)
        self._call("initialization", self._fmu.enterInitializationMode)
        self._call("initialization", self._fmu.exitInitializationMode)
        self._initialized = True

    def array_refs(self, name: str) -> list[int]:
        return [v.valueReference for v in self._arrays[name]]

    def set_input(self, name: str, values) -> None:
        """Set the input array ``name`` (e.g. valve_voltage, V)."""
        buffer = self._inputs[name]
        buffer.array[:] = values
        self._call(f"setting {name}", self._fmu.fmi2SetReal, self._fmu.component, buffer.refs, len(buffer.array),
                   buffer.values)

    def step(self, time: float, step: float) -> None:
        """Advance the plant from ``time`` by ``step`` seconds."""
        self._call(f"doStep at t = {time:.6f} s", self._fmu.doStep, time, step)

    def outputs(self) -> dict[str, np.ndarray]:
        """All outputs, one array per output name."""
        buffer = self._outputs
        self._call("reading the outputs", self._fmu.fmi2GetReal, self._fmu.component, buffer.refs,
                   len(buffer.array), buffer.values)
        values = buffer.array.copy()
        return {n: values[s] for n, s in self._output_slices.items()}

    def close(self) -> None:
        if self._fmu is not None:
            try:
                if self._initialized:
                    self._fmu.terminate()
            except FMICallException:
                pass
            self._fmu.freeInstance()
            self._fmu = None
        shutil.rmtree(self._unzipped, ignore_errors=True)

    def __enter__(self) -> "PlantFMU":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def parameter_names(model: str) -> set[str]:
    """Parameter names of an installed plant FMU: scalars, array elements and array names."""
    names = {v.name for v in read_model_description(str(plant(model).fmu())).modelVariables
             if v.causality == "parameter"}
    return names | {_array_name(n) for n in names}
