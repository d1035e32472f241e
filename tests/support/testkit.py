"""What the tests share: the paths of the checkout, the ``hil`` command run as a user runs it
(a real process), with ``tests/support`` importable by the controller processes it starts
(fault controllers named ``fault_controllers:Class`` live here), and the sockets a process
tree holds (``ss``) and the addresses it connects to (``strace``), to check that they stay
on loopback, and the wake-up latency the kernel holds idle cores to."""

from __future__ import annotations

import ipaddress
import os
import re
import shutil
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from google.protobuf.descriptor import FieldDescriptor
from mcap.reader import make_reader

from hil_configs import DIRECTORY as CONFIGS  # noqa: F401  (re-exported: the bundled configs)
from io_bridge.analysis.metrics import run_with_metrics
from io_bridge.log.reader import read_run_log

SUPPORT = Path(__file__).resolve().parent
TESTS = SUPPORT.parent
ROOT = TESTS.parent
DATA = TESTS / "data"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SUPPORT), str(ROOT), os.environ.get("PYTHONPATH", "")])}
HIL = [sys.executable, "-m", "io_bridge.cli"]


def hil(*args: str, timeout: float = 600, env: dict | None = None) -> subprocess.CompletedProcess:
    """``hil ARGS...`` in its own process (``env``: variables added to ENV); stdout and stderr
    captured as text."""
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout, env={**ENV, **(env or {})},
                          cwd=ROOT)


def cpu_latency_limit() -> int:
    """The wake-up latency [us] the kernel holds idle cores to now: the tightest PM QoS request
    on /dev/cpu_dma_latency (0 while a run with ``poll_idle`` lasts; 2000000000 when none)."""
    fd = os.open("/dev/cpu_dma_latency", os.O_RDONLY)
    try:
        return struct.unpack("i", os.read(fd, 4))[0]
    finally:
        os.close(fd)


def log_path(stdout: str) -> Path:
    """The log a ``hil run`` printed (its ``log: PATH`` line)."""
    return Path(re.search(r"^log: (.+)$", stdout, re.M).group(1))


def wait_until_ticking(log_dir: Path, timeout: float = 120.0) -> Path:
    """The log of the run writing into ``log_dir``, once its ticks run (past its first 300 kB:
    the controller's start-up, which takes seconds on a loaded machine, is over)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        logs = list(log_dir.glob("*.mcap"))
        if logs and logs[0].stat().st_size > 300_000:
            return logs[0]
        time.sleep(0.05)
    raise TimeoutError(f"no run ticking in {log_dir} after {timeout} s")


def hil_run_log(config: str, log_dir: Path, *sets: str, duration: float | None = None) -> tuple[str, Path]:
    """``hil run`` of a bundled config, which must complete; (stdout, log path)."""
    args = ["run", str(CONFIGS / f"{config}.toml"), "--log-dir", str(log_dir), "--quiet"]
    if duration is not None:
        args += ["--duration", str(duration)]
    for s in sets:
        args += ["--set", s]
    done = hil(*args)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout, log_path(done.stdout)


def hil_run(config: str, log_dir: Path, *sets: str, duration: float | None = None):
    """``hil run`` of a bundled config; (stdout, RunData of its log with its metrics, log path)."""
    stdout, path = hil_run_log(config, log_dir, *sets, duration=duration)
    return stdout, run_with_metrics(path, max_rows=None), path


DATA_TOPICS = ("/sensors", "/command", "/truth", "/events")


def data_messages(path: Path, topics=DATA_TOPICS) -> dict[str, list[tuple[int, bytes]]]:
    """(log time, raw bytes) of every record of ``topics`` (default: /sensors, /command,
    /truth and /events) of a log."""
    with open(path, "rb") as f:
        out: dict[str, list[tuple[int, bytes]]] = {}
        for _, channel, message in make_reader(f).iter_messages(topics=list(topics)):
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
        self.stdout = self.stderr = b""
        self._readers = [threading.Thread(target=self._read, args=(name,), daemon=True) for name in ("stdout", "stderr")]
        for reader in self._readers:
            reader.start()

    def _read(self, name: str) -> None:
        while chunk := os.read(getattr(self.process, name).fileno(), 4096):
            setattr(self, name, getattr(self, name) + chunk)

    def run_id(self, timeout: float = 120) -> str:
        """The run's id, once ``hil run`` printed it (``run id: ID``, before the loop starts)."""
        deadline = time.monotonic() + timeout
        while (found := re.search(rb"^run id: (\S+)$", self.stdout, re.M)) is None:
            assert self.process.poll() is None, f"hil run ended early:\n{self.stdout.decode()}{self.stderr.decode()}"
            assert time.monotonic() < deadline, f"no run id within {timeout} s"
            time.sleep(0.01)
        return found.group(1).decode()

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
        self.process.wait(timeout)
        for reader in self._readers:
            reader.join(timeout)
        return self.process.returncode, self.stdout.decode(), self.stderr.decode()


