"""The controller side of a run in the bridge's own process (the "in-process" runs of
docs/performance.md#runtime): a link whose put calls the subscribers of its key at once, in the
caller's thread, and the configured controller on a ``ControllerNode`` over it.

A lockstep run gives the same data on it as with the controller in its own process over
zenoh (the bridge puts the same bytes whatever the link); ``hil bench runtime`` and ``hil
bench log`` use it to measure what the bridge loop costs without zenoh and a second process.
``hil run`` always starts the controller in its own process
(``io_bridge.run.controller.ControllerProcess``)."""

from __future__ import annotations

import queue

from controller_service.node import ControllerNode


class _Bytes:
    def __init__(self, data: bytes):
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class _Sample:
    def __init__(self, data: bytes, attachment: bytes | None):
        self.payload = _Bytes(data)
        self.attachment = None if attachment is None else _Bytes(attachment)


class _Channel:
    """A subscriber declared with a handler: samples queued, taken by ``recv``/``try_recv``."""

    def __init__(self):
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self.put = self._queue.put

    def recv(self):
        return self._queue.get()

    def try_recv(self):
        try:
            return self._queue.get_nowait()
        except queue.Empty:
            return None

    def undeclare(self) -> None:
        pass


class InProcessSession:
    """The in-process link: ``declare_publisher``, ``declare_subscriber`` (a callback, or a
    handler: then the subscriber queues) and ``put`` as on a zenoh session; publisher options
    (congestion control, priority, locality) mean nothing here."""

    def __init__(self):
        self._subscribers: dict[str, list] = {}

    def declare_publisher(self, key: str, **options):
        session = self

        class Publisher:
            def put(self, payload: bytes, attachment: bytes | None = None) -> None:
                session.put(key, payload, attachment)

            def undeclare(self) -> None:
                pass

        return Publisher()

    def declare_subscriber(self, key: str, handler):
        if callable(handler):
            self._subscribers.setdefault(key, []).append(handler)

            class Subscriber:
                def undeclare(self) -> None:
                    pass

            return Subscriber()
        channel = _Channel()
        self._subscribers.setdefault(key, []).append(channel.put)
        return channel

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        for callback in self._subscribers.get(key, []):
            callback(_Sample(bytes(payload), attachment))


class InProcessController:
    """The controller side of a run (see ``io_bridge.run.controller``) called in this process:
    the configured controller on a :class:`ControllerNode` over an :class:`InProcessSession`."""

    endpoint = "in-process"

    def __init__(self):
        self._node = None

    def start(self, config, rig, run_id: str) -> InProcessSession:
        session = InProcessSession()
        self._node = ControllerNode(config.controller.name, run_id, config.controller.parameters.to_dict(),
                                    rig.controller_rig(), session)
        return session  # the node says hello when the bridge reports STARTING

    def alive(self) -> bool:
        return True

    def stop(self, wait: bool = True) -> None:
        """Close the node (it ends with the bridge's call: nothing to wait for, ``wait`` or not)."""
        if self._node is not None:
            self._node.close()
