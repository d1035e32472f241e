"""Reading and checking a run configuration: :func:`load_config` reads the TOML file,
applies ``--set`` overrides, validates everything against the schema before any process
starts and returns a fully defaulted :class:`RunConfig`.  Every problem is reported as
``dotted.key: message`` in one :class:`~io_bridge.errors.ConfigError` (all problems at once).

The ``[io]`` table takes ``preset``, ``seed`` and any per-element setting of the chosen
plant's MicroLabBox I/O settings (``controller_service.microlabbox.settings``); the resolved
settings (preset plus overrides) are part of the validated config, so the logged config is
complete.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Callable

from controller_service.protocol import session
from controller_service.settings import did_you_mean, show
from controller_service.trajectories import REFERENCES
from hil_configs import bundled
from io_bridge.config.checks import check_errors
from io_bridge.config.faults import fault_errors
from io_bridge.config.schedule import PREFIXES, schedule_errors
from io_bridge.config.plant import channel_map_of, plant_kind, referenced_channels, tunable_parameters
from io_bridge.config.schema import ENDPOINT, SCHEMA, Table
from io_bridge.config.toml import parse_value
from io_bridge.config.user_plant import check_user_plant
from io_bridge.errors import ConfigError, HilError
from controller_service.microlabbox import settings as io_settings
from plant_fmu import PLANTS, plant


def _unknown(key: str, name: str, known: Iterable[str]) -> str:
    known = list(known)
    hint = did_you_mean(name, known) or (f"known: {', '.join(known)}" if known else "")
    return f"unknown key; {hint}" if hint else "unknown key"


def _get(root: dict, dotted: str):
    cur: Any = root
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def _validate_table(table: Table, raw: Any, prefix: str, root: dict, errors: list, out: dict) -> None:
    """Validate ``raw`` against ``table`` into ``out`` (already linked into ``root``, so
    later keys can look up earlier ones)."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        errors.append((prefix, f"must be a table, got {show(raw)}"))
        raw = {}
    dot = f"{prefix}." if prefix else ""
    for name, spec in table.fields.items():
        key = dot + name
        present = name in raw
        if isinstance(spec, Table):
            out[name] = {}
            _validate_table(spec, raw.get(name), key, root, errors, out[name])
            continue
        if spec.when is not None:
            cond_key, allowed = spec.when
            cond = _get(root, cond_key)
            if cond not in allowed:
                if present:
                    errors.append((key, f"not used when {cond_key} = {show(cond)}"))
                continue
        if present:
            v, problems = spec.check(raw[name], key)
            errors.extend(problems)
            if v is not None:
                out[name] = v
        elif spec.required:
            errors.append((key, "required"))
        else:
            d = spec.default(root) if callable(spec.default) else copy.deepcopy(spec.default)
            if d is not None:
                out[name] = d
    extra = {k: v for k, v in raw.items() if k not in table.fields}
    if table.extra == "io":
        _validate_io(extra, out, prefix, root, errors)
    else:
        for name in extra:
            errors.append((dot + name, _unknown(dot + name, name, table.fields)))


def _validate_io(extra: dict, out: dict, prefix: str, root: dict, errors: list) -> None:
    model = _get(root, "plant.model")
    if model is None and _get(root, "plant.fmu") is not None:
        _validate_channels(extra, out, prefix, errors)
        return
    if model not in PLANTS:
        return  # plant.model already reported; the I/O keys depend on it
    kind = PLANTS[model].kind
    settings, errs = io_settings.setting_errors(kind, {"preset": out.get("preset", "microlabbox"), **extra})
    for k, msg in errs:
        if k == "preset":
            continue  # already checked as a field
        if msg.startswith("unknown"):
            msg = _unknown(k, k, ["preset", "seed", *io_settings.SETTINGS[kind]])
        errors.append((f"{prefix}.{k}", msg))
    out.update(settings)


