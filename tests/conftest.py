"""The runs several test files share, each made once per session as a user makes it."""

import pytest
from testkit import hil_run


@pytest.fixture(scope="session")
def pi_traj1_ideal(tmp_path_factory):
    """The README's main job: ``hil run stewart_pi_traj1_ideal``, PI on Trajectory 1 with ideal
    I/O, its default 20 s in lockstep: (stdout, RunData, log path)."""
    return hil_run("stewart_pi_traj1_ideal", tmp_path_factory.mktemp("pi_traj1_ideal"))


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
