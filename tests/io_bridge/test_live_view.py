"""Watching a live run (io_bridge.live: frames.py, view.py): real runs, real viewers (rerun's
web viewer and its gRPC relay on 127.0.0.1), real zenoh over loopback with scouting off.

- a viewer joined with the run's operator credentials receives frames while the run runs, and
  the web viewer's gRPC relay serves the recording: a real rerun client (``rerun download``,
  which reads the relay as the browser's viewer does) gets the entities of ``hil review``,
  every 20th tick of the log's values, the blueprint and the run's summary;
- ``hil run --view web``: the log is the very record of the same run without a view, an
  outsider without the run's credentials gets nothing while the viewer gets its frames, and
  the Ctrl-C that ends the web viewer after the run prints one line;
- ``hil view RUN_ID --web`` from another shell: Ctrl-C prints one line and the run goes on;
  ``--spawn`` without a display says so; wrong credentials are refused.

The native viewer (``spawn``) is not run: no display here.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from rrd import Rrd, download
from testkit import CONFIGS, ENV, ROOT, SUPPORT, data_messages, hil_run, running

from io_bridge.analysis.review import review
from io_bridge.errors import HilError
from io_bridge.live import registry
from io_bridge.live.client import connect
from io_bridge.live.frames import EVERY
from io_bridge.live.registry import RunAccess
from io_bridge.live.view import watch
from io_bridge.log.reader import read_run_log
from io_bridge.log.rundata import read_run
from controller_service.protocol.access import Credentials

CONFIG = str(CONFIGS / "stewart_pi_traj1_ideal.toml")


@pytest.fixture(scope="module", autouse=True)
def rerun_analytics_off():
    subprocess.run([str(Path(sys.executable).with_name("rerun")), "analytics", "disable"], check=True,
                   capture_output=True, timeout=60)


def env() -> dict:
    """The processes' environment, with this session's HIL_RUNS_DIR (tests/conftest.py)."""
    return {**ENV, "HIL_RUNS_DIR": os.environ["HIL_RUNS_DIR"]}


class Process:
    """A ``hil`` command in its own process and session, its stdout and stderr read as they come."""

    def __init__(self, *args: str, environment: dict | None = None):
        self.process = subprocess.Popen([sys.executable, "-m", "io_bridge.cli", *args], stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True, env=environment or env(), cwd=ROOT,
                                        start_new_session=True)
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._readers = [threading.Thread(target=self._read, args=(s, lines), daemon=True)
                         for s, lines in ((self.process.stdout, self.stdout), (self.process.stderr, self.stderr))]
        for reader in self._readers:
            reader.start()

    @staticmethod
    def _read(stream, lines: list[str]) -> None:
        for line in stream:
            lines.append(line.rstrip("\n"))

    def wait_for(self, start: str, timeout: float = 120) -> str:
        """The first stdout line that begins with ``start``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            found = [line for line in self.stdout if line.startswith(start)]
            if found:
                return found[0]
            assert self.process.poll() is None or any(line.startswith(start) for line in self.stdout), \
                f"ended without {start!r}:\n" + "\n".join(self.stdout + self.stderr)
            time.sleep(0.05)
        raise AssertionError(f"no {start!r} within {timeout} s:\n" + "\n".join(self.stdout + self.stderr))

    def interrupt(self) -> None:
        self.process.send_signal(signal.SIGINT)

    def finish(self, timeout: float = 120) -> int:
        code = self.process.wait(timeout)
        for reader in self._readers:
            reader.join(10)
        return code


