"""The table ``hil test`` and ``hil check`` print: config, check, value, bound, verdict."""

from __future__ import annotations

import math


def _value(v) -> str:
    if v is None:
        return "n/a"
    return "inf" if math.isinf(v) else f"{v:.4g}"


def rows(name: str, verdicts) -> list[str]:
    return [f"| {name} | {v.check.name} | {_value(v.value)} | {v.check.describe_bound()} | "
            f"{'pass' if v.passed else 'FAIL'} |" for v in verdicts]


def table(results) -> str:
    """Markdown: one row per check of every config (a config that could not run: one row saying why)."""
    lines = ["| config | check | value | bound | verdict |", "|---|---|---|---|---|"]
    for r in results:
        if r.error is not None:
            lines.append(f"| {r.name} | the run | n/a | | ERROR: {r.error.splitlines()[0]} |")
        lines += rows(r.name, r.verdicts)
    return "\n".join(lines)
