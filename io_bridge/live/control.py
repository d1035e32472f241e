"""The bridge's side of a live run: its control queryable (``hil/<run_id>/control``, which
zenoh's access control opens to the run's operator only, ``access.py``) and its schedule.

A request is decoded on zenoh's thread and handed to the run's :class:`Worker`, which checks
it (:mod:`io_bridge.live.tuning`) against the run as it stands and answers at once when it
cannot be done; a good one waits for the loop, which applies it at the next tick boundary
(:meth:`Control.apply`, when ``k >= next_due``: one comparison a tick) and answers with the
tick it took effect at.  One request is applied before the next is checked.  A scheduled
``set`` is checked again and applied at its own tick, on the loop's thread, so that a lockstep
run with a schedule is the same run every time.
"""

from __future__ import annotations

import heapq
import itertools
import json
import queue
import threading
from typing import Callable

from controller_service.protocol import messages
from controller_service.controllers.registry import resolve
from io_bridge.config.schedule import BLEND_TICKS, SHADOW_TICKS, Entry, SwapSpec
from io_bridge.errors import ConfigError
from io_bridge.live.tuning import LiveState, config_after, controller_error, first_line, literal, live_io, plan

NEVER = 1 << 62  # a tick no run reaches
ANSWER_WITHIN = 10.0  # s of wall clock a checked request waits for its tick boundary


class Worker:
    """A thread that runs, in order, what must not run on the loop's thread (checks of requests,
    starting and ending processes).  The bridge schedules it as its log's writer (below the
    loop, on its core: ``realtime.apply``'s background), so that it holds the GIL only while
    the loop waits."""

    def __init__(self, name: str = "live-worker"):
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def thread_id(self) -> int:
        return self._thread.native_id

    def _run(self) -> None:
        while (job := self._queue.get()) is not None:
            try:
                job()
            except Exception as exc:  # noqa: BLE001 -- one job's failure must not end the others
                print(f"hil: live request failed: {exc!r}", flush=True)

    def submit(self, job: Callable[[], object]) -> None:
        self._queue.put(job)

    def close(self, timeout: float = 10.0) -> None:
        """Run the jobs submitted so far, then end."""
        self._queue.put(None)
        self._thread.join(timeout)


