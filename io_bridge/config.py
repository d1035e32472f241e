"""Run configuration of ``hil run CONFIG [--set dotted.key=value ...]``.

A run is described by one TOML file (``hil_configs/README.md`` documents every key).  The
schema below is declarative: each key is a :class:`Field` (kind, default or required,
allowed values, bounds, unit, one-line doc) inside nested tables; :func:`load_config`
reads the file, applies ``--set`` overrides, validates everything before any process
starts and returns a fully defaulted :class:`RunConfig`.  Every problem is reported as
``dotted.key: message`` in one :class:`ConfigError` (all problems at once).

The ``[io]`` table takes ``preset``, ``seed`` and any per-element setting of
:data:`io_bridge.sensors.SETTINGS` for the chosen plant; the resolved settings (preset
plus overrides) are part of the validated config, so the logged config is complete.
"""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from controller_service.trajectories import REFERENCES
from plant_fmu import PLANTS, plant

from controller_service.protocol import session
from controller_service.settings import check_value, did_you_mean, is_number, show

from . import sensors

__all__ = [
    "ConfigError",
    "Field",
    "Table",
    "REQUIRED",
    "SCHEMA",
    "RunConfig",
    "apply_overrides",
    "parse_value",
    "validate_config",
    "load_config",
    "loads_config",
    "iter_fields",
    "schema_markdown",
]



class ConfigError(ValueError):
    """Invalid configuration.  ``errors`` is a list of ``(dotted_key, message)``; the
    message of the exception is one ``dotted.key: message`` line per problem."""

    def __init__(self, errors: list[tuple[str, str]] | str):
        if isinstance(errors, str):
            errors = [("", errors)]
        self.errors = list(errors)
        super().__init__("\n".join(f"{k}: {m}" if k else m for k, m in self.errors))

    @property
    def key(self) -> str:
        """Dotted key of the first problem."""
        return self.errors[0][0] if self.errors else ""


class _Required:
    def __repr__(self):
        return "REQUIRED"


REQUIRED = _Required()


@dataclass(frozen=True)
class Field:
    """One configuration key.

    kind: ``str``, ``int``, ``float``, ``bool``, ``floats`` (list of numbers), ``strs``
    (list of strings), ``params`` (free-form table of name -> number, bool, string or list
    of numbers), ``table`` (free-form table, any TOML values).
    ``default``: a value, :data:`REQUIRED`, or a callable of the partly validated root
    config returning the default.  ``when = (dotted key, allowed values)``: the field only
    exists when that (earlier) key has one of these values.
    """

    kind: str
    doc: str
    default: Any = REQUIRED
    choices: tuple = ()
    gt: float | None = None
    ge: float | None = None
    le: float | None = None
    length: int | None = None
    pattern: str | None = None
    pattern_doc: str = ""  # what the pattern means, for the error message
    unit: str = ""
    when: tuple[str, tuple] | None = None
    default_doc: str | None = None  # how to show a callable default in the docs

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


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
_ENDPOINT = r"^[a-z][a-z0-9-]*/\S+$"


def _default_reference(root: dict) -> str | None:
    """The first reference of the plant's kind (``REFERENCES``), or None for an unknown plant."""
    model = root.get("plant", {}).get("model")
    kind = PLANTS[model].kind if model in PLANTS else None
    return next((ref for ref, of in REFERENCES.items() if of == kind), None)


_ARM_REFS = ("arm_step", "arm_quintic")

