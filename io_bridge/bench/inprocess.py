"""The benchmark's in-process baseline (SPEC 5: "the same controller called in-process"):
a link whose put calls the subscribers of its key at once, in the caller's thread.  It
measures what the bridge loop costs without zenoh and a second process; runs and tests
always use real zenoh sessions."""

from __future__ import annotations

from controller_service.controllers.base import Rig
from controller_service.node import ControllerNode


class _Payload:
    def __init__(self, data: bytes):
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class _Sample:
    def __init__(self, data: bytes):
        self.payload = _Payload(data)


class InProcessSession:
    """The in-process link: ``declare_publisher``, ``declare_subscriber`` and ``put`` as on a
    zenoh session."""

    def __init__(self):
        self._subscribers: dict[str, list] = {}

    def declare_publisher(self, key: str):
        session = self

        class Publisher:
            def put(self, payload: bytes) -> None:
                session.put(key, payload)

        return Publisher()

    def declare_subscriber(self, key: str, callback):
        self._subscribers.setdefault(key, []).append(callback)

        class Subscriber:
            def undeclare(self) -> None:
                pass

        return Subscriber()

    def put(self, key: str, payload: bytes) -> None:
        for callback in self._subscribers.get(key, []):
            callback(_Sample(bytes(payload)))


class InProcessController:
    """The controller side of a run (see ``io_bridge.run.controller``) called in this process:
    the configured controller on a :class:`ControllerNode` over an :class:`InProcessSession`."""

    endpoint = "in-process"

    def __init__(self):
        self._node = None

    def start(self, config, rig, run_id: str) -> InProcessSession:
        session = InProcessSession()
        self._node = ControllerNode(config.controller.name, run_id, config.controller.parameters.to_dict(),
                                    Rig(config.run.period, rig.io.settings), session)
        return session  # the node says hello when the bridge reports STARTING

    def alive(self) -> bool:
        return True

    def stop(self) -> None:
        if self._node is not None:
            self._node.close()
