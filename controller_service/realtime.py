"""Scheduling of the loop's two processes: pinned to different cores, raised to SCHED_FIFO
where the machine permits it (else left as they are, with one printed note), the garbage
collector frozen after set-up and off in the loop, waits that sleep to a margin before
a deadline and spin the rest, and idle cores that poll instead of halting while the loop runs.

The bridge takes core 0 and its controller core 1 (``BRIDGE_CPU``, ``CONTROLLER_CPU``, modulo
the cores this process may use: a campaign's run is confined to a core set of its own first,
``io_bridge.campaign.cores``, and its two processes take the set's first and second core, or
its one core).  A setting applies to every thread of the process (zenoh's too) and to the
threads they start afterwards.  The bridge's own zenoh threads go to the controller's core
(``io_cpu``): its put then hands the sensors to a thread on the other core instead of being
preempted on its own by the send, and the controller waits for those very sensors meanwhile
(`hil bench runtime`, quiet machine: realtime bridge work p50 115-129 -> 76-96 us, PI latency
p50 188-209 -> 135-199 us; README).
"""

from __future__ import annotations

import errno
import gc
import os
from contextlib import contextmanager
import struct
import sys
import threading
import time
from dataclasses import dataclass

BRIDGE_CPU, CONTROLLER_CPU = 0, 1
FIFO_PRIORITY = 10  # of 1..99, the loop's thread: above every normal process, below the kernel's RT threads
IO_PRIORITY = 11  # the process's other threads (zenoh's I/O): they preempt the loop to take a sample in
BACKGROUND_PRIORITY = 9  # threads that work while the loop waits (the log's writer): never preempt it
SPIN = 150e-6  # s: a wait sleeps to this long before its deadline, then spins
OPTIONS = ("pin", "fifo", "gc", "spin", "poll_idle")  # what run.scheduling may name
CPU_LATENCY = "/dev/cpu_dma_latency"  # the kernel's PM QoS device: the wake-up latency idle cores must meet


@dataclass(frozen=True)
class Scheduling:
    """What to apply: ``cpu`` (None: not pinned), ``io_cpu`` (the core of the process's other
    threads, zenoh's; None: ``cpu``), ``fifo`` (SCHED_FIFO at FIFO_PRIORITY), ``gc`` (freeze
    after set-up, off in the loop), ``spin`` [s] before a deadline (0: sleep), ``poll_idle``
    (idle cores poll instead of halting, from :func:`apply` to :func:`restore`)."""

    cpu: int | None = None
    fifo: bool = False
    gc: bool = False
    spin: float = 0.0
    io_cpu: int | None = None
    poll_idle: bool = False

    @classmethod
    def of(cls, options, cpu: int, fifo_allowed: bool = True, io_cpu: int | None = None) -> "Scheduling":
        """From ``run.scheduling``'s names; ``fifo_allowed`` False drops SCHED_FIFO (lockstep);
        ``io_cpu`` as the class says, when pinned."""
        options = set(options)
        pin = "pin" in options
        return cls(cpu=cpu if pin else None, fifo="fifo" in options and fifo_allowed,
                   gc="gc" in options, spin=SPIN if "spin" in options else 0.0, io_cpu=io_cpu if pin else None,
                   poll_idle="poll_idle" in options)

    def names(self) -> list[str]:
        return [name for name, on in (("pin", self.cpu is not None), ("fifo", self.fifo), ("gc", self.gc),
                                      ("spin", self.spin > 0), ("poll_idle", self.poll_idle)) if on]


_idle_request: int | None = None  # the file of this process's CPU_LATENCY request, apply() to restore()
_spread: list[int] | None = None  # the cores apply() found the calling thread on (a campaign run's set), to restore()


def _poll_idle() -> str:
    """Hold idle cores to polling instead of halting: a PM QoS request of 0 us wake-up latency
    on CPU_LATENCY, as cyclictest makes.  A thread woken on an idle core (the loop by the answer
    zenoh's thread took in, the controller by the sensors) then runs at once instead of after
    the core leaves its halt, which on a VM is a return from the hypervisor (``hil bench
    transport``: the round trip 159 -> 106 us p50).  The cores burn their idle time meanwhile,
    but give it to any other work at once, as idle time.  The kernel drops the request when
    the file closes, also when the process is killed.  Returns a note where not permitted."""
    global _idle_request
    if _idle_request is not None:
        return ""
    fd = None
    try:
        fd = os.open(CPU_LATENCY, os.O_WRONLY)
        os.write(fd, struct.pack("i", 0))  # us, as the binary s32 the kernel takes
    except OSError as exc:
        if fd is not None:
            os.close(fd)
        return f"poll_idle: idle cores left to halt ({CPU_LATENCY}: {exc.strerror})"
    _idle_request = fd
    return ""


def _threads() -> list[int]:
    """This process's thread ids (zenoh's among them)."""
    return [int(tid) for tid in os.listdir("/proc/self/task")]


