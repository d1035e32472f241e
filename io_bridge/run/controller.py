"""The controller of a run, as the bridge reaches it: by default its own process
(``python -m controller_service NAME ...``, or any command line that speaks the wire
protocol) connecting to a zenoh session the bridge listens on at a free loopback port.

A controller side has ``start(config, rig, run_id) -> session`` (the session the bridge
publishes and subscribes on), ``endpoint``, ``alive()`` and ``stop()``; the benchmark's
in-process baseline (``io_bridge.bench.inprocess``) is the other one.
"""

from __future__ import annotations

import json
import subprocess
import sys

from controller_service.protocol.session import free_tcp_port, loopback_endpoint, open_session


def controller_command(config, rig, run_id: str, endpoint: str) -> list[str]:
    """The command line of the controller process: ``python -m controller_service NAME ...``."""
    rig_description = {"period": config.run.period, "io": rig.io.settings}
    return [sys.executable, "-m", "controller_service", config.controller.name, "--run-id", run_id,
            "--connect", endpoint, "--parameters", json.dumps(config.controller.parameters.to_dict()),
            "--rig", json.dumps(rig_description, default=list)]


class ControllerProcess:
    """The controller as its own process; ``command(config, rig, run_id, endpoint)`` gives its
    command line (default :func:`controller_command`)."""

    def __init__(self, command=controller_command):
        self.command = command
        self.endpoint = ""
        self._process: subprocess.Popen | None = None
        self._session = None

    def start(self, config, rig, run_id: str):
        """Listen on ``zenoh.listen`` (port 0: a free loopback port), start the process."""
        listen = config.zenoh.listen
        self.endpoint = loopback_endpoint(free_tcp_port()) if listen.endswith(":0") else listen
        self._session = open_session(listen=[self.endpoint], connect=list(config.zenoh.connect))
        self._process = subprocess.Popen(self.command(config, rig, run_id, self.endpoint),
                                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        return self._session

    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None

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