def _validate_channels(extra: dict, out: dict, prefix: str, errors: list) -> None:
    """A user FMU's ``[io]``: its channel tables resolved with the preset's defaults; no other keys."""
    for role in ("sensor", "actuator"):
        out[role], errs = io_settings.channel_errors(role, out.get(role, []), out.get("preset", "microlabbox"))
        errors.extend((f"{prefix}.{k}", m) for k, m in errs)
    for name in extra:
        errors.append((f"{prefix}.{name}", _unknown(name, name, ["preset", "seed", "sensor", "actuator"]) +
                       " (a user FMU's I/O is its [[io.sensor]] and [[io.actuator]] channels)"))


def _check_plant(cfg: dict, errors: list) -> None:
    plant = cfg.get("plant", {})
    if "model" in plant and "fmu" in plant:
        errors.append(("plant.fmu", "give plant.model (a built-in plant) or plant.fmu (your FMU), not both"))
    elif "model" not in plant and "fmu" not in plant:
        errors.append(("plant.model", "required (a built-in plant), or give plant.fmu (your FMU)"))


def _cross_checks(cfg: dict, errors: list, known_parameters, source: str | None) -> None:
    _check_plant(cfg, errors)
    if "fmu" in cfg.get("plant", {}) and "model" not in cfg["plant"]:
        check_user_plant(cfg, errors, source)
    model = _get(cfg, "plant.model")
    kind = _get(cfg, "reference.kind")
    plant_kind = PLANTS[model].kind if model in PLANTS else "channels" if "fmu" in cfg.get("plant", {}) else None
    if plant_kind and kind in REFERENCES and REFERENCES[kind] != plant_kind:
        needed = "plant.fmu (a user's FMU)" if REFERENCES[kind] == "channels" else \
            f"plant.model = {plant(REFERENCES[kind]).model!r}"
        errors.append(("reference.kind", f"{kind!r} needs {needed}, got " +
                       (f"{model!r}" if model else "plant.fmu")))
    run = cfg.get("run", {})
    period, duration = run.get("period"), run.get("duration")
    if period is not None and duration is not None and duration < period:
        errors.append(("run.duration", f"must be >= run.period ({period:g}), got {duration:g}"))
    if period is not None and run.get("watchdog_timeout") is not None and run["watchdog_timeout"] < period:
        errors.append(("run.watchdog_timeout", f"must be >= run.period ({period:g}), got {run['watchdog_timeout']:g}"))
    ref = cfg.get("reference", {})
    if duration is not None and ref.get("step_time") is not None and ref["step_time"] >= duration:
        errors.append(("reference.step_time", f"must be < run.duration ({duration:g}), got {ref['step_time']:g}"))
    if duration is not None and ref.get("move_time") is not None and ref["move_time"] > duration:
        errors.append(("reference.move_time", f"must be <= run.duration ({duration:g}), got {ref['move_time']:g}"))
    zenoh = cfg.get("zenoh", {})
    endpoints = [("zenoh.listen", zenoh.get("listen"))] + [("zenoh.connect", e) for e in zenoh.get("connect") or []]
    for key, endpoint in endpoints:
        if isinstance(endpoint, str) and re.match(ENDPOINT, endpoint):  # the transport's own rule, before any socket
            try:
                session.check_endpoint(endpoint, any_port=key == "zenoh.listen")
            except session.TransportConfigError as exc:
                errors.append((key, str(exc)))
    if model in PLANTS and period is not None and "io" in cfg:
        io = cfg["io"]
        if all(k in io for k in io_settings.SETTINGS[PLANTS[model].kind]):
            nyq = math.pi / period
            for k, w in io_settings.active_cutoffs(model, io).items():
                if not w < nyq:
                    errors.append((f"io.{k}", f"must be < pi / run.period = {nyq:g} rad/s, got {w:g}"))
    _check_faults_and_checks(cfg, errors)
    if known_parameters is not None and model in PLANTS:
        known = known_parameters(model) if callable(known_parameters) else known_parameters
        known = set(known)
        for name in _get(cfg, "plant.parameters") or {}:
            if name not in known:
                hint = did_you_mean(name, known)
                errors.append((f"plant.parameters.{name}", f"unknown parameter of {model}" + (f"; {hint}" if hint else "")))


