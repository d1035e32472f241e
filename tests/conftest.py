"""The runs several test files share, each made once per session as a user makes it."""

import pytest
from testkit import hil_run


@pytest.fixture(scope="session")
def pi_traj1_ideal(tmp_path_factory):
    """The README's main job: ``hil run stewart_pi_traj1_ideal``, PI on Trajectory 1 with ideal
    I/O, its default 20 s in lockstep: (stdout, RunData, log path)."""
    return hil_run("stewart_pi_traj1_ideal", tmp_path_factory.mktemp("pi_traj1_ideal"))
