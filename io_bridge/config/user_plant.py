"""The checks of a run on a user's FMU (``plant.fmu``), before anything starts: the file is an
FMU this machine can run, every ``plant.parameters`` name is one it declares, every channel
names an FMU variable of the right causality and type (a Real-only map: FMI Real / Float64),
the reference's signals name sensor channels, and a table signal's CSV reads.  Each problem is
one ``(dotted key, message)``; the channel tables' units and the signals' tables are filled
in, so that the logged config is complete."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from controller_service.settings import did_you_mean
from io_bridge.config.schema import SIGNAL
from io_bridge.fmu_file import FmuFile, PlantFileError

ROLES = {"sensor": ("output",), "actuator": ("input",)}


def fmu_path(cfg: dict, source: str | None) -> Path:
    """``plant.fmu`` resolved against the config file's folder (the working directory for a
    config given as text)."""
    path = Path(cfg["plant"]["fmu"]).expanduser()
    if not path.is_absolute():
        path = (Path(source).resolve().parent if source else Path.cwd()) / path
    return path.resolve()


def check_user_plant(cfg: dict, errors: list, source: str | None) -> None:
    """Every check of the module docstring, into ``errors``; ``cfg`` gets the resolved FMU path
    and the filled-in tables."""
    path = fmu_path(cfg, source)
    cfg["plant"]["fmu"] = str(path)
    parameters = cfg["plant"].get("parameters", {})
    try:
        file = FmuFile(path)
        structural = {n: v for n, v in parameters.items()
                      if n in file.variables and file.variables[n].causality == "structuralParameter"}
        file = file.resized(structural)
    except PlantFileError as exc:
        errors.append(("plant.fmu", str(exc)))
        return
    except (TypeError, ValueError) as exc:  # a structural parameter that is not a size
        errors.append(("plant.parameters", f"a structural parameter is not a whole number ({exc})"))
        return
    known = file.parameter_names()
    for name in parameters:
        if name not in known:
            hint = did_you_mean(name, known)
            errors.append((f"plant.parameters.{name}", f"unknown parameter of {file.model_name}" +
                           (f"; {hint}" if hint else "")))
    io = cfg.get("io", {})
    for role in ("sensor", "actuator"):
        if not io.get(role):
            errors.append((f"io.{role}", f"a run on plant.fmu needs at least one [[io.{role}]] table"))
        for table in io.get(role, []):
            _check_channel(file, role, table, errors)
    measured = [t.get("name") for t in io.get("sensor", [])]
    for table in io.get("sensor", []):
        if table.get("derivative") in measured:
            errors.append((f"io.sensor.{table.get('name')}.derivative",
                           f"{table['derivative']!r} is the name of a sensor channel already"))
    names = set(measured) | {t["derivative"] for t in io.get("sensor", []) if t.get("derivative")}
    period = cfg.get("run", {}).get("period")
    if period:
        _check_cutoffs(io, math.pi / period, errors)
    reference = cfg.get("reference", {})
    if reference.get("kind") == "signals":
        _check_signals(reference, names, errors, path_of=lambda p: _beside(p, source))


def _check_channel(file: FmuFile, role: str, table: dict, errors: list) -> None:
    where = f"io.{role}.{table.get('name', '?')}"
    variable = table.get("variable")
    if variable is None:
        return  # already reported as required
    try:
        element = file.element(variable)
    except LookupError as exc:
        errors.append((f"{where}.variable", str(exc)))
        return
    if element.causality not in ROLES[role]:
        errors.append((f"{where}.variable", f"{variable} is {_a(element.causality)} of {file.model_name}; "
                                            f"{_a(role)} channel takes {_a(' or '.join(ROLES[role]))}"))
    elif not element.real:
        errors.append((f"{where}.variable", f"{variable} is {_a(element.type)} variable; the channel map is Real-only: "
                                            "it takes Real (FMI 3.0: Float64) variables"))
    if not table.get("unit"):
        table["unit"] = element.unit


def _a(word: str) -> str:
    return f"{'an' if word[0] in 'aeiouAEIOU' else 'a'} {word}"


def _check_cutoffs(io: dict, nyquist: float, errors: list) -> None:
    for role in ("sensor", "actuator"):
        for table in io.get(role, []):
            for key in ("cutoff", "derivative_cutoff", "derivative_cutoff_2"):
                w = table.get(key)
                if w is not None and not w < nyquist:
                    errors.append((f"io.{role}.{table.get('name', '?')}.{key}",
                                   f"must be < pi / run.period = {nyquist:g} rad/s, got {w:g}"))


def _beside(path: str, source: str | None) -> Path:
    p = Path(path).expanduser()
    return p if p.is_absolute() else (Path(source).resolve().parent if source else Path.cwd()) / p


def _check_signals(reference: dict, sensors: set, errors: list, path_of) -> None:
    """Each ``[[reference.signal]]``: its keys for its kind, a sensor channel of the map (one
    signal each), a table's CSV read into ``times`` and ``values``."""
    out, seen = [], set()
    for n, raw in enumerate(reference.get("signal", []), start=1):
        where = f"reference.signal[{n}]"
        kind = raw.get("kind")
        signal = {}
        for key, (field, kinds) in SIGNAL.items():
            if key not in raw:
                if kind in kinds and field.required:
                    errors.append((f"{where}.{key}", "required" + (f" for kind = {kind!r}" if key != "kind" else "")))
                elif kind in kinds and not field.required:
                    signal[key] = field.default
                continue
            if kind in SIGNAL["kind"][0].choices and kind not in kinds:
                errors.append((f"{where}.{key}", f"not used by kind = {kind!r}"))
                continue
            value, problems = field.check(raw[key], f"{where}.{key}")
            errors.extend(problems)
            if value is not None:
                signal[key] = value
        for key in raw:
            if key not in SIGNAL:
                hint = did_you_mean(key, SIGNAL)
                errors.append((f"{where}.{key}", "unknown key of a signal" + (f"; {hint}" if hint else "")))
        sensor = signal.get("sensor")
        if sensor is not None and sensor not in sensors:
            hint = did_you_mean(sensor, sensors)
            errors.append((f"{where}.sensor", f"no sensor channel {sensor!r}" + (f"; {hint}" if hint else "")))
        elif sensor in seen:
            errors.append((f"{where}.sensor", f"a second signal for sensor channel {sensor!r}"))
        seen.add(sensor)
        if signal.get("kind") == "table" and "file" in signal:
            try:
                signal["times"], signal["values"] = read_table(path_of(signal["file"]))
                signal["file"] = str(path_of(signal["file"]).resolve())
            except ValueError as exc:
                errors.append((f"{where}.file", str(exc)))
        out.append(signal)
    reference["signal"] = out


def read_table(path: Path) -> tuple[list[float], list[float]]:
    """(times [s], values) of a CSV of ``time, value`` rows (a first line that is not numbers is
    a header); ValueError naming the file and the row at fault."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    times, values = [], []
    for n, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or all(not cell.strip() for cell in row):
            continue
        try:
            t, v = (float(cell) for cell in row[:2])
            if len(row) != 2:
                raise ValueError
        except ValueError:
            if n == 1 and not times:
                continue  # a header
            raise ValueError(f"{path}: row {n} is not 'time, value': {','.join(row)!r}") from None
        if not (math.isfinite(t) and math.isfinite(v)):
            raise ValueError(f"{path}: row {n} is not finite")
        if times and not t > times[-1]:
            raise ValueError(f"{path}: row {n}: times must increase, got {t:g} after {times[-1]:g}")
        times.append(t)
        values.append(v)
    if not times:
        raise ValueError(f"{path}: no rows of 'time, value'")
    return times, values
