"""The live view's frames: what the bridge publishes on ``hil/<run_id>/view`` for a viewer to
watch, and how a viewer reads a frame back.

The bridge's side is a tap on the run log's writer (:attr:`RunLogWriter.tap`): it sees every
record on the writer's thread once written, never on the loop's, and publishes every
:data:`EVERY`-th tick's records (the 3D scene's 50 Hz at 1 ms), each tick as one
:class:`ViewFrame` of the log's own serialised bytes, with the occasional records (``/events``,
``/status``) that came since the last frame.  Its zenoh publisher drops what the link cannot
take at once (``CongestionControl.DROP``, low priority): the view may lose frames, the log
never loses a record.  Frames are offered from every run that has a link of its own, so that a
viewer may join at any time (``hil view RUN_ID``); while no viewer's subscription matches, no
frame is built (zenoh's matching status, looked at once per frame tick).  ``hil bench view``
measured what that costs.
"""

from __future__ import annotations

from collections import deque

import zenoh
from google.protobuf import descriptor_pool, message_factory

from controller_service.protocol import messages, wire_pb2  # noqa: F401  (wire_pb2: its types in the pool)
from controller_service.protocol.keys import keys
from io_bridge.log import log_pb2  # noqa: F401  (its types in the pool)

EVERY = 20  # ticks between frames: 50 Hz at 1 ms, the rate of the 3D scene
TOPICS = ("/sensors", "/command", "/truth", "/timing")  # a tick's records a viewer uses (no /tf, /scene)
OCCASIONAL = ("/events", "/status")  # records held for the next frame; a /status goes out at once
MAX_HELD = 256  # occasional records held; beyond, the oldest go


class FramePublisher:
    """The log writer's tap that publishes view frames of run ``run_id`` on ``session``
    (module docstring); ``period`` [s] is the run's tick."""

    def __init__(self, session, run_id: str, period: float):
        self._pub = session.declare_publisher(keys(run_id).view, congestion_control=zenoh.CongestionControl.DROP,
                                              priority=zenoh.Priority.DATA_LOW)
        self._tick_ns = int(round(period * 1e9))
        self._held: deque = deque(maxlen=MAX_HELD)
        self.seq = 0  # frames published
        self.closed = False

    @property
    def watched(self) -> bool:
        """Whether a viewer's subscription matches the frames' key now."""
        try:
            return not self.closed and self._pub.matching_status.matching
        except zenoh.ZError:  # the session closed as the run ended
            self.closed = True
            return False

    def __call__(self, records: list) -> None:
        """The records the log just wrote, (topic, type, bytes, log time [ns]) each (the writer's thread)."""
        topic, _, _, log_time = records[0]
        if topic in OCCASIONAL:
            self._held.extend(records)
            if topic == "/status":
                self._publish([])
        elif (log_time + self._tick_ns // 2) // self._tick_ns % EVERY == 0:  # tick k's records, k = EVERY j
            self._publish([r for r in records if r[0] in TOPICS])

    def _publish(self, records: list) -> None:
        if not self.watched:
            return
        frame = messages.ViewFrame(seq=self.seq)
        for topic, type_name, data, _ in (*self._held, *records):
            frame.records.add(topic=topic, type=type_name, data=data)
        self._held.clear()
        try:
            self._pub.put(frame.SerializeToString())
        except zenoh.ZError:  # the session closed as the run ended: the view is over, the log goes on
            self.closed = True
            return
        self.seq += 1

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._pub.undeclare()


_POOL = descriptor_pool.Default()
_CLASSES: dict[str, type] = {}


def records_of(payload: bytes) -> tuple[int, list]:
    """(seq, [(topic, decoded message), ...]) of a view frame; a record of a type this side does
    not know is left out."""
    frame = messages.decode(messages.ViewFrame, payload)
    out = []
    for record in frame.records:
        cls = _CLASSES.get(record.type)
        if cls is None:
            try:
                cls = _CLASSES[record.type] = message_factory.GetMessageClass(_POOL.FindMessageTypeByName(record.type))
            except KeyError:
                continue
        message = cls()
        message.ParseFromString(record.data)
        out.append((record.topic, message))
    return frame.seq, out
