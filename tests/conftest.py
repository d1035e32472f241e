"""The runs several test files share, each made once per session as a user makes it, and how
the session's workers share the machine (session_workers)."""

import session_workers  # first: it sets what every process the tests start inherits

import pytest
from testkit import hil_run_log

from io_bridge.analysis.metrics import run_with_metrics

#: The test files that take longest, started first so that no worker is left with one at the
#: end (pytest --durations); the other files follow in their order, each on one worker.
LONGEST_FIRST = ["controller_service/test_arm_robust.py", "controller_service/test_stewart_identification.py",
                 "plant_fmu/test_solver_metrics.py", "controller_service/test_compiled_io.py", "io_bridge/test_run.py",
                 "io_bridge/test_fault_injection.py", "controller_service/test_stewart_ct.py",
                 "plant_fmu/test_solver.py", "io_bridge/test_faults.py"]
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
    def place(item) -> tuple[int, str | None]:
        """(rank, xdist group or None)."""
        if item.get_closest_marker("whole_machine"):
            return len(LONGEST_FIRST) + 1, "whole_machine"
        file = item.path.relative_to(config.rootpath / "tests").as_posix()
        rank = LONGEST_FIRST.index(file) if file in LONGEST_FIRST else len(LONGEST_FIRST)
        return rank, None if file in SPREAD else file

    places = {item: place(item) for item in items}
    items.sort(key=lambda item: places[item][0])
    for item, (_, group) in places.items():
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    with session_workers.turn(alone=item.get_closest_marker("whole_machine") is not None):
        return (yield)


class BundledRuns:
    """``hil run NAME`` of bundled configs at their defaults (full length, lockstep), each made
    once per session, by the first worker to ask for it, into the workers' shared folder."""

    def __init__(self):
        self._logs: dict[str, tuple] = {}
        self._data: dict[str, object] = {}

    def log(self, name: str):
        """(stdout, log path) of the run of ``name``."""
        if name not in self._logs:
            folder = session_workers.made_once(f"bundled/{name}",
                                               lambda f: (f / "stdout").write_text(hil_run_log(name, f)[0]))
            self._logs[name] = (folder / "stdout").read_text(), next(folder.glob("*.mcap"))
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

    def build(folder):
        fmus = build_third_party_fmus(folder)
        (folder / "fmus.json").write_text(json.dumps({model: str(path) for model, path in fmus.items()}))

    built = session_workers.made_once("fmus", build) / "fmus.json"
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
