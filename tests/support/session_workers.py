"""How the session's test workers share the machine.

The suite runs in pytest-xdist workers, one per core (``-n auto`` in pyproject.toml), as a
campaign runs its runs (io_bridge/campaign/cores.py):

- each worker keeps to a core of its own (:func:`keep_to_own_core`, with the campaign's
  ``core_sets``), and every process a test starts inherits it, so two workers' lockstep runs
  never take turns on the same cores;
- a test marked ``whole_machine`` (it times a realtime run, reads the cores' idle state or
  splits the cores) runs alone with every core (:func:`turn`): it holds the machine lock
  alone, every other test holds it shared, and a turnstile keeps the shared takers from
  starving it;
- the workers share one folder (:data:`SHARED`): the lock, what the first worker to need it
  makes for all (:func:`made_once`: the bundled runs and test FMUs of tests/conftest.py), and
  the session's compiled bytecode (``PYTHONPYCACHEPREFIX``), so that the hundreds of Python
  processes the tests start compile the project's modules once, not once each (``PYTHONDONTWRITEBYTECODE`` is dropped for the session's processes);
- a SIGINT reaches the processes the tests start as a terminal's Ctrl-C reaches a user's: a
  shell ignores SIGINT in what it starts in the background, every process inherits that, and
  the tests that send one (Ctrl-C at any moment, a web viewer's Ctrl-C) would wait on
  processes deaf to it; the session takes SIGINT as Python does by default.

The first process of the session (xdist's controller, or pytest without workers) makes the
folder and removes it at the end (:func:`remove_shared`).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Callable
from contextlib import contextmanager, nullcontext
from pathlib import Path

_OWNER = "HIL_TESTS_SHARED" not in os.environ
if _OWNER:
    os.environ["HIL_TESTS_SHARED"] = tempfile.mkdtemp(prefix="hil-tests-")
SHARED = Path(os.environ["HIL_TESTS_SHARED"])
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # inherited from a shell's background job
    signal.signal(signal.SIGINT, signal.default_int_handler)
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
os.environ["PYTHONPYCACHEPREFIX"] = sys.pycache_prefix = str(SHARED / "pycache")
sys.dont_write_bytecode = False

from io_bridge.campaign.cores import confined, core_sets  # noqa: E402  (after the bytecode cache is set)

WORKER = os.environ.get("PYTEST_XDIST_WORKER")  # "gw0", "gw1", ... in a worker; None without
MACHINE = sorted(os.sched_getaffinity(0))


def keep_to_own_core() -> None:
    """A worker's process (and what it starts) on its set of the machine's cores, split among
    the workers as a campaign splits them among its runs (one core each, one worker per core)."""
    if WORKER is not None:
        workers = int(os.environ["PYTEST_XDIST_WORKER_COUNT"])
        os.sched_setaffinity(0, core_sets(MACHINE, workers)[int(WORKER.removeprefix("gw"))])


@contextmanager
def turn(alone: bool):
    """The machine for one test: shared with the other workers' tests, or ``alone`` (every
    core, once no other test runs)."""
    with open(SHARED / "turnstile", "a") as turnstile, open(SHARED / "machine", "a") as machine:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        fcntl.flock(machine, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        fcntl.flock(turnstile, fcntl.LOCK_UN)
        try:
            with confined(MACHINE) if alone else nullcontext():
                yield
        finally:
            fcntl.flock(machine, fcntl.LOCK_UN)


def made_once(name: str, make: Callable[[Path], None]) -> Path:
    """The folder ``SHARED/name``, filled by ``make(folder)`` once per session: by the first
    worker to ask, while the others wait for it."""
    folder, done = SHARED / name, SHARED / f"{name}.done"
    with open(SHARED / f"{name.replace('/', '-')}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not done.exists():
                folder.mkdir(parents=True, exist_ok=True)
                make(folder)
                done.touch()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return folder


def remove_shared() -> None:
    """The session's end, in the process that made :data:`SHARED`."""
    if _OWNER:
        shutil.rmtree(SHARED, ignore_errors=True)