def _check_faults_and_checks(cfg: dict, errors: list) -> None:
    """``[[fault]]`` and ``[[check]]`` against the run's channel map (when the plant and its I/O
    are good), and their tables normalised in the config."""
    try:
        channels = channel_map_of(cfg)
        tunable = tunable_parameters(cfg)
    except (KeyError, ValueError, TypeError, LookupError, HilError):  # the plant or its I/O is reported already
        channels = tunable = None
    kind = plant_kind(cfg) if channels is not None else None
    faults, problems = fault_errors(cfg.get("fault", []), channels, tunable)
    errors.extend(problems)
    if not problems:
        cfg["fault"] = [{k: v for k, v in f.__dict__.items() if v is not None} for f in faults]
    references = referenced_channels(cfg, channels) if channels is not None else set()
    checks, problems = check_errors(cfg.get("check", []), channels, kind, references)
    errors.extend(problems)
    if not problems:
        cfg["check"] = [{k: v for k, v in c.__dict__.items() if v is not None} for c in checks]
    entries, problems = schedule_errors(cfg.get("schedule", []), cfg.get("run", {}).get("duration"))
    errors.extend(problems)
    for entry in entries:
        for key, _ in entry.settings:
            name = key.removeprefix("plant.parameters.")
            if not key.startswith(PREFIXES):
                errors.append((f"{entry.where}.set.{key}", "not a setting that may change while the run runs: "
                                                           "controller.parameters.*, plant.parameters.* and io.* are"))
            elif name != key and tunable is not None and name not in tunable:
                hint = did_you_mean(name, tunable)
                errors.append((f"{entry.where}.set.{key}", "no tunable FMU parameter "
                               + (f"{name!r}; {hint}" if hint else f"{name!r}; tunable: {', '.join(sorted(tunable))}")))
    for n, table in enumerate(cfg.get("fault", []), start=1):
        duration = cfg.get("run", {}).get("duration")
        if duration is not None and table.get("start", 0.0) >= duration:
            errors.append((f"fault[{n}].start", f"must be < run.duration ({duration:g}), got {table['start']:g}"))


class Section(Mapping):
    """Read-only view of a config table with attribute access (``cfg.run.duration``)."""

    def __init__(self, data: dict):
        object.__setattr__(self, "_data", data)

    def __getattr__(self, name):
        try:
            v = self._data[name]
        except KeyError:
            raise AttributeError(name) from None
        return Section(v) if isinstance(v, dict) else copy.deepcopy(v) if isinstance(v, list) else v

    def __setattr__(self, name, value):
        raise AttributeError("config sections are read-only")

    def __getitem__(self, name):
        return self.__getattr__(name) if name in self._data else self._data[name]

    def __iter__(self):
        return iter(self._data)

    def __len__(self):
        return len(self._data)

    def to_dict(self) -> dict:
        return copy.deepcopy(self._data)

    def __repr__(self):
        return f"{type(self).__name__}({self._data!r})"


class RunConfig(Section):
    """A validated, fully defaulted run configuration (attribute access, :meth:`to_dict`)."""

    def __init__(self, data: dict, source: str | None = None, overrides: tuple[str, ...] = ()):
        super().__init__(data)
        object.__setattr__(self, "source", source)
        object.__setattr__(self, "overrides", tuple(overrides))

    @property
    def plant_kind(self) -> str:
        """``"stewart"``, ``"arm"`` or ``"channels"`` (a user's FMU)."""
        return plant_kind(self._data)

    def io_settings(self) -> dict:
        """Full I/O settings for :func:`controller_service.microlabbox.chain.make_io` (``io`` without ``seed``)."""
        return {k: copy.deepcopy(v) for k, v in self._data["io"].items() if k != "seed"}


#: a part of a dotted key, as TOML writes it: bare, or quoted (a table named with spaces)
_KEY_PART = r"""[A-Za-z0-9_-]+|"[^"\\]*"|'[^']*'"""
_OVERRIDE = re.compile(rf"\s*((?:{_KEY_PART})(?:\s*\.\s*(?:{_KEY_PART}))*)\s*=(.*)", re.S)


