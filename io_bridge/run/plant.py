"""A plant FMU in Co-Simulation, loaded with fmpy, FMI 2.0 or 3.0: parameters by name (FMI 3.0
structural parameters set in configuration mode), every Real output read in one call per tick,
inputs set by their elements in one call (:meth:`PlantFMU.input_port`), and the FMU's own log
messages kept so that an error says what the FMU said.  Names are those of
:mod:`io_bridge.fmu_file`: ``w``, ``y[2]``."""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from ctypes import byref
from pathlib import Path

import numpy as np
from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real,
                       fmi2True, fmi2ValueReference)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64

from io_bridge.fmu_file import FmuFile
from plant_fmu import plant

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
WARNING = 1  # a status above it is a failed call
FATAL = 4  # the FMU must not be called again, not even to free it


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
        self.address = self.array.ctypes.data
        self.args = (component, self.refs, len(refs), self.values) + ((size,) if fmi_version == 3 else ())


class InputPort:
    """Some input elements of a plant, set together in one call: :meth:`set` writes their
    values (in the order asked for) and sends every variable they belong to (an FMI 3.0 array
    whole, its other elements at the values they had)."""

    def __init__(self, plant: "PlantFMU", elements: Sequence[str]):
        self.plant, self.elements = plant, list(elements)
        found = [plant.file.element(e) for e in self.elements]
        variables = list(dict.fromkeys(e.variable for e in found))
        self.buffer = plant._buffer(variables)
        starts, start = {}, 0
        for v in variables:
            starts[v] = start
            start += plant.file.size(v)
        self.positions = [starts[e.variable] + e.index for e in found]
        self._all = self.positions == list(range(len(self.buffer.array)))
        before = len(plant.messages)
        plant._check(before, plant._get_real(*self.buffer.args), "reading the inputs %s", ", ".join(variables))
        self.name = ", ".join(variables)

    def set(self, values) -> None:
        buffer, plant = self.buffer, self.plant
        if plant.fatal:
            raise PlantError(f"{plant.description.modelName}: the FMU reported a fatal error; it takes no input")
        if self._all:
            buffer.array[:] = values
        else:
            buffer.array[self.positions] = values
        before = len(plant.messages)
        plant._check(before, plant._set_real(*buffer.args), "setting %s", self.name)


