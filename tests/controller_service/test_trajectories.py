"""Tests of the reference trajectories (docs/models/stewart-control.md#trajectories): tables,
derivatives, leg ranges."""

import math

import numpy as np
import pytest


from plant_fmu.stewart import kinematics as kin
from plant_fmu.params import StewartParams
from controller_service.trajectories import TRAJECTORY_1, TRAJECTORY_2, StewartSineTrajectory

P = StewartParams.defaults()
T_GRID = np.linspace(0.0, 20.0, 20001)


def test_tables_converted_to_si():
    d = math.radians
    np.testing.assert_allclose(TRAJECTORY_1.amplitude, [0.04, 0.02, 0.08, d(6), d(8), d(1)])
    np.testing.assert_allclose(TRAJECTORY_1.frequency, [0.1, 0.01, 0.1, 0.12, 0.2, 0.06])
    np.testing.assert_allclose(TRAJECTORY_1.offset, [0, 0, 0.6074, 0, 0, 0])
    np.testing.assert_allclose(TRAJECTORY_2.amplitude, [0.012, 0.055, 0.13, d(0.36), d(0.16), d(0.085)])
    np.testing.assert_allclose(TRAJECTORY_2.offset, [0, 0.007, 0.6, 0, d(-1.42), d(0.09)])
    np.testing.assert_allclose(TRAJECTORY_2.phase, [-math.pi / 2.5, 2.1 * math.pi / 3, math.pi / 2, -math.pi / 2, -0.75 * math.pi, math.pi / 2])
    # the formula itself, coordinate by coordinate
    t = 3.7
    X, _, _ = TRAJECTORY_1.pose(t)
    for k in range(6):
        A, f, ph, off = (TRAJECTORY_1.amplitude[k], TRAJECTORY_1.frequency[k], TRAJECTORY_1.phase[k], TRAJECTORY_1.offset[k])
        assert X[k] == pytest.approx(A * math.sin(2 * math.pi * f * t + ph) + off, abs=1e-15)


@pytest.mark.parametrize("traj", [TRAJECTORY_1, TRAJECTORY_2], ids=["traj1", "traj2"])
def test_pose_derivatives_against_finite_differences(traj):
    t = np.linspace(0.0, 20.0, 101)
    h = 1e-5
    X, Xd, Xdd = traj.pose(t)
    assert X.shape == Xd.shape == Xdd.shape == (101, 6)
    Xp, Xdp, _ = traj.pose(t + h)
    Xm, Xdm, _ = traj.pose(t - h)
    np.testing.assert_allclose(Xd, (Xp - Xm) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(Xdd, (Xdp - Xdm) / (2 * h), atol=1e-8)
    # scalar t gives (6,) and the same values
    x5, xd5, xdd5 = traj.pose(t[5])
    assert x5.shape == (6,)
    np.testing.assert_allclose(x5, X[5], atol=0)
    np.testing.assert_allclose(xdd5, Xdd[5], atol=0)


@pytest.mark.parametrize("traj", [TRAJECTORY_1, TRAJECTORY_2], ids=["traj1", "traj2"])
def test_leg_references_against_finite_differences(traj):
    t = np.linspace(0.0, 20.0, 61)
    h = 1e-5
    q, qd, qdd = traj.legs(t, P)
    assert q.shape == qd.shape == qdd.shape == (61, 6)
    np.testing.assert_allclose(q, kin.inverse_kinematics(traj.pose(t)[0], P), atol=0)
    qp, qdp, _ = traj.legs(t + h, P)
    qm, qdm, _ = traj.legs(t - h, P)
    np.testing.assert_allclose(qd, (qp - qm) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(qdd, (qdp - qdm) / (2 * h), atol=1e-7)
    q1, qd1, qdd1 = traj.legs(7.25, P)
    assert q1.shape == (6,)
    np.testing.assert_allclose(qdd1, traj.legs(np.array([7.25]), P)[2][0], atol=1e-15)


@pytest.mark.parametrize(
    "traj, lo, hi", [(TRAJECTORY_1, 0.559, 0.823), (TRAJECTORY_2, 0.534, 0.821)], ids=["traj1", "traj2"]
)
def test_leg_ranges_match_spec(traj, lo, hi):
    q, _, _ = traj.legs(T_GRID, P)
    assert q.min() == pytest.approx(lo, abs=2e-3)
    assert q.max() == pytest.approx(hi, abs=2e-3)
    assert q.min() >= P.l_min and q.max() <= P.l_max  # inside the stroke


@pytest.mark.parametrize("traj", [TRAJECTORY_1, TRAJECTORY_2], ids=["traj1", "traj2"])
def test_trajectories_stay_away_from_singularities(traj):
    X, _, _ = traj.pose(T_GRID[::20])
    assert np.max(kin.singularity_measure(X, P)) < 20.0


def test_custom_trajectory_and_validation():
    tr = StewartSineTrajectory.from_table([0, 0, 0.01, 0, 0, 2.0], [0, 0, 1.0, 0, 0, 0.5], [0] * 6, [0, 0, 0.6, 0, 0, 0])
    X, Xd, Xdd = tr.pose(0.25)
    assert X[2] == pytest.approx(0.61)
    assert Xd[5] == pytest.approx(math.radians(2.0) * 2 * math.pi * 0.5 * math.cos(2 * math.pi * 0.5 * 0.25))
    with pytest.raises(ValueError):
        StewartSineTrajectory([0] * 6, [-1] * 6, [0] * 6, [0] * 6)
    with pytest.raises(ValueError):
        StewartSineTrajectory([0] * 5, [0] * 6, [0] * 6, [0] * 6)
