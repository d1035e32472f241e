"""A campaign file and its points.

A campaign is a base run config and a sweep over it; each point of the sweep is one run of
that config with ``--set``-style overrides.  The file (TOML; top-level keys before the first
table)::

    name = "stewart_payload"             # letters, digits, _ . - (the runs are named after it)
    description = "free text"
    base = "stewart_pi_traj1_ideal"      # a bundled config's name, or a path (relative to this file)
    set = ["run.duration=20"]            # overrides common to every run
    repeats = 20                         # io.seed = 0 .. 19, innermost: the replicates of each point

    [grid]                               # lists per dotted key, crossed
    "plant.parameters.payload_mass" = [0, 50, 100]
    base = ["stewart_pi_traj1_ideal", "stewart_ct_traj1_ideal"]   # the base config is a key too

    [zip.masses]                         # lists stepped together: one axis named "masses"
    "plant.parameters.m1" = [0.24, 0.26]
    "plant.parameters.m2" = [0.24, 0.26]
    labels = ["low", "high"]             # optional: the axis' value in the table and plots

    [draw]                               # a random draw over ranges: one axis of `samples` points
    method = "latin-hypercube"           # or "monte-carlo"
    samples = 8
    seed = 1
    ranges = { "controller.parameters.kp" = [300.0, 700.0] }   # floats, uniform in [lo, hi]

The axes are crossed in the order grid keys, zip axes, draw, repeats.  Every point is then
checked with the run's own checks (:func:`io_bridge.run.launch.check`) before anything
starts: a bad key or value is a :class:`~io_bridge.errors.ConfigError` naming the dotted key
and the points it spoils.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

from controller_service.settings import Field, did_you_mean, show
from io_bridge.config.load import config_path
from io_bridge.config.toml import toml_literal
from io_bridge.errors import ConfigError, HilError

REPEAT_KEY = "io.seed"
RESERVED = ("name", "run.log_dir", "run.mode")  # set by the campaign for every run (Point.run_overrides)
METHODS = ("monte-carlo", "latin-hypercube")
FIELDS = {
    "name": Field("str", "campaign name", pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
                  pattern_doc="letters, digits, '_', '.', '-', starting with a letter or digit"),
    "description": Field("str", "free text", ""),
    "base": Field("str", "the base run config: a bundled config's name or a path", None),
    "set": Field("strs", "dotted.key=value overrides common to every run", []),
    "repeats": Field("int", "replicates over io.seed = 0 .. repeats - 1", None, ge=1),
}
DRAW_FIELDS = {
    "method": Field("str", "how to draw", choices=METHODS),
    "samples": Field("int", "how many points", ge=1),
    "seed": Field("int", "seed of the draw", 0, ge=0),
}
TABLES = ("grid", "zip", "draw")


@dataclass(frozen=True)
class Point:
    """One run of a campaign: ``params`` (column -> value) is what the sweep set, ``base``
    the base config as written and ``base_text`` its TOML, ``overrides`` the ``--set``-style
    overrides (common ones first); ``key`` identifies the point in the results table."""

    index: int
    params: dict[str, Any]
    base: str
    base_text: str
    overrides: tuple[str, ...]
    files: tuple[str, ...] = ()  # overrides that name the base config's own files by absolute paths

    @property
    def key(self) -> str:
        """12 hex digits of a hash of the base config's text and the overrides: the same run,
        the same key (``--resume`` skips it)."""
        return hashlib.sha256("\n".join((self.base_text, *self.overrides)).encode()).hexdigest()[:12]

    def describe(self) -> str:
        return ", ".join(f"{k}={show(v)}" for k, v in self.params.items()) or "the base config"

    def run_overrides(self, name: str) -> list[str]:
        """The overrides of this point's run: the base config's files where it is not (its text
        is written elsewhere), its own, then the campaign's: the run's ``name`` and lockstep (the
        task adds ``run.log_dir``)."""
        return [*self.files, *self.overrides, f"name={json.dumps(name)}", 'run.mode="lockstep"']


@dataclass(frozen=True)
class Axis:
    """One swept axis: ``name`` (its column), ``kind`` (grid, zip, draw or repeat), its
    ``steps`` (one dict of column -> value each) and ``keys``, the dotted keys it sets."""

    name: str
    kind: str
    steps: list[dict[str, Any]]
    keys: tuple[str, ...]


@dataclass(frozen=True)
class Campaign:
    name: str
    description: str
    source: Path
    axes: list[Axis]
    points: list[Point]

    @property
    def columns(self) -> list[str]:
        """The parameter columns of the results table, in axis order."""
        return list(dict.fromkeys(c for p in self.points for c in p.params))


def _value_override(key: str, value) -> str:
    return f"{key}={toml_literal(value)}"


def _column_value(value):
    """A swept value as a table cell: numbers, booleans and strings as they are, lists and
    tables as their TOML literal."""
    return value if isinstance(value, (bool, int, float, str)) else toml_literal(value)


def _sweep_key(key: str, where: str, errors: list) -> bool:
    if key in RESERVED:
        errors.append((f"{where}.{key}", "set by the campaign for every run (its name, lockstep, logs in OUT/logs)"))
        return False
    return True


def _grid(raw, errors) -> list[Axis]:
    if not isinstance(raw, dict):
        errors.append(("grid", f"must be a table of dotted.key = [values], got {show(raw)}"))
        return []
    axes = []
    for key, values in raw.items():
        if not isinstance(values, list) or not values:
            errors.append((f"grid.{key}", f"must be a non-empty list of values, got {show(values)}"))
        elif _sweep_key(key, "grid", errors):
            axes.append(Axis(key, "grid", [{key: v} for v in values], (key,)))
    return axes


def _zip(raw, errors) -> list[Axis]:
    if not isinstance(raw, dict) or not all(isinstance(t, dict) for t in raw.values()):
        errors.append(("zip", "must hold tables [zip.NAME] of dotted.key = [values]"))
        return []
    axes = []
    for name, table in raw.items():
        where = f"zip.{name}"
        lists = {k: v for k, v in table.items() if k != "labels"}
        labels = table.get("labels")
        lengths = {len(v) if isinstance(v, list) else -1 for v in lists.values()}
        if not lists or -1 in lengths or 0 in lengths:
            errors.append((where, "must hold dotted.key = [values] lists, each non-empty"))
            continue
        if len(lengths) > 1:
            errors.append((where, "its lists must have one length, got "
                                  + ", ".join(f"{k}: {len(v)}" for k, v in lists.items())))
            continue
        (n,) = lengths
        if labels is not None and (not isinstance(labels, list) or len(labels) != n
                                   or not all(isinstance(x, str) for x in labels)):
            errors.append((f"{where}.labels", f"must be a list of {n} strings, got {show(labels)}"))
            continue
        if not all(_sweep_key(k, where, errors) for k in lists):
            continue
        steps = [{name: labels[i] if labels else i, **{k: v[i] for k, v in lists.items()}} for i in range(n)]
        axes.append(Axis(name, "zip", steps, tuple(lists)))
    return axes


def _check_fields(fields: dict, raw: dict, prefix: str, errors: list) -> dict:
    out = {}
    for name, spec in fields.items():
        if name in raw:
            out[name], problems = spec.check(raw[name], prefix + name)
            errors.extend(problems)
        elif spec.required:
            errors.append((prefix + name, "required"))
        else:
            out[name] = spec.default
    return out


def draw(method: str, samples: int, seed: int, ranges: dict[str, list[float]]) -> list[dict[str, float]]:
    """``samples`` points uniform over the box ``ranges`` (key -> [lo, hi]): independent
    draws (monte-carlo) or a Latin hypercube (one point in each of ``samples`` equal slices of
    every range), both reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    unit = (rng.random((samples, len(ranges))) if method == "monte-carlo"
            else qmc.LatinHypercube(d=len(ranges), rng=rng).random(samples))
    lo = np.array([r[0] for r in ranges.values()])
    hi = np.array([r[1] for r in ranges.values()])
    values = lo + unit * (hi - lo)
    return [dict(zip(ranges, map(float, row))) for row in values]