class Control:
    """The control of ``bridge`` (a :class:`~io_bridge.run.bridge.Bridge`): its live state
    (``state``, changed on the loop's thread only), the actions due at tick boundaries, and the
    controller settings for the next sensors message out."""

    def __init__(self, bridge, state: LiveState, schedule: list[Entry], worker: Worker):
        self.bridge, self.state, self.worker = bridge, state, worker
        self.next_due = NEVER
        self._due: list = []  # heap of (tick, n, action(k))
        self._count = itertools.count()
        self._lock = threading.Lock()
        self.settings: list = []  # messages.Setting s the next sensors message out carries
        self._queryable = None
        h = bridge.period
        for entry in schedule:
            if entry.settings:
                self.at(int(round(entry.at / h)), lambda k, entry=entry: self._scheduled(k, entry))

    def open(self, session, key: str) -> None:
        self._queryable = session.declare_queryable(key, self._on_query)

    def close(self) -> None:
        """No more requests; the ones waiting are answered."""
        if self._queryable is not None:
            self._queryable.undeclare()
        with self._lock:
            due, self._due, self.next_due = self._due, [], NEVER
        for _, _, action in due:
            getattr(action, "cancel", lambda: None)()

    # ---- the actions due at tick boundaries ----

    def at(self, tick: int, action: Callable[[int], None]) -> None:
        """Run ``action(k)`` on the loop's thread at the first tick boundary k >= ``tick``."""
        with self._lock:
            heapq.heappush(self._due, (tick, next(self._count), action))
            self.next_due = self._due[0][0]

    def apply(self, k: int) -> None:
        """The loop's thread, tick k begins: every action due."""
        with self._lock:
            ready = []
            while self._due and self._due[0][0] <= k:
                ready.append(heapq.heappop(self._due)[2])
            self.next_due = self._due[0][0] if self._due else NEVER
        for action in ready:
            action(k)

    def take_settings(self) -> list:
        out, self.settings = self.settings, []
        return out

    def _apply(self, k: int, checked) -> list:
        """Apply ``checked`` (a Plan) at tick k: its changes, the live state after them, an event
        per change; the Change messages."""
        changes = []
        for change in checked.changes:
            change.old = literal(change.apply())
            if change.controller is not None:
                name, value = change.controller
                self.settings.append(messages.Setting(key=name, value_json=json.dumps(value)))
            changes.append(messages.Change(key=change.key, old=change.old, new=change.new, tick=k))
            self.bridge.event(k, "tune", f"{change.key}: {change.old} -> {change.new}")
        if checked.state is not None:
            self.state = checked.state
        return changes

    def _scheduled(self, k: int, entry: Entry) -> None:
        try:
            self._apply(k, plan(self.bridge, self.state, list(entry.settings)))
        except (ConfigError, ValueError, RuntimeError) as exc:
            why = first_line(exc) if isinstance(exc, ConfigError) else str(exc)
            self.bridge.event(k, "tune_failed", f"{entry.where}: {why}; nothing changed")

    # ---- requests: zenoh's thread, then the worker's ----

    def _on_query(self, query) -> None:
        try:
            request = messages.decode(messages.ControlRequest, query.payload.to_bytes() if query.payload else b"")
        except messages.WireError as exc:
            return _reply(query, messages.ControlReply(ok=False, error=f"not a ControlRequest: {exc}"))
        self.worker.submit(lambda: self._serve(query, request))

    def _serve(self, query, request) -> None:
        if request.status:
            return self._status(query)
        if request.HasField("swap"):
            return self._swap(query, request.swap)
        try:
            settings = [(s.key, json.loads(s.value_json)) for s in request.set]
            checked = plan(self.bridge, self.state, settings)
        except json.JSONDecodeError as exc:
            return _reply(query, messages.ControlReply(ok=False, error=f"a value is not JSON: {exc}"))
        except ConfigError as exc:
            return _reply(query, messages.ControlReply(ok=False, error=first_line(exc)))
        done = threading.Event()

        def action(k: int) -> None:
            try:
                _reply(query, messages.ControlReply(ok=True, tick=k, changes=self._apply(k, checked)))
            except (ValueError, RuntimeError) as exc:  # the FMU refused a value: what was applied stays logged
                _reply(query, messages.ControlReply(ok=False, tick=k, error=str(exc)))
            finally:
                done.set()

        action.cancel = lambda: (_reply(query, messages.ControlReply(
            ok=False, error="the run ended before the request's tick")), done.set())
        self.at(0, action)
        done.wait(ANSWER_WITHIN)  # the next request is checked against the run with this one applied

    def _swap(self, query, swap) -> None:
        """A live swap, checked here (its controller, its parameters by its own checks) and
        answered once it is done or has failed."""
        def reply(ok: bool, tick: int, detail: str) -> None:
            _reply(query, messages.ControlReply(ok=ok, tick=tick, error="" if ok else detail,
                                                status_json=json.dumps({"swap": detail})))

        try:
            parameters = json.loads(swap.parameters_json or "{}")
            controller = resolve(swap.controller)
            if getattr(controller, "kind", None) != self.bridge.rig.kind:
                raise ValueError(f"{swap.controller} does not control this run's plant ({self.bridge.rig.kind})")
            state = LiveState.of(swap.controller, parameters, self.state.rig)
        except (ValueError, TypeError, KeyError, json.JSONDecodeError) as exc:
            return reply(False, self.bridge.tick, "{}: {}".format(*controller_error(exc, "controller")))
        spec = SwapSpec(swap.controller, parameters, swap.shadow_ticks or SHADOW_TICKS, swap.blend_ticks or BLEND_TICKS)
        self.bridge.request_swap(spec, state, reply)

    def _status(self, query) -> None:
        """The run's status: tick, counters and plant values read at a tick boundary, the rest here."""
        got, done = {}, threading.Event()

        def read(k: int) -> None:
            got.update(self.bridge.status(k))
            done.set()

        read.cancel = done.set
        self.at(0, read)
        if not done.wait(ANSWER_WITHIN) or not got:
            return _reply(query, messages.ControlReply(ok=False, error="the run did not reach a tick boundary"))
        state = self.state
        got["tunable"] = {**{f"controller.parameters.{k}": v for k, v in state.tunables().items()},
                          **got.pop("plant"), **self._io_values(state)}
        _reply(query, messages.ControlReply(ok=True, tick=got["tick"], status_json=json.dumps(got)))

    def _io_values(self, state: LiveState) -> dict:
        return live_io(config_after(self.bridge.config, state.io_overrides))


def _reply(query, reply) -> None:
    try:
        query.reply(query.key_expr, reply.SerializeToString())
    except Exception:  # noqa: BLE001 -- an operator that went away takes no answer
        pass
    finally:
        query.drop()
