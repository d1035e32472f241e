"""Scheduling of a loop's process: every thread pinned and raised, a background thread (the
log's writer) pinned with the loop and below it, the other threads (zenoh's) on the loop's core
or on ``io_cpu``, and everything put back afterwards."""

import os
import threading

import pytest

from controller_service import realtime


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
