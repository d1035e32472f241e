"""One rule set for typed settings: the declarative :class:`Field` that the run config, the
MicroLabBox I/O settings and the controllers' parameters are checked with, the message each
gives when a value is refused, and the hint for a misspelt name."""

from __future__ import annotations

import copy
import difflib
import math
import re
from dataclasses import dataclass
from typing import Any, Iterable


def is_number(v) -> bool:
    """An int or float, not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def did_you_mean(name: str, known: Iterable[str]) -> str | None:
    """"did you mean 'x'?" for the known name closest to a misspelt ``name``, or None."""
    close = difflib.get_close_matches(name, sorted(known), n=1)
    return f"did you mean '{close[0]}'?" if close else None


def show(v) -> str:
    """A value as it reads in TOML: strings quoted, booleans lower-case."""
    return repr(v) if isinstance(v, str) else str(v).lower() if isinstance(v, bool) else str(v)


def check_value(kind: str, value: Any, *, choices: tuple = (), gt: float | None = None, ge: float | None = None,
                le: float | None = None) -> tuple[Any, str | None]:
    """(normalised value, None) or (None, why it is refused) for ``kind`` bool, str (one of
    ``choices`` if given), int or float (finite, with the bounds given)."""
    if kind == "bool":
        return (value, None) if isinstance(value, bool) else (None, f"must be true or false, got {show(value)}")
    if kind == "str":
        if not isinstance(value, str):
            return None, f"must be a string, got {show(value)}"
        if choices and value not in choices:
            return None, f"must be one of {', '.join(map(repr, choices))}, got {value!r}"
        return value, None
    if kind == "int" and (isinstance(value, bool) or not isinstance(value, int)):
        return None, f"must be an integer, got {show(value)}"
    if not is_number(value):
        return None, f"must be a number, got {show(value)}"
    v = value if kind == "int" else float(value)
    if not math.isfinite(v):
        return None, f"must be finite, got {show(value)}"
    if gt is not None and not v > gt:
        return None, f"must be > {gt:g}, got {show(value)}"
    if ge is not None and not v >= ge:
        return None, f"must be >= {ge:g}, got {show(value)}"
    if le is not None and not v <= le:
        return None, f"must be <= {le:g}, got {show(value)}"
    return v, None


class _Required:
    def __repr__(self):
        return "REQUIRED"


REQUIRED = _Required()


@dataclass(frozen=True)
class Field:
    """One typed setting: its kind, what it means, its default and the rules a value must pass.

    kind: ``bool``; ``str`` (one of ``choices`` if given, matching ``pattern`` if given);
    ``int`` and ``float`` (finite, within ``gt`` / ``ge`` / ``le``); ``floats`` (a list of
    finite numbers, ``length`` of them if given); ``pair`` ([lo, hi] finite numbers, hi > lo);
    ``strs`` (a list of strings, each matching ``pattern`` if given); ``params`` (a table of
    name -> finite number, bool, string or list of numbers); ``table`` (any table); ``tables``
    (an array of tables, ``[[key]]``, each checked by its owner).
    ``default``: a value, :data:`REQUIRED`, or a callable of the partly validated root config
    returning the default.  ``when = (dotted key, allowed values)``: the field only exists
    when that (earlier) key has one of these values.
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

    def check(self, value: Any, key: str) -> tuple[Any, list[tuple[str, str]]]:
        """(normalised value or None, problems as ``(dotted key, why)``) of ``value`` at ``key``;
        a ``params`` table keeps its good entries and names each bad one by its own key."""
        k = self.kind
        if k in ("str", "bool", "int", "float"):
            v, why = check_value(k, value, choices=self.choices, gt=self.gt, ge=self.ge, le=self.le)
            if why is None and k == "str" and self.pattern and not re.match(self.pattern, v):
                why = f"invalid value {v!r}" + (f", expected {self.pattern_doc}" if self.pattern_doc else "")
            return (v, []) if why is None else (None, [(key, why)])
        if k in ("floats", "pair"):
            if not isinstance(value, (list, tuple)) or not all(is_number(x) for x in value):
                return None, [(key, f"must be a list of numbers, got {show(value)}")]
            length = 2 if k == "pair" else self.length
            if length is not None and len(value) != length:
                return None, [(key, f"must have {length} elements, got {len(value)}")]
            if not all(math.isfinite(x) for x in value):
                return None, [(key, f"must be finite, got {show(value)}")]
            if k == "pair" and not value[1] > value[0]:
                return None, [(key, f"needs hi > lo, got {show(list(value))}")]
            return [float(x) for x in value], []
        if k == "strs":
            if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
                return None, [(key, f"must be a list of strings, got {show(value)}")]
            bad = [x for x in value if self.pattern and not re.match(self.pattern, x)]
            if bad:
                return None, [(key, f"invalid value {bad[0]!r}" + (f", expected {self.pattern_doc}"
                                                                    if self.pattern_doc else ""))]
            return list(value), []
        if k == "tables":
            if not isinstance(value, list) or not all(isinstance(x, dict) for x in value):
                return None, [(key, f"must be an array of tables ([[{key}]]), got {show(value)}")]
            return copy.deepcopy(value), []
        if not isinstance(value, dict):
            return None, [(key, f"must be a table, got {show(value)}")]
        if k == "table":
            return copy.deepcopy(value), []
        return _params(value, key)


def _params(table: dict, key: str) -> tuple[dict, list[tuple[str, str]]]:
    out, problems = {}, []
    for name, v in table.items():
        ok = isinstance(v, (bool, str)) or (is_number(v) and math.isfinite(v)) or (
            isinstance(v, list) and v and all(is_number(x) and math.isfinite(x) for x in v))
        if ok:
            out[name] = list(v) if isinstance(v, list) else v
        elif is_number(v) or (isinstance(v, list) and v and all(is_number(x) for x in v)):
            problems.append((f"{key}.{name}", f"must be finite, got {v}"))
        else:
            problems.append((f"{key}.{name}", f"must be a number, bool, string or list of numbers, got {show(v)}"))
    return out, problems
