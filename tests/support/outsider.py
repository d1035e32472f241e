"""A hostile process on a run's host, for the link-security test.  It learns the run id and
the bridge's port from the command line of the controller that ``hil run`` process PID
started, as any user of the host can with ``ps`` (it leaves every other run on the host
alone), and until that controller exits it tries everything at once:

- read: sessions without credentials and with made-up ones (user "controller", a guessed
  password), as zenoh clients (refused, or let in) and as peers, each subscribed to
  ``hil/**`` (what comes from elsewhere) and to every liveliness token;
- drive: through each session, a +10 V command for every tick, blind (seq 0, 1, ...,
  BLIND_TICKS - 1, again and again) and in answer to every sensors message it receives;
- end the run: a BridgeStatus COMPLETED on the run's status key, every 10 ms;
- act on the live run: a ``hil tune`` of kp to 0 and a ``hil swap`` to its own controller on
  the run's control key, and commands on the swap slot's key, every 20 ms;
- flood: 10,000 garbage payloads a second on the command key, and TCP connections to the
  bridge's port that send 4 kB of random bytes each.

Usage: ``outsider.py PID REPORT.json``; it writes what it got and tried there.
"""

from __future__ import annotations

import json
import random
import socket
import sys
import time
from pathlib import Path

import zenoh

from controller_service.protocol import messages
from controller_service.protocol.keys import keys
from controller_service.protocol.session import zenoh_config
from testkit import children, running

GARBAGE_PER_S = 10_000
BLIND_TICKS = 4000  # the test's run: 4 s at 1 ms (long enough for the attack to begin on a loaded machine)
GUESSED = {"transport/auth/usrpwd/user": "controller", "transport/auth/usrpwd/password": "hunter2"}


def find_controller(parent: int) -> tuple[int, str, str]:
    """(pid, run id, endpoint) of the controller process of ``parent``, read from /proc as
    ``ps`` reads it."""
    while running(parent):
        for pid in children(parent):
            try:
                argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
            except OSError:
                continue
            if "controller_service" in argv and "--run-id" in argv and "--connect" in argv:
                return pid, argv[argv.index("--run-id") + 1], argv[argv.index("--connect") + 1]
        time.sleep(0.005)
    raise SystemExit(f"process {parent} ended before it started a controller")


def main(parent: int, report_path: str) -> None:
    pid, run_id, endpoint = find_controller(parent)
    k = keys(run_id)
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    report = {"run_id": run_id, "endpoint": endpoint, "client_sessions_tried": 0, "client_sessions_refused": 0,
              "peer_sessions": 0, "transports_seen": 0, "received": 0, "received_keys": [], "commands_injected": 0,
              "status_spoofed": 0, "garbage_payloads": 0, "tcp_garbage_connections": 0, "tcp_refused": 0,
              "control_requests": 0, "control_replies": 0}

    def on_reply(reply):
        report["control_replies"] += reply.ok is not None

    def on_sample(sample):
        report["received"] += 1
        report["received_keys"] = sorted(set(report["received_keys"]) | {str(sample.key_expr)})
        if str(sample.key_expr) == k.sensors:  # answer it at once, as the hostile test on main did
            seq = messages.decode_sensors(sample.payload.to_bytes(), "stewart").seq
            sample_session.put(k.command, messages.encode(messages.command("stewart", seq, [10.0] * 6)))

    sessions = []
    for extra in ({}, GUESSED):
        report["client_sessions_tried"] += 1
        try:
            sessions.append(zenoh.open(zenoh_config(connect=[endpoint], mode="client", extra=extra)))
        except zenoh.ZError:
            report["client_sessions_refused"] += 1
        sessions.append(zenoh.open(zenoh_config(connect=[endpoint], extra=extra)))  # a peer retries in the background
        report["peer_sessions"] += 1
    sample_session = sessions[0]
    handles = []
    for session in sessions:
        handles.append(session.declare_subscriber("hil/**", on_sample, allowed_origin=zenoh.Locality.REMOTE))
        handles.append(session.liveliness().declare_subscriber("hil/**", on_sample, history=True))
    spoof = messages.encode(messages.bridge_status(run_id, "COMPLETED", 0, "spoofed by an outsider"))
    tune = messages.ControlRequest(set=[messages.Setting(key="controller.parameters.kp", value_json="0")])
    swap = messages.ControlRequest(swap=messages.Swap(controller="stewart-openloop"))
    rng = random.Random(16)
    began, tick = time.monotonic(), 0
    while running(pid):
        tick += 1
        for session in sessions:
            session.put(k.command, messages.encode(messages.command("stewart", tick % BLIND_TICKS, [10.0] * 6)))
            report["commands_injected"] += 1
            if tick % 10 == 0:
                session.put(k.status, spoof)
                report["status_spoofed"] += 1
            if tick % 20 == 0:
                for request in (tune, swap):
                    session.get(k.control, on_reply, payload=request.SerializeToString(), timeout=0.5)
                    report["control_requests"] += 1
                session.put(k.command_swap, messages.encode(messages.command("stewart", tick, [10.0] * 6)))
        for _ in range(10):
            sessions[tick % len(sessions)].put(k.command, rng.randbytes(rng.randint(1, 600)))
            report["garbage_payloads"] += 1
        if tick % 50 == 0:
            try:
                with socket.create_connection((host, int(port)), timeout=0.2) as raw:
                    raw.sendall(rng.randbytes(4096))
                report["tcp_garbage_connections"] += 1
            except OSError:
                report["tcp_refused"] += 1
        report["transports_seen"] = max(report["transports_seen"], *(len(s.info.transports()) for s in sessions))
        time.sleep(max(0.0, began + report["garbage_payloads"] / GARBAGE_PER_S - time.monotonic()))
    report["attack_seconds"] = time.monotonic() - began
    for handle in handles:
        handle.undeclare()
    for session in sessions:
        session.close()
    Path(report_path).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2])
