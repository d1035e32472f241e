"""A controller taking over from the one in control, bumplessly (``hil swap``, or a scheduled
swap, ``[[schedule]] swap = {...}``).

A :class:`Swap` goes through these phases, each change at a tick boundary:

- ``starting``: its process starts in the slot the controller in control is not in (its own
  command and hello keys and credentials, ``access.py``) and says hello.  A scheduled swap's
  process starts with the run, so that no process starts while the loop runs, and answers only
  from its shadow's first tick on (``--from-seq``).
- ``shadow`` from tick S: it gets every sensors message; its answers are decoded and checked
  like any command and logged on ``/shadow/command``, not applied (lockstep: the bridge waits
  for its answer too; realtime: its newest answer is taken as the tick begins, before the
  sensors go out).  It takes control once it has answered ``shadow_ticks`` ticks, at tick T
  (a scheduled swap: T = at / h and S = T - shadow_ticks; realtime: the first tick from then
  on after one whose answer came on time, so that the first answer it owes in control is
  likely there).
- ``blend``, ticks T .. T + B - 1 (B = ``blend_ticks``): the new controller is in control (its
  commands on ``/command``, the watchdog's); the command applied is a_j u_new + (1 - a_j)
  u_old with a_j = (j + 1) / B at tick T + j, u_old the old controller's answer (on
  ``/shadow/command``; its last one if it misses a tick).
- ``done``: the old controller is retired (``BridgeStatus.retired``) and its process ends.
- ``failed``: its process ended, its hello was refused, it sent a command the bridge rejects,
  it left a lockstep tick unanswered for ``run.stall_timeout``, or in realtime it did not take
  control within :data:`SHADOW_LIMIT` ticks more than its shadow's: it is retired and the
  controller in control keeps control.

Bumpless by a blend, not by initialising the new controller's integrators to the applied
command: the bridge cannot set the state of a controller in another process (any controller,
in any language, speaks only the wire protocol), and computed torque has no integrator whose
state would make its first command the applied one.  The blend bounds the step of the applied
command to |u_new - u_old| / B on top of the tick's own change, whatever the two controllers.
Every phase change is an event (``swap_start``, ``swap_shadow``, ``swap``, ``swap_done``,
``swap_failed``).
"""

from __future__ import annotations

import time

from controller_service.protocol.mailbox import CallbackInbox, Mailbox
from io_bridge.config.load import RunConfig
from io_bridge.config.schedule import SwapSpec
from io_bridge.run.commands import decode_command
from io_bridge.run.hello import AwaitedHello

#: realtime: ticks a shadow may last beyond its ``shadow_ticks`` before the swap fails
SHADOW_LIMIT = 2000


class Swap:
    """One controller taking over (module docstring): ``spec``, the live state it brings
    (``state``: its name, parameters and the bridge's instance of it), the tick it takes
    control at (``take_over_at``, a scheduled swap) and the request to answer (``reply(ok,
    tick, detail)``, or None)."""

    def __init__(self, spec: SwapSpec, state, take_over_at: int | None = None, reply=None):
        self.spec, self.state, self.reply = spec, state, reply
        self.take_over_at = take_over_at
        self.shadow_from = None if take_over_at is None else max(take_over_at - spec.shadow_ticks, 0)
        self.phase = "starting"
        self.slot = ""
        self.process = None
        self.inbox = None
        self.greeting = AwaitedHello()  # its hello, or why it failed to start
        self.shadow_start = self.blend_start = None  # ticks
        self.answered = 0  # ticks answered in shadow
        self.answered_seq = -1  # the newest of them
        self.on_time = False  # the last shadow tick's answer came on time
        self.last = None  # the volts of the answer the blend takes from the controller going out
        self.old_pid = 0

    @property
    def name(self) -> str:
        return self.state.controller


