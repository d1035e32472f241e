"""The runs several test files share, each made once per session as a user makes it, and how
the session's workers share the machine (session_workers)."""

import session_workers  # first: it sets what every process the tests start inherits

import pytest
from testkit import hil_run_log

from io_bridge.analysis.metrics import run_with_metrics

#: The test files that take longest, started first so that no worker is left with one at the
#: end (pytest --durations); the other files follow in their order, each on one worker.
LONGEST_FIRST = ["controller_service/test_arm_robust.py", "controller_service/test_stewart_identification.py",
                 "controller_service/test_compiled_io.py", "io_bridge/test_run.py", "io_bridge/test_fault_injection.py",
                 "controller_service/test_stewart_ct.py", "plant_fmu/test_solver.py", "io_bridge/test_faults.py"]
#: Files whose tests share no module fixture: each test goes to whichever worker is free.
SPREAD = {"plant_fmu/test_solver_metrics.py"}


def pytest_configure(config):
    config.addinivalue_line("markers", "whole_machine: the test runs alone, with every core (session_workers)")
    session_workers.keep_to_own_core()


def pytest_unconfigure(config):
    session_workers.remove_shared()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """The order and the groups the workers take the tests in: the files in LONGEST_FIRST, then
    the others, a file's tests on one worker (SPREAD's each on whichever is free), and last the
    whole_machine tests, on one worker, each once the other worker's test at hand is done."""
    def file_of(item):
        return item.path.relative_to(config.rootpath / "tests").as_posix()

    def rank(item):
        if item.get_closest_marker("whole_machine"):
            return len(LONGEST_FIRST) + 1
        return LONGEST_FIRST.index(file_of(item)) if file_of(item) in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)
    for item in items:
        if item.get_closest_marker("whole_machine"):
            item.add_marker(pytest.mark.xdist_group("whole_machine"))
        elif file_of(item) not in SPREAD:
            item.add_marker(pytest.mark.xdist_group(file_of(item)))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    with session_workers.turn(alone=item.get_closest_marker("whole_machine") is not None):
        return (yield)


class BundledRuns:
    """``hil run NAME`` of bundled configs at their defaults (full length, lockstep), each made
    once per session, by the first worker to ask for it, into the workers' shared folder."""

    def __init__(self):
        self._folder = session_workers.SHARED / "bundled"
        self._logs: dict[str, tuple] = {}
        self._data: dict[str, object] = {}

    def log(self, name: str):
        """(stdout, log path) of the run of ``name``."""
        if name not in self._logs:
            folder = self._folder / name
            with session_workers.only_one(f"bundled-{name}"):
                if not (folder / "stdout").exists():
                    stdout, _ = hil_run_log(name, folder)
                    (folder / "stdout").write_text(stdout)
            stdout = (folder / "stdout").read_text()
            self._logs[name] = stdout, next(folder.glob("*.mcap"))
        return self._logs[name]

    def __call__(self, name: str):
        """(stdout, RunData of the log with its metrics, log path) of the run of ``name``."""
        stdout, path = self.log(name)
        if name not in self._data:
            self._data[name] = run_with_metrics(path, max_rows=None)
        return stdout, self._data[name], path


@pytest.fixture(scope="session")
def bundled_run():
    """The session's runs of the bundled configs as a user makes them: ``bundled_run(NAME)``."""
    return BundledRuns()


@pytest.fixture(scope="session")
def pi_traj1_ideal(bundled_run):
    """The README's main job: ``hil run stewart_pi_traj1_ideal``, PI on Trajectory 1 with ideal
    I/O, its default 20 s in lockstep: (stdout, RunData, log path)."""
    return bundled_run("stewart_pi_traj1_ideal")


@pytest.fixture(scope="session", autouse=True)
def nothing_written_into_the_checkout():
    """Tests write only under their temporary directories: the checkout's logs/ ends the
    session as it began."""
    from testkit import ROOT

    before = set((ROOT / "logs").iterdir())
    yield
    added = set((ROOT / "logs").iterdir()) - before
    assert not added, f"tests wrote into the checkout: {sorted(str(p) for p in added)}"


@pytest.fixture(scope="session")
def third_party_fmus():
    """The test FMUs built by third-party exporters (testkit.build_third_party_fmus), once per
    session by the first worker to ask: model name -> .fmu path."""
    import json
    from pathlib import Path

    from testkit import build_third_party_fmus

    built = session_workers.SHARED / "fmus.json"
    with session_workers.only_one("fmus"):
        if not built.exists():
            fmus = build_third_party_fmus(session_workers.SHARED / "fmus")
            built.write_text(json.dumps({model: str(path) for model, path in fmus.items()}))
    return {model: Path(path) for model, path in json.loads(built.read_text()).items()}


@pytest.fixture(scope="session", autouse=True)
def live_runs_dir(tmp_path_factory):
    """Where the session's live runs leave their operator credentials (io_bridge.live.registry):
    a folder of the session's own, inherited by every process a test starts."""
    import os

    import testkit

    path = tmp_path_factory.mktemp("live_runs")
    before = os.environ.get("HIL_RUNS_DIR")
    os.environ["HIL_RUNS_DIR"] = testkit.ENV["HIL_RUNS_DIR"] = str(path)
    yield path
    testkit.ENV.pop("HIL_RUNS_DIR")
    if before is None:
        os.environ.pop("HIL_RUNS_DIR")
    else:
        os.environ["HIL_RUNS_DIR"] = before
