"""The cores of a campaign's runs: runs that run at once on one node never share a core.

A node runs up to S runs at once (S: the campaign's ``--workers``, at most the node's Ray
CPUs).  Its cores C (the ones a Ray worker may use) are split into S sets
(:func:`core_sets`): for S <= |C| contiguous sets of |C| // S cores (the first |C| mod S
sets one more), so 1 worker has every core, 2 workers on 2 cores {0} and {1}, on 4 cores
{0, 1} and {2, 3}; for S > |C| set s is the one core C[s mod |C|] (several runs must share a
core then).  A run takes the lowest set no other run on the node holds (:func:`claim`: a
lock file per set, held while the run lasts, let go of by the kernel when its worker dies),
and its task confines itself to that set before the run starts (:func:`confined`).  The
controller process inherits the set, and ``run.scheduling``'s ``pin``, which counts
``BRIDGE_CPU`` and ``CONTROLLER_CPU`` modulo the cores its process may use, then puts the
bridge on the set's first core and the controller on its second, or both on the one core of
a one-core set: a lockstep run is a ping-pong between the two, about one core's worth of
work in all, alternating.  Without ``pin`` the run's processes still stay in its set.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def core_sets(cores: list[int], slots: int) -> list[list[int]]:
    """``cores`` split into ``slots`` sets, as the module says."""
    cores = sorted(cores)
    if slots <= len(cores):
        size, extra = divmod(len(cores), slots)
        starts = [s * size + min(s, extra) for s in range(slots + 1)]
        return [cores[starts[s]:starts[s + 1]] for s in range(slots)]
    return [[cores[s % len(cores)]] for s in range(slots)]


def cpulist(cpus: list[int]) -> str:
    """``[0, 1, 2, 5]`` as the kernel writes it: ``0-2,5``."""
    parts, cpus = [], sorted(cpus)
    i = 0
    while i < len(cpus):
        j = i
        while j + 1 < len(cpus) and cpus[j + 1] == cpus[j] + 1:
            j += 1
        parts.append(str(cpus[i]) if i == j else f"{cpus[i]}-{cpus[j]}")
        i = j + 1
    return ",".join(parts)


def lock_folder() -> Path:
    return Path(tempfile.gettempdir()) / "hil-campaign" / "cores"


@contextmanager
def claim(sets: list[list[int]], folder: Path | None = None) -> Iterator[list[int]]:
    """The lowest of ``sets`` that no other process holds, held until the block ends (an
    exclusive ``flock`` on ``FOLDER/cpus-LIST.lock``; the kernel lets go of it when the
    process ends, however it ends).  When every set is held (more runs at once on the node
    than sets: another campaign on it), the set of this process's id modulo their number,
    shared."""
    folder = folder or lock_folder()
    folder.mkdir(parents=True, exist_ok=True)
    for cpus in sets:
        fd = os.open(folder / f"cpus-{cpulist(cpus)}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        try:
            yield cpus
        finally:
            os.close(fd)  # lets go of the lock
        return
    yield sets[os.getpid() % len(sets)]


@contextmanager
def confined(cpus: list[int]) -> Iterator[None]:
    """The calling thread, and every thread and process it starts meanwhile, on ``cpus``;
    its own affinity back afterwards."""
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, cpus)
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def node_cpus() -> int | None:
    """The Ray CPUs of the node this Ray task runs on (how many runs it takes at once); None
    outside a Ray task."""
    try:
        import ray

        if not ray.is_initialized():
            return None
        me = ray.get_runtime_context().get_node_id()
        return next((int(n["Resources"].get("CPU", 0)) or None for n in ray.nodes() if n["NodeID"] == me), None)
    except Exception:  # noqa: BLE001 -- no Ray, or it cannot tell: the campaign's figure alone
        return None


def slots_here(workers: int | None) -> int:
    """How many runs may run at once on this node: ``workers`` (the campaign's), at most the
    node's Ray CPUs, at least 1; the node's Ray CPUs, or its cores, without ``workers``."""
    counts = [n for n in (workers, node_cpus()) if n]
    return max(1, min(counts) if counts else len(os.sched_getaffinity(0)))
