"""The bridge's side of a live run: the control queryable (``hil/<run_id>/control``), which
admits only the run's operator (``access.py``).  A request is checked on zenoh's thread as it
arrives (:mod:`io_bridge.live.tuning`) and answered at once when it cannot be done; a good one
waits for the loop, which applies it at the next tick boundary (:meth:`Control.apply`, when
:attr:`Control.due`: one comparison a tick) and answers with the tick it took effect at.
Scheduled changes (``[[schedule]]``) go through the same path at their tick, so a lockstep
run with them is the same run every time."""

from __future__ import annotations

import json
import threading
from collections import deque

from controller_service.protocol import messages
from io_bridge.config.load import RunConfig
from io_bridge.errors import ConfigError
from io_bridge.live.tuning import Plan, first_line, plan


class Control:
    """The control of ``bridge`` (a :class:`~io_bridge.run.bridge.Bridge`)."""

    def __init__(self, bridge, session, key: str):
        self.bridge = bridge
        self._lock = threading.Lock()
        self._pending: deque = deque()  # (query or None, Plan or swap request)
        self.due = False  # a request waits for the next tick boundary
        self.controller_settings: list[tuple[str, object]] = []  # for the next sensors message
        self._queryable = session.declare_queryable(key, self._on_query)

    def close(self) -> None:
        self._queryable.undeclare()
        with self._lock:
            pending, self._pending = list(self._pending), deque()
            self.due = False
        for query, _ in pending:
            if query is not None:
                _reply(query, messages.ControlReply(ok=False, error="the run ended before the request's tick"))

    # ---- zenoh's thread ----

    def _on_query(self, query) -> None:
        try:
            request = messages.decode(messages.ControlRequest, query.payload.to_bytes() if query.payload else b"")
        except messages.WireError as exc:
            _reply(query, messages.ControlReply(ok=False, error=f"not a ControlRequest: {exc}"))
            return
        if request.status:
            _reply(query, messages.ControlReply(ok=True, tick=self.bridge.tick,
                                                status_json=json.dumps(self.bridge.status())))
            return
        if request.HasField("swap"):
            self.bridge.swaps.request(query, request.swap)
            return
        try:
            with self._lock:  # one check at a time against the run as it stands
                checked = plan(self.bridge, [(s.key, s.value) for s in request.set])
        except ConfigError as exc:
            _reply(query, messages.ControlReply(ok=False, error=first_line(exc)))
            return
        self.submit(checked, query)

    def submit(self, checked: Plan, query=None) -> None:
        with self._lock:
            self._pending.append((query, checked))
            self.due = True

    # ---- the loop's thread, at a tick boundary ----

    def apply(self, tick: int) -> None:
        """Apply every request waiting: its changes, its events, its answer."""
        with self._lock:
            pending, self._pending = list(self._pending), deque()
            self.due = False
        for query, checked in pending:
            changes = []
            try:
                for change in checked.changes:
                    change.apply(tick)
                    if change.controller is not None:
                        self.controller_settings.append(change.controller)
                    changes.append(messages.Change(key=change.key, old=change.old, new=change.new, tick=tick))
                    self.bridge.event(tick, "tune", f"{change.key}: {change.old} -> {change.new}")
            except (ValueError, RuntimeError) as exc:  # the FMU refused a value: what was applied stays logged
                if query is not None:
                    _reply(query, messages.ControlReply(ok=False, error=f"{checked.changes[len(changes)].key}: {exc}",
                                                        tick=tick, changes=changes))
                continue
            if checked.config is not None:
                self.bridge.config = RunConfig(checked.config.to_dict(), self.bridge.config.source,
                                               self.bridge.config.overrides)
            if query is not None:
                _reply(query, messages.ControlReply(ok=True, tick=tick, changes=changes))

    def take_controller_settings(self) -> list[tuple[str, object]]:
        out, self.controller_settings = self.controller_settings, []
        return out


def _reply(query, reply) -> None:
    try:
        query.reply(query.key_expr, reply.SerializeToString())
    except Exception:  # noqa: BLE001 -- an operator that went away takes no answer
        pass
    finally:
        query.drop()