def filled(msg, seed: int = 1):
    """Set every field of ``msg`` (recursively) to a non-default value."""
    rng = np.random.default_rng(seed)
    for fd in msg.DESCRIPTOR.fields:
        repeated = fd.is_repeated
        if fd.type == FieldDescriptor.TYPE_MESSAGE:
            filled(getattr(msg, fd.name).add() if repeated else getattr(msg, fd.name), seed + 1)
            continue
        if fd.type == FieldDescriptor.TYPE_DOUBLE:
            vals = rng.normal(size=6).tolist()
        elif fd.type == FieldDescriptor.TYPE_FLOAT:
            vals = rng.normal(size=18).astype(np.float32).tolist()
        elif fd.type == FieldDescriptor.TYPE_STRING:
            vals = [f"{fd.name}-value"]
        elif fd.type == FieldDescriptor.TYPE_BYTES:
            vals = [rng.bytes(12)]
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


def joint_rmse(run, t0: float, t1: float) -> float:
    """Joint RMSE [m] of a run's ground truth over t0..t1 s."""
    inside = (run.time >= t0) & (run.time < t1)
    return float(np.sqrt(np.mean((run.truth["leg_length"] - run.reference["leg"])[inside] ** 2)))


def events(run, kind: str) -> list:
    """The run's /events records of ``kind``, read from its log."""
    return [e for e in read_run_log(run.path, topics=["/events"]).topics["/events"] if e.kind == kind]


def process_tree(pid: int) -> set[int]:
    """``pid`` and every process below it, now (from /proc)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(stat.parent.name))
    tree, todo = set(), [pid]
    while todo:
        p = todo.pop()
        tree.add(p)
        todo += children.get(p, [])
    return tree


def sockets_of(pids: set[int]) -> set[tuple[str, str, str, str, str]]:
    """(protocol, state, local address, peer address, process name) of every TCP and UDP
    socket the processes ``pids`` hold, as ``ss -tanp`` / ``ss -uanp`` list them."""
    out = set()
    for proto in ("tcp", "udp"):
        listing = subprocess.run(["ss", f"-{proto[0]}anpH"], capture_output=True, text=True, check=True).stdout
        for line in listing.splitlines():
            users = re.findall(r'\("([^"]*)",pid=(\d+)', line)
            if any(int(pid) in pids for _, pid in users):
                state, _, _, local, peer = line.split()[:5]
                out.add((proto, state, local, peer, users[0][0]))
    return out


def on_loopback(address: str) -> bool:
    """Whether an ``ss`` address (``127.0.0.1:80``, ``[::ffff:127.0.0.1]:80``, ``*:80``) is in
    127.0.0.0/8 or ::1."""
    host = address.rsplit(":", 1)[0].strip("[]").split("%")[0]
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False
    return (getattr(ip, "ipv4_mapped", None) or ip).is_loopback


STRACE = shutil.which("strace")


def traced(command: list[str], trace: Path) -> list[str]:
    """``command`` under strace, every ``connect()`` of it and its descendants written to ``trace``."""
    return [STRACE, "-f", "-qq", "--seccomp-bpf", "-e", "trace=connect", "-e", "signal=none", "-o", str(trace), *command]


def connected_addresses(trace: Path) -> list[str]:
    """The IPv4 and IPv6 addresses of every ``connect()`` in an strace log of :func:`traced`."""
    text = trace.read_text()
    return [a or b for a, b in re.findall(r'inet_addr\("([^"]+)"\)|inet_pton\(AF_INET6, "([^"]+)"', text)]


#: the third-party FMUs the tests build (tests/support/fmus/): script -> (exporter, model name)
THIRD_PARTY = {"mass_spring_damper.py": ("pythonfmu3", "MassSpringDamper"),
               "oscillators.py": ("pythonfmu3", "Oscillators"), "faulty.py": ("pythonfmu", "Faulty")}


def build_third_party_fmus(out: Path) -> dict[str, Path]:
    """Build every test FMU with its third-party exporter's command (``python -m pythonfmu
    build`` for FMI 2.0, ``pythonfmu3`` for FMI 3.0), and the bundled DC motor's script too
    (hil_configs/fmus/dc_motor.py): model name -> .fmu path.  Each build is a process of its
    own, as a user runs it: a pythonfmu FMU loaded in this process puts its own copy of
    pythonfmu, which carries no binaries, first on ``sys.path``."""
    out.mkdir(parents=True, exist_ok=True)
    scripts = {"DCMotor": ("pythonfmu", CONFIGS / "fmus" / "dc_motor.py")}
    scripts |= {model: (exporter, SUPPORT / "fmus" / script) for script, (exporter, model) in THIRD_PARTY.items()}
    for exporter, script in scripts.values():
        subprocess.run([sys.executable, "-m", exporter, "build", "-f", str(script), "-d", str(out)], check=True,
                       capture_output=True)
    return {model: out / f"{model}.fmu" for model in scripts}
