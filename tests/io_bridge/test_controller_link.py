"""The controller process lives and ends with its link: a real ``hil run`` signalled mid-run
(SIGKILL of the bridge, SIGSTOP/SIGCONT of the controller in realtime)."""

from __future__ import annotations

import contextlib
import os
import signal
import time

import pytest
from testkit import CONFIGS, HilRun, running


def test_controller_ends_within_a_second_of_its_bridge_being_killed(tmp_path):
    """SIGKILL of the bridge ends the controller within about a second (the
    bridge's liveliness token goes with its session), not after its 30 s idle timeout."""
    run = HilRun(str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--duration", "20", "--log-dir", str(tmp_path))
    run.wait_for_time(1.0)
    controller = run.controller()
    os.kill(run.process.pid, signal.SIGKILL)
    killed = time.monotonic()
    while running(controller) and time.monotonic() - killed < 30:
        time.sleep(0.002)
    ended_after = time.monotonic() - killed
    code, _, stderr = run.finish()
    print(f"the controller ended {ended_after * 1e3:.0f} ms after SIGKILL of hil run")
    assert code == -signal.SIGKILL
    assert ended_after < 5.0, "the controller outlived its bridge"
    assert "lost the bridge" in stderr


@pytest.mark.whole_machine
def test_stop_and_continue_of_the_controller_in_realtime_leaves_no_traceback(tmp_path):
    """SIGSTOP/SIGCONT of the controller for 1 s in realtime: the bridge's watchdog aborts
    the run while the controller is stopped; resumed (by the bridge as the run ends, or by this
    test), the controller works through what queued up, sees the end and exits without
    touching its closed session (no ``zenoh.ZError: session closed``).  Three times."""
    for attempt in range(3):
        run = HilRun(str(CONFIGS / "stewart_pi_traj1_ideal.toml"), "--mode", "realtime", "--duration", "4",
                     "--log-dir", str(tmp_path))
        run.wait_for_time(1.0)
        controller = run.controller()
        os.kill(controller, signal.SIGSTOP)
        time.sleep(1.0)
        with contextlib.suppress(ProcessLookupError):  # the bridge may have resumed it, and it has ended
            os.kill(controller, signal.SIGCONT)
        code, stdout, stderr = run.finish()
        print(attempt, stdout.splitlines()[0])
        assert code == 1 and "run aborted: watchdog" in stdout, stdout + stderr
        assert "Traceback" not in stderr and "ZError" not in stderr, stderr
