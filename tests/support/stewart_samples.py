"""Sample states of the Stewart platform the physics tests share: the default parameters,
the home pose X0 and random poses and rates inside the workspace."""

import numpy as np

from plant_fmu.params import StewartParams

P = StewartParams.defaults()
X0 = np.array([0.0, 0.0, 0.6074, 0.0, 0.0, 0.0])
RNG_SEED = 20240611


def random_pose(rng, n=None):
    """Poses inside the workspace (a few cm, a few degrees around X0)."""
    shape = (6,) if n is None else (n, 6)
    d = rng.uniform(-1.0, 1.0, size=shape) * np.array([0.05, 0.05, 0.08, 0.12, 0.12, 0.15])
    return X0 + d


def random_rate(rng, n=None):
    shape = (6,) if n is None else (n, 6)
    return rng.uniform(-1.0, 1.0, size=shape) * np.array([0.2, 0.2, 0.2, 0.8, 0.8, 0.8])