def _draw(raw, errors) -> list[Axis]:
    if not isinstance(raw, dict):
        errors.append(("draw", f"must be a table, got {show(raw)}"))
        return []
    settings = _check_fields(DRAW_FIELDS, raw, "draw.", errors)
    for name in raw:
        if name not in (*DRAW_FIELDS, "ranges"):
            errors.append((f"draw.{name}", _unknown(name, (*DRAW_FIELDS, "ranges"))))
    ranges = raw.get("ranges")
    if not isinstance(ranges, dict) or not ranges:
        errors.append(("draw.ranges", "required: a table of dotted.key = [lo, hi]"))
        return []
    checked = {}
    for key, pair in ranges.items():
        value, problems = Field("pair", "range").check(pair, f"draw.ranges.{key}")
        errors.extend(problems)
        if not problems and _sweep_key(key, "draw.ranges", errors):
            checked[key] = value
    if len(checked) < len(ranges) or None in settings.values():
        return []
    steps = draw(settings["method"], settings["samples"], settings["seed"], checked)
    return [Axis("draw", "draw", steps, tuple(checked))]


def _unknown(name: str, known) -> str:
    hint = did_you_mean(name, known)
    return f"unknown key; {hint}" if hint else f"unknown key; known: {', '.join(known)}"


def _base_text(name: str, folder: Path) -> tuple[str, tuple[str, ...]]:
    """The TOML of a base config (a path relative to the campaign file, a path, or a bundled
    config's name), and the overrides that give its files relative to its own folder (a user
    FMU's ``plant.fmu``, a table signal's ``file``) as absolute paths."""
    path = folder / name if (folder / name).is_file() else config_path(name)
    text = path.read_text(encoding="utf-8")
    return text, _file_overrides(text, path.resolve().parent)


