"""Every way a run ends leaves a valid log (docs/reliability-security.md#run-ends): SIGINT,
SIGTERM and SIGKILL sent to a real ``hil run`` at chosen points -- starting up, inside the log
writer between the start and the end of a record, at a chunk's close, in the FMU step, waiting
for the controller, in the log's close and fsync, while the controller shuts down and while the
metrics are read back.

Each signal is sent by a profile hook at the N-th call of a function (tests/support/
interrupt_run.py), so every case lands at the same place every time.  SIGINT and SIGTERM
must leave a finalised log (footer and run_status) whose every message decodes, and exit
codes 0 (the run had completed) or 1 (aborted) without a traceback; SIGKILL a log readable
to its last complete chunk."""

import subprocess
import sys
from collections import Counter

import pytest
from testkit import ENV, ROOT, SUPPORT

from io_bridge.log.reader import read_run_log

CASES = [  # (function, its N-th call, signals)
    ("io_bridge.run.bridge.Bridge.wait_for_controller", 1, ("INT", "TERM", "KILL")),
    ("mcap.data_stream.RecordBuilder.finish_record", 1200, ("INT", "TERM", "KILL")),
    ("mcap.writer.Writer.__finalize_chunk", 5, ("INT", "KILL")),
    ("io_bridge.run.plant.PlantFMU.step", 300, ("INT", "TERM")),
    ("io_bridge.run.bridge.Bridge._await_answer", 250, ("INT",)),
    ("mcap.writer.Writer.finish", 1, ("INT", "TERM", "KILL")),
    ("os.fsync", 1, ("INT", "KILL")),
    ("io_bridge.run.controller.ControllerProcess.stop", 1, ("INT", "TERM")),
    ("io_bridge.run.launch._report", 1, ("INT",)),
]
SIGNALLED = [(f, n, s) for f, n, signals in CASES for s in signals]
# called once the run's ticks are over: a signal there finds the run completed
AFTER_THE_RUN = {"mcap.writer.Writer.finish", "os.fsync", "io_bridge.run.controller.ControllerProcess.stop",
                 "io_bridge.run.launch._report"}


def interrupted_run(function: str, call: int, signal: str, folder, *flags: str, start_new_session: bool = False):
    """(exit code, stderr) of the run; its output goes to files, not pipes, so that a
    controller outliving a killed ``hil run`` cannot hold the test up.  ``flags``: interrupt_run.py's
    (``--group``, ``--controller``); ``start_new_session``: the run in a process group of its own."""
    cmd = [sys.executable, str(SUPPORT / "interrupt_run.py"), *flags, function, str(call), signal,
           "run", "stewart_pi_traj1_ideal", "--duration", "0.5", "--log-dir", str(folder), "--quiet"]
    with open(folder / "stdout", "w") as out, open(folder / "stderr", "w") as err:
        code = subprocess.run(cmd, stdout=out, stderr=err, timeout=120, env=ENV, cwd=ROOT,
                              start_new_session=start_new_session).returncode
    return code, (folder / "stderr").read_text()


class Outcomes:
    """Each case of SIGNALLED run once per session, on first asking: (exit code, stderr, log)."""

    def __init__(self, tmp_path_factory):
        self._tmp, self._done = tmp_path_factory, {}

    def __call__(self, function: str, call: int, signal: str):
        case = (function, call, signal)
        if case not in self._done:
            folder = self._tmp.mktemp(f"{function.rsplit('.', 1)[-1].strip('_')}-{signal}")
            code, stderr = interrupted_run(function, call, signal, folder)
            (path,) = folder.glob("*.mcap")
            self._done[case] = code, stderr, read_run_log(path)  # every message decoded, or a reason in log.error
        return self._done[case]


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    return Outcomes(tmp_path_factory)


