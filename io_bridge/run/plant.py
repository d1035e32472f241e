"""A plant FMU in Co-Simulation, loaded with fmpy, FMI 2.0 or 3.0: parameters by name, vector
inputs and outputs by their array names (``valve_voltage``: ``valve_voltage[1..6]`` in FMI
2.0, one array variable in FMI 3.0), and the FMU's own log messages kept so that an error
says what the FMU said."""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from ctypes import byref
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real,
                       fmi2True, fmi2ValueReference)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64

from plant_fmu import plant

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
WARNING = 1  # a status above it is a failed call


class PlantError(RuntimeError):
    """The FMU refused a call; the message carries the FMU's own log text."""


def _array_name(name: str) -> str:
    return name.split("[", 1)[0]


class _RealBuffer:
    """Value references and a value array for one fmi2GetReal / fmi2SetReal (fmi3GetFloat64 /
    fmi3SetFloat64) call, built once: fmpy's getReal / setReal build both per call, which is
    most of a 1 ms tick's FMU I/O.  ``size``: the number of values (FMI 3.0: of all arrays).
    ``args``: the C function's arguments."""

    def __init__(self, component, refs: list[int], size: int, fmi_version: int):
        self.refs = (fmi2ValueReference * len(refs))(*refs)
        self.values = (fmi2Real * size)()
        self.array = np.ctypeslib.as_array(self.values)  # the same memory, as numpy
        self.args = (component, self.refs, len(refs), self.values) + ((size,) if fmi_version == 3 else ())


def _size(v) -> int:
    """Number of values of a variable: its array size in FMI 3.0, 1 for an FMI 2.0 scalar."""
    return int(np.prod(v.shape)) if v.shape else 1


