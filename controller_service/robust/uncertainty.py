"""Monte Carlo bounds of the computed-torque input matrix eta (Costa (2016), eqs. (67) .. (73);
docs/models/arm.md#uncertainty).

Computed torque built on the identified model, tau = M_hat (theta_d_dd - u) + n_hat, applied to
the plant M theta_dd + n = tau gives e_dd = M^-1 M_hat u + ..., so the input matrix of the
error dynamics is eta = (M_hat^-1 M)^-1 = M^-1 M_hat.  theta_1 does not enter M, so the
configuration range is theta_2 in [-pi, pi].

Which mass matrix is uncertain (``sample``):

- ``"model"`` (default): the plant M has the true masses (ArmParams, 0.25 / 0.25 kg); the
  model masses of M_hat are drawn uniformly from m_hat_i +- n_sigma sigma_i (the spread of
  the identified estimate around the truth).  This is the reading that reproduces the
  one-sided structure of Table 5 (eta22 < 1 throughout, because m2_hat = 0.2498 < 0.25).
- ``"plant"``: M_hat is fixed at m_hat and the plant masses are drawn from
  m_hat_i +- n_sigma sigma_i; eta is then centred on I (what a controller designer who does
  not know the truth would do).

Table 5 (eta11 [1.0000, 1.0022], eta12 = 0, eta21 [-0.0065, 0], eta22 [0.9989, 0.9995]) is
reproduced to the printed digits by ``sample="model"`` with ``n_sigma=1`` (1e5 samples:
[0.9999, 1.0023], 0, [-0.0066, 0], [0.9989, 0.9995]); the default 3 sigma of the text gives
[0.9990, 1.0036], 0, [-0.0103, 0.0008], [0.9983, 1.0001].  With no mass sampling at all
(M_hat at m_hat, M true) eta ranges over [1.0004, 1.0016], 0, [-0.0048, 0], 0.9992 with theta_2
alone, so the table's one-sided eta21 and eta22 < 1 come from the identification bias
m_hat - m_true, not from sigma.

sigma_i is the relative standard deviation of Tables 3, 4 in percent: sigma_i =
sigma_percent_i / 100 * m_hat_i.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np

from controller_service.identification.arm import SEED_ESTIMATE
from plant_fmu.arm.dynamics import mass_matrix
from plant_fmu.params import ArmParams

__all__ = ["EtaBounds", "SEED_M_HAT", "SEED_SIGMA_PERCENT", "eta_bounds", "eta_matrix", "identified_masses",
           "polytope_vertices"]

SEED_M_HAT = (SEED_ESTIMATE["m1"][0], SEED_ESTIMATE["m2"][0])  # Tables 3, 4 [kg]
SEED_SIGMA_PERCENT = (SEED_ESTIMATE["m1"][1], SEED_ESTIMATE["m2"][1])  # relative standard deviations [%]


def _mass_matrix(m1, m2, theta2, p: ArmParams) -> np.ndarray:
    """M (n, 2, 2) for arrays of masses and theta_2 (plant_fmu.arm.dynamics.mass_matrix)."""
    pp = dataclasses.replace(p, m1=np.asarray(m1, float), m2=np.asarray(m2, float))
    theta = np.stack(np.broadcast_arrays(np.zeros_like(theta2), theta2), axis=-1)
    return mass_matrix(theta, pp)


def eta_matrix(m_model, m_plant, theta2, p: ArmParams | None = None) -> np.ndarray:
    """eta = (M_hat^-1 M)^-1 = M^-1 M_hat, shape (n, 2, 2); M_hat with the masses ``m_model``
    (..., 2), M with ``m_plant`` (..., 2), both at theta_2 = ``theta2`` (broadcast)."""
    p = p or ArmParams.defaults()
    m_model = np.asarray(m_model, float)
    m_plant = np.asarray(m_plant, float)
    th2 = np.asarray(theta2, float)
    shape = np.broadcast_shapes(m_model.shape[:-1], m_plant.shape[:-1], th2.shape)
    mm = np.broadcast_to(m_model, shape + (2,))
    mp = np.broadcast_to(m_plant, shape + (2,))
    th2 = np.broadcast_to(th2, shape)
    M_hat = _mass_matrix(mm[..., 0], mm[..., 1], th2, p)
    M = _mass_matrix(mp[..., 0], mp[..., 1], th2, p)
    return np.linalg.solve(M, M_hat)


@dataclasses.dataclass(frozen=True)
class EtaBounds:
    """Element-wise bounds of eta: ``lower``, ``upper`` (2, 2); ``vertices`` (2^k, 2, 2)."""

    lower: np.ndarray
    upper: np.ndarray
    vertices: np.ndarray
    samples: int
    seed: int | None
    sample: str
    n_sigma: float
    m_hat: tuple
    sigma_percent: tuple
    m_true: tuple

    def as_dict(self) -> dict:
        return {
            "lower": self.lower.tolist(), "upper": self.upper.tolist(),
            "vertices": self.vertices.tolist(), "samples": self.samples, "seed": self.seed,
            "sample": self.sample, "n_sigma": self.n_sigma, "m_hat": list(self.m_hat),
            "sigma_percent": list(self.sigma_percent), "m_true": list(self.m_true),
        }


def polytope_vertices(lower, upper, tol: float = 1e-9) -> np.ndarray:
    """The 2^k matrices taking each non-degenerate element (upper - lower > tol) at its lower or
    upper bound; degenerate elements take their midpoint (exactly 0 if
    within ``tol`` of 0).  Shape (2^k, 2, 2)."""
    lo = np.asarray(lower, float)
    hi = np.asarray(upper, float)
    mid = 0.5 * (lo + hi)
    mid[np.abs(mid) < tol] = 0.0  # a degenerate zero element (eta12) is exactly zero
    free = [idx for idx in np.ndindex(lo.shape) if hi[idx] - lo[idx] > tol]
    out = []
    for combo in itertools.product((0, 1), repeat=len(free)):
        v = mid.copy()
        for idx, c in zip(free, combo):
            v[idx] = hi[idx] if c else lo[idx]
        out.append(v)
    return np.array(out)


def identified_masses(source) -> dict:
    """``eta_bounds`` keywords (m_hat, sigma_percent, p with the plant's true masses) from a
    ``hil identify arm --json`` file, or from Costa (2016), Tables 3, 4 for ``"seed"``."""
    if str(source) == "seed":
        return {"m_hat": SEED_M_HAT, "sigma_percent": SEED_SIGMA_PERCENT}
    doc = json.loads(Path(source).read_text())
    return {"m_hat": (doc["m1"]["value"], doc["m2"]["value"]),
            "sigma_percent": (doc["m1"]["sigma_percent"], doc["m2"]["sigma_percent"]),
            "p": ArmParams.defaults(m1=doc["m1"]["true"], m2=doc["m2"]["true"])}


def eta_bounds(samples: int = 100_000, seed: int | None = 0, *, m_hat=SEED_M_HAT,
               sigma_percent=SEED_SIGMA_PERCENT, n_sigma: float = 3.0, sample: str = "model",
               p: ArmParams | None = None, tol: float = 1e-9) -> EtaBounds:
    """Monte Carlo element-wise bounds of eta (vectorised; no loop over samples).

    Masses uniform in m_hat_i +- n_sigma sigma_i, theta_2 uniform in [-pi, pi].  eta12 is
    identically 0 (M^-1 M_hat has a zero (1, 2) element for this M), so the polytope has
    2^3 = 8 vertices.
    ``sample``: "model" (M_hat uncertain, plant at the true masses of ``p``) or "plant".
    """
    if samples < 1:
        raise ValueError("samples must be >= 1")
    if sample not in ("model", "plant"):
        raise ValueError(f"sample must be 'model' or 'plant', got {sample!r}")
    p = p or ArmParams.defaults()
    rng = np.random.default_rng(seed)
    m_hat_a = np.asarray(m_hat, float)
    sig = np.asarray(sigma_percent, float) / 100.0 * m_hat_a
    m = m_hat_a + rng.uniform(-1.0, 1.0, size=(samples, 2)) * (n_sigma * sig)
    th2 = rng.uniform(-np.pi, np.pi, size=samples)
    m_true = np.array([p.m1, p.m2], float)
    if sample == "model":
        eta = eta_matrix(m, m_true, th2, p)
    else:
        eta = eta_matrix(m_hat_a, m, th2, p)
    lo = eta.min(axis=0)
    hi = eta.max(axis=0)
    return EtaBounds(lower=lo, upper=hi, vertices=polytope_vertices(lo, hi, tol),
                     samples=int(samples), seed=seed, sample=sample, n_sigma=float(n_sigma),
                     m_hat=tuple(float(v) for v in m_hat_a),
                     sigma_percent=tuple(float(v) for v in sigma_percent),
                     m_true=tuple(float(v) for v in m_true))