def _file_overrides(text: str, folder: Path) -> tuple[str, ...]:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return ()  # the run's own check reports it
    out = []
    fmu = raw.get("plant", {}).get("fmu")
    if isinstance(fmu, str) and not Path(fmu).is_absolute():
        out.append(f"plant.fmu={json.dumps(str(folder / fmu))}")
    signals = raw.get("reference", {}).get("signal")
    if isinstance(signals, list) and any(isinstance(s, dict) and isinstance(s.get("file"), str)
                                         and not Path(s["file"]).is_absolute() for s in signals):
        absolute = [{**s, "file": str(folder / s["file"])} if isinstance(s, dict) and isinstance(s.get("file"), str)
                    else s for s in signals]
        out.append(f"reference.signal={toml_literal(absolute)}")
    return tuple(out)


def _points(base, common, axes, folder) -> list[Point]:
    texts: dict[str, str] = {}
    points = []
    for index, steps in enumerate(itertools.product(*(a.steps for a in axes))):
        params = {k: v for step in steps for k, v in step.items()}
        overrides = list(common)
        for axis, step in zip(axes, steps):
            overrides += [_value_override(k, step[k]) for k in axis.keys if k != "base"]
        name = params.get("base", base)
        if name not in texts:
            texts[name] = _base_text(name, folder)
        text, files = texts[name]
        points.append(Point(index, {k: _column_value(v) for k, v in params.items()}, name, text, tuple(overrides),
                            files))
    return points


def load_campaign(path: str | Path) -> Campaign:
    """Read a campaign file and expand its points (not yet checked against the run config:
    :func:`check_points`); a ConfigError naming every bad key of the file."""
    source = Path(path)
    try:
        raw = tomllib.loads(source.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from None
    errors: list[tuple[str, str]] = []
    top = _check_fields(FIELDS, raw, "", errors)
    for name in raw:
        if name not in (*FIELDS, *TABLES):
            errors.append((name, _unknown(name, (*FIELDS, *TABLES))))
    axes = _grid(raw.get("grid", {}), errors) + _zip(raw.get("zip", {}), errors)
    if "draw" in raw:
        axes += _draw(raw["draw"], errors)
    swept = {k for a in axes for k in a.keys}
    if top.get("repeats"):
        if REPEAT_KEY in swept:
            errors.append(("repeats", f"{REPEAT_KEY} is swept already"))
        axes.append(Axis(REPEAT_KEY, "repeat", [{REPEAT_KEY: s} for s in range(top["repeats"])], (REPEAT_KEY,)))
    if "base" not in swept and not top.get("base"):
        errors.append(("base", "required (or sweep it in [grid] or a [zip.NAME])"))
    if errors:
        raise ConfigError(errors)
    try:
        points = _points(top["base"], top["set"], axes, source.parent)
    except HilError as exc:
        raise ConfigError([("base", str(exc))]) from None
    first: dict[str, Point] = {}
    for point in points:
        if point.key in first:
            errors.append(("points", f"{first[point.key].index} and {point.index} are the same run ({point.describe()})"))
        first.setdefault(point.key, point)
    if errors:
        raise ConfigError(errors)
    return Campaign(top["name"], top["description"], source, axes, points)


def check_points(campaign: Campaign, check) -> None:
    """Check every point's run with ``check(config_path, overrides)`` (the run's own checks,
    :func:`io_bridge.run.launch.check`); one ConfigError naming each bad key once, with the
    points it spoils."""
    spoiled: dict[tuple[str, str], list[int]] = {}
    with tempfile.TemporaryDirectory(prefix="hil-campaign-check-") as folder:
        for point in campaign.points:
            base = Path(folder) / f"{point.key}.toml"
            base.write_text(point.base_text, encoding="utf-8")
            try:
                check(base, point.run_overrides(f"{campaign.name}-{point.index}"))
            except ConfigError as exc:
                for key, message in exc.errors:
                    spoiled.setdefault((key, message), []).append(point.index)
            except HilError as exc:
                spoiled.setdefault(("", str(exc)), []).append(point.index)
    if spoiled:
        raise ConfigError([(key, f"{message} ({_which(campaign, indices)})") for (key, message), indices in spoiled.items()])


def _which(campaign: Campaign, indices: list[int]) -> str:
    first = f"point {indices[0]}: {campaign.points[indices[0]].describe()}"
    return first if len(indices) == 1 else f"{len(indices)} points: {', '.join(map(str, indices))}; {first}"
