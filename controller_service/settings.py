"""One rule set for typed settings: what the run config (io_bridge.config), the I/O settings
(io_bridge.sensors) and the controllers' parameters accept for a bool, string, integer or
number, the message each gives when a value is refused, and the hint for a misspelt name."""

from __future__ import annotations

import difflib
import math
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
