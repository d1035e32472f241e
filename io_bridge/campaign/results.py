"""The campaign's results: one table, one row per run, as ``results.parquet`` and
``results.csv`` in the campaign's folder.

Columns: ``index`` (the point's place in the campaign) and ``point`` (its key, see
:class:`~io_bridge.campaign.spec.Point`), the swept parameters, ``status`` (completed |
aborted | failed) and ``reason``, every metric of ``hil metrics --json`` (empty when the run
left no log), for each ``[[check]]`` of the run's config ``check.NAME.value`` (the measured
value; empty: not measured), ``check.NAME.bound`` and ``check.NAME.passed``, ``wall_time_s`` (the run, s), ``started_at`` (s since the epoch), ``node`` (the
host that ran it), ``cpus`` (the cores its processes had, as ``0`` or ``0-1``: see
:mod:`io_bridge.campaign.cores`) and ``log`` (the log's path relative to the folder).  Rows are in point
order; both files are rewritten after every run (write then rename), so a campaign that
stops keeps every row it had.
"""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from io_bridge.campaign.cores import cpulist

PARQUET = "results.parquet"
CSV = "results.csv"
LEAD = ("index", "point")
STATUS = ("status", "reason")
TAIL = ("wall_time_s", "started_at", "node", "cpus", "log")


def make_row(point, outcome, log: str | None) -> dict:
    """The row of ``point`` (a campaign Point) run with ``outcome`` (an execute.Outcome)."""
    return {"index": point.index, "point": point.key, **point.params, "status": outcome.status,
            "reason": outcome.reason, **outcome.metrics, **outcome.checks, "wall_time_s": outcome.wall_time_s,
            "started_at": outcome.started_at, "node": outcome.node,
            "cpus": None if outcome.cpus is None else cpulist(outcome.cpus), "log": log}


CHECK = "check."  # how the columns of the checks begin


def metric_columns(rows: list[dict], params: list[str]) -> list[str]:
    """The metric columns of ``rows``, in first-seen order."""
    fixed = {*LEAD, *params, *STATUS, *TAIL}
    return list(dict.fromkeys(c for r in rows for c in r if c not in fixed and not c.startswith(CHECK)))


def check_names(rows: list[dict]) -> list[str]:
    """The names of the checks of ``rows``, in first-seen order."""
    return list(dict.fromkeys(c[len(CHECK):-len(".passed")] for r in rows for c in r
                              if c.startswith(CHECK) and c.endswith(".passed")))


def _array(values: list) -> pa.Array:
    """One column; values of mixed kinds (e.g. a swept key given as 1 and "a") as text."""
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else str(v) for v in values])


def write(folder: Path, rows: list[dict], params: list[str]) -> None:
    """``results.parquet`` and ``results.csv`` of ``rows`` (sorted by index)."""
    rows = sorted(rows, key=lambda r: r["index"])
    checks = [f"{CHECK}{name}.{part}" for name in check_names(rows) for part in ("value", "bound", "passed")]
    columns = [*LEAD, *params, *STATUS, *metric_columns(rows, params), *checks, *TAIL]
    table = pa.table({c: _array([r.get(c) for r in rows]) for c in columns})
    for name, writer in ((PARQUET, pq.write_table), (CSV, pa_csv.write_csv)):
        partial = folder / f".{name}.partial"
        writer(table, partial)
        os.replace(partial, folder / name)


def read(folder: Path) -> list[dict]:
    """The rows of ``folder/results.parquet`` ([] if there is none)."""
    path = Path(folder) / PARQUET
    return pq.read_table(path).to_pylist() if path.is_file() else []
