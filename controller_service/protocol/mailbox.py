"""A subscriber read from the caller's own thread (a FIFO handler and ``recv()``, as zenoh's
``z_ping``), with a timeout zenoh's ``recv()`` lacks.

``hil bench transport`` measured this against a Python callback feeding a queue (round trips
of the run's secured loopback link, variants taking turns, load 8-10 on 2 cores): 14-35 us
less at the median of paired turns in two runs of three; pinning and SCHED_FIFO
(``controller_service.realtime``) took 200 us off the median and cut p99 from 11-16 ms to
0.7-0.8 ms.  A waker thread puts an empty sample with attachment ``WAKE`` on the same key,
delivered to this session only (``Locality.SESSION_LOCAL``: it never reaches the link), every
``poll`` seconds, so that a blocked :meth:`Mailbox.get` returns to look at its timeout.
Publishers of the loop use :func:`loop_publisher`: ``CongestionControl.BLOCK`` and
``Priority.REAL_TIME``; express (no batching) measured +8 to +100 us, so it is off.
"""

from __future__ import annotations

import queue
import threading
import time

import zenoh

WAKE = b"wake"
DEPTH = 1024  # samples a FIFO handler holds (about a second of commands at 1 kHz)


def loop_publisher(session, key: str):
    """A publisher of the loop's messages: blocking congestion control, real-time priority."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     priority=zenoh.Priority.REAL_TIME)


def blocking_publisher(session, key: str):
    """A publisher whose puts wait for room rather than drop (zenoh's default drops when congested)."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


class Mailbox:
    """Samples of ``key`` on ``session``, taken by the caller: :meth:`get` (blocking, with a
    timeout of ``poll`` granularity) and :meth:`get_nowait`, each (received perf_counter [s],
    payload bytes) or None."""

    def __init__(self, session, key: str, poll: float = 0.1):
        self.poll = poll
        self._sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(DEPTH))
        self._waker_pub = session.declare_publisher(key, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        self._stop = threading.Event()
        self._waker = threading.Thread(target=self._wake, name=f"mailbox-waker {key}", daemon=True)
        self._waker.start()

    def _wake(self) -> None:
        while not self._stop.wait(self.poll):
            try:
                self._waker_pub.put(b"", attachment=WAKE)
            except zenoh.ZError:  # the session closed under it (the run ended with an error): nothing to wake
                return

    @staticmethod
    def _is_wake(sample) -> bool:
        attachment = sample.attachment
        return attachment is not None and attachment.to_bytes() == WAKE and not sample.payload.to_bytes()

    def get(self, timeout: float):
        """The next sample's (received, payload), None after ``timeout`` s (give or take ``poll``)."""
        end = time.perf_counter() + timeout
        while True:
            sample = self._sub.try_recv()
            if sample is None:
                if time.perf_counter() >= end:
                    return None
                sample = self._sub.recv()
            if not self._is_wake(sample):
                return time.perf_counter(), sample.payload.to_bytes()
            if time.perf_counter() >= end:
                return None

    def get_nowait(self):
        """A sample already received, or None."""
        while (sample := self._sub.try_recv()) is not None:
            if not self._is_wake(sample):
                return time.perf_counter(), sample.payload.to_bytes()
        return None

    def undeclare(self) -> None:
        self._stop.set()
        self._waker.join()
        self._waker_pub.undeclare()
        self._sub.undeclare()


class CallbackInbox:
    """The same interface fed by a callback on zenoh's thread, which stamps each sample as it
    arrives: for a loop that sleeps between looks (realtime), so that a latency counts to the
    sample's arrival, not to the next look."""

    def __init__(self, session, key: str):
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._sub = session.declare_subscriber(key, self._arrived)

    def _arrived(self, sample) -> None:
        self._queue.put((time.perf_counter(), sample.payload.to_bytes()))

    def get(self, timeout: float):
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def get_nowait(self):
        # the one reader: not empty stays not empty (an empty queue's exception costs 1 us a tick)
        return None if self._queue.empty() else self._queue.get_nowait()

    def undeclare(self) -> None:
        self._sub.undeclare()
