"""The points of a campaign as Ray tasks: each is one full lockstep run (:func:`io_bridge.run.launch.run`:
bridge and controller processes, zenoh on loopback, its own MCAP log) in a Ray worker.

Where Ray runs:

- no address: a local Ray on this machine with ``workers`` CPUs and the dashboard off, on
  loopback only (:data:`LOOPBACK_ENV`);
- ``auto`` or ``HOST:PORT`` on loopback: join that cluster, with the same environment (a head
  started with it, see the README);
- a non-loopback ``HOST:PORT``: a multi-host cluster, with the environment the user gives it.

Runs that run at once on a node never share a core: each takes a set of the node's cores of its
own and confines its bridge and controller to it (:mod:`io_bridge.campaign.cores`).

The log comes back as bytes in the task's result, whatever node ran it: the driver is the one
writer of OUT, and no node needs a shared folder.  A run's scratch folder (its log while it
runs) is ``$TMPDIR/hil-campaign/RUN_NAME`` on the node, removed when the task returns.
"""

from __future__ import annotations

import ipaddress
import json
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from io_bridge.campaign.cores import claim, confined, core_sets, slots_here
from io_bridge.errors import HilError, LogError

LOOPBACK_MODE = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
NO_EGRESS_PROXY = "http://127.0.0.1:9"  # a closed loopback port
LOOPBACK_ENV = {
    # Ray's single-machine mode (its default on macOS and Windows): every listener, GCS, raylet,
    # object manager, workers, agents, client server, binds 127.0.0.1, and Ray never asks the
    # network for the machine's own address
    LOOPBACK_MODE: "0",
    "RAY_USAGE_STATS_ENABLED": "0",
    # Even with usage statistics off, the head's dashboard process asks the cloud metadata
    # services (169.254.169.254, metadata.google.internal) which cloud it runs on, and a head
    # started by `ray start` tells usage-stats.ray.io that statistics are off.  Through an
    # HTTP(S) proxy on a closed loopback port those requests end as refused connections to
    # 127.0.0.1, and no name is looked up.
    **{name: NO_EGRESS_PROXY for name in ("http_proxy", "https_proxy", "HTTP_PROXY", "HTTPS_PROXY")},
    "no_proxy": "", "NO_PROXY": "",
}


class ClusterError(HilError):
    """Ray could not be started or joined, or it is not where the campaign expects it."""


@dataclass
class Outcome:
    """What one point's run gave: status (completed | aborted | failed) and reason, its
    metrics (``hil metrics --json``; empty without a log), where it ran (node and cores), its log
    as bytes, and times [s since the epoch, or s] of its parts and the CPU time of its two
    processes for the benchmark."""

    status: str = "failed"
    reason: str = ""
    metrics: dict = field(default_factory=dict)
    checks: dict = field(default_factory=dict)  # the columns of the run's checks (check_columns)
    node: str | None = None
    log_name: str | None = None
    log_bytes: bytes | None = None
    started_at: float | None = None  # the task's body began
    wall_time_s: float | None = None  # run() took
    metrics_s: float | None = None  # reading the log for its metrics and checks took
    ended_at: float | None = None  # the task's body returned
    worker: int | None = None  # pid of the Ray worker
    cpus: list[int] | None = None  # the cores the run's processes were confined to
    bridge_cpu_s: float | None = None  # CPU time of the bridge's process (the Ray worker) in run()
    controller_cpu_s: float | None = None  # and of the controller's process
    loop_cpu_s: float | None = None  # the bridge's loop thread (the task's) on a CPU in run()
    loop_runqueue_s: float | None = None  # and runnable, waiting for a CPU (its schedstat)


def run_point(base_text: str, overrides: list[str], name: str, workers: int | None = None) -> Outcome:
    """The Ray task: one lockstep run of the config ``base_text`` with ``overrides``, named
    ``name``, on a set of this node's cores no other run of it holds (``workers``: the
    campaign's, how many run at once; :mod:`io_bridge.campaign.cores`); its metrics and its
    log.  A run that fails is an Outcome with the reason."""
    out = Outcome(node=socket.gethostname(), started_at=time.time(), worker=os.getpid())
    cores = sorted(os.sched_getaffinity(0))
    with claim(core_sets(cores, slots_here(workers))) as cpus, confined(cpus):
        out.cpus = cpus
        _run_point(base_text, overrides, name, out)
    out.ended_at = time.time()
    return out


