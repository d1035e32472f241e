"""The after-run tools on a user FMU's run, from its log alone: ``hil metrics`` (each referenced
channel's tracking, each actuator's range), ``hil review`` (every channel's plots, no 3D scene),
``hil report``, ``hil compare``, and ``hil campaign`` over the bundled example."""

import json
import shutil
import tempfile

import numpy as np
import pytest
from rrd import Rrd
from testkit import hil

from io_bridge.analysis.metrics import metrics_from_log, window
from io_bridge.campaign import results
from io_bridge.log.rundata import read_run


@pytest.fixture(scope="module")
def motor_log(tmp_path_factory):
    """A 1.5 s lockstep run of the bundled example, dc_motor_pid (the third-party-built DC motor)."""
    folder = tmp_path_factory.mktemp("motor")
    done = hil("run", "dc_motor_pid", "--duration", "1.5", "--log-dir", str(folder), "--quiet")
    assert done.returncode == 0, done.stderr
    return next(folder.glob("dc_motor_pid-*.mcap"))


def test_metrics_are_each_channels_tracking_and_each_actuators_range(motor_log):
    """Over the window of every run (the last 90 %): reference - plant of the tracked channel,
    recomputed here from the log's arrays; the plant input's range."""
    m = metrics_from_log(motor_log)
    data = read_run(motor_log, max_rows=None)
    t0, t1 = window(1.5)
    inside = (data.time >= t0 - 1e-9) & (data.time <= t1 + 1e-9)
    error = (data.reference_of("speed") - data.truth_of("speed"))[inside]
    assert m["speed.rmse"] == pytest.approx(np.sqrt(np.mean(error ** 2)), rel=1e-12)
    assert m["speed.max_error"] == pytest.approx(np.abs(error).max(), rel=1e-12)
    applied = data.truth_of("voltage")[inside]
    assert (m["voltage.min"], m["voltage.max"]) == (applied.min(), applied.max())
    assert "current.rmse" not in m  # no reference, no tracking
    shown = hil("metrics", str(motor_log))
    assert "| speed |" in shown.stdout and "rad/s" in shown.stdout and "| voltage |" in shown.stdout
    assert json.loads(hil("metrics", str(motor_log), "--json").stdout) == m


def test_review_plots_every_channel(motor_log, tmp_path):
    rrd_path = tmp_path / "motor.rrd"
    assert hil("review", str(motor_log), "--rrd", str(rrd_path)).returncode == 0
    rrd = Rrd(rrd_path)
    data = read_run(motor_log, max_rows=None)
    for entity in ("/channels/speed", "/channels/current", "/commands/voltage/applied", "/commands/voltage/command"):
        assert len(rrd.rows[entity]) == data.ticks, entity
    assert rrd.static["/channels/speed"]["SeriesLines:names"] == ["speed reference [rad/s]", "speed sensor [rad/s]",
                                                                  "speed plant [rad/s]"]
    speed = np.array(rrd.column("/channels/speed", "Scalars:scalars"))
    np.testing.assert_allclose(speed[:, 1], data.sensor("speed"))
    assert not any(e.startswith("/world") for e in rrd.entities())  # no 3D scene for a user's FMU
    assert "| speed |" in rrd.text("/run/summary")


def test_report_and_compare(motor_log, tmp_path):
    done = hil("report", str(motor_log), "--out", str(tmp_path / "report"))
    assert done.returncode == 0, done.stderr
    figures = {p.stem for p in (tmp_path / "report").glob("*/*.png")}
    assert figures == {"sensors", "actuators", "timing"}
    assert "| speed |" in (tmp_path / "report" / "report.md").read_text()
    compared = hil("compare", str(motor_log), str(motor_log))
    assert compared.returncode == 0 and compared.stdout.count("| speed |") == 2


def test_a_campaign_over_the_bundled_example(tmp_path):
    """Three armature resistances on a local Ray, one worker: a row each, with every channel
    metric as a column; more resistance, slower speed loop, more tracking error."""
    (tmp_path / "sweep.toml").write_text('name = "motor_r"\nbase = "dc_motor_pid"\nset = ["run.duration=1.0"]\n'
                                         '[grid]\n"plant.parameters.R" = [0.5, 1.0, 2.0]\n')
    ray_dir = tempfile.mkdtemp(prefix="hilray-")
    try:
        done = hil("campaign", str(tmp_path / "sweep.toml"), "--out", str(tmp_path / "out"), "--workers", "1",
                   env={"TMPDIR": str(tmp_path), "RAY_TMPDIR": ray_dir}, timeout=900)
    finally:
        shutil.rmtree(ray_dir, ignore_errors=True)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = results.read(tmp_path / "out")
    assert [r["plant.parameters.R"] for r in rows] == [0.5, 1.0, 2.0] and {r["status"] for r in rows} == {"completed"}
    assert {"speed.rmse", "speed.max_error", "voltage.min", "voltage.max"} <= set(rows[0])
    rmse = [r["speed.rmse"] for r in rows]
    assert rmse[0] < rmse[1] < rmse[2]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "3 runs: 3 completed" in report and "| 2 | 1/1 |" in report, report
