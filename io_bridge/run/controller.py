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

from controller_service.protocol.access import bridge_settings, dictionary_file, dump_credentials, new_credentials
from controller_service.protocol.keys import keys
from controller_service.protocol.session import free_tcp_port, loopback_endpoint, open_session, zenoh_config


def controller_command(config, rig, run_id: str, endpoint: str) -> list[str]:
    """The command line of the controller process: ``python -m controller_service NAME ...``
    (its credentials go to its stdin, never here: any user of the host can read this)."""
    return [sys.executable, "-m", "controller_service", config.controller.name, "--run-id", run_id,
            "--connect", endpoint, "--parameters", json.dumps(config.controller.parameters.to_dict()),
            "--rig", json.dumps(rig.controller_rig().to_json(), default=list),
            "--scheduling", ",".join(controller_scheduling(config))]


def controller_scheduling(config) -> list[str]:
    """What the controller process gets of ``run.scheduling``: SCHED_FIFO in realtime runs only
    (a lockstep run at SCHED_FIFO would take a core from every other job for its whole length),
    no spin (it waits for sensors, not deadlines), no poll_idle (the bridge's request holds
    for the whole machine)."""
    return [o for o in config.run.scheduling if o in ("pin", "gc") or (o == "fifo" and config.run.mode == "realtime")]


class ControllerProcess:
    """The controller as its own process; ``command(config, rig, run_id, endpoint)`` gives its
    command line (default :func:`controller_command`); the process reads the run's
    credentials, one JSON line, from its stdin."""

    def __init__(self, command=controller_command):
        self.command = command
        self.endpoint = ""
        self._process: subprocess.Popen | None = None
        self._session = None
        self._alive = None  # the bridge's liveliness token

    def start(self, config, rig, run_id: str):
        """Listen on ``zenoh.listen`` (port 0: a free loopback port) for the run's controller
        only, declare the bridge's liveliness token, start the process."""
        listen = config.zenoh.listen
        self.endpoint = loopback_endpoint(free_tcp_port()) if listen.endswith(":0") else listen
        credentials = new_credentials()
        with dictionary_file(credentials) as users:  # read by zenoh as the session opens, then deleted
            self._session = open_session(config=zenoh_config([self.endpoint], config.zenoh.connect,
                                                             extra=bridge_settings(run_id, credentials, users)))
        self._alive = self._session.liveliness().declare_token(keys(run_id).bridge)  # goes with the session
        # A terminal's Ctrl-C reaches the whole process group, the controller too: the process
        # starts with SIGINT blocked (the mask goes through fork and exec), so that it cannot
        # land in its imports; python -m controller_service takes it once it serves
        # (controller_service.node.serve), and a command that leaves it blocked ends as the
        # bridge ends the run
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            self._process = subprocess.Popen(self.command(config, rig, run_id, self.endpoint),
                                             stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        try:
            self._process.stdin.write(dump_credentials(credentials))
            self._process.stdin.close()
        except BrokenPipeError:  # the process already ended: the bridge sees it exit before its hello
            pass
        return self._session

    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the controller process (a fault: SIGKILL, SIGSTOP, SIGCONT)."""
        if self.alive():
            self._process.send_signal(sig)

    def stop(self) -> None:
        """Wait for the process to end (it does when the bridge reports the run's end), then
        terminate or kill it; close the session."""
        if self._process is not None:
            try:
                self._process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._process.terminate()
                try:
                    self._process.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self._process.kill()
        if self._session is not None:
            self._session.close()