def _run_point(base_text: str, overrides: list[str], name: str, out: Outcome) -> None:
    from io_bridge.analysis.metrics import metrics_of, run_with_metrics
    from io_bridge.run.launch import run

    scratch = Path(tempfile.gettempdir()) / "hil-campaign" / name
    scratch.mkdir(parents=True, exist_ok=True)
    try:
        base = scratch / "base.toml"
        base.write_text(base_text, encoding="utf-8")
        logs = scratch / "logs"
        cpu, loop = os.times(), _schedstat()
        try:
            result = run(base, [*overrides, f"run.log_dir={json.dumps(str(logs))}"], quiet=True, out=None)
            out.status, out.reason = result.status, result.reason
        except HilError as exc:
            out.reason = str(exc)
        except Exception as exc:  # noqa: BLE001 -- a run that crashes is a row with its reason; the campaign goes on
            out.reason = f"{type(exc).__name__}: {exc}"
        out.wall_time_s = time.time() - out.started_at
        after = os.times()  # the controller's process counts once it has been waited for (run() does)
        out.bridge_cpu_s = after.user + after.system - cpu.user - cpu.system
        out.controller_cpu_s = after.children_user + after.children_system - cpu.children_user - cpu.children_system
        if loop is not None and (now := _schedstat()) is not None:
            out.loop_cpu_s, out.loop_runqueue_s = now[0] - loop[0], now[1] - loop[1]
        log = next(iter(sorted(logs.glob("*.mcap"))), None)
        if log is not None:
            t = time.time()
            try:
                data = run_with_metrics(log, max_rows=None if has_checks(base_text, overrides) else 0)
                out.checks = check_columns(data)
                out.metrics = metrics_of(data)
            except LogError as exc:
                out.reason += f" (no metrics: {exc})"
            out.metrics_s = time.time() - t
            out.log_name, out.log_bytes = log.name, log.read_bytes()
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def has_checks(base_text: str, overrides: list[str]) -> bool:
    """Whether the point's config (the base with its overrides) has ``[[check]]`` tables."""
    import tomllib

    from io_bridge.config.load import apply_overrides

    return bool(apply_overrides(tomllib.loads(base_text), overrides).get("check"))


def check_columns(run) -> dict:
    """The results table's columns of a run's checks (:mod:`io_bridge.campaign.results`):
    ``check.NAME.value``, ``.bound`` and ``.passed`` of each; none when it has no checks."""
    from io_bridge.hiltest.run import check_run

    if not run.config.get("check"):
        return {}
    columns = {}
    for v in check_run(run):
        columns |= {f"check.{v.check.name}.value": v.value, f"check.{v.check.name}.bound": v.bound,
                    f"check.{v.check.name}.passed": v.passed}
    return columns


def _schedstat() -> tuple[float, float] | None:
    """This thread's time on a CPU and runnable waiting for one [s], from the kernel's
    schedstat (None where the kernel keeps none)."""
    try:
        on_cpu, waiting, _ = Path("/proc/thread-self/schedstat").read_text().split()
    except (OSError, ValueError):
        return None
    return int(on_cpu) / 1e9, int(waiting) / 1e9


def is_loopback(address: str | None) -> bool:
    """No address, ``auto`` (a cluster on this machine) or a 127.0.0.0/8 / localhost HOST."""
    if address in (None, "auto"):
        return True
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@contextmanager
def cluster(address: str | None, workers: int | None):
    """Ray started (no ``address``) or joined, then shut down; yields the ``ray`` module.
    On loopback it refuses a cluster with a node outside 127.0.0.0/8."""
    if address not in (None, "auto"):  # Ray waits minutes for a GCS that is not there
        host, _, port = address.rpartition(":")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
        except (OSError, ValueError) as exc:
            raise ClusterError(f"--address {address}: no Ray cluster answers there ({exc})") from None
    loopback = is_loopback(address)
    os.environ.update(LOOPBACK_ENV if loopback else {"RAY_USAGE_STATS_ENABLED": "0"})
    import ray
    from ray._private import ray_constants

    if loopback and ray_constants.ENABLE_RAY_CLUSTER:
        raise ClusterError(f"Ray is not in its loopback mode ({LOOPBACK_MODE}=0 was set after ray was imported): "
                           "it would bind the machine's own address")
    try:
        if address is None:
            ray.init(address="local", num_cpus=workers or os.cpu_count(), include_dashboard=False,
                     _node_ip_address="127.0.0.1", log_to_driver=False, logging_level="warning")
        else:
            ray.init(address=address, log_to_driver=False, logging_level="warning")
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ClusterError(f"--address {address}: cannot join the Ray cluster: {exc}") from None
    try:
        outside = [n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"] and not is_loopback(n["NodeManagerAddress"])]
        if loopback and outside:
            raise ClusterError(f"the Ray cluster has nodes outside 127.0.0.0/8 ({', '.join(outside)})")
        yield ray
    finally:
        ray.shutdown()


def execute(jobs: list[tuple[str, str, list[str]]], address: str | None,
            workers: int | None) -> Iterator[tuple[int, Outcome, float, float]]:
    """Run ``jobs`` (name, base config text, overrides) as Ray tasks, one CPU each, at most
    ``workers`` at a time (the local Ray has that many CPUs; on a cluster the driver holds the
    rest back; default: every CPU); yields (job index, Outcome, time it was submitted, time the
    driver had its result) as each ends.  A task whose worker died is a failed Outcome with
    Ray's reason."""
    with cluster(address, workers) as ray:
        task = ray.remote(num_cpus=1, max_retries=0)(run_point)
        limit = workers if address is not None and workers else len(jobs)  # else Ray queues them
        queue = list(enumerate(jobs))
        pending: dict = {}
        submitted: dict[int, float] = {}
        while queue or pending:
            while queue and len(pending) < limit:
                index, (name, text, overrides) = queue.pop(0)
                submitted[index] = time.time()
                pending[task.remote(text, overrides, name, workers)] = index
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(ref)
            try:
                outcome = ray.get(ref)
            except ray.exceptions.RayError as exc:  # its times: from its submission (a free slot) to now
                lines = str(exc).strip().splitlines()
                outcome = Outcome(reason=f"the run's process died ({type(exc).__name__}: {lines[0] if lines else ''})",
                                  started_at=submitted[index], wall_time_s=time.time() - submitted[index])
            yield index, outcome, submitted[index], time.time()
