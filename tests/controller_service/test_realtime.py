"""Scheduling of a loop's process: every thread pinned and raised, a background thread (the
log's writer) pinned with the loop and below it, the other threads (zenoh's) on the loop's core
or on ``io_cpu``, idle cores polling, and everything put back afterwards."""

import os
import subprocess
import sys
import threading

import pytest
from testkit import ENV, ROOT, cpu_latency_limit

from controller_service import realtime

pytestmark = pytest.mark.whole_machine  # realtime runs, the cores' idle state


@pytest.mark.parametrize("io_cpu", [None, realtime.CONTROLLER_CPU])  # the controller's, the bridge's
def test_a_background_thread_is_pinned_with_the_loop_and_below_it(io_cpu):
    stop = threading.Event()
    io_thread, writer = threading.Thread(target=stop.wait), threading.Thread(target=stop.wait)
    io_thread.start()
    writer.start()
    before = realtime.current()
    cpus = sorted(os.sched_getaffinity(0))
    cpu = cpus[realtime.BRIDGE_CPU % len(cpus)]
    try:
        got, notes = realtime.apply(realtime.Scheduling(cpu=realtime.BRIDGE_CPU, fifo=True, io_cpu=io_cpu),
                                    quiet=True, background=(writer.native_id,))
        print(f"got {got}, notes {notes}")
        for tid in (threading.get_native_id(), writer.native_id):
            assert os.sched_getaffinity(tid) == {cpu}
        assert os.sched_getaffinity(io_thread.native_id) == {cpu if io_cpu is None else cpus[io_cpu % len(cpus)]}
        if "fifo" not in got:  # a machine that does not permit SCHED_FIFO says so, and the threads stay normal
            assert any(note.startswith("fifo:") for note in notes)
            assert os.sched_getscheduler(writer.native_id) == os.SCHED_OTHER
            return
        priority = {tid: (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                    for tid in (threading.get_native_id(), io_thread.native_id, writer.native_id)}
        assert priority[threading.get_native_id()] == (os.SCHED_FIFO, realtime.FIFO_PRIORITY)
        assert priority[io_thread.native_id] == (os.SCHED_FIFO, realtime.IO_PRIORITY)
        assert priority[writer.native_id] == (os.SCHED_FIFO, realtime.BACKGROUND_PRIORITY)
        assert realtime.BACKGROUND_PRIORITY < realtime.FIFO_PRIORITY < realtime.IO_PRIORITY
    finally:
        realtime.restore(before)
        stop.set()
        io_thread.join()
        writer.join()
    assert realtime.current()[threading.get_native_id()] == before[threading.get_native_id()]


def test_poll_idle_holds_idle_cores_to_polling_until_restore():
    """``poll_idle``: a PM QoS request of 0 us, read back from the kernel, held once however
    often it is applied, and dropped by restore()."""
    before, normal = cpu_latency_limit(), realtime.current()
    assert before > 0  # no one else holds the cores awake
    try:
        got, notes = realtime.apply(realtime.Scheduling(poll_idle=True), quiet=True)
        assert (got, notes) == (["poll_idle"], [])
        assert realtime.apply(realtime.Scheduling(poll_idle=True), quiet=True)[0] == ["poll_idle"]
        assert cpu_latency_limit() == 0
    finally:
        realtime.restore(normal)
    assert cpu_latency_limit() == before


def test_poll_idle_ends_with_a_killed_process():
    """The kernel drops the request of a process killed while it holds it (SIGKILL: no cleanup)."""
    before = cpu_latency_limit()
    holder = subprocess.Popen([sys.executable, "-c", "from controller_service import realtime; import time; "
                               "print(realtime.apply(realtime.Scheduling(poll_idle=True), quiet=True)[0], flush=True); "
                               "time.sleep(60)"], stdout=subprocess.PIPE, text=True, cwd=ROOT, env=ENV)
    try:
        assert holder.stdout.readline().strip() == "['poll_idle']"
        assert cpu_latency_limit() == 0
    finally:
        holder.kill()
        holder.wait(10)
    assert cpu_latency_limit() == before


def test_poll_idle_where_not_permitted_says_so_and_holds_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(realtime, "CPU_LATENCY", str(tmp_path / "cpu_dma_latency"))  # a machine without the device
    normal = realtime.current()
    try:
        got, notes = realtime.apply(realtime.Scheduling(gc=True, poll_idle=True), who="bridge")
    finally:
        realtime.restore(normal)
    assert got == ["gc"]
    assert notes == [f"poll_idle: idle cores left to halt ({tmp_path / 'cpu_dma_latency'}: No such file or directory)"]
    assert capsys.readouterr().err == f"bridge: {notes[0]}\n"
