"""``hil test CONFIG|DIR ... [--junit FILE] [--out DIR]``: each config run (lockstep unless it
says realtime) with its log in DIR, its checks evaluated on the log, one table printed, the
JUnit XML written; exit 0 only if every check of every config passed."""

from __future__ import annotations

import datetime as dt
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from hil_configs import DIRECTORY
from io_bridge.analysis.metrics import run_with_metrics
from io_bridge.analysis.verdicts import Verdict, verdicts
from io_bridge.config.checks import check_errors
from io_bridge.config.load import config_path
from io_bridge.config.plant import referenced_channels
from io_bridge.errors import ConfigError, HilError
from io_bridge.hiltest.junit import write_junit
from io_bridge.hiltest.table import table
from io_bridge.log.rundata import RunData


@dataclass
class ConfigResult:
    """One config of a test: its run's status and log, its checks' verdicts, or why it did not run."""

    name: str
    config: Path
    status: str = "not run"
    log: Path | None = None
    wall_time: float = 0.0  # s
    verdicts: list[Verdict] = field(default_factory=list)
    error: str | None = None  # the config could not run or be checked

    @property
    def passed(self) -> bool:
        return self.error is None and bool(self.verdicts) and all(v.passed for v in self.verdicts)


def configs_of(targets) -> list[Path]:
    """The configs of ``targets``: files, folders (every ``*.toml`` in them, sorted), a bundled
    config's name, or a bundled folder's (``tests``: the bundled test suite)."""
    out = []
    for target in targets:
        path = Path(target)
        if not path.exists() and (DIRECTORY / target).is_dir():
            path = DIRECTORY / target
        if path.is_dir():
            found = sorted(p for p in path.glob("*.toml"))
            if not found:
                raise ConfigError(f"{path}: a folder with no *.toml config")
            out.extend(found)
        else:
            out.append(config_path(target))
    return out


def check_log(log: Path, checks=None) -> list[Verdict]:
    """The verdicts of ``checks`` (``[[check]]`` tables; default: the logged config's) on the log."""
    return check_run(run_with_metrics(log, max_rows=None), checks)


def check_run(run: RunData, checks=None) -> list[Verdict]:
    """The verdicts of ``checks`` (default: the run's config's) on a run read with its metrics
    (``run_with_metrics(log, max_rows=None)``); ConfigError when a check is bad or there is none."""
    tables = run.config.get("check", []) if checks is None else checks
    parsed, errors = check_errors(tables, run.channels, run.kind, referenced_channels(run.config, run.channels))
    if errors:
        raise ConfigError(errors)
    if not parsed:
        raise ConfigError("no [[check]] to evaluate: the config has none (give --checks FILE)")
    return verdicts(run, parsed)


def test_config(path: Path, out: Path) -> ConfigResult:
    """Run one config into ``out`` and check its log."""
    from io_bridge.run.launch import run

    result = ConfigResult(path.stem, path)
    began = time.perf_counter()
    try:
        done = run(path, [f"run.log_dir={json.dumps(str(out))}"], quiet=True, out=None)
        result.status, result.log = done.status, done.log
        result.verdicts = check_log(done.log)
    except HilError as exc:
        result.error = str(exc)
    result.wall_time = time.perf_counter() - began
    return result


def run_tests(targets, junit: str | None = None, out: str | None = None, say=print) -> int:
    """``hil test``: every config of ``targets``; 0 if every check passed, else 1."""
    paths = configs_of(targets)
    folder = Path(out) if out else Path("logs") / f"test-{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%SZ}"
    folder.mkdir(parents=True, exist_ok=True)
    results = []
    for path in paths:
        say(f"{path.stem}: running")
        results.append(test_config(path, folder))
    say(table(results))
    if junit:
        say(f"junit: {write_junit(junit, results)}")
    passed = sum(r.passed for r in results)
    checks = [v for r in results for v in r.verdicts]
    say(f"{passed} of {len(results)} configs passed, {sum(v.passed for v in checks)} of {len(checks)} checks; "
        f"logs in {folder}")
    return 0 if passed == len(results) else 1