class PlantFMU:
    """One Co-Simulation instance of a plant FMU: the installed FMU of the built-in ``model``
    ("StewartHydraulic", "PlanarArm2DOF") of ``fmi_version`` 2 or 3, or the FMU at ``path``.
    Call :meth:`set_parameters`, then :meth:`initialize`; the outputs and inputs are sized then."""

    def __init__(self, model: str | None = None, path: str | Path | None = None, instance_name: str = "plant",
                 fmi_version: int = 2):
        self.path = Path(path) if path else plant(model).fmu(fmi_version)
        self.file = FmuFile(self.path)
        self.description = self.file.description
        self.fmi_version = self.file.fmi_version
        self.variables = self.file.variables
        self.messages: list[tuple[str, str]] = []  # (status, text) as logged by the FMU
        self._structural: dict[str, object] = {}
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
            # successful time): the plants are stepped at a fixed period, so unread
            self._step_results = (fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64())
            self._step_flags = (True, *map(byref, self._step_results))
        # the per-tick calls go to the C functions as fmpy loaded them (argument types set),
        # not through fmpy's wrappers: 0.3-1 us less each (the status is checked here)
        prefix, dll = f"fmi{self.fmi_version}", self._fmu.dll
        self._do_step = getattr(dll, prefix + "DoStep")
        self._get_real = getattr(dll, prefix + ("GetReal" if self.fmi_version == 2 else "GetFloat64"))
        self._set_real = getattr(dll, prefix + ("SetReal" if self.fmi_version == 2 else "SetFloat64"))
        self._initialized = False
        self.fatal = False  # the FMU reported fmi2Fatal / fmi3Fatal: no further call

    # ---- the variables' layout (after the structural parameters are set) ----

    def _arrays(self, causality: str) -> dict[str, list[str]]:
        """Real variables of ``causality`` grouped by array name (an FMI 2.0 ``x[3]`` under
        ``x``; an FMI 3.0 array is one variable): name -> its FMU variables, in order."""
        out: dict[str, list[str]] = {}
        for v in self.description.modelVariables:
            if v.causality == causality and v.type in ("Real", "Float64"):
                out.setdefault(_array_name(v.name) if self.fmi_version == 2 else v.name, []).append(v.name)
        return out

    def _buffer(self, variables: list[str]) -> _RealBuffer:
        refs = [self.variables[v].valueReference for v in variables]
        return _RealBuffer(self._fmu.component, refs, sum(self.file.size(v) for v in variables), self.fmi_version)

    def _layout(self) -> None:
        """The output buffer (every Real output) and the input arrays, sized as configured."""
        self.file = self.file.resized(self._structural)
        outputs = self._arrays("output")
        self.outputs_names = list(outputs)
        self.input_names = list(self._arrays("input"))
        variables = [v for vs in outputs.values() for v in vs]
        self._outputs = self._buffer(variables)
        self.output_elements = [e.name for v in variables for e in self.file.elements.values() if e.variable == v]
        self._output_slices, start = {}, 0
        for name, vs in outputs.items():
            size = sum(self.file.size(v) for v in vs)
            self._output_slices[name] = slice(start, start + size)
            start += size
        self._ports = {}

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
            self.fatal = self.fatal or status == FATAL
            raise self._failure(what % args, before, f"status {STATUS[status] if status < len(STATUS) else status}")

    # ---- parameters ----

    def set_parameters(self, parameters: Mapping[str, object]) -> None:
        """Set parameters by name before initialization: structural parameters first (FMI 3.0,
        in configuration mode), then the others.  An array name takes a sequence, an element
        name ("pose_start[3]") one number.  Enumerations take their item number or item name."""
        structural = {n: v for n, v in parameters.items()
                      if n in self.variables and self.variables[n].causality == "structuralParameter"}
        if structural:
            self._call("entering configuration mode", self._fmu.enterConfigurationMode)
            for name, value in structural.items():
                self._set_one(self.variables[name], [value])
                self._structural[name] = value
            self._call("leaving configuration mode", self._fmu.exitConfigurationMode)
            self.file = self.file.resized(self._structural)
        for name, value in parameters.items():
            if name in structural:
                continue
            v = self.variables.get(name)
            arrays = self._arrays("parameter") if self.fmi_version == 2 else {}
            if v is not None and v.causality == "parameter" and not v.dimensions:
                self._set_one(v, [value])
            elif v is not None and v.causality == "parameter":
                self._set_values(v, value, self.file.size(name))
            elif name in arrays:
                self._set_fmi2_array(name, arrays[name], value)
            elif self.fmi_version == 3 and "[" in name:
                self._set_element(name, value)
            else:
                raise ValueError(f"{self.description.modelName} has no parameter {name!r}")

    def _set_values(self, v, value, size: int) -> None:
        values = list(value) if isinstance(value, (list, tuple, np.ndarray)) else None
        if values is None or len(values) != size:
            raise ValueError(f"parameter {v.name} takes {size} values, got {value!r}")
        self._set_one(v, values)

    def _set_fmi2_array(self, name: str, scalars: list[str], value) -> None:
        values = list(value) if isinstance(value, (list, tuple, np.ndarray)) else None
        if values is None or len(values) != len(scalars):
            raise ValueError(f"parameter {name} takes {len(scalars)} values, got {value!r}")
        for scalar, x in zip(scalars, values):
            self._set_one(self.variables[scalar], [x])

    def _set_element(self, name: str, value) -> None:
        """FMI 3.0: element k of an array parameter, the others kept as the FMU has them."""
        try:
            e = self.file.element(name)
        except LookupError:
            e = None
        v = self.variables.get(e.variable) if e is not None else None
        if v is None or v.causality != "parameter" or v.type not in ("Float64",):
            raise ValueError(f"{self.description.modelName} has no parameter {name!r}")
        values = self._fmu.getFloat64([v.valueReference], self.file.size(v.name))
        values[e.index] = value
        self._set_one(v, values)

    def _set_one(self, v, values: list) -> None:
        """Set variable v (an FMI 2.0 scalar or an FMI 3.0 variable, array or not) to ``values``."""
        vr = [v.valueReference]
        what = f"setting {v.name}"
        if v.type in ("Real", "Float64", "Float32"):
            if any(isinstance(x, bool) or not isinstance(x, (int, float, np.floating)) for x in values):
                raise ValueError(f"parameter {v.name} is a number, got {values if v.dimensions else values[0]!r}")
            setter = self._fmu.setReal if self.fmi_version == 2 else getattr(self._fmu, f"set{v.type}")
            self._call(what, setter, vr, [float(x) for x in values])
        elif v.type == "Boolean":
            if not all(isinstance(x, bool) for x in values):
                raise ValueError(f"parameter {v.name} is true or false, got {values[0]!r}")
            self._call(what, self._fmu.setBoolean, vr, values)
        elif v.type == "String":
            if not all(isinstance(x, str) for x in values):
                raise ValueError(f"parameter {v.name} is a string, got {values[0]!r}")
            self._call(what, self._fmu.setString, vr, values)
        else:  # Integer (FMI 2.0), Int8 .. UInt64 (FMI 3.0), or Enumeration
            ints = [self._integer(v, x) for x in values]
            setter = (self._fmu.setInteger if self.fmi_version == 2 else
                      self._fmu.setInt64 if v.type == "Enumeration" else getattr(self._fmu, f"set{v.type}"))
            self._call(what, setter, vr, ints)

    @staticmethod
    def _integer(v, value) -> int:
        if isinstance(value, str) and v.declaredType is not None and getattr(v.declaredType, "items", None):
            items = [item.name for item in v.declaredType.items]
            if value not in items:
                raise ValueError(f"parameter {v.name} is one of {items}, got {value!r}")
            return items.index(value) + 1
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"parameter {v.name} is an integer, got {value!r}")
        return value

    def tunable(self) -> set[str]:
        """The names of the parameters that may change between steps (variability tunable)."""
        return {e.name for e in self.file.of_causality("parameter") if e.variability == "tunable"} | \
            {e.variable for e in self.file.of_causality("parameter") if e.variability == "tunable"}

    def get_parameter(self, name: str):
        """The current value of a Real parameter (an element or a scalar; an array: its values)."""
        e = self.file.elements.get(name)
        v = self.variables[e.variable if e is not None else name]
        size = self.file.size(v.name)
        values = (self._fmu.getReal([v.valueReference]) if self.fmi_version == 2 else
                  self._fmu.getFloat64([v.valueReference], size))
        return values[e.index] if e is not None and (v.dimensions or size > 1) else (values if size > 1 else values[0])

    def set_parameter(self, name: str, value) -> None:
        """Set one parameter between steps (tunable ones only): ValueError naming it otherwise."""
        if name not in self.tunable():
            raise ValueError(f"{self.description.modelName} parameter {name!r} is not tunable (it may change only "
                             f"before the run); tunable: {', '.join(sorted(self.tunable())) or 'none'}")
        self.set_parameters({name: value})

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
        self._layout()

    def input_port(self, elements: Sequence[str]) -> InputPort:
        """An :class:`InputPort` of these input elements (after :meth:`initialize`)."""
        return InputPort(self, elements)

    def input_size(self, name: str) -> int:
        """Number of values of the input array ``name``."""
        return len(self._port(name).positions)

    def _port(self, name: str) -> InputPort:
        port = self._ports.get(name)
        if port is None:
            variables = self._arrays("input")[name]
            elements = [e.name for v in variables for e in self.file.elements.values() if e.variable == v]
            port = self._ports[name] = InputPort(self, elements)
        return port

    def set_input(self, name: str, values) -> None:
        """Set the input array ``name`` (e.g. valve_voltage, V)."""
        self._port(name).set(values)

    def step(self, time: float, step: float) -> None:
        """Advance the plant from ``time`` by ``step`` seconds."""
        before = len(self.messages)
        self._check(before, self._do_step(self._fmu.component, time, step, *self._step_flags),
                    "doStep at t = %.6f s", time)

    def read_outputs(self) -> np.ndarray:
        """Read every Real output into the output buffer (:attr:`output_values`, one value per
        :attr:`output_elements`) and return it; the next call overwrites it."""
        buffer, before = self._outputs, len(self.messages)
        self._check(before, self._get_real(*buffer.args), "reading the outputs")
        return buffer.array

    @property
    def output_values(self) -> np.ndarray:
        return self._outputs.array

    @property
    def output_address(self) -> int:
        """The address of the output buffer (float64, :attr:`output_elements` long)."""
        return self._outputs.address

    def outputs(self) -> dict[str, np.ndarray]:
        """All outputs, one array per output name (a copy)."""
        values = self.read_outputs().copy()
        return {n: values[s] for n, s in self._output_slices.items()}

    def close(self) -> None:
        if self._fmu is not None and self.fatal:  # "the FMU must not be used any more" (FMI): not even freed
            self._fmu = None
        if self._fmu is not None:
            try:
                if self._initialized:
                    self._fmu.terminate()
            except FMICallException:
                pass
            _release_python_state(self._fmu.dll)
            self._fmu.freeInstance()
            self._fmu = None
        shutil.rmtree(self._unzipped, ignore_errors=True)

    def __enter__(self) -> "PlantFMU":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _release_python_state(library) -> None:
    """Reset the Python state an FMU exported by pythonfmu or pythonfmu3 keeps, before its
    instance is freed (in a Python host the state holds no interpreter of its own).  The state
    is a static shared pointer that the library's unload hook resets; the library cannot be
    unloaded (its unique C++ symbols make it permanent), so that hook runs only at process
    exit, after the pointer's destructor has freed the state, and writes into the freed heap:
    a completed run may then abort with "corrupted double-linked list".  Reset here, the
    pointer is empty when the hook runs.  Other FMUs lack the function."""
    release = getattr(library, "finalizePythonInterpreter", None)
    if release is not None:
        release()


def parameter_names(model: str) -> set[str]:
    """Parameter names of an installed plant FMU: scalars, array elements and array names
    (the same in both FMI versions)."""
    names = {e.name for e in FmuFile(plant(model).fmu()).of_causality("parameter")}
    return names | {_array_name(n) for n in names}
