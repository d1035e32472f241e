"""Only the run's own controller is on the run's link (docs/reliability-security.md#link-security:
any other process on the host can neither read it, nor get a command applied, nor end the run,
nor tune or swap it: ``hil tune`` and ``hil swap`` need the run's operator credentials), and a
command that answers a tick ahead of the current one is counted and logged."""

from __future__ import annotations

import json
import subprocess
import sys

from testkit import CONFIGS, ENV, ROOT, SUPPORT, HilRun, data_messages, hil_run, log_path, running

from io_bridge.analysis.metrics import metrics_from_log
from io_bridge.log.reader import read_run_log
from io_bridge.run.controller import ControllerProcess
from io_bridge.run.launch import run

COUNTERS = ("rejected_commands", "clamped_commands", "ahead_commands", "missing_commands", "late_commands")


def test_an_outsider_can_neither_read_nor_drive_nor_end_a_run(tmp_path):
    """A lockstep run with a hostile process on the host (tests/support/outsider.py, which
    reads the run id and port off the controller's command line and attacks from then
    until the controller exits) is the very run made without it."""
    _, _, alone_log = hil_run("stewart_pi_traj1_ideal", tmp_path / "alone", duration=4)
    attacked = HilRun(str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--duration", "4", "--log-dir",
                      str(tmp_path / "attacked"), "--quiet")
    report = tmp_path / "outsider.json"
    outsider = subprocess.Popen([sys.executable, str(SUPPORT / "outsider.py"), str(attacked.process.pid), str(report)],
                                env=ENV, cwd=ROOT)
    try:
        code, stdout, stderr = attacked.finish()
        outsider.wait(timeout=60)
    finally:
        if running(outsider.pid):
            outsider.kill()
    assert code == 0, stdout + stderr
    attacked_log = log_path(stdout)
    attacked = read_run_log(attacked_log)
    got = json.loads(report.read_text())
    print("outsider:", json.dumps(got))
    assert got["run_id"] == attacked.metadata["run"]["run_id"]  # it attacked this run
    # every attempt was made, for as long as the controller lived. The attack lasts as long as
    # the run (1.5 s on a quiet machine, seconds on a loaded one) and its counts follow it: per
    # 1 ms, a command from each of its two sessions and 10 garbage payloads, a status every 10,
    # a TCP connection every 50. Held: over 0.2 s of attack (a run at 20x real time), and the
    # counts of 0.1 s at that pace (an outsider slowed by the machine's load)
    assert got["client_sessions_tried"] == 2 and got["peer_sessions"] == 2
    assert got["attack_seconds"] > 0.2
    assert got["commands_injected"] >= 200 and got["status_spoofed"] >= 20
    assert got["garbage_payloads"] >= 1000 and got["tcp_garbage_connections"] >= 2
    assert got["control_requests"] >= 20  # hil tune and hil swap of the live run, without its credentials
    # ... and refused at the transport: no session got in, nothing was read
    assert got["client_sessions_refused"] == 2
    assert got["transports_seen"] == 0
    assert got["received"] == 0, got["received_keys"]
    assert got["control_replies"] == 0
    # nothing reached the bridge, nothing was applied, the controller did not quit
    status = attacked.metadata["run_status"]
    assert status["status"] == "completed"
    assert {c: status[c] for c in COUNTERS} == {c: "0" for c in COUNTERS}
    a, b = data_messages(alone_log), data_messages(attacked_log)
    assert len(b["/truth"]) == 4000
    for channel in ("/sensors", "/command", "/truth", "/events"):
        assert a.get(channel) == b.get(channel), f"{channel} differs from the run without the outsider"
    assert metrics_from_log(alone_log) == metrics_from_log(attacked_log)


def test_commands_ahead_of_the_tick_are_counted_logged_and_not_applied(tmp_path):
    """A controller that sends, before every 25th answer, a +10 V command for 5 ticks later."""
    peer = SUPPORT / "raw_command_peer.py"
    result = run(CONFIGS / "stewart_pi_traj1_ideal.toml", ["run.duration=1.0", f"run.log_dir={json.dumps(str(tmp_path))}"],
                 quiet=True, out=None,
                 controller=ControllerProcess(lambda config, rig, run_id, endpoint: [sys.executable, str(peer), run_id,
                                                                                  endpoint, "ahead"]))
    assert result.ok
    assert result.counters["ahead_commands"] == 1000 // 25
    assert result.counters["rejected_commands"] == result.counters["missing_commands"] == 0
    log = read_run_log(result.log)
    ahead = [e for e in log.topics["/events"] if e.kind == "ahead_command"]
    assert [e.seq for e in ahead] == [k for k in range(1000) if k % 25 == 24]
    assert "answers tick 29, ahead of tick 24" in ahead[0].detail
    assert log.metadata["run_status"]["ahead_commands"] == str(1000 // 25)
    assert all(list(t.valve_voltage) == [0.0] * 6 for t in log.topics["/truth"])  # only the 0 V answers applied
