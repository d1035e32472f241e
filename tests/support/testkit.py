"""What the tests share: the paths of the checkout and the ``hil`` command run as a user
runs it (a real process), with ``tests/support`` importable by the controller processes it
starts (fault controllers named ``fault_controllers:Class`` live here)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from google.protobuf.descriptor import FieldDescriptor
from mcap.reader import make_reader

from hil_configs import DIRECTORY as CONFIGS  # noqa: F401  (re-exported: the bundled configs)
from io_bridge.log.rundata import read_run

SUPPORT = Path(__file__).resolve().parent
TESTS = SUPPORT.parent
ROOT = TESTS.parent
DATA = TESTS / "data"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SUPPORT), str(ROOT), os.environ.get("PYTHONPATH", "")])}


def hil(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """``hil ARGS...`` in its own process; stdout and stderr captured as text."""
    return subprocess.run([sys.executable, "-m", "io_bridge.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=ENV, cwd=ROOT)


def log_path(stdout: str) -> Path:
    """The log a ``hil run`` printed (its ``log: PATH`` line)."""
    return Path(re.search(r"^log: (.+)$", stdout, re.M).group(1))


def hil_run(config: str, log_dir: Path, *sets: str, duration: float | None = None):
    """``hil run`` of a bundled config; (stdout, RunData of its log, log path)."""
    args = ["run", str(CONFIGS / f"{config}.toml"), "--log-dir", str(log_dir), "--quiet"]
    if duration is not None:
        args += ["--duration", str(duration)]
    for s in sets:
        args += ["--set", s]
    done = hil(*args)
    assert done.returncode == 0, done.stdout + done.stderr
    path = log_path(done.stdout)
    return done.stdout, read_run(path), path


def data_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """(log time, raw bytes) of every /sensors, /command, /truth and /events record of a log."""
    with open(path, "rb") as f:
        out: dict[str, list[tuple[int, bytes]]] = {}
        for _, channel, message in make_reader(f).iter_messages(topics=["/sensors", "/command", "/truth", "/events"]):
            out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


def running(pid: int) -> bool:
    """Whether process ``pid`` exists and has not exited (a zombie has)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``, from /proc."""
    out = []
    for entry in os.listdir("/proc"):
        try:
            if entry.isdigit() and int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
        except OSError:
            continue
    return out


class HilRun:
    """``hil run ARGS...`` in its own process and session (progress shown: ``t = 1.0 / ...``
    on stderr), for tests that signal it mid-run."""

    def __init__(self, *args: str):
        self.process = subprocess.Popen([sys.executable, "-m", "io_bridge.cli", "run", *args], stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, env=ENV, cwd=ROOT, start_new_session=True)
        self.stderr = b""
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while chunk := os.read(self.process.stderr.fileno(), 4096):
            self.stderr += chunk

    def wait_for_time(self, seconds: float, timeout: float = 120) -> None:
        """Until the run's progress shows ``seconds`` of simulated time."""
        mark = f"t = {seconds:6.1f} /".encode()
        deadline = time.monotonic() + timeout
        while mark not in self.stderr:
            assert self.process.poll() is None, f"hil run ended early:\n{self.stderr.decode()}"
            assert time.monotonic() < deadline, f"no {mark!r} within {timeout} s"
            time.sleep(0.01)

    def controller(self) -> int:
        """The pid of the run's controller process."""
        (pid,) = children(self.process.pid)
        return pid

    def finish(self, timeout: float = 120) -> tuple[int, str, str]:
        """(exit code, stdout, stderr) once ``hil run`` has ended."""
        stdout = self.process.stdout.read()
        self.process.wait(timeout)
        self._reader.join(timeout)
        return self.process.returncode, stdout.decode(), self.stderr.decode()


def filled(msg, seed: int = 1):
    """Set every field of ``msg`` (recursively) to a non-default value."""
    rng = np.random.default_rng(seed)
    for fd in msg.DESCRIPTOR.fields:
        repeated = fd.is_repeated
        if fd.type == FieldDescriptor.TYPE_MESSAGE:
            filled(getattr(msg, fd.name), seed + 1)
            continue
        if fd.type == FieldDescriptor.TYPE_DOUBLE:
            vals = rng.normal(size=6).tolist()
        elif fd.type == FieldDescriptor.TYPE_FLOAT:
            vals = rng.normal(size=18).astype(np.float32).tolist()
        elif fd.type == FieldDescriptor.TYPE_STRING:
            vals = [f"{fd.name}-value"]
        elif fd.type == FieldDescriptor.TYPE_BOOL:
            vals = [True]
        elif fd.type == FieldDescriptor.TYPE_ENUM:
            vals = [fd.enum_type.values[-1].number]
        else:  # integers
            vals = [int(rng.integers(1, 2**31))]
        if repeated:
            getattr(msg, fd.name).extend(vals)
        else:
            setattr(msg, fd.name, vals[0])
    return msg
