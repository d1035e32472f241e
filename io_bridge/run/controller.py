"""The controller of a run, as the bridge reaches it: by default its own process
(``python -m controller_service NAME ...``, or any command line that speaks the wire
protocol) connecting to a zenoh session the bridge listens on at a free loopback port.

The link is the run's alone (``controller_service.protocol.access``): the session admits
only a peer with the run's fresh credentials, which the process reads from its stdin, and
lets that peer act only as the run's controller.  The session holds the bridge's liveliness
token, so the controller ends soon after the bridge does, however it ends.

A controller side has ``start(config, rig, run_id) -> session`` (the session the bridge
publishes and subscribes on), ``endpoint``, ``alive()`` and ``stop()``; the controller
called in the bridge's process (``io_bridge.run.inprocess``) is the other one.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys

from controller_service import realtime
from controller_service.protocol.access import RunCredentials, bridge_settings, dictionary_file, dump_credentials
from controller_service.protocol.keys import keys
from controller_service.protocol.session import free_tcp_port, loopback_endpoint, open_session, zenoh_config

#: s a controller process is given to end by itself at the end of a run, and again after SIGTERM
END_GRACE = 5.0


def controller_command(config, rig, run_id: str, endpoint: str, slot: str = "controller",
                       from_seq: int = 0) -> list[str]:
    """The command line of the controller process: ``python -m controller_service NAME ...``
    (its credentials go to its stdin, never here: any user of the host can read this); a
    controller started beside the running one to take over: its ``slot``, and the first tick
    it answers."""
    return [sys.executable, "-m", "controller_service", config.controller.name, "--run-id", run_id,
            "--connect", endpoint, "--parameters", json.dumps(config.controller.parameters.to_dict()),
            "--rig", json.dumps(rig.controller_rig().to_json(), default=list),
            "--scheduling", ",".join(controller_scheduling(config))] + (
                ["--slot", slot, "--from-seq", str(from_seq)] if slot != "controller" or from_seq else [])


def controller_scheduling(config) -> list[str]:
    """What the controller process gets of ``run.scheduling``: SCHED_FIFO in realtime runs only
    (a lockstep run at SCHED_FIFO would take a core from every other job for its whole length),
    no spin (it waits for sensors, not deadlines), no poll_idle (the bridge's request holds
    for the whole machine)."""
    return [o for o in config.run.scheduling if o in ("pin", "gc") or (o == "fifo" and config.run.mode == "realtime")]


class ControllerProcess:
    """The controller as its own process; ``command(config, rig, run_id, endpoint)`` gives its
    command line (default :func:`controller_command`); the process reads the run's
    credentials, one JSON line, from its stdin.  A swap starts another beside it
    (:meth:`spawn`, always :func:`controller_command`) which then takes control
    (:meth:`take_over`); :meth:`alive` and :meth:`signal` are of the one in control."""

    def __init__(self, command=controller_command):
        self.command = command
        self.endpoint = ""
        self._process: subprocess.Popen | None = None  # the one in control
        self._others: list[subprocess.Popen] = []  # started for a swap, or retired by one
        self._session = None
        self._alive = None  # the bridge's liveliness token
        self.credentials: RunCredentials | None = None  # the run's: its controller's, the swap slot's, the operator's

    def start(self, config, rig, run_id: str):
        """Listen on ``zenoh.listen`` (port 0: a free loopback port) for the run's peers only,
        declare the bridge's liveliness token, start the process."""
        listen = config.zenoh.listen
        self.endpoint = loopback_endpoint(free_tcp_port()) if listen.endswith(":0") else listen
        credentials = self.credentials = RunCredentials.new()
        with dictionary_file(*credentials.all()) as users:  # read by zenoh as the session opens, then deleted
            self._session = open_session(config=zenoh_config([self.endpoint], config.zenoh.connect,
                                                             extra=bridge_settings(run_id, credentials, users)))
        self._alive = self._session.liveliness().declare_token(keys(run_id).bridge)  # goes with the session
        self._process = self._popen(self.command(config, rig, run_id, self.endpoint), credentials.controller)
        return self._session

    def _popen(self, command: list[str], credentials) -> subprocess.Popen:
        """The process of ``command``, started at normal priority on every core (it sets its own
        scheduling), its ``credentials`` on its stdin.

        A terminal's Ctrl-C reaches the whole process group, the controller too: the process
        starts with SIGINT blocked (the mask goes through fork and exec), so that it cannot land
        in its imports; python -m controller_service takes it once it serves
        (controller_service.node.serve), and a command that leaves it blocked ends as the bridge
        ends the run."""
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            with realtime.ordinary():
                process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        try:
            process.stdin.write(dump_credentials(credentials))
            process.stdin.close()
        except BrokenPipeError:  # the process already ended: the bridge sees it exit before its hello
            pass
        return process

    def spawn(self, config, rig, run_id: str, slot: str, from_seq: int = 0) -> subprocess.Popen:
        """Start ``config``'s controller in ``slot`` ("controller" or "swap": the one the
        controller in control is not in), with that slot's credentials, answering from tick
        ``from_seq``."""
        credentials = self.credentials.controller if slot == "controller" else self.credentials.swap
        process = self._popen(controller_command(config, rig, run_id, self.endpoint, slot, from_seq), credentials)
        self._others.append(process)
        return process

    def take_over(self, process: subprocess.Popen) -> subprocess.Popen:
        """``process`` (from :meth:`spawn`) is in control from now on; the one that was."""
        old, self._process = self._process, process
        self._others.remove(process)
        self._others.append(old)
        return old

    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the controller process in control (a fault: SIGKILL, SIGSTOP, SIGCONT)."""
        if self.alive():
            self._process.send_signal(sig)

    @staticmethod
    def end(process: subprocess.Popen, timeout: float = END_GRACE) -> None:
        """Wait up to ``timeout`` s for ``process`` to end (it does when the bridge reports the
        run's end, or retires it), then terminate it, and kill it if it is still there
        END_GRACE s later."""
        if process.poll() is None:
            process.send_signal(signal.SIGCONT)  # a controller a fault stopped ends like the others
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.terminate()
            try:
                process.wait(timeout=END_GRACE)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()

    def stop(self, wait: bool = True) -> None:
        """End every process (:meth:`end`); close the session.  ``wait`` False: the controller
        in control is terminated at once rather than given END_GRACE s to end on its own, for a
        run that ended before its first tick (it may still be starting, its imports, its
        subscriptions, and then never sees the run's end) or one it stalled (hung, it sees
        nothing)."""
        for process in [p for p in (self._process, *self._others) if p is not None]:
            self.end(process, END_GRACE if wait or process is not self._process else 0.0)
        if self._session is not None:
            self._session.close()
