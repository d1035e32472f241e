"""Run review: `hil review` (rerun .rrd), `hil report` (PNG + report.md), the MCAP in rerun's
own loader, and truncated logs.  Real logs from real 2 s runs (one Stewart, one arm), made
once per module.

Every test that starts the `rerun` binary first runs `rerun analytics disable` (the
`rerun_cli` fixture).  `--spawn` (a viewer) is not tested: no screen here.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from rrd import Rrd
from testkit import CONFIGS

from io_bridge import cli
from io_bridge.analysis.metrics import format_arm_row, format_stewart_row, metrics_from_log
from io_bridge.log.reader import read_run_log
from io_bridge.log.rundata import read_run
from io_bridge.run.launch import run

CONFIG_OF = {"stewart": "stewart_pi_traj1_ideal.toml", "arm": "arm_pd_step.toml"}
SERIES = {
    "stewart": ["/pose/p_x", "/pose/p_y", "/pose/p_z", "/pose/alpha", "/pose/beta", "/pose/gamma",
                *[f"/legs/leg_{i}" for i in range(1, 7)], "/errors/translation", "/errors/rotation",
                "/errors/joint", "/valves/voltage", "/hydraulics/p1", "/hydraulics/p2", "/hydraulics/force",
                "/timing/controller_compute", "/timing/latency", "/timing/fmu_step"],
    "arm": ["/angles/theta_1", "/angles/theta_2", "/velocities/omega_1", "/velocities/omega_2", "/errors/joint",
            "/torque", "/timing/controller_compute", "/timing/latency", "/timing/fmu_step"],
}
SCENE = {"stewart": ["/world/top", "/world/desired", "/world/legs"], "arm": ["/world/arm", "/world/reference"]}
STATIC = {"stewart": ["/world/base/plate", "/world/base/joints", "/world/top/plate", "/world/desired/ghost",
                      "/run/summary"],
          "arm": ["/world/base", "/run/summary"]}
FIGURES = {"stewart": ["pose", "legs", "task_errors", "joint_errors", "valves", "forces", "pressures", "timing"],
           "arm": ["angles", "velocities", "errors", "torques", "timing"]}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """kind -> MCAP log of a real 2 s lockstep run."""
    out = {}
    for kind, config in CONFIG_OF.items():
        folder = tmp_path_factory.mktemp(f"log_{kind}")
        result = run(CONFIGS / config, ["run.duration=2.0", f"run.log_dir={json.dumps(str(folder))}"], quiet=True,
                     out=None)
        assert result.ok, result.reason
        (out[kind],) = folder.glob("*.mcap")
    return out


@pytest.fixture(scope="module")
def rerun_cli():
    """The rerun binary, with its usage analytics switched off first."""
    exe = Path(sys.executable).with_name("rerun")
    assert exe.exists(), f"no rerun binary next to {sys.executable}"
    subprocess.run([str(exe), "analytics", "disable"], check=True, capture_output=True, timeout=60)
    return exe


def review(log: Path, out: Path) -> Rrd:
    assert cli.main(["review", str(log), "--rrd", str(out)]) == 0
    assert out.exists()
    return Rrd(out)


# --------------------------------------------------------------------------- hil review

@pytest.mark.parametrize("kind", ["stewart", "arm"])
def test_review_rrd_loads_back_with_one_row_per_tick(logs, tmp_path, kind, rerun_cli):
    data = read_run(logs[kind])
    n = len(data.time)
    assert n == 2000
    rrd = review(logs[kind], tmp_path / "run.rrd")
    assert [r.application_id for r in rrd.recordings] == ["hil_review"]
    assert len(rrd.blueprints) == 1  # the default layout travels with the file
    missing = set(SERIES[kind] + SCENE[kind] + STATIC[kind] + ["/events"]) - rrd.entities()
    assert not missing, f"missing entities {missing}; have {sorted(rrd.entities())}"
    for entity in SERIES[kind]:
        assert len(rrd.rows[entity]) == n, entity  # one row per logged tick
        assert "SeriesLines:names" in rrd.static[entity]
    np.testing.assert_allclose(rrd.times("/errors/joint"), data.time, atol=1e-9)  # timeline = simulated time
    every = 20  # 3D at 50 Hz
    for entity in SCENE[kind]:
        assert len(rrd.rows[entity]) == math.ceil(n / every), entity
        np.testing.assert_allclose(rrd.times(entity), data.time[::every], atol=1e-9)

    # the values are the log's, in the units the series names say
    if kind == "stewart":
        errors = np.array(rrd.column("/errors/joint", "Scalars:scalars"))
        np.testing.assert_allclose(errors, (data.reference["leg"] - data.truth["leg_length"]) * 1e3, rtol=1e-12)
        pz = np.array(rrd.column("/pose/p_z", "Scalars:scalars"))
        np.testing.assert_allclose(pz[:, 1], data.truth["pose"][:, 2] * 1e3, rtol=1e-12)
        assert rrd.static["/pose/p_z"]["SeriesLines:names"] == ["p_z desired [mm]", "p_z actual [mm]"]
        translation = np.array(rrd.column("/world/top", "Transform3D:translation"))
        np.testing.assert_allclose(translation[:, 0], data.truth["pose"][::every, :3], rtol=1e-6)
        strips = rrd.column("/world/legs", "LineStrips3D:strips")
        assert all(len(s) == 6 for s in strips)  # six legs per frame
        legs = np.array(strips[-1])  # base joint -> top joint: its length is the leg length
        np.testing.assert_allclose(np.linalg.norm(legs[:, 1] - legs[:, 0], axis=1),
                                   data.truth["leg_length"][(n - 1) // every * every], rtol=1e-6)
    else:
        theta = np.array(rrd.column("/angles/theta_2", "Scalars:scalars"))
        np.testing.assert_allclose(theta, np.stack([data.reference["theta"][:, 1], data.truth["theta"][:, 1]], 1))
        links = rrd.column("/world/arm", "LineStrips3D:strips")
        assert all(len(s) == 1 and len(s[0]) == 3 for s in links)  # base, elbow, tip
        np.testing.assert_allclose(np.array([s[0][2][:2] for s in links]), data.truth["tip"][::every], atol=1e-6)

    summary = rrd.text("/run/summary")
    label = logs[kind].stem
    row = (format_stewart_row if kind == "stewart" else format_arm_row)(label, metrics_from_log(logs[kind]))
    assert row in summary and "**Status**: completed" in summary and "INCOMPLETE" not in summary
    events = rrd.column("/events", "TextLog:text")
    assert ["status COMPLETED: 2000 ticks"] in events
    # and rerun itself accepts the file
    done = subprocess.run([str(rerun_cli), "rrd", "verify", str(tmp_path / "run.rrd")], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


# --------------------------------------------------------------------------- hil report

def test_report_of_a_stewart_and_an_arm_run(logs, tmp_path):
    out = tmp_path / "report"
    assert cli.main(["report", str(logs["stewart"]), str(logs["arm"]), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    saved = json.loads((out / "metrics.json").read_text())
    for kind, log in logs.items():
        expected = metrics_from_log(log)
        assert saved[log.stem] == expected  # exactly what `hil metrics` computes
        row = (format_stewart_row if kind == "stewart" else format_arm_row)(log.stem, expected)
        assert md.count(row) == 2  # the combined table and the run's own section
        assert f"## {log.stem}\n\n**Status**: completed: 2000 ticks" in md
        for name in FIGURES[kind]:
            png = out / log.stem / f"{name}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000, png
            assert f"]({log.stem}/{name}.png)" in md
        # the run's config, as TOML that reads back to the logged config
        section = md.split(f"## {log.stem}")[1]
        toml_text = re.search(r"```toml\n(.*?)\n```", section, re.S).group(1)
        assert tomllib.loads(toml_text) == read_run(log, max_rows=0).config
    assert "## All runs" in md and "INCOMPLETE" not in md


# --------------------------------------------------------------------------- rerun's own MCAP loader

def test_mcap_opens_in_rerun_own_loader(logs, tmp_path, rerun_cli):
    """`rerun mcap convert` (no project code): /tf arrives as a native Transform3D, our
    protobuf topics arrive decoded as struct columns."""
    for kind, log in logs.items():
        out = tmp_path / f"{kind}.rrd"
        done = subprocess.run([str(rerun_cli), "mcap", "convert", str(log), "-o", str(out)], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stdout + done.stderr
        rrd = Rrd(out)
        data = read_run(log)
        schema = "StewartTruth" if kind == "stewart" else "ArmTruth"
        truth = [row[0] for row in rrd.column("/truth", f"hil.v1.{schema}:message")]
        assert len(truth) == 2000 and isinstance(truth[0], dict)  # decoded, not opaque bytes
        field = "pose" if kind == "stewart" else "theta"
        np.testing.assert_allclose([m[field] for m in truth], data.truth[field])
        sensors = [c for c in rrd.rows["/sensors"][0] if c.startswith("hil.v1.")]
        assert sensors == [f"hil.v1.{'Stewart' if kind == 'stewart' else 'Arm'}Sensors:message"]
        assert f"hil.v1.{'Stewart' if kind == 'stewart' else 'Arm'}Command:message" in rrd.rows["/command"][0]
        if kind == "stewart":
            rows = rrd.rows["/tf"]
            assert len(rows) == 100  # 50 Hz
            assert rows[0]["Transform3D:parent_frame"] == ["base"] and rows[0]["Transform3D:child_frame"] == ["top"]
            translation = np.array([r["Transform3D:translation"][0] for r in rows])
            np.testing.assert_allclose(translation, data.truth["pose"][::20, :3], rtol=1e-6)
            assert all(len(r["Transform3D:quaternion"][0]) == 4 for r in rows)


# --------------------------------------------------------------------------- truncated logs

def test_truncated_log_reviews_and_reports_marked_incomplete(logs, tmp_path):
    """A killed run: the Stewart log cut at 60 % of its bytes (and at 90 %, past its first
    chunk, so that partial data goes through too)."""
    data = logs["stewart"].read_bytes()
    ticks = {}
    for fraction in (0.6, 0.9):
        cut = tmp_path / f"cut{int(fraction * 100)}.mcap"
        cut.write_bytes(data[:int(len(data) * fraction)])
        run_data = read_run(cut)
        assert not run_data.info.complete
        n = ticks[fraction] = len(run_data.time)

        rrd = review(cut, tmp_path / f"{cut.stem}.rrd")
        summary = rrd.text("/run/summary")
        assert "**INCOMPLETE LOG" in summary and f"({n} whole ticks)" in summary
        assert any("INCOMPLETE LOG" in t[0] for t in rrd.column("/events", "TextLog:text"))
        levels = rrd.column("/events", "TextLog:level")
        assert ["ERROR"] in levels
        for entity in SERIES["stewart"][:6]:
            assert len(rrd.rows.get(entity, [])) == n

        out = tmp_path / f"report{cut.stem}"
        assert cli.main(["report", str(cut), "--out", str(out)]) == 0
        md = (out / "report.md").read_text()
        assert "**INCOMPLETE LOG: it ends at" in md
        saved = json.loads((out / "metrics.json").read_text())
        label = cut.stem
        if n:
            expected = metrics_from_log(cut)
            assert saved[label] == expected and format_stewart_row(label, expected) in md
            assert f"({n} whole ticks)" in md and "of the logged part only" in md
            assert (out / cut.stem / "pose.png").exists()
        else:
            assert saved[label] is None and "No metrics: the log holds no complete tick." in md
            assert "none: the log holds no complete tick" in md
    assert ticks[0.9] > 0, f"the 90 % cut holds no whole chunk: {ticks}"


def test_review_shows_the_controllers_estimates_beside_the_truth(tmp_path, rerun_cli):
    """A CT run that sends every estimate there is (leg observer, adaptive payload and friction,
    MicroLabBox I/O, 1 s): one series per estimate, with the values of the logged commands and,
    per leg, the plant's true value of the same tick beside it."""
    result = run(CONFIGS / "stewart_ct_observer_adaptive_traj1_microlabbox_200kg.toml",
                 ["run.duration=1.0", 'controller.parameters.friction_compensation="adaptive"',
                  f"run.log_dir={json.dumps(str(tmp_path))}"], quiet=True, out=None)
    assert result.ok, result.reason
    (log,) = tmp_path.glob("*.mcap")
    data = read_run(log)
    commands = [c for c in read_run_log(log, topics=["/command"]).topics["/command"] if c.HasField("estimates")]
    assert len(commands) == len(data.estimates["time"]) > 900  # the commands that carried estimates
    rrd = review(log, tmp_path / "run.rrd")
    seq = [c.seq for c in commands]
    np.testing.assert_allclose(rrd.times("/estimates/payload_mass"), np.array(seq) * 1e-3, atol=1e-9)
    np.testing.assert_array_equal(np.array(rrd.column("/estimates/payload_mass", "Scalars:scalars"))[:, 0],
                                  [c.estimates.payload_mass for c in commands])
    np.testing.assert_array_equal(rrd.column("/estimates/friction_levels", "Scalars:scalars"),
                                  [list(c.estimates.friction_levels) for c in commands])
    velocity = np.array(rrd.column("/estimates/leg_velocity/leg_3", "Scalars:scalars"))
    np.testing.assert_allclose(velocity[:, 0], [c.estimates.leg_velocity[2] * 1e3 for c in commands], rtol=1e-12)
    np.testing.assert_allclose(velocity[:, 1], data.truth["leg_velocity"][seq, 2] * 1e3, rtol=1e-12)
    assert rrd.static["/estimates/leg_velocity/leg_3"]["SeriesLines:names"] == ["v3 estimated [mm/s]",
                                                                                 "v3 true [mm/s]"]
    for name in ("leg_length", "p1", "p2"):
        assert all(f"/estimates/{name}/leg_{i}" in rrd.entities() for i in range(1, 7)), name