SCHEMA = Table({
    "name": Field("str", "run name, used in the log file name LOG_DIR/NAME-UTCTIME.mcap "
                         "(letters, digits, _ . -)", pattern=_NAME,
                 pattern_doc="letters, digits, '_', '.', '-', starting with a letter or digit"),
    "description": Field("str", "free text, stored in the log", ""),
    "plant": Table({
        "model": Field("str", "plant FMU", choices=tuple(PLANTS)),
        "parameters": Field("params", "FMU parameter overrides, name = number | bool | enumeration item "
                                      "| list of numbers; names are checked against the FMU's "
                                      "modelDescription, values by the FMU at initialisation", {}),
    }, "the plant FMU"),
    "io": Table({
        "preset": Field("str", "I/O preset: 'ideal' (no noise, quantization or filters: the seeds' "
                               "simulations) or 'microlabbox' (the seed's experiments)", "microlabbox",
                        choices=("ideal", "microlabbox")),
        "seed": Field("int", "seed of every noise sample and sensor offset", 0, ge=0),
    }, "the MicroLabBox stand-in; any key of the plant's I/O settings (below) overrides the preset",
        extra="io"),
    "reference": Table({
        "kind": Field("str", "reference: stewart_sine (Stewart, SPEC 2.5), arm_step, arm_quintic or "
                              "arm_excitation (arm; the last is the identification trajectory A-101, A-102)",
                      _default_reference, choices=tuple(REFERENCES),
                      default_doc="stewart_sine for StewartHydraulic, arm_step for PlanarArm2DOF"),
        "trajectory": Field("str", "which sine table of SPEC 2.5", "trajectory1",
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
        "theta_max": Field("float", "theta_max of the excitation A-101, A-102 (the seed does not give it): "
                                    "each joint swings over +-0.95 theta_max", math.pi / 2, gt=0, le=math.pi,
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
        "start_timeout": Field("float", "wait this long for the controller to come up", 30.0, gt=0, unit="s"),
        "log_dir": Field("str", "directory of the MCAP logs (relative to the working directory)", "logs"),
    }, "clock and run"),
    "zenoh": Table({
        "listen": Field("str", "endpoint the bridge listens on; port 0 = a free port", "tcp/127.0.0.1:0",
                        pattern=_ENDPOINT, pattern_doc="protocol/address, e.g. tcp/127.0.0.1:7447"),
        "connect": Field("strs", "endpoints to connect to (routers, remote controllers)", []),
    }, "transport; defaults are loopback only, multicast scouting is always off"),
})


# --------------------------------------------------------------------------- helpers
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


def _check_field(f: Field, value: Any, key: str, errors: list) -> Any:
    """Normalised value, or None after appending an error."""

    def bad(msg):
        errors.append((key, msg))
        return None

    k = f.kind
    if k in ("str", "bool", "int", "float"):
        v, why = check_value(k, value, choices=f.choices, gt=f.gt, ge=f.ge, le=f.le)
        if why is not None:
            return bad(why)
        if k == "str" and f.pattern and not re.match(f.pattern, v):
            return bad(f"invalid value {v!r}" + (f", expected {f.pattern_doc}" if f.pattern_doc else ""))
        return v
    if k == "floats":
        if not isinstance(value, list) or not all(is_number(x) for x in value):
            return bad(f"must be a list of numbers, got {show(value)}")
        if f.length is not None and len(value) != f.length:
            return bad(f"must have {f.length} elements, got {len(value)}")
        if not all(math.isfinite(x) for x in value):
            return bad(f"must be finite, got {show(value)}")
        return [float(x) for x in value]
    if k == "strs":
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            return bad(f"must be a list of strings, got {show(value)}")
        if key.startswith("zenoh."):
            for x in value:
                if not re.match(_ENDPOINT, x):
                    return bad(f"invalid endpoint {x!r} (expected protocol/address, e.g. tcp/127.0.0.1:7447)")
        return list(value)
    if k == "params":
        if not isinstance(value, dict):
            return bad(f"must be a table, got {show(value)}")
        out = {}
        for name, v in value.items():
            sub = f"{key}.{name}"
            if isinstance(v, bool) or isinstance(v, str):
                out[name] = v
            elif is_number(v):
                if not math.isfinite(v):
                    errors.append((sub, f"must be finite, got {v}"))
                    continue
                out[name] = v
            elif isinstance(v, list) and v and all(is_number(x) for x in v):
                if not all(math.isfinite(x) for x in v):
                    errors.append((sub, f"must be finite, got {v}"))
                    continue
                out[name] = list(v)
            else:
                errors.append((sub, f"must be a number, bool, string or list of numbers, got {show(v)}"))
        return out
    if k == "table":
        if not isinstance(value, dict):
            return bad(f"must be a table, got {show(value)}")
        return copy.deepcopy(value)
    raise AssertionError(f"bad schema kind {k}")  # pragma: no cover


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
            v = _check_field(spec, raw[name], key, errors)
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
    if model not in PLANTS:
        return  # plant.model already reported; the I/O keys depend on it
    kind = PLANTS[model].kind
    settings, errs = sensors.setting_errors(kind, {"preset": out.get("preset", "microlabbox"), **extra})
    for k, msg in errs:
        if k == "preset":
            continue  # already checked as a field
        if msg.startswith("unknown"):
            msg = _unknown(k, k, ["preset", "seed", *sensors.SETTINGS[kind]])
        errors.append((f"{prefix}.{k}", msg))
    out.update(settings)


def _cross_checks(cfg: dict, errors: list, known_parameters) -> None:
    model = _get(cfg, "plant.model")
    kind = _get(cfg, "reference.kind")
    if model in PLANTS and kind in REFERENCES and REFERENCES[kind] != PLANTS[model].kind:
        needed = plant(REFERENCES[kind]).model
        errors.append(("reference.kind", f"{kind!r} needs plant.model = {needed!r}, got {model!r}"))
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
        if isinstance(endpoint, str) and re.match(_ENDPOINT, endpoint):  # the transport's own rule, before any socket
            try:
                session.check_endpoint(endpoint, any_port=key == "zenoh.listen")
            except session.TransportConfigError as exc:
                errors.append((key, str(exc)))
    if model in PLANTS and period is not None and "io" in cfg:
        io = cfg["io"]
        if all(k in io for k in sensors.SETTINGS[PLANTS[model].kind]):
            nyq = math.pi / period
            for k, w in sensors.active_cutoffs(model, io).items():
                if not w < nyq:
                    errors.append((f"io.{k}", f"must be < pi / run.period = {nyq:g} rad/s, got {w:g}"))
    if known_parameters is not None and model in PLANTS:
        known = known_parameters(model) if callable(known_parameters) else known_parameters
        known = set(known)
        for name in _get(cfg, "plant.parameters") or {}:
            if name not in known:
                hint = did_you_mean(name, known)
                errors.append((f"plant.parameters.{name}", f"unknown parameter of {model}" + (f"; {hint}" if hint else "")))


# --------------------------------------------------------------------------- the result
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
        """``"stewart"`` or ``"arm"``."""
        return PLANTS[self._data["plant"]["model"]].kind

    def io_settings(self) -> dict:
        """Full I/O settings for :func:`io_bridge.sensors.make_io` (``io`` without ``seed``)."""
        return {k: copy.deepcopy(v) for k, v in self._data["io"].items() if k != "seed"}


# --------------------------------------------------------------------------- entry points
def parse_value(text: str) -> Any:
    """A ``--set`` value as a TOML literal (5 -> int, 5.0 -> float, true -> bool, "x" -> str,
    [1, 2] -> list, {a = 1} -> table); anything that is not a TOML literal (a bare word) is
    taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


_KEY_PART = re.compile(r"^[A-Za-z0-9_-]+$")


def apply_overrides(raw: Mapping, overrides: Iterable[str]) -> dict:
    """A copy of ``raw`` with each ``dotted.key=value`` set (value parsed by
    :func:`parse_value`); missing tables are created."""
    out = copy.deepcopy(dict(raw))
    errors = []
    for item in overrides:
        key, sep, text = str(item).partition("=")
        key = key.strip()
        parts = key.split(".")
        if not sep or not key or not all(_KEY_PART.match(p) for p in parts):
            errors.append((key or str(item), f"override must look like dotted.key=value, got {item!r}"))
            continue
        if not text.strip():
            errors.append((key, "override has an empty value"))
            continue
        cur = out
        for i, part in enumerate(parts[:-1]):
            nxt = cur.setdefault(part, {})
            if not isinstance(nxt, dict):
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
    _cross_checks(root, errors, known_parameters)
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


def overlay_overrides(path) -> list[str]:
    """The ``dotted.key=value`` overrides that set every value of the TOML file at ``path``
    (a partial config, e.g. the parameter file of ``hil identify stewart --write-parameters``);
    ``hil run --overlay FILE`` applies them before any ``--set``."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"{p}: cannot read the overlay: {e}") from None

    def leaves(table: dict, prefix: str):
        for key, value in table.items():
            if isinstance(value, dict):
                yield from leaves(value, f"{prefix}{key}.")
            else:
                yield f"{prefix}{key}={toml_literal(value)}"

    return list(leaves(doc, ""))


def load_config(path, overrides: Iterable[str] = (), known_parameters: KnownParameters = None) -> RunConfig:
    """Read, override (``["run.duration=5", ...]``) and validate a TOML run configuration."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{p}: cannot read: {e.strerror or e}") from None
    return loads_config(text, overrides, known_parameters, source=str(p))


# --------------------------------------------------------------------------- docs
def iter_fields(table: Table = SCHEMA, prefix: str = ""):
    """(dotted key, Field) for every fixed key of the schema, in order."""
    for name, spec in table.fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if isinstance(spec, Table):
            yield from iter_fields(spec, key)
        else:
            yield key, spec


def _toml_key(key: str) -> str:
    return key if key and all(c.isalnum() or c in "_-" for c in key) else json.dumps(key)


def toml_literal(v, exact: bool = True) -> str:
    """A value as a TOML literal; floats in full (``repr``), or short (``%g``) for the docs."""
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        t = repr(float(v)) if exact else f"{v:g}"  # float(): numpy scalars too
        return t if any(c in t for c in ".einf") else t + ".0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_literal(x, exact) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_literal(x, exact)}" for k, x in v.items()) + "}"
    return json.dumps("" if v is None else str(v))


def to_toml(data: Mapping[str, Any], _prefix: str = "") -> str:
    """A nested dict as TOML: a ``[table]`` per nested dict (its header left out when it holds
    only tables), values as exact literals (:func:`toml_literal`)."""
    scalars = [f"{_toml_key(k)} = {toml_literal(v)}" for k, v in data.items() if not isinstance(v, dict)]
    tables = [(k, v) for k, v in data.items() if isinstance(v, dict)]
    parts = []
    if _prefix and (scalars or not tables):
        parts.append("\n".join([f"[{_prefix}]"] + scalars))
    elif scalars:
        parts.append("\n".join(scalars))
    for k, v in tables:
        parts.append(to_toml(v, f"{_prefix}.{_toml_key(k)}" if _prefix else _toml_key(k)))
    return "\n\n".join(parts)


def overlay_toml(comments: Iterable[str], tables: Mapping[str, Any]) -> str:
    """A partial run config for ``hil run CONFIG --overlay FILE``: ``comments`` as ``#`` lines,
    then the nested ``tables`` (e.g. ``{"controller": {"parameters": {...}}}``) as TOML."""
    return "".join(f"# {c}\n" for c in comments) + "\n" + to_toml(tables) + "\n"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _doc_default(f: Field) -> str:
    if f.required:
        return "**required**"
    if f.default_doc:
        return f.default_doc
    return f"`{toml_literal(f.default, exact=False)}`"


def _doc_allowed(f: Field) -> str:
    parts = []
    if f.choices:
        parts.append(" \\| ".join(f'`"{c}"`' for c in f.choices))
    if f.kind == "floats" and f.length:
        parts.append(f"{f.length} numbers")
    for op, lim in (("> ", f.gt), (">= ", f.ge), ("<= ", f.le)):
        if lim is not None:
            parts.append(f"{op}{lim:g}")
    if f.when:
        parts.append(f"only for {f.when[0]} = " + " \\| ".join(f.when[1]))
    if not parts:
        parts.append({"str": "string", "strs": "list of strings", "params": "table", "table": "table",
                      "int": "integer", "float": "number", "bool": "bool"}.get(f.kind, f.kind))
    return ", ".join(parts)


def schema_markdown() -> str:
    """Markdown tables of every key (run schema and both plants' I/O settings)."""
    lines = ["| key | default | allowed | unit | meaning |", "|---|---|---|---|---|"]
    for key, f in iter_fields():
        lines.append(f"| `{key}` | {_doc_default(f)} | {_doc_allowed(f)} | {f.unit} | {_cell(f.doc)} |")
    for title, kind in ((p.model, p.kind) for p in PLANTS.values()):
        lines += ["", f"### `[io]` settings for {title}", "",
                  "| key | ideal | microlabbox | unit | meaning |", "|---|---|---|---|---|"]
        for key, st in sensors.SETTINGS[kind].items():
            vals = [f"`{toml_literal(sensors.PRESETS[kind][preset][key], exact=False)}`" for preset in ("ideal", "microlabbox")]
            lines.append(f"| `io.{key}` | {vals[0]} | {vals[1]} | {st.unit} | {_cell(st.doc)} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # python -m io_bridge.config: print the key tables (for hil_configs/README.md)
    print(schema_markdown(), end="")
