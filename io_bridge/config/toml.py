"""The run configuration as TOML text: value literals (``--set``), whole tables (the logged
config in reviews and reports) and partial configs (``--overlay`` files)."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from io_bridge.errors import ConfigError


def parse_value(text: str) -> Any:
    """A ``--set`` value as a TOML literal (5 -> int, 5.0 -> float, true -> bool, "x" -> str,
    [1, 2] -> list, {a = 1} -> table); anything that is not a TOML literal (a bare word) is
    taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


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