class Swaps:
    """The swaps of one run, one at a time, for ``bridge`` (its loop calls :meth:`before_tick`,
    :meth:`shadow`, realtime as the tick begins, lockstep after the answer of the controller in
    control, and :meth:`mix`); ``worker`` runs what must not run on the loop's thread
    (starting and ending processes, undeclaring subscribers)."""

    def __init__(self, bridge, controller, worker):
        self.bridge, self.controller, self.worker = bridge, controller, worker
        self.active: Swap | None = None
        self.waiting: list[Swap] = []  # scheduled swaps after the active one
        self.in_control = "controller"  # the slot of the controller in control

    # ---- starting (the worker's thread, or before the loop) ----

    def add(self, swap: Swap) -> None:
        """Start ``swap`` now if none is active, else after the active one."""
        if self.active is None:
            self._start(swap)
        else:
            self.waiting.append(swap)

    def _start(self, swap: Swap) -> None:
        b = self.bridge
        swap.slot = "swap" if self.in_control == "controller" else "controller"
        key = b.keys.command_swap if swap.slot == "swap" else b.keys.command
        swap.inbox = (CallbackInbox if b.realtime else Mailbox)(b.session, key)
        config = RunConfig({**b.config.to_dict(), "controller": {"name": swap.name,
                                                                  "parameters": swap.state.parameters}},
                           b.config.source, b.config.overrides)
        swap.process = self.controller.spawn(config, b.rig, b.run_id, swap.slot, swap.shadow_from or 0)
        self.active = swap  # the loop looks at it from its next tick on
        b.event_later("swap_start", f"{swap.name} started beside {b.control.state.controller}"
                      + (f", to take control at tick {swap.take_over_at}" if swap.take_over_at is not None else ""))

    def on_hello(self, slot: str, hello) -> None:
        """A hello on ``slot``'s key (zenoh's thread), for the active swap."""
        swap = self.active
        if swap is not None and swap.slot == slot:
            swap.greeting.take(hello, self.bridge.hello_verdict(hello))

    def wait_ready(self, timeout: float) -> None:
        """Block until the active swap's controller said hello (or failed), ``timeout`` s at most."""
        swap = self.active
        deadline = time.monotonic() + timeout
        while swap is not None and not swap.greeting.ready.wait(0.1):
            if swap.process.poll() is not None:
                swap.greeting.fail("its process ended before its hello")
            elif time.monotonic() > deadline:
                swap.greeting.fail(f"no hello within run.start_timeout = {timeout} s")
            else:
                self.bridge.check_interrupts()

    # ---- the loop's thread ----

    def before_tick(self, k: int) -> None:
        """Tick k begins: the active swap's shadow starts, or it takes control."""
        swap = self.active
        if swap.phase == "starting":
            due = swap.shadow_from is not None and k >= swap.shadow_from
            greeting = swap.greeting
            if due and not self.bridge.realtime and not greeting.ready.is_set():  # lockstep: the shadow waits for it
                self.wait_ready(self.bridge.config.run.start_timeout)
            if swap.process.poll() is not None:
                greeting.fail("its process ended before its hello")
            if greeting.failure:
                return self._fail(k, greeting.failure)
            if greeting.ready.is_set() and (swap.shadow_from is None or due):
                swap.phase, swap.shadow_start = "shadow", k
                self.bridge.welcome(greeting.hello.pid)
                self.bridge.event(k, "swap_shadow", f"{swap.name} in shadow from tick {k}: its commands logged on "
                                                    f"/shadow/command, not applied")
        elif swap.phase == "shadow":
            if swap.process.poll() is not None:
                return self._fail(k, "its process ended in shadow")
            if swap.answered >= swap.spec.shadow_ticks and swap.on_time and \
                    (swap.take_over_at is None or k >= swap.take_over_at):
                self._take_over(k, swap)
            elif self.bridge.realtime and k - swap.shadow_start > SHADOW_LIMIT + swap.spec.shadow_ticks:
                self._fail(k, f"it answered {swap.answered} of {swap.spec.shadow_ticks} ticks, its last "
                              f"{'on time' if swap.on_time else 'late'}, in {k - swap.shadow_start} ticks of shadow")

    def shadow(self, k: int):
        """The other controller's answer at tick k ((seq, volts) or None): in shadow counted and
        checked, in the blend kept for :meth:`mix`; None when there is none (the active swap
        failed, or its answer is late)."""
        swap = self.active
        if swap.phase not in ("shadow", "blend"):
            return None
        realtime = self.bridge.realtime
        answer = self._realtime_answer(k, swap) if realtime else self._lockstep_answer(k, swap)
        if answer is not None and answer[0] < swap.shadow_start - 1:  # a backlog from before its shadow
            answer = None
        if swap.phase == "shadow":
            swap.on_time = answer is not None and answer[0] == (k - 1 if realtime else k)
        if answer is None or answer[1] is None:
            if swap.phase == "shadow" and answer is not None:
                self._fail(k, f"its command was rejected in shadow: {answer[2]}")
            elif swap.phase == "shadow" and not realtime and k >= swap.shadow_start:
                self._fail(k, f"no answer to tick {k} within run.stall_timeout = {self.bridge.stall_timeout} s")
            return None
        seq, volts = answer[0], answer[1]
        if swap.phase == "shadow" and seq > swap.answered_seq:
            swap.answered, swap.answered_seq = swap.answered + 1, seq
        elif swap.phase == "blend":
            swap.last = volts
        return seq, volts

    def _lockstep_answer(self, k: int, swap: Swap):
        """Lockstep: the answer to tick k, waited for (``run.stall_timeout``, and not in the blend,
        where the controller going out may be gone): (seq, volts or None, why) or None."""
        waited, limit = 0.0, self.bridge.stall_timeout if swap.phase == "shadow" else 1.0
        while waited < limit:
            before = time.perf_counter()
            got = swap.inbox.get(timeout=0.1)
            waited += min(time.perf_counter() - before, 0.2)
            if got is None:
                if swap.process.poll() is not None and swap.phase == "shadow":
                    return None
                continue
            result = decode_command(got[1], self.bridge.rig.kind, self.bridge.rig.channels)
            if result.seq == k:
                return k, result.values, result.reason
        return None

    def _realtime_answer(self, k: int, swap: Swap):
        """Realtime, as tick k begins (its sensors not yet out): the newest answer received by
        now ((seq, volts or None, why) or None)."""
        newest = None
        while (got := swap.inbox.get_nowait()) is not None:
            result = decode_command(got[1], self.bridge.rig.kind, self.bridge.rig.channels)
            if result.seq is None:
                continue
            if result.values is None:
                return result.seq, None, result.reason
            if newest is None or result.seq > newest[0]:
                newest = (result.seq, result.values, result.reason)
        return newest

    def mix(self, k: int, volts):
        """The command to apply at tick k: in the blend, the new controller's ``volts`` blended
        with the old one's last; the blend's last tick ends the swap."""
        swap = self.active
        if swap is None or swap.phase != "blend":  # none, or it failed in this tick's shadow
            return volts
        j = k - swap.blend_start
        a = (j + 1) / swap.spec.blend_ticks
        if volts is not None and swap.last is not None and a < 1.0:
            volts = a * volts + (1.0 - a) * swap.last
        if j + 1 >= swap.spec.blend_ticks:
            self._done(k, swap)
        return volts

    def _take_over(self, k: int, swap: Swap) -> None:
        b = self.bridge
        old_name = b.control.state.controller
        swap.inbox = b.swap_inbox(swap.inbox)
        old = self.controller.take_over(swap.process)
        swap.process, swap.old_pid = old, b.controller_pid
        b.controller_pid = swap.greeting.hello.pid
        self.in_control = swap.slot
        b.control.state = swap.state  # what hil tune changes from now on
        swap.phase, swap.blend_start = "blend", k
        b.event(k, "swap", f"{old_name} -> {swap.name}: {swap.name} in control from tick {k} after "
                           f"{k - swap.shadow_start} ticks in shadow, its command blended in over "
                           f"{swap.spec.blend_ticks} ticks")

    def _done(self, k: int, swap: Swap) -> None:
        self.bridge.event(k, "swap_done", f"{swap.name} alone in control from tick {k + 1}; the controller before it "
                                          "retired")
        self._finish(swap, swap.old_pid, f"{swap.name} in control from tick {swap.blend_start}, alone from tick "
                                         f"{k + 1}")

    def _fail(self, k: int, why: str) -> None:
        swap = self.active
        swap.phase = "failed"
        self.bridge.event(k, "swap_failed", f"{swap.name} not switched in ({why}); "
                                            f"{self.bridge.control.state.controller} keeps control")
        hello = swap.greeting.hello
        self._finish(swap, hello.pid if hello is not None else 0, f"{swap.name} not switched in: {why}")

    def _finish(self, swap: Swap, retired_pid: int, outcome: str) -> None:
        """The active swap is over: the controller it leaves out retired, its subscriber and
        process ended off the loop's thread, the request answered, the next swap started."""
        if swap.phase != "failed":
            swap.phase = "done"
        self.active = None
        if retired_pid:
            self.bridge.retire(retired_pid)
        inbox, process = swap.inbox, swap.process
        self.worker.submit(lambda: (inbox.undeclare(), self.controller.end(process)))
        if swap.reply is not None:
            tick = swap.blend_start if swap.blend_start is not None else self.bridge.tick
            self.worker.submit(lambda: swap.reply(swap.phase == "done", tick, outcome))
        if self.waiting:
            following = self.waiting.pop(0)
            self.worker.submit(lambda: self._start(following))

    def close(self) -> None:
        """The run ended: an active swap's subscriber goes (its process ends with the run's)."""
        swap, self.active = self.active, None
        if swap is not None:
            swap.inbox.undeclare()
            if swap.reply is not None:
                swap.reply(False, self.bridge.tick, f"{swap.name} not switched in: the run ended first")

