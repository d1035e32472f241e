"""The runs several test files share, each made once per session as a user makes it, and the
long work a session starts at its beginning, beside the other tests."""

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


@pytest.fixture(scope="session")
def third_party_fmus(tmp_path_factory):
    """The test FMUs built by third-party exporters (testkit.build_third_party_fmus): model
    name -> .fmu path."""
    from testkit import build_third_party_fmus

    return build_third_party_fmus(tmp_path_factory.mktemp("fmus"))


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


class Background:
    """Long work that tests wait for, started when the session starts, so that it runs beside
    the session's other tests (which leave a core idle most of the time) instead of holding
    them up.  A test module declares it as ``start_early(tmp_path_factory, items)``, which
    starts what its selected ``items`` need and returns what they use (with a ``close()`` for
    the session's end); it is called only when a selected test of the module asks for the
    ``background`` fixture (itself or through another fixture), and ``background.early(NAME)``
    gives what the start_early of module NAME returned.  Such work must leave the machine as
    it is for the tests beside it: no ``run.scheduling`` (its poll_idle holds every core
    awake, which tests/controller_service/test_realtime.py reads)."""

    def __init__(self, modules: dict, tmp_path_factory):
        self._early = {module.__name__: module.start_early(tmp_path_factory, items)
                       for module, items in modules.items() if hasattr(module, "start_early")}

    def early(self, module: str):
        return self._early[module]

    def stop(self) -> None:
        for started in self._early.values():
            started.close()


@pytest.fixture(scope="session", autouse=True)
def _background_started(request, tmp_path_factory):
    """The session's Background, started before its first test."""
    modules: dict = {}
    for item in request.session.items:
        if "background" in item.fixturenames:
            modules.setdefault(item.module, []).append(item)
    work = Background(dict(sorted(modules.items(), key=lambda kv: kv[0].__name__)), tmp_path_factory)
    yield work
    work.stop()


@pytest.fixture(scope="session")
def background(_background_started):
    """The session's Background (see the class)."""
    return _background_started
