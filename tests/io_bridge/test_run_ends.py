"""The ends of a run that are not a signal (tests/io_bridge/test_fault_injection.py has those):
a disk that fills mid-run, a log folder that cannot hold a log, a duration no disk can hold.
Each is one clear line, nothing is lost, and the log reads up to its last complete record."""

import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from testkit import ENV, ROOT, hil, log_path

from io_bridge.log.reader import read_run_log


def test_a_disk_that_fills_mid_run_stops_safe_with_one_line(tmp_path):
    """The log file may not grow past 400 kB (RLIMIT_FSIZE: the disk is full for it), about
    0.4 s into a 2 s run: inside the metric window (from 0.2 s)."""
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))

    done = subprocess.run([sys.executable, "-m", "io_bridge.cli", "run", "stewart_pi_traj1_ideal", "--duration", "2",
                           "--log-dir", str(tmp_path), "--quiet"], capture_output=True, text=True, env=ENV, cwd=ROOT,
                          preexec_fn=limit, timeout=120)
    print(done.stdout, done.stderr)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    run_id, first = done.stdout.splitlines()[:2]  # the run's id, printed before its first tick; then the end
    assert run_id.startswith("run id: stewart_pi_traj1_ideal-")
    assert first.startswith("run aborted: the log could not be written") and "File too large" in first
    assert "valves set to 0 V" in first
    log = read_run_log(log_path(done.stdout))  # reads, to its last complete record
    assert not log.complete and log.status is None and len(log.topics["/sensors"]) > 0
    metrics = json.loads(hil("metrics", str(log_path(done.stdout)), "--json").stdout)
    assert metrics["complete"] is False and 0.2 < metrics["logged_s"] < 2.0


def test_a_log_folder_under_a_file_or_that_is_a_file_is_one_line(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for folder, said in ((a_file / "logs", "cannot create the folder (Not a directory)"),
                         (a_file, "is a file, not a folder")):
        done = hil("run", "stewart_pi_traj1_ideal", "--log-dir", str(folder), "--quiet")
        assert done.returncode == 2 and done.stderr == f"hil run: run.log_dir {folder}: {said}\n", done.stderr


def test_an_unwritable_log_folder_is_one_line():
    """As a user without the right to write there (root drops its override through setpriv);
    the folder lies in a temporary directory every user can reach (pytest's is root's own)."""
    with tempfile.TemporaryDirectory() as top:
        Path(top).chmod(0o755)
        folder = Path(top) / "readonly"
        folder.mkdir(mode=0o555)
        cmd = [sys.executable, "-m", "io_bridge.cli", "run", "stewart_pi_traj1_ideal", "--log-dir", str(folder),
               "--quiet"]
        if os.geteuid() == 0:
            cmd = [shutil.which("setpriv"), "--reuid=65534", "--regid=65534", "--clear-groups", *cmd]
        done = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd="/", timeout=120)
        assert done.returncode == 2 and done.stderr == f"hil run: run.log_dir {folder}: not writable\n", done.stderr
        assert not list(folder.iterdir())


@pytest.mark.parametrize("duration,said", [
    ("nan", "run.duration: must be finite, got nan"),
    ("inf", "run.duration: must be finite, got inf"),
    ("-1", "run.duration: must be > 0, got -1.0"),
    ("1e9", "run.duration: 1000000000000 ticks need at least 1e+05 GB of log"),
])
def test_a_duration_nothing_can_hold_is_one_line(tmp_path, duration, said):
    done = hil("run", "stewart_pi_traj1_ideal", "--duration", duration, "--log-dir", str(tmp_path), "--quiet")
    assert done.returncode == 2 and done.stderr.startswith(f"hil run: {said}") and done.stderr.count("\n") == 1, \
        done.stderr
    assert not list(tmp_path.iterdir())