def live_run(timeout: float = 120) -> str:
    """The id of the one run live in this session's HIL_RUNS_DIR, once it is there."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        runs = registry.live_runs()
        if runs:
            return runs[0]
        time.sleep(0.02)
    raise AssertionError(f"no live run within {timeout} s")


def scene_times(rrd: Rrd) -> np.ndarray:
    return rrd.times("/world/top")


# --------------------------------------------------------------------------- the Python API, the gRPC relay

@pytest.mark.whole_machine
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a live relay's download is cut, not closed
def test_a_viewer_receives_frames_while_the_run_runs_and_the_relay_serves_the_recording(tmp_path):
    run = Process("run", CONFIG, "--mode", "realtime", "--duration", "3", "--log-dir", str(tmp_path), "--quiet")
    run_id = live_run()
    access = registry.lookup(run_id)
    with pytest.raises(HilError, match="refused the link"):  # an outsider's guess at the operator's password
        watch(RunAccess(run_id, access.endpoint, Credentials("operator", "guessed"), access.pid, access.log), "web")
    with connect(run_id) as operator, operator.watch("web") as view:  # the Python API's watch
        while view.frames == 0:
            assert not view.done, view.error
            time.sleep(0.01)
        assert running(run.process.pid) and run_id in registry.live_runs()  # frames came while the run ran
        early = view.frames
        status = view.wait(timeout=120)
        assert status is not None and status.status == "completed", view.error
        assert view.frames > early and view.lost < view.frames / 10
        assert run.finish() == 0
        log = next(tmp_path.glob("*.mcap"))

        # the web viewer: its page, and its gRPC relay, which a real rerun client reads
        page = urllib.request.urlopen(view.url, timeout=30)
        assert page.status == 200 and b"<html" in page.read().lower()
        live = Rrd(download(view.grpc_url, tmp_path / "download"))
        reviewed = Rrd(review(log, tmp_path / "review.rrd")[0])
    assert [r.application_id for r in live.recordings] == ["hil_live"] and len(live.blueprints) == 1
    assert live.entities() == reviewed.entities()  # the entities of hil review, every one
    data = read_run(log, max_rows=None)
    ticks = np.round(scene_times(live) / 1e-3).astype(int)
    assert ticks[-1] == 3000 - EVERY and np.all(ticks % EVERY == 0)  # every 20th tick, to the last
    if view.lost == 0:
        np.testing.assert_array_equal(ticks, np.arange(ticks[0], 3000, EVERY))
    np.testing.assert_allclose(np.array(live.column("/pose/p_z", "Scalars:scalars"))[:, 1],
                               data.truth["pose"][ticks, 2] * 1e3, rtol=1e-12)  # the log's values
    np.testing.assert_allclose(live.times("/errors/joint"), data.time[ticks], atol=1e-9)
    summary = live.text("/run/summary")
    assert "**Status**: completed: 3000 ticks" in summary and "## Metrics" in summary and "Live view" in summary
    assert ["status COMPLETED: 3000 ticks"] in live.column("/events", "TextLog:text")
    with pytest.raises(OSError):  # closed, the web viewer is gone
        urllib.request.urlopen(view.url, timeout=5)


# --------------------------------------------------------------------------- hil run --view web

def test_a_watched_run_logs_the_same_record_and_an_outsider_sees_nothing(tmp_path):
    """Lockstep 2 s runs: one alone, one with ``--view web`` and a hostile process on the host
    (tests/support/outsider.py: sessions without credentials and with guessed ones, subscribed
    to everything under hil/)."""
    _, _, alone = hil_run("stewart_pi_traj1_ideal", tmp_path / "alone", duration=2)
    watched = Process("run", CONFIG, "--duration", "2", "--log-dir", str(tmp_path / "watched"), "--quiet",
                      "--view", "web")
    report = tmp_path / "outsider.json"
    outsider = subprocess.Popen([sys.executable, str(SUPPORT / "outsider.py"), str(watched.process.pid), str(report)],
                                env=env(), cwd=ROOT)
    try:
        done = watched.wait_for("view of ")
        watched.wait_for("the web viewer stays up at http://127.0.0.1:")
        outsider.wait(timeout=60)
        watched.interrupt()  # Ctrl-C: the web viewer goes, with one line
        assert watched.finish() == 0, "\n".join(watched.stdout + watched.stderr)
    finally:
        for process in (outsider, watched.process):
            if running(process.pid):
                process.kill()
    assert watched.stderr == [f"hil view: the web viewer of {watched.stdout[0].split(': ')[1]} is closed"]
    assert "completed: 2000 ticks" in done and int(done.split("; ")[-1].split()[0]) >= 2000 // EVERY
    got = json.loads(report.read_text())
    assert got["client_sessions_refused"] == 2 and got["transports_seen"] == 0
    assert got["received"] == 0, got["received_keys"]  # no frame, no status: nothing
    viewed = next((tmp_path / "watched").glob("*.mcap"))
    a, b = data_messages(alone), data_messages(viewed)
    assert len(b["/truth"]) == 2000
    for channel in ("/sensors", "/command", "/truth", "/events"):
        assert a.get(channel) == b.get(channel), f"{channel} differs from the run without the view"
    logs = [read_run_log(log) for log in (alone, viewed)]
    counts = [{t: len(m) for t, m in log.topics.items() if t != "/status"} for log in logs]
    assert counts[0] == counts[1]  # every topic, /timing, /tf and /scene too
    states = [[s.state for s in log.topics["/status"] if s.state != s.STARTING] for log in logs]
    assert states[0] == states[1]  # and /status but its STARTING, repeated until the controller says hello


# --------------------------------------------------------------------------- hil view from another shell

@pytest.mark.whole_machine
def test_hil_view_ctrl_c_prints_one_line_and_the_run_goes_on(tmp_path):
    run = Process("run", CONFIG, "--mode", "realtime", "--duration", "60", "--log-dir", str(tmp_path), "--quiet")
    try:
        run_id = live_run()
        no_display = {k: v for k, v in env().items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")}
        spawn = subprocess.run([sys.executable, "-m", "io_bridge.cli", "view", run_id, "--spawn"], capture_output=True,
                               text=True, env=no_display, cwd=ROOT, timeout=120)
        assert spawn.returncode == 2 and spawn.stdout == ""
        assert spawn.stderr.startswith("hil view: no display here") and spawn.stderr.count("\n") == 1
        view = Process("view", run_id, "--web")
        line = view.wait_for("watching ")
        assert line.startswith(f"watching {run_id} in the web viewer: http://127.0.0.1:")
        time.sleep(0.5)
        view.interrupt()
        assert view.finish(timeout=60) == 0
        assert view.stdout == [line]
        assert view.stderr == [f"hil view: stopped watching {run_id} (the run goes on)"]
        assert run.process.poll() is None and run_id in registry.live_runs()
    finally:
        run.interrupt()
        run.finish()
    assert "run aborted: interrupted (Ctrl-C, SIGINT)" in run.stdout


def test_a_ctrl_c_during_the_report_ends_the_web_viewer_too(tmp_path):
    """SIGINT as the report of a watched run begins (the run still takes signals as a flag
    there): the run stays completed, and the web viewer, which would otherwise stay up for a
    Ctrl-C that already came, ends at once with its one line."""
    cmd = [sys.executable, str(SUPPORT / "interrupt_run.py"), "io_bridge.run.launch._report", "1", "INT",
           "run", "stewart_pi_traj1_ideal", "--duration", "1", "--log-dir", str(tmp_path), "--quiet", "--view", "web"]
    with open(tmp_path / "stdout", "w") as out, open(tmp_path / "stderr", "w") as err:
        code = subprocess.run(cmd, stdout=out, stderr=err, timeout=120, env=env(), cwd=ROOT).returncode
    stderr = (tmp_path / "stderr").read_text()
    assert code == 0, stderr
    viewer_lines = [line for line in stderr.splitlines() if line.startswith("hil view:")]
    assert len(viewer_lines) == 1 and "Traceback" not in stderr, stderr  # closed, or stopped before its summary
    (log,) = tmp_path.glob("*.mcap")
    assert read_run_log(log).status == "completed"