class PlantFMU:
    """One Co-Simulation instance of a plant FMU.

    ``model`` is "StewartHydraulic" or "PlanarArm2DOF" (the installed FMU of ``fmi_version``
    2 or 3) unless ``path`` names another .fmu file.
    """

    def __init__(self, model: str, path: str | Path | None = None, instance_name: str = "plant",
                 fmi_version: int = 2):
        self.path = Path(path) if path else plant(model).fmu(fmi_version)
        self.description = read_model_description(str(self.path))
        self.fmi_version = int(self.description.fmiVersion[0])
        self.variables = {v.name: v for v in self.description.modelVariables}
        self._arrays: dict[str, list] = {}  # name -> its FMI 2.0 scalars, or the one FMI 3.0 array
        for v in self.description.modelVariables:
            self._arrays.setdefault(_array_name(v.name), []).append(v)
        self.outputs_names = [n for n, vs in self._arrays.items() if vs[0].causality == "output"]
        self.input_names = [n for n, vs in self._arrays.items() if vs[0].causality == "input"]
        self.messages: list[tuple[str, str]] = []  # (status, text) as logged by the FMU
        self._unzipped = extract(str(self.path))
        kwargs = dict(guid=self.description.guid, unzipDirectory=self._unzipped,
                      modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=instance_name)
        if self.fmi_version == 2:
            self._logger = fmi2CallbackLoggerTYPE(self._log)
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = self._logger
            self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
            self._callbacks.freeMemory = defaultCallbacks.freeMemory
            self._fmu = FMU2Slave(**kwargs)
            self._fmu.instantiate(callbacks=self._callbacks)
            self._step_flags = (fmi2True,)  # noSetFMUStatePriorToCurrentPoint
        else:
            self._fmu = FMU3Slave(**kwargs)
            self._fmu.instantiate(logMessage=self._log3)
            # what doStep reports back (event handling needed, terminate, early return, last
            # successful time): the plants have no events and never return early, so unread
            self._step_results = (fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64())
            self._step_flags = (True, *map(byref, self._step_results))
        # the per-tick calls go to the C functions as fmpy loaded them (argument types set),
        # not through fmpy's wrappers: 0.3-1 us less each (the status is checked here)
        prefix, dll = f"fmi{self.fmi_version}", self._fmu.dll
        self._do_step = getattr(dll, prefix + "DoStep")
        self._get_real = getattr(dll, prefix + ("GetReal" if self.fmi_version == 2 else "GetFloat64"))
        self._set_real = getattr(dll, prefix + ("SetReal" if self.fmi_version == 2 else "SetFloat64"))
        self._outputs = self._buffer(self.outputs_names)
        self._inputs = {n: self._buffer([n]) for n in self.input_names}
        self._output_slices = {}
        start = 0
        for n in self.outputs_names:
            size = sum(_size(v) for v in self._arrays[n])
            self._output_slices[n] = slice(start, start + size)
            start += size
        self._initialized = False

    def _buffer(self, names: list[str]) -> _RealBuffer:
        variables = [v for n in names for v in self._arrays[n]]
        return _RealBuffer(self._fmu.component, [v.valueReference for v in variables],
                           sum(_size(v) for v in variables), self.fmi_version)

    def _log(self, env, instance_name, status, category, message):
        self.messages.append((STATUS[status], message.decode("utf-8", "replace")))

    def _log3(self, env, status, category, message):
        self.messages.append((STATUS[status], message.decode("utf-8", "replace")))

    def _call(self, what: str, fn, *args):
        """``fn(*args)``, an fmpy call; PlantError with what the FMU logged if it fails."""
        before = len(self.messages)
        try:
            return fn(*args)
        except FMICallException as exc:
            raise self._failure(what, before, str(exc)) from None

    def _failure(self, what: str, before: int, otherwise: str) -> PlantError:
        said = "; ".join(text for _, text in self.messages[before:]) or otherwise
        return PlantError(f"{self.description.modelName}: {what} failed: {said}")

    def _check(self, before: int, status: int, what: str, *args) -> None:
        """The status of a direct C call; ``what % args`` (formatted only on failure) says what failed."""
        if status > WARNING:
            raise self._failure(what % args, before, f"status {STATUS[status] if status < len(STATUS) else status}")

    # ---- parameters ----

    def set_parameters(self, parameters: Mapping[str, object]) -> None:
        """Set parameters by name before initialization; an array name takes a sequence, an
        element name ("pose_start[3]") one number.  Enumerations take their item number or
        item name."""
        for name, value in parameters.items():
            v = self.variables.get(name)
            if v is not None and v.causality == "parameter" and not v.shape:
                self._set_one(v, [value])
            elif name in self._arrays and self._arrays[name][0].causality == "parameter":
                self._set_array(name, value)
            elif self.fmi_version == 3 and "[" in name:
                self._set_element(name, value)
            else:
                raise ValueError(f"{self.description.modelName} has no parameter {name!r}")

    def _set_array(self, name: str, value) -> None:
        values = list(value) if isinstance(value, (list, tuple, np.ndarray)) else None
        size = sum(_size(v) for v in self._arrays[name])
        if values is None or len(values) != size:
            raise ValueError(f"parameter {name} takes {size} values, got {value!r}")
        if self.fmi_version == 2:
            for v, x in zip(self._arrays[name], values):
                self._set_one(v, [x])
        else:
            self._set_one(self._arrays[name][0], values)

    def _set_element(self, name: str, value) -> None:
        """FMI 3.0: element k of an array parameter, the others kept as the FMU has them."""
        v = self.variables.get(_array_name(name))
        try:
            k = int(name[len(_array_name(name)) + 1:-1]) - 1
        except ValueError:
            k = -1
        if v is None or v.causality != "parameter" or not v.shape or not 0 <= k < _size(v):
            raise ValueError(f"{self.description.modelName} has no parameter {name!r}")
        values = self._fmu.getFloat64([v.valueReference], _size(v))
        values[k] = value
        self._set_one(v, values)

    def _set_one(self, v, values: list) -> None:
        """Set variable v (an FMI 2.0 scalar or an FMI 3.0 array) to ``values``."""
        vr = [v.valueReference]
        if v.type in ("Real", "Float64"):
            if any(isinstance(x, bool) or not isinstance(x, (int, float, np.floating)) for x in values):
                raise ValueError(f"parameter {v.name} is a number, got {values if v.shape else values[0]!r}")
            self._call(f"setting {v.name}", self._fmu.setReal if self.fmi_version == 2 else self._fmu.setFloat64,
                       vr, [float(x) for x in values])
        elif v.type == "Boolean":
            if not isinstance(values[0], bool):
                raise ValueError(f"parameter {v.name} is true or false, got {values[0]!r}")
            self._call(f"setting {v.name}", self._fmu.setBoolean, vr, values)
        else:  # Integer (Int32) or Enumeration
            value = values[0]
            if isinstance(value, str) and v.declaredType is not None:
                items = [item.name for item in v.declaredType.items]
                if value not in items:
                    raise ValueError(f"parameter {v.name} is one of {items}, got {value!r}")
                value = items.index(value) + 1
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"parameter {v.name} is an integer, got {value!r}")
            setter = (self._fmu.setInteger if self.fmi_version == 2 else
                      self._fmu.setInt64 if v.type == "Enumeration" else self._fmu.setInt32)
            self._call(f"setting {v.name}", setter, vr, [value])

    # ---- simulation ----

    def initialize(self, start_time: float = 0.0) -> None:
        """End initialization: the FMU checks its parameters and computes its initial state."""
        if self.fmi_version == 2:
            self._call("setupExperiment", self._fmu.setupExperiment, None, start_time)
            self._call("initialization", self._fmu.enterInitializationMode)
        else:
            self._call("initialization", self._fmu.enterInitializationMode, None, start_time)
        self._call("initialization", self._fmu.exitInitializationMode)
        self._initialized = True

    def input_size(self, name: str) -> int:
        """Number of values of the input array ``name``."""
        return len(self._inputs[name].array)

    def set_input(self, name: str, values) -> None:
        """Set the input array ``name`` (e.g. valve_voltage, V)."""
        buffer, before = self._inputs[name], len(self.messages)
        buffer.array[:] = values
        self._check(before, self._set_real(*buffer.args), "setting %s", name)

    def step(self, time: float, step: float) -> None:
        """Advance the plant from ``time`` by ``step`` seconds."""
        before = len(self.messages)
        self._check(before, self._do_step(self._fmu.component, time, step, *self._step_flags),
                    "doStep at t = %.6f s", time)

    def outputs(self) -> dict[str, np.ndarray]:
        """All outputs, one array per output name."""
        buffer, before = self._outputs, len(self.messages)
        self._check(before, self._get_real(*buffer.args), "reading the outputs")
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
    """Parameter names of an installed plant FMU: scalars, array elements and array names
    (the same in both FMI versions)."""
    names = {v.name for v in read_model_description(str(plant(model).fmu())).modelVariables
             if v.causality == "parameter"}
    return names | {_array_name(n) for n in names}
