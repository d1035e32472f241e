"""Robust control of the 2-DOF arm (Costa (2016), eqs. (67) .. (105), with the corrections of
docs/models/index.md#corrections; docs/models/arm.md).

- :mod:`.uncertainty`: Monte Carlo bounds of eta = (M_hat^-1 M)^-1 and the polytope vertices.
- :mod:`.lmi`: the three LMI designs (cvxpy) and their solver-independent certificate.
"""

from .lmi import DesignInfeasible, DesignResult, certify, design
from .uncertainty import EtaBounds, eta_bounds, eta_matrix, identified_masses, polytope_vertices

__all__ = [
    "DesignInfeasible",
    "DesignResult",
    "EtaBounds",
    "certify",
    "design",
    "eta_bounds",
    "eta_matrix",
    "identified_masses",
    "polytope_vertices",
]
