"""The io_bridge loop: owns the clock, steps the plant FMU, publishes sensors, takes
commands, keeps the watchdog, and logs every tick to MCAP.

Tick k (period h, simulated time t_k = k h):
  1. sense the plant at t_k, publish sensors(seq = k);
  2. get a command: lockstep waits for the one answering k; realtime (absolute 1 ms
     deadlines) takes the newest received, which should answer k - 1 (one period to
     compute, as on the rig), holds the last one otherwise and counts k - 1 late;
  3. command -> filter, saturation, DAC -> FMU input, step the FMU from t_k to t_k + h;
  4. log sensors (without the reference, a function of the config and time that readers
     recompute), command, ground truth and timing of tick k: lockstep while it waits for the
     answer to k + 1; realtime REALTIME_LOG_EVERY ticks at a time, each once its answer had
     its chance (at the end of tick k + 1 or later); the records are built and written on the
     log's thread (``RunLogWriter.write_later``).
SIGINT and SIGTERM (``interrupts``, a flag set by io_bridge.run.interrupts) are looked at
between ticks and while the bridge waits; a log the disk refuses (``LogWriteError``) ends the
run the same way, with the rest of the log left as it stands.
Live changes (``io_bridge.live``: ``hil tune``, ``hil status``, ``[[schedule]]``) are applied
at the start of a tick, when one is due (one comparison a tick); a swap (``io_bridge.run.swap``)
adds its shadow controller's answer to the tick while one is under way.
The watchdog trips when no valid command came for ``watchdog_timeout`` seconds of the run's
clock (realtime: the wall clock; lockstep: simulated time, so the trip tick is deterministic),
when a lockstep answer takes longer than ``stall_timeout`` wall-clock seconds (a hung
controller: the simulated clock stands still while it waits, so machine load alone must not
trip it), or when the controller process has exited.  Every output then goes to its safe
value (valves 0 V, closed centre), the plant keeps running for ``run.hold_after_abort``
simulated seconds so the log shows what the rig did, and the run ends aborted.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


from controller_service import realtime
from controller_service.protocol import messages
from controller_service.protocol.keys import keys
from controller_service.protocol.mailbox import CallbackInbox, Mailbox, blocking_publisher, loop_publisher
from io_bridge.log import log_pb2
from io_bridge.log.writer import LogWriteError, RunLogWriter
from io_bridge.config.faults import faults_of
from io_bridge.config.schedule import schedule_of
from io_bridge.live.control import Control, Worker
from io_bridge.live.tuning import LiveState
from io_bridge.run.commands import decode_command
from io_bridge.run.faults import FaultSchedule
from io_bridge.run.hello import AwaitedHello
from io_bridge.run.plant import PlantError, PlantFMU
from io_bridge.run.swap import Swap, Swaps
from io_bridge.run.ticks import RING, RecentTicks, StageClock, TimingStat

LIVENESS_EVERY = 10  # realtime: ticks between checks that the controller process still runs
LIVENESS_POLL = 0.1  # s of wall clock between checks that a silent controller process still runs
#: ticks handed to the log's writer at once in realtime (lockstep: every tick, in the wait for
#: the answer, which one tick's records fill): a hand-over wakes the writer, whose work then
#: cools the loop's caches.  Ten at once took 8-12 us off the work p50 and mean of a realtime
#: PI run; their records are about 0.25 ms of the writer's (`hil bench log`), well inside the
#: idle part of a period
REALTIME_LOG_EVERY = 10
GIL_SWITCH_INTERVAL = 50e-6  # s: lets zenoh's callback thread and the log's writer in quickly between the loop's calls
#: the stages of a tick in their order, each timed from the end of the one before
#: (StageClock): sense the plant, encode the sensors, publish them, take the command
#: (lockstep: log the previous tick's records, ``wait`` for the answer, then decode it;
#: realtime: decode the newest received), actuate (filter, DAC, FMU input), the FMU step,
#: read its outputs and events; realtime logs the ticks before this one last, with their
#: answers' timing and lateness, off the path from the command to the FMU (every
#: REALTIME_LOG_EVERY ticks: the stage is empty in the others).  Either way the records go to
#: the log's writer thread as one batch just before the loop waits.  Last, the next
#: tick's reference is made ready (a new block every REFERENCE_BLOCK ticks, rig.py).
STAGES = {"lockstep": ("sense", "encode", "publish", "log", "wait", "command", "actuate", "step", "outputs",
                       "reference"),
          "realtime": ("sense", "encode", "publish", "command", "actuate", "step", "outputs", "log", "reference")}
Status = messages.BridgeStatus


@dataclass
class RunResult:
    status: str  # completed | aborted | failed
    reason: str
    ticks: int
    wall_time: float  # s of wall clock from tick 0 to the end of the run
    startup_time: float  # s of wall clock until the controller said hello
    counters: dict[str, int] = field(default_factory=dict)
    timing: dict[str, TimingStat] = field(default_factory=dict)  # jitter, latency, step, compute [s]
    stages: dict[str, TimingStat] = field(default_factory=dict)  # STAGES and work (outside the wait) [s]
    scheduling: list[str] = field(default_factory=list)  # what the bridge got of run.scheduling
    log: Path | None = None  # the run's MCAP log (set by io_bridge.run.launch)
    controller_hung: bool = False  # aborted by a controller alive that answered nothing

    @property
    def ok(self) -> bool:
        return self.status == "completed"


class Aborted(Exception):
    """The run must stop: watchdog, lost controller, a signal (reason in args[0]); ``hung``:
    the controller in control is alive but answers nothing."""

    def __init__(self, reason: str, hung: bool = False):
        super().__init__(reason)
        self.hung = hung


class _NoInterrupts:
    reason = None


class Bridge:
    """One run of one plant against one controller.  ``session`` is an open zenoh session,
    ``controller_alive`` a callable telling whether the controller process still runs,
    ``controller`` the controller side (:class:`~io_bridge.run.controller.ControllerProcess`:
    faults and swaps act on it), ``live`` the run's live state (``io_bridge.live.tuning``) with
    ``swap_states``, the live state of each scheduled swap's controller, in time order."""

    def __init__(self, config, rig, plant: PlantFMU, log: RunLogWriter, session, run_id: str,
                 controller_alive=lambda: True, progress=None, interrupts=_NoInterrupts(), controller=None,
                 live=None, swap_states=()):
        self.config, self.rig, self.plant, self.log = config, rig, plant, log
        self.run_id = run_id
        self.period = config.run.period
        self.n_ticks = int(round(config.run.duration / self.period))
        self.realtime = config.run.mode == "realtime"
        self.watchdog = config.run.watchdog_timeout
        self.stall_timeout = config.run.stall_timeout
        self.controller_alive = controller_alive
        self.faults = FaultSchedule(faults_of(config), rig, self.period, config.io.seed, controller)
        self.hold_after_abort = config.run.hold_after_abort
        self.progress = progress
        self.interrupts = interrupts
        self.keys = keys(run_id)
        self.counters = dict(rejected_commands=0, clamped_commands=0, late_commands=0, missing_commands=0,
                             ahead_commands=0, overrun_ticks=0)
        self._hello = AwaitedHello()  # the first controller's, before tick 0
        self.session = session
        self.layout = rig.layout(run_id)
        self._layout = self.layout.SerializeToString()
        self._sensor_pub = loop_publisher(session, self.keys.sensors)
        self._status_pub = blocking_publisher(session, self.keys.status)  # a final status must not be dropped
        self._layout_pub = blocking_publisher(session, self.keys.layout)
        # lockstep blocks on the answer: taken in this thread (one hand-off less); realtime
        # sleeps between looks: stamped on arrival by zenoh's thread
        self._inbox = (CallbackInbox if self.realtime else Mailbox)(session, self.keys.command)
        self._subs = [session.declare_subscriber(self.keys.hello, self._on_hello),
                      session.declare_subscriber(self.keys.hello_swap, self._on_swap_hello)]
        self.scheduling = realtime.Scheduling.of(config.run.scheduling, realtime.BRIDGE_CPU,
                                                 fifo_allowed=self.realtime, io_cpu=realtime.CONTROLLER_CPU)
        self._clock = StageClock(STAGES[config.run.mode], wait=None if self.realtime else "wait")
        self.timing = {name: TimingStat() for name in ("jitter", "latency", "step", "compute")}
        self._ticks = RecentTicks()
        self._answers = 0  # ticks that got an answer
        self._tick = 0  # the tick being worked on
        self._pending: list[tuple] = []  # arguments of _log_tick for stepped ticks not yet written
        self._start: float | None = None  # perf_counter time of tick 0
        self.controller_pid = 0  # of the controller in control, as its hello says
        self.worker = Worker()
        live = live or LiveState.of(config.controller.name, config.controller.parameters.to_dict(), rig.controller_rig())
        self.control = Control(self, live, schedule_of(config), self.worker)
        self.swaps = Swaps(self, controller, self.worker)
        h = self.period
        for entry, state in zip([e for e in schedule_of(config) if e.swap is not None], swap_states):
            self.swaps.add(Swap(entry.swap, state, take_over_at=int(round(entry.at / h))))
        if getattr(controller, "credentials", None) is not None:  # a link of its own: the run has an operator
            self.control.open(session, self.keys.control)

    # ---- zenoh callbacks (zenoh's threads) ----

    def _on_hello(self, sample) -> None:
        """A hello starts the run when it names this run's layout (a built-in plant's also with
        none); any other is answered with the layout.  Once the run runs, a hello on this key
        is a swap's."""
        try:
            hello = messages.decode(messages.ControllerHello, sample.payload.to_bytes())
        except messages.WireError:
            return
        if self._hello.ready.is_set():
            self.swaps.on_hello("controller", hello)
        else:
            self._hello.take(hello, self.hello_verdict(hello))

    def _on_swap_hello(self, sample) -> None:
        try:
            self.swaps.on_hello("swap", messages.decode(messages.ControllerHello, sample.payload.to_bytes()))
        except messages.WireError:
            return

    def hello_verdict(self, hello) -> str:
        """"ok" for a hello naming this run's layout (a built-in plant's also none); "layout"
        when it names none or another (the layout goes out again); else why it is refused."""
        if not messages.speaks_this_major(hello):
            return f"the controller speaks protocol {hello.protocol!r}; this bridge speaks {messages.PROTOCOL_REVISION}"
        if hello.layout_id == self.layout.layout_id or (hello.layout_id == 0 and self.rig.kind != "channels"):
            return "ok"
        self._layout_pub.put(self._layout)
        return "layout"

    # ---- helpers ----

    def _status(self, state, tick: int, reason: str = "", retired=(), welcomed=()) -> None:
        """Publish the run's state to the controller, and log it while the log takes writes (a
        failed log is noticed by the next tick's records)."""
        msg = messages.bridge_status(self.run_id, state, tick, reason, **self.counters)
        msg.retired.extend(retired)
        msg.welcomed.extend(welcomed)
        self._status_pub.put(msg.SerializeToString())
        self._on_the_way_out(self.log.write, "/status", msg, int(round(tick * self.period * 1e9)))

    def _on_the_way_out(self, write, *args) -> None:
        """A log write while a run ends: skipped once the log has failed, its failure kept."""
        if self.log.error is None:
            try:
                write(*args)
            except LogWriteError:
                pass

    def check_interrupts(self) -> None:
        if self.interrupts.reason:
            raise Aborted(self.interrupts.reason)

    def event(self, seq: int, kind: str, detail: str) -> None:
        """Log an event at tick ``seq`` (the loop's thread)."""
        t = seq * self.period
        self.log.write("/events", log_pb2.RunEvent(time=t, kind=kind, detail=detail, seq=seq), int(round(t * 1e9)))

    def event_later(self, kind: str, detail: str) -> None:
        """An event from another thread, logged at the next tick boundary."""
        self.control.at(0, lambda k: self.event(k, kind, detail))

    # ---- live: what control and swaps ask of the run ----

    @property
    def tick(self) -> int:
        return self._tick

    def status(self, k: int) -> dict:
        """The run's status at tick k (the loop's thread: the FMU's tunable values are read here)."""
        swap = self.swaps.active
        plant = {f"plant.parameters.{name}": self.plant.get_parameter(name) for name in sorted(self.plant.tunable())}
        return {"run_id": self.run_id, "tick": k, "time": k * self.period, "mode": self.config.run.mode,
                "ticks": self.n_ticks, "controller": self.control.state.controller,
                "swap": None if swap is None else {"controller": swap.name, "phase": swap.phase},
                "counters": dict(self.counters), "plant": plant}

    def request_swap(self, spec, state, reply) -> None:
        """A live swap to ``spec`` (its controller's live state ``state``), answered by ``reply``
        (ok, tick, detail); refused while another is under way (the worker's thread)."""
        if self.swaps.active is not None or self.swaps.waiting:
            return reply(False, self._tick, "a swap is under way; try again once it is done")
        self.swaps.add(Swap(spec, state, reply=reply))

    def swap_inbox(self, inbox):
        """The commands of the controller in control come from ``inbox`` from now on; the inbox before it."""
        old, self._inbox = self._inbox, inbox
        return old

    def retire(self, pid: int) -> None:
        """Tell the controller of ``pid`` to end (a swap is done with it)."""
        self._status(Status.RUNNING, self._tick, retired=[pid])

    def welcome(self, pid: int) -> None:
        """Tell the swap-slot controller of ``pid`` its hello was taken (its shadow begins)."""
        self._status(Status.RUNNING, self._tick, welcomed=[pid])

    def wait_for_controller(self) -> messages.ControllerHello:
        deadline = time.monotonic() + self.config.run.start_timeout
        self._layout_pub.put(self._layout)
        while not self._hello.ready.wait(0.1):
            self.check_interrupts()
            self._layout_pub.put(self._layout)
            self._status(Status.STARTING, 0)
            if not self.controller_alive():
                raise Aborted("the controller process exited before saying hello")
            if time.monotonic() > deadline:
                raise Aborted(f"no controller hello within run.start_timeout = {self.config.run.start_timeout} s")
        if self._hello.failure:
            raise Aborted(self._hello.failure)
        return self._hello.hello

    def _accept(self, received: float, payload: bytes, tick: int):
        """Decode one command payload, counting and logging what is wrong with it.
        Returns (seq, volts or None if unusable, received) or None when it carries no seq or
        answers a tick after ``tick`` (whose sensors nobody has seen yet)."""
        result = decode_command(payload, self.rig.kind, self.rig.channels)
        seq = result.seq
        if seq is not None and seq > tick:
            self.counters["ahead_commands"] += 1
            self.event(tick, "ahead_command", f"a command answers tick {seq}, ahead of tick {tick}: not applied")
            return None
        if result.status == "rejected":
            self.counters["rejected_commands"] += 1
            self.event(tick, "rejected_command", result.reason)
            return None if seq is None else (seq, None, received)
        if seq is None:
            return None
        if result.status == "clamped":
            self.counters["clamped_commands"] += 1
            self.event(tick, "clamped_command", result.reason)
        ticks, i = self._ticks, self._ticks.slot(seq)
        if i is None:  # a tick not yet published, or too long ago to matter
            return None
        first = not ticks.answered[i]
        if first:
            ticks.answered[i] = True
            self._answers += 1
        ticks.flags[i] = result.command.flags
        ticks.estimates[i] = messages.estimates_of(result.command)
        if result.command.flags & messages.FLAG_FK_FAILED:
            self.event(seq, "fk_failure", "the controller's forward kinematics failed; it holds a safe command")
        ticks.latency[i] = received - ticks.published[i]
        ticks.compute[i] = result.command.compute_time
        if first:  # counted here, not as logged: an answer after its tick's log counts too
            self.timing["latency"].add(ticks.latency[i])
            self.timing["compute"].add(ticks.compute[i])
        return seq, result.values, received

    def _await_answer(self, k: int):
        """Lockstep: block until the command answering tick k; None when ``stall_timeout``
        passes first or the controller process exits meanwhile (polled every LIVENESS_POLL s).
        A machine that stops the processes is not a hung controller (seen here once, at a load
        of 10: the bridge stood still 10.6 s between two ticks of a 210 s run, and the next
        answer's wait tripped): a poll that returns far past its timeout counts as two."""
        waited = 0.0  # s of wall clock; a wait that overran its poll by far counts as two polls
        while True:
            before = time.perf_counter()
            got = self._inbox.get(timeout=min(max(self.stall_timeout - waited, 0.0), LIVENESS_POLL))
            if got is None:
                waited += min(time.perf_counter() - before, 2 * LIVENESS_POLL)
                self.check_interrupts()
                if waited >= self.stall_timeout or not self.controller_alive():
                    return None
                continue
            waited += min(time.perf_counter() - before, 2 * LIVENESS_POLL)
            answer = self._accept(*got, k)
            if answer is not None and answer[0] == k:
                return answer

    def _newest_answer(self, k: int):
        """Realtime: the newest command received so far that answers a tick before k."""
        newest = None
        while True:
            got = self._inbox.get_nowait()
            if got is None:
                return newest
            answer = self._accept(*got, k)
            if answer is not None and answer[0] < k and (newest is None or answer[0] > newest[0]):
                newest = answer

    # ---- the loop ----

    def run(self) -> RunResult:
        sys.setswitchinterval(GIL_SWITCH_INTERVAL)
        began, self._start = time.perf_counter(), None
        normal = realtime.current()
        got, notes = realtime.apply(self.scheduling, "bridge", background=(self.log.thread_id, self.worker.thread_id))
        hung = False
        try:
            hello = self.wait_for_controller()
            self.controller_pid = hello.pid
            self._start = time.perf_counter()  # tick 0: TickTiming.wall_time and RunResult.wall_time count from here
            self.log.write_metadata("controller", {"name": hello.controller, "version": hello.version,
                                                   "pid": str(hello.pid)})
            self.log.write_metadata("scheduling", {"bridge": ",".join(got), "notes": "; ".join(notes)})
            self._status(Status.RUNNING, 0)
            with realtime.Loop(self.scheduling) as gc_loop:
                self._loop(gc_loop)
            status, reason = "completed", f"{self.n_ticks} ticks"
            self._status(Status.COMPLETED, self._tick, reason)
        except (Aborted, LogWriteError) as exc:
            status, hung = "aborted", isinstance(exc, Aborted) and exc.hung
            reason = str(exc.args[0]) if isinstance(exc, Aborted) else (
                f"the log could not be written ({exc}); valves set to 0 V at tick {self._tick}, the log ends "
                "at its last complete record")
            self._on_the_way_out(self._flush_log)
            self._on_the_way_out(self.event, self._tick, "abort", reason)
            self._hold_safe(self._tick)
            self._status(Status.ABORTED, self._tick, reason)
        except PlantError as exc:
            status, reason = "failed", str(exc)
            self._on_the_way_out(self._flush_log)
            self._on_the_way_out(self.event, self._tick, "fmu_error", reason)
            self._set_safe()
            self._status(Status.FAILED, self._tick, reason)
        self._on_the_way_out(self._flush_log)
        self.control.close()
        self.swaps.close()
        self._inbox.undeclare()
        for sub in self._subs:
            sub.undeclare()
        self.worker.close()
        self.counters["missing_commands"] = min(self._tick, self.n_ticks) - self._answers
        end = time.perf_counter()
        realtime.restore(normal)
        self._clock.fold()
        loop_start = end if self._start is None else self._start  # None: no hello, the loop never ran
        return RunResult(status, reason, self._tick, end - loop_start, loop_start - began, dict(self.counters),
                         self.timing, self._clock.stats, got, controller_hung=hung)

    def _loop(self, gc_loop: realtime.Loop) -> None:
        plant, rig, h, clock, faults = self.plant, self.rig, self.period, self._clock, self.faults
        control, swaps = self.control, self.swaps
        now = time.perf_counter
        outputs = rig.read()
        rig.start()
        rig.reference.prepare(0)
        hold = rig.safe_input()
        last_valid = now() if self.realtime else 0.0  # on the run's clock
        spin = self.scheduling.spin
        t0 = now() + 0.01
        for k in range(self.n_ticks):
            self._tick = k
            self.check_interrupts()
            t = k * h
            jitter = math.nan
            if self.realtime:
                deadline = t0 + k * h
                realtime.sleep_until(deadline, spin)
                began = now()
                jitter = began - deadline
                if jitter >= h:  # the loop is a period or more behind the wall clock
                    self.counters["overrun_ticks"] += 1
            else:
                began = now()
            clock.begin(began)
            if k >= control.next_due:  # a live change, a scheduled one, a status read
                control.apply(k)
            shadow = None  # the other controller's answer, while a swap is under way
            if swaps.active is not None:
                swaps.before_tick(k)
                if self.realtime and swaps.active is not None:  # its newest, before this tick's sensors go out
                    shadow = swaps.shadow(k)
            faulty = k >= faults.due  # one comparison on a tick with no fault to start, end or apply
            if faulty:
                for kind, detail in faults.step(k):
                    self.event(k, kind, detail)
            sensors = rig.sensors(k, t)
            sent = faults.sensors(k, sensors) if faulty else sensors  # None: dropped
            unanswered = sent is None or (faults.stopped and not self.realtime)  # lockstep: nothing to wait for
            if sent is not None and control.settings:  # controller parameters tuned at this boundary
                sent.tune.extend(control.take_settings())
            clock.stamp(now())
            payload = sent.SerializeToString() if sent is not None else None
            clock.stamp(now())
            self._ticks.start(k, now(), jitter)
            if payload is not None and not (faults.stopped and not self.realtime):
                self._sensor_pub.put(payload)
            clock.stamp(now())
            if self.realtime:  # zero-order hold of the newest command; the answer to k - 1 is due now
                answer = self._newest_answer(k)
                if k > 0 and (answer is None or answer[0] != k - 1):
                    self._ticks.late[(k - 1) % RING] = True
                    self.counters["late_commands"] += 1
                if now() - last_valid > self.watchdog or (k % LIVENESS_EVERY == 0 and not self.controller_alive()):
                    raise Aborted(self._watchdog_reason(k))
            elif unanswered:  # lockstep, no sensors out (dropped) or a stopped controller: hold
                self._flush_log()
                clock.stamp(now())
                answer = None
                clock.stamp(now())
            else:  # lockstep: wait for the answer to this very tick
                self._flush_log()  # the previous tick's records, written while the controller computes
                clock.stamp(now())
                answer = self._await_answer(k)
                if answer is None:
                    raise self._stalled(k)
                clock.stamp(answer[2])  # the wait ends as the answer arrives; then its decoding
            clock.stamp(now())
            volts = answer[1] if answer is not None else None
            if swaps.active is not None and not unanswered:
                if not self.realtime:  # lockstep: its answer to this very tick
                    shadow = swaps.shadow(k)
                volts = swaps.mix(k, volts)
            if faulty:
                volts = faults.command(k, volts)
            if not self.realtime and volts is None and t - last_valid > self.watchdog:
                raise Aborted(self._watchdog_reason(k))
            command = answer[:2] if answer is not None and answer[1] is not None else None  # logged as received
            if volts is not None:
                hold = rig.actuate(volts)
                if answer is not None:
                    last_valid = answer[2] if self.realtime else t
            applied = faults.inputs(k, hold) if faulty else hold
            rig.apply(applied)
            before = now()
            clock.stamp(before)
            plant.step(t, h)
            after = now()
            clock.stamp(after)
            self._ticks.step[k % RING] = after - before
            self._pending.append((k, t, sent if sent is not None else sensors, command, outputs, applied, shadow))
            outputs = rig.read()
            for kind, detail in rig.events(outputs):
                self.event(k + 1, kind, detail)
            clock.stamp(now())
            if self.realtime:
                if len(self._pending) > REALTIME_LOG_EVERY:  # the ticks before k: their answers had their chance
                    self._flush_log(keep=1)
                clock.stamp(now())
            rig.reference.prepare(k + 1)
            clock.stamp(now())
            clock.end()
            if self.progress and k % 1000 == 0:
                self.progress(k, self.n_ticks)
            gc_loop.collect(k)
        self._tick = self.n_ticks
        self._flush_log()

    def _flush_log(self, keep: int = 0) -> None:
        """Log the pending ticks but the last ``keep``, as one batch."""
        if len(self._pending) > keep:
            with self.log.batch():
                while len(self._pending) > keep:
                    self._log_tick(*self._pending.pop(0))

    def _watchdog_reason(self, k: int) -> str:
        if not self.controller_alive():
            return f"watchdog: controller process exited; outputs set to safe values at tick {k}"
        return f"watchdog: no valid command for {self.watchdog} s; outputs set to safe values at tick {k}"

    def _stalled(self, k: int) -> Aborted:
        """The abort of a lockstep tick whose answer never came: the controller exited, or it
        is alive and hung."""
        if not self.controller_alive():
            return Aborted(self._watchdog_reason(k))
        return Aborted(f"watchdog: no answer to tick {k} within run.stall_timeout = {self.stall_timeout} s (wall "
                       f"clock); outputs set to safe values", hung=True)

    def _log_tick(self, k, t, sensors, command, outputs, applied, shadow) -> None:
        """Records of tick k, built on the log's thread (:meth:`_records`) from what is taken
        here; ``command`` is (seq, volts) of the command applied in it."""
        ticks, i = self._ticks, k % RING
        timing = dict(seq=k, wall_time=time.perf_counter() - self._start, step_duration=ticks.step[i],
                      tick_jitter=ticks.jitter[i], latency=ticks.latency[i], late=ticks.late[i],
                      controller_compute=ticks.compute[i])
        for name in ("jitter", "step"):
            self.timing[name].add(getattr(ticks, name)[i])
        if command is not None:  # with the flags and estimates its answer carried
            j = command[0] % RING
            command = (*command, ticks.flags[j], ticks.estimates[j])
        self.log.write_later(self._records, k, t, sensors, command, outputs, applied, timing, shadow)

    def _records(self, k, t, sensors, command, outputs, applied, timing, shadow):
        """The log's records of tick k, (topic, message, log time [ns]) each (on the log's
        thread).  The command goes as applied (after clamping), with the controller's
        estimates; its timing goes to /timing, so that lockstep runs log identical /command
        records.  While a swap is under way, the other controller's command goes to
        /shadow/command."""
        t_ns = int(round(t * 1e9))
        if self.rig.kind != "channels":  # published already; a reader recomputes it (io_bridge.reference)
            sensors.ClearField("reference")
        yield "/sensors", sensors, t_ns
        if command is not None:
            seq, volts, flags, estimates = command
            msg = messages.command(self.rig.kind, seq, volts, flags)
            if estimates is not None:
                msg.estimates.CopyFrom(estimates)
            yield "/command", msg, int(round(seq * self.period * 1e9))
        if shadow is not None:
            yield "/shadow/command", messages.command(self.rig.kind, shadow[0], shadow[1]), \
                int(round(shadow[0] * self.period * 1e9))
        yield "/truth", self.rig.truth(k, t, outputs, applied), t_ns
        yield "/timing", log_pb2.TickTiming(**timing), t_ns
        yield from self.rig.scene(outputs, k, t_ns)

    def _set_safe(self) -> None:
        """After an FMU error: every input at its safe value, as far as the FMU still takes it."""
        try:
            self.rig.apply(self.rig.safe_input())
        except PlantError:
            pass

    def _hold_safe(self, k0: int) -> None:
        """After an abort: safe outputs, keep the plant running and logged for a while."""
        safe = self.rig.safe_input()
        self.rig.apply(safe)
        outputs = self.rig.read()
        for k in range(k0, min(k0 + int(round(self.hold_after_abort / self.period)), self.n_ticks)):
            t = k * self.period
            self._on_the_way_out(self.log.write, "/truth", self.rig.truth(k, t, outputs, safe), int(round(t * 1e9)))
            try:
                self.plant.step(t, self.period)
            except PlantError:
                return
            outputs = self.rig.read()