@pytest.mark.parametrize("function,call,signal", SIGNALLED, ids=lambda v: str(v).rsplit(".", 1)[-1])
def test_a_signal_at_any_point_leaves_a_valid_log(function, call, signal, outcomes):
    code, stderr, log = outcomes(function, call, signal)
    assert "Traceback" not in stderr, stderr
    if signal == "KILL":
        assert code == -9
        assert log.error is None or log.truncated, log.error  # readable to its last complete chunk
    else:
        assert log.complete and log.error is None, log.error
        assert (log.status, code) in {("completed", 0), ("aborted", 1)}, (log.status, code)
    print(f"{signal} at call {call} of {function}: exit {code}, status {log.status}, "
          f"{sum(len(m) for m in log.topics.values())} messages, complete {log.complete}")


def test_a_signal_before_the_runs_end_aborts_it_and_one_after_finds_it_completed(outcomes):
    """Across the cases: SIGINT or SIGTERM while the ticks run ends the run as an abort; once
    the ticks are over, the run stays completed.  The counts of the outcomes are printed."""
    counts = Counter()
    for function, call, signal in SIGNALLED:
        code, _, log = outcomes(function, call, signal)
        if signal == "KILL":
            counts["killed: finalised" if log.complete else "killed: readable to its last chunk"] += 1
            continue
        counts[f"{signal}: {log.status}"] += 1
        assert log.status == ("completed" if function in AFTER_THE_RUN else "aborted"), (function, signal)
    print(dict(counts))


# A terminal's Ctrl-C: SIGINT to the whole process group (hil and its controller) at moments of
# the start-up and after: (the process whose call sends it, function, its N-th call)
CTRL_C = [
    ("hil", "import:numpy", 1),  # hil's own imports: no run yet
    ("hil", "mcap.writer.Writer.start", 1),  # the log's file just created, its header not yet written
    ("hil", "io_bridge.run.bridge.Bridge.wait_for_controller", 1),  # the controller process just started
    ("controller", "import:zenoh", 1),  # the controller's imports
    ("controller", "import:controller_service.controllers.stewart_ct", 1),  # its registry of controllers
    ("controller", "controller_service.node.ControllerNode.__init__", 1),  # connected, before its hello
    ("hil", "io_bridge.run.plant.PlantFMU.step", 300),  # mid-run
    ("hil", "io_bridge.run.launch._report", 1),  # the run over, its report
    ("hil", "sys.exit", 1),  # the process exiting
]
ONE_LINE = {"hil run: interrupted", "controller stewart-pi: interrupted"}


@pytest.mark.parametrize("where,function,call", CTRL_C, ids=lambda v: str(v).rsplit(".", 1)[-1].replace("import:", ""))
def test_ctrl_c_at_any_moment_is_at_most_one_line_per_process(where, function, call, tmp_path):
    """No traceback, from either process: each prints at most the one line that says it was
    interrupted; a log, once created, is finalised and valid."""
    flags = ("--group", "--controller") if where == "controller" else ("--group",)
    code, stderr = interrupted_run(function, call, "INT", tmp_path, *flags, start_new_session=True)
    print(f"Ctrl-C at call {call} of {function} in the {where} process: exit {code}, stderr {stderr!r}")
    assert "Traceback" not in stderr, stderr
    lines = stderr.splitlines()
    assert set(lines) <= ONE_LINE and len(lines) == len(set(lines)), stderr
    logs = list(tmp_path.glob("*.mcap"))
    if function == "import:numpy":  # before the run: the command's one line, and nothing written
        assert (code, lines, logs) == (130, ["hil run: interrupted"], [])
        return
    (path,) = logs
    log = read_run_log(path)
    assert log.complete and log.error is None, log.error
    assert "hil run: interrupted" not in lines  # a run takes the signal as a flag and says so in its report
    if function in ("io_bridge.run.launch._report", "sys.exit"):
        assert (log.status, code) == ("completed", 0)
    else:
        assert (log.status, code) == ("aborted", 1) and "Ctrl-C" in log.metadata["run_status"]["reason"]
    if where == "controller" or function in ("mcap.writer.Writer.start",
                                             "io_bridge.run.bridge.Bridge.wait_for_controller"):
        assert "controller" not in log.metadata  # it came before the controller's hello
