"""The runs several test files share, each made once per session as a user makes it."""

import pytest
from testkit import hil_run_log

from io_bridge.analysis.metrics import run_with_metrics


class BundledRuns:
    """``hil run NAME`` of bundled configs at their defaults (full length, lockstep), each made
    once per session by whichever test asks for it first."""

    def __init__(self, tmp_path_factory):
        self._tmp = tmp_path_factory
        self._logs: dict[str, tuple] = {}
        self._data: dict[str, object] = {}

    def log(self, name: str):
        """(stdout, log path) of the run of ``name``."""
        if name not in self._logs:
            self._logs[name] = hil_run_log(name, self._tmp.mktemp(name))
        return self._logs[name]

    def __call__(self, name: str):
        """(stdout, RunData of the log with its metrics, log path) of the run of ``name``."""
        stdout, path = self.log(name)
        if name not in self._data:
            self._data[name] = run_with_metrics(path, max_rows=None)
        return stdout, self._data[name], path


@pytest.fixture(scope="session")
def bundled_run(tmp_path_factory):
    """The session's runs of the bundled configs as a user makes them: ``bundled_run(NAME)``."""
    return BundledRuns(tmp_path_factory)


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