def current() -> dict[int, tuple]:
    """Every thread's (affinity, policy, priority), for :func:`restore`."""
    state = {}
    for tid in _threads():
        try:
            state[tid] = (os.sched_getaffinity(tid), os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
        except OSError:  # the thread ended meanwhile
            pass
    return state


def restore(state: dict[int, tuple]) -> None:
    """Put back what :func:`current` saw, on the threads still there, and let idle cores halt again."""
    global _idle_request, _spread
    _spread = None
    if _idle_request is not None:
        os.close(_idle_request)
        _idle_request = None
    for tid, (affinity, policy, priority) in state.items():
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
            os.sched_setaffinity(tid, affinity)
        except OSError:
            pass


@contextmanager
def ordinary():
    """The calling thread at normal priority on the cores :func:`apply` found it on (every core
    the process may use: all of them, or a campaign run's set) for the block, as it was after:
    a process it starts there (which inherits both) does not compete with a pinned realtime loop."""
    try:
        saved = os.sched_getaffinity(0), os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.sched_setaffinity(0, _spread or saved[0])
    except OSError:
        saved = None
    try:
        yield
    finally:
        if saved is not None:
            try:
                os.sched_setscheduler(0, saved[1], saved[2])
                os.sched_setaffinity(0, saved[0])
            except OSError:
                pass


def apply(scheduling: Scheduling, who: str = "", quiet: bool = False,
          background: tuple[int, ...] = ()) -> tuple[list[str], list[str]]:
    """Pin and raise every thread of this process (and the ones they start later) as
    ``scheduling`` says: the calling thread (the loop's) and the ``background`` ones to ``cpu``,
    the others to ``io_cpu``; under SCHED_FIFO the calling thread gets FIFO_PRIORITY,
    the others IO_PRIORITY, the ``background`` ones (thread ids: the log's writer)
    BACKGROUND_PRIORITY; with ``poll_idle``, idle cores poll until :func:`restore`.  Pinned
    to the loop's core and below it, a background thread runs while the loop sleeps or waits
    for the GIL, which it then gives back at once (left unpinned at normal priority, the log's
    writer made 53 % of a realtime CT run's ticks late).  Returns (the names of what it got,
    notes on what could not be done); the notes, unless ``quiet``, are printed once to stderr
    (the run goes on without it)."""
    global _spread
    notes = set()
    cpus = _spread = sorted(os.sched_getaffinity(0))
    me = threading.get_native_id()
    for tid in _threads():
        try:
            if scheduling.cpu is not None:
                io = tid != me and tid not in background and scheduling.io_cpu is not None
                os.sched_setaffinity(tid, {cpus[(scheduling.io_cpu if io else scheduling.cpu) % len(cpus)]})
        except OSError as exc:
            if exc.errno != errno.ESRCH:
                notes.add(f"pin: not pinned to a core ({exc.strerror})")
        try:
            if scheduling.fifo:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(
                    FIFO_PRIORITY if tid == me else BACKGROUND_PRIORITY if tid in background else IO_PRIORITY))
        except OSError as exc:
            if exc.errno != errno.ESRCH:
                notes.add(f"fifo: SCHED_FIFO not permitted here ({exc.strerror}): normal priority")
    if scheduling.poll_idle and (note := _poll_idle()):
        notes.add(note)
    if notes and not quiet:
        print(f"{who or 'hil'}: " + "; ".join(sorted(notes)), file=sys.stderr)
    failed = {note.split(":")[0] for note in notes}
    return [name for name in scheduling.names() if name not in failed], sorted(notes)


class Loop:
    """The garbage collector around a loop: frozen and off inside ``with Loop(scheduling):``
    when ``scheduling.gc`` (a long run collects once a second between ticks instead,
    see :meth:`collect`), as it was afterwards."""

    COLLECT_EVERY = 1000  # ticks between young-generation collections in the loop

    def __init__(self, scheduling: Scheduling):
        self.on = scheduling.gc
        self._was_enabled = gc.isenabled()

    def __enter__(self):
        if self.on:
            gc.collect()
            gc.freeze()
            gc.disable()
        return self

    def collect(self, tick: int) -> None:
        """Every COLLECT_EVERY ticks, the youngest generation (tens of us, off the deadline)."""
        if self.on and tick % self.COLLECT_EVERY == 0:
            gc.collect(0)

    def __exit__(self, *exc):
        if self.on:
            gc.unfreeze()
            if self._was_enabled:
                gc.enable()


def sleep_until(deadline: float, spin: float = 0.0) -> None:
    """Wait to ``deadline`` (time.perf_counter() [s]): sleep to ``spin`` s before it, then spin."""
    remaining = deadline - time.perf_counter() - spin
    if remaining > 0:
        time.sleep(remaining)
    if spin > 0:
        while time.perf_counter() < deadline:
            pass
