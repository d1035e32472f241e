"""How the session's test workers share the machine.

The suite runs in pytest-xdist workers, one per core (``-n auto`` in pyproject.toml), as a
campaign runs its runs (io_bridge/campaign/cores.py):

- each worker keeps to a core of its own (:func:`keep_to_own_core`), and every process a test
  starts inherits it, so two workers' lockstep runs never take turns on the same cores;
- a test marked ``whole_machine`` (it times a realtime run, reads the cores' idle state or
  splits the cores) runs alone with every core (:func:`turn`): it holds the machine lock
  alone, every other test holds it shared, and a turnstile keeps the shared takers from
  starving it;
- the workers share one folder (:data:`SHARED`): the lock, the bundled runs
  (tests/conftest.py), and the session's compiled bytecode (``PYTHONPYCACHEPREFIX``), so that
  the hundreds of Python processes the tests start compile the project's modules once, not
  once each (``PYTHONDONTWRITEBYTECODE`` is dropped for the session's processes).

The first process of the session (xdist's controller, or pytest without workers) makes the
folder and removes it at the end (:func:`remove_shared`).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

_OWNER = "HIL_TESTS_SHARED" not in os.environ
if _OWNER:
    os.environ["HIL_TESTS_SHARED"] = tempfile.mkdtemp(prefix="hil-tests-")
SHARED = Path(os.environ["HIL_TESTS_SHARED"])
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
os.environ["PYTHONPYCACHEPREFIX"] = sys.pycache_prefix = str(SHARED / "pycache")
sys.dont_write_bytecode = False

WORKER = os.environ.get("PYTEST_XDIST_WORKER")  # "gw0", "gw1", ... in a worker; None without
MACHINE = sorted(os.sched_getaffinity(0))


def keep_to_own_core() -> None:
    """A worker's process (and what it starts) on core ``MACHINE[index % cores]``."""
    if WORKER is not None:
        os.sched_setaffinity(0, {MACHINE[int(WORKER.removeprefix("gw")) % len(MACHINE)]})


@contextmanager
def turn(alone: bool):
    """The machine for one test: shared with the other workers' tests, or ``alone`` (every
    core, once no other test runs)."""
    with open(SHARED / "turnstile", "a") as turnstile, open(SHARED / "machine", "a") as machine:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        fcntl.flock(machine, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        fcntl.flock(turnstile, fcntl.LOCK_UN)
        own = os.sched_getaffinity(0)
        if alone:
            os.sched_setaffinity(0, MACHINE)
        try:
            yield
        finally:
            os.sched_setaffinity(0, own)
            fcntl.flock(machine, fcntl.LOCK_UN)


@contextmanager
def only_one(name: str):
    """Held by one worker at a time: for work the first worker to need it does for all."""
    with open(SHARED / f"{name}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def remove_shared() -> None:
    """The session's end, in the process that made :data:`SHARED`."""
    if _OWNER:
        shutil.rmtree(SHARED, ignore_errors=True)