def _key_parts(key: str) -> list[str]:
    """The parts of a dotted key (``check."leg 1 tracks".bound``: check, leg 1 tracks, bound)."""
    return [part.strip("\"'") for part in re.findall(_KEY_PART, key)]


def apply_overrides(raw: Mapping, overrides: Iterable[str]) -> dict:
    """A copy of ``raw`` with each ``dotted.key=value`` set (value parsed by
    :func:`parse_value`); missing tables are created.  A part after an array of tables names
    one of its tables by its ``name`` (``io.sensor.speed.cutoff=50``), a table without one by
    its ``actuator`` (a pid loop: ``controller.parameters.loop.voltage.kp=2``); a part is
    quoted as in TOML where a name has spaces (``check."leg 1 tracks".bound=0.02``)."""
    out = copy.deepcopy(dict(raw))
    errors = []
    for item in overrides:
        match = _OVERRIDE.fullmatch(str(item))
        if match is None:
            key = str(item).partition("=")[0].strip()
            errors.append((key or str(item), f"override must look like dotted.key=value, got {item!r}"))
            continue
        parts, text = _key_parts(match[1]), match[2]
        key = ".".join(parts)
        if not text.strip():
            errors.append((key, "override has an empty value"))
            continue
        cur = out
        for i, part in enumerate(parts[:-1]):
            if isinstance(cur, list):  # an array of tables: the one with this name
                nxt = next((t for t in cur if isinstance(t, dict) and t.get("name", t.get("actuator")) == part), None)
                if nxt is None:
                    errors.append((".".join(parts[: i + 1]), f"no [[{'.'.join(parts[:i])}]] table named {part!r}"))
                    break
            else:
                nxt = cur.setdefault(part, {})
            if not isinstance(nxt, (dict, list)) or (isinstance(nxt, list) and i == len(parts) - 2):
                errors.append((".".join(parts[: i + 1]), f"is not a table, cannot set {key}"))
                break
            cur = nxt
        else:
            cur[parts[-1]] = parse_value(text)
    if errors:
        raise ConfigError(errors)
    return out


KnownParameters = Callable[[str], Iterable[str]] | Iterable[str] | None


def validate_config(raw: Mapping, known_parameters: KnownParameters = None, *, source: str | None = None,
                    overrides: Iterable[str] = ()) -> RunConfig:
    """Validate a raw (parsed TOML) config.  ``known_parameters``: the FMU's parameter names,
    as a collection or a callable ``model -> names`` (e.g. read from modelDescription.xml)."""
    errors: list[tuple[str, str]] = []
    root: dict = {}
    _validate_table(SCHEMA, dict(raw), "", root, errors, root)
    _cross_checks(root, errors, known_parameters, source)
    if errors:
        raise ConfigError(errors)
    return RunConfig(root, source=source, overrides=tuple(overrides))


def loads_config(text: str, overrides: Iterable[str] = (), known_parameters: KnownParameters = None,
                 source: str | None = None) -> RunConfig:
    """Like :func:`load_config` from a TOML string."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{source or '<string>'}: invalid TOML: {e}") from None
    overrides = tuple(overrides)
    return validate_config(apply_overrides(raw, overrides), known_parameters, source=source, overrides=overrides)


def file_or_bundled(name: str | Path, lookup) -> Path:
    """``name`` if it is a file, else ``lookup(name)`` (a bundled file of that name); a
    ConfigError naming both when it is neither."""
    path = Path(name)
    if path.is_file():
        return path
    try:
        return lookup(str(name))
    except LookupError as exc:
        raise ConfigError(f"{name}: no such file; {exc}") from None


def config_path(config: str | Path) -> Path:
    """The file of ``hil run CONFIG``: a path, or the bundled config of that name
    (``stewart_pi_traj1_ideal``)."""
    return file_or_bundled(config, bundled)


def load_config(path, overrides: Iterable[str] = (), known_parameters: KnownParameters = None) -> RunConfig:
    """Read, override (``["run.duration=5", ...]``) and validate a TOML run configuration."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{p}: cannot read: {e.strerror or e}") from None
    return loads_config(text, overrides, known_parameters, source=str(p))
