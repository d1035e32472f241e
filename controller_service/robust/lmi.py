"""LMI robust designs for the arm's error dynamics (Costa (2016), eqs. (84), (85), (99), (100),
corrected as in docs/models/arm.md#hinf-recipe).

Error dynamics (eqs. (49) .. (53), (71) .. (75)): x = [e1, e2, e1_dot, e2_dot],
x_dot = A x + B2 u + B1 w, A = [[0, I], [0, 0]], B2 = [0; eta], B1 = [0; I], u = -K x, with eta
at the vertices of the polytope of :mod:`.uncertainty`.  Decision variables X = P^-1 > 0 and
G = K X (so K = G X^-1).

Designs (``method``):

- ``"polytopic"``: quadratic stabilisation (eqs. (84), (85)): A X + X A^T - B2_i G - G^T B2_i^T
  (+ 2 alpha X) <= -eps I at every vertex, eps I <= X <= I (normalisation and conditioning: the
  strict LMI alone is homogeneous in (X, G)), minimise a bound t on |G| (G G^T <= t I) so that
  the gain stays finite.  alpha = 0 (the default) is the thesis' eq. (84); alpha > 0 adds the decay
  rate of eq. (100), because the minimal-gain stabiliser is otherwise far too soft for the arm's
  friction (position gain 0.1 rad/s^2 per rad; see hil_configs/README.md).  (With X >= I alone
  the minimal-gain stabiliser has position gains ~1e-4 and a spectral abscissa of -0.003.)
- ``"hinf-polytopic"``: bounded-real lemma from w to z = [x; rho u] at every vertex.  The
  thesis' eq. (99) (z = x) is ill-posed (gamma -> 0 as |K| -> inf); with rho > 0 the
  infimum gamma* (-> rho) is not attained either, hence the two-step recipe: (1) minimise
  gamma -> gamma*; (2) fix gamma = factor * gamma* and minimise t with G G^T <= t I and
  X >= eps I.
- ``"hinf-decay"``: the same with the decay term 2 alpha X in the (1, 1) block (eq. (100), with
  alpha as eq. (105) corrected), so that every vertex's closed loop has spectral abscissa
  <= -alpha.

Every design comes with a certificate computed from K and X alone (numpy/scipy, no solver
status): X > 0, every vertex LMI < 0 by eigenvalues, closed-loop spectral abscissa at every
vertex (< 0, <= -alpha with a decay rate) and, for the H-infinity designs, the H-infinity norm
w -> z at every vertex by a frequency sweep (dense log grid + bounded local refinement)
<= gamma.  ``certificate["ok"]`` is the conjunction.  A solve that cvxpy calls
optimal_inaccurate is kept (each solve's status in ``solver_status``): the certificate decides.
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import cvxpy as cp
import numpy as np
from scipy.optimize import minimize_scalar

__all__ = ["DesignInfeasible", "DesignResult", "METHODS", "certify", "closed_loop", "design",
           "error_dynamics", "hinf_norm"]

METHODS = ("polytopic", "hinf-polytopic", "hinf-decay")


class DesignInfeasible(RuntimeError):
    """The LMIs of a design have no solution (or the solver could not find one)."""


def error_dynamics(eta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B2, B1) of the error dynamics for one eta (2, 2)."""
    Z, I = np.zeros((2, 2)), np.eye(2)
    A = np.block([[Z, I], [Z, Z]])
    B2 = np.vstack([Z, np.asarray(eta, float)])
    B1 = np.vstack([Z, I])
    return A, B2, B1


def closed_loop(K, eta, rho: float):
    """(A_cl, B1, C_z) of x_dot = (A - B2 K) x + B1 w, z = [x; rho u] = [I; -rho K] x."""
    A, B2, B1 = error_dynamics(eta)
    K = np.asarray(K, float)
    return A - B2 @ K, B1, np.vstack([np.eye(4), -rho * K])


def hinf_norm(A, B, C, w_min=1e-4, w_max=1e4, n=2000) -> tuple[float, float]:
    """(H-infinity norm, peak frequency [rad/s]) of C (sI - A)^-1 B for a Hurwitz A, by a dense
    log-spaced sweep (plus w = 0) and a bounded scalar refinement around the grid maximum."""
    nx = A.shape[0]

    def sv(w):
        w = np.atleast_1d(np.asarray(w, float))
        R = 1j * w[:, None, None] * np.eye(nx) - A
        T = C @ np.linalg.solve(R, np.broadcast_to(B, (len(w),) + B.shape))
        return np.linalg.svd(T, compute_uv=False)[:, 0]

    grid = np.concatenate([[0.0], np.logspace(np.log10(w_min), np.log10(w_max), n)])
    s = sv(grid)
    k = int(np.argmax(s))
    best, w_best = float(s[k]), float(grid[k])
    lo = grid[max(k - 1, 0)]
    hi = grid[min(k + 1, len(grid) - 1)]
    if hi > lo:
        r = minimize_scalar(lambda w: -sv(w)[0], bounds=(lo, hi), method="bounded",
                            options={"xatol": 1e-10 * max(hi, 1.0)})
        if -r.fun > best:
            best, w_best = float(-r.fun), float(r.x)
    return best, w_best


def _vertex_lmi(X, G, eta, method, gamma, rho, alpha):
    """The vertex LMI (numpy or cvxpy expression, same algebra).  X and G numpy or cvxpy."""
    A, B2, B1 = error_dynamics(eta)
    lyap = A @ X + X @ A.T - B2 @ G - G.T @ B2.T
    if alpha:
        lyap = lyap + 2.0 * alpha * X
    if method == "polytopic":
        return lyap
    npy = isinstance(X, np.ndarray)
    blk = np.block if npy else cp.bmat
    Z = (lambda r, c: np.zeros((r, c)))
    gI = (lambda k: gamma * np.eye(k))
    return blk([
        [lyap, B1, X, -rho * G.T],
        [B1.T, -gI(2), Z(2, 4), Z(2, 2)],
        [X, Z(4, 2), -gI(4), Z(4, 2)],
        [-rho * G, Z(2, 2), Z(2, 4), -gI(2)],
    ])


@dataclasses.dataclass
class DesignResult:
    method: str
    K: np.ndarray
    X: np.ndarray
    gamma: float | None
    gamma_star: float | None
    weights: dict
    vertices: np.ndarray
    certificate: dict
    solve_time: float
    solver: str
    solver_status: list  # cvxpy's status of each solve (step 1, step 2 of the H-infinity designs)

    def as_dict(self) -> dict:
        return {
            "method": self.method, "K": self.K.tolist(), "X": self.X.tolist(),
            "gamma": self.gamma, "gamma_star": self.gamma_star, "weights": self.weights,
            "vertices": self.vertices.tolist(), "certificate": self.certificate,
            "solve_time_s": self.solve_time, "solver": self.solver,
            "solver_status": self.solver_status,
        }


def _w(weights: dict) -> str:
    return "(" + ", ".join(f"{k}={v:g}" for k, v in weights.items()) + ")"


def _solve(prob: cp.Problem, solver: str, what: str) -> str:
    """Solve ``prob``; its status, optimal or optimal_inaccurate.  cvxpy's warning of an
    inaccurate solution is left out: the status says it, and the certificate decides."""
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            prob.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise DesignInfeasible(f"{what}: solver {solver} failed ({exc})") from None
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise DesignInfeasible(f"{what}: the LMIs are infeasible (solver {solver}: {prob.status})")
    return prob.status


DEFAULT_ALPHA = {"polytopic": 0.0, "hinf-polytopic": 0.0, "hinf-decay": 0.4}  # 1/s


def design(method: str, vertices, *, alpha: float | None = None, rho: float = 1.0,
           eps: float = 0.05, gamma_factor: float = 1.2, margin: float = 1e-6,
           solver: str = "CLARABEL") -> DesignResult:
    """Solve one design over the eta polytope ``vertices`` (n, 2, 2), e.g. those of
    :func:`.uncertainty.eta_bounds`.

    Weights: ``rho`` (control-effort output z = [x; rho u]), ``eps`` (X >= eps I in step 2 of
    the H-infinity designs; eps I <= X <= I and LMI <= -eps I in the polytopic design),
    ``gamma_factor`` (gamma = gamma_factor * gamma*), ``alpha`` (decay rate [1/s]: default
    DEFAULT_ALPHA; not for hinf-polytopic),
    ``margin`` (strictness of the LMIs: <= -margin I).  Infeasible: :class:`DesignInfeasible`.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    alpha = DEFAULT_ALPHA[method] if alpha is None else float(alpha)
    if method == "hinf-polytopic" and alpha:
        raise ValueError("hinf-polytopic has no decay rate (use hinf-decay)")
    if rho <= 0 or eps <= 0 or gamma_factor < 1.0 or alpha < 0:
        raise ValueError("need rho > 0, eps > 0, gamma_factor >= 1, alpha >= 0")
    V = np.asarray(vertices, float)
    t0 = time.perf_counter()
    X = cp.Variable((4, 4), symmetric=True)
    G = cp.Variable((2, 4))
    t = cp.Variable()
    gbound = cp.bmat([[t * np.eye(2), G], [G.T, np.eye(4)]]) >> 0  # G G^T <= t I
    gamma = gamma_star = None
    weights: dict = {}

    def lmis(gam):
        out = []
        for eta in V:
            L = _vertex_lmi(X, G, eta, method, gam, rho, alpha)
            n = L.shape[0]
            out.append(0.5 * (L + L.T) << -margin * np.eye(n))
        return out

    if method == "polytopic":
        weights = {"eps": eps, "margin": margin, "alpha": alpha}
        cons = [X >> eps * np.eye(4), X << np.eye(4)] + [
            0.5 * (L + L.T) << -eps * np.eye(4)
            for L in (_vertex_lmi(X, G, eta, method, None, rho, alpha) for eta in V)
        ] + [gbound]
        status = [_solve(cp.Problem(cp.Minimize(t), cons), solver, f"polytopic {_w(weights)}")]
    else:
        weights = {"rho": rho, "eps": eps, "gamma_factor": gamma_factor, "margin": margin}
        if method == "hinf-decay":
            weights["alpha"] = alpha
        g = cp.Variable()
        status = [_solve(cp.Problem(cp.Minimize(g), [X >> margin * np.eye(4)] + lmis(g)), solver,
                         f"{method} {_w(weights)} step 1 (min gamma)")]
        gamma_star = float(g.value)
        gamma = gamma_factor * gamma_star
        what = (f"{method} {_w(weights)} step 2 (gamma = {gamma_factor} gamma* = {gamma:.4g}; X >= eps I caps the "
                f"condition number of X at 1/eps, and a decay rate alpha needs about alpha^2: a smaller eps may help)")
        status.append(_solve(cp.Problem(cp.Minimize(t), [X >> eps * np.eye(4), gbound] + lmis(gamma)), solver, what))
    Xv = 0.5 * (X.value + X.value.T)
    K = np.linalg.solve(Xv, G.value.T).T  # K = G X^-1 (X symmetric)
    solve_time = time.perf_counter() - t0
    cert = certify(method, K, Xv, V, gamma=gamma, rho=rho, alpha=alpha)
    return DesignResult(method=method, K=K, X=Xv, gamma=gamma, gamma_star=gamma_star,
                        weights=weights, vertices=V, certificate=cert, solve_time=solve_time,
                        solver=solver, solver_status=status)


def certify(method, K, X, vertices, *, gamma=None, rho=1.0, alpha=0.0, rtol=1e-6) -> dict:
    """Independent check of a design from K and X alone (see the module docstring).

    The vertex LMIs are re-evaluated with G = K X (the same algebra as the design, in numpy);
    the H-infinity norm is measured by frequency sweep, with relative tolerance ``rtol`` on
    gamma (the sweep's own accuracy)."""
    K = np.asarray(K, float)
    X = np.asarray(X, float)
    V = np.asarray(vertices, float)
    G = K @ X
    x_min_eig = float(np.linalg.eigvalsh(X).min())
    lmi_max, abscissa, hinf, peak_w = [], [], [], []
    for eta in V:
        L = _vertex_lmi(X, G, eta, method, gamma, rho, alpha)
        lmi_max.append(float(np.linalg.eigvalsh(0.5 * (L + L.T)).max()))
        Acl, B1, Cz = closed_loop(K, eta, rho)
        a = float(np.linalg.eigvals(Acl).real.max())
        abscissa.append(a)
        if a < 0:
            h, w = hinf_norm(Acl, B1, Cz)
        else:
            h, w = float("inf"), float("nan")
        hinf.append(h)
        peak_w.append(w)
    bound = -alpha
    checks = {
        "X_positive_definite": x_min_eig > 0,
        "vertex_lmis_negative_definite": max(lmi_max) < 0,
        "spectral_abscissa_ok": max(abscissa) < 0 and max(abscissa) <= bound + 1e-9,
    }
    if gamma is not None:
        checks["hinf_within_gamma"] = max(hinf) <= gamma * (1.0 + rtol)
    return {
        "ok": bool(all(checks.values())),
        "checks": {k: bool(v) for k, v in checks.items()},
        "X_min_eigenvalue": x_min_eig,
        "vertex_lmi_max_eigenvalue": lmi_max,
        "spectral_abscissa": abscissa,
        "spectral_abscissa_bound": bound,
        "hinf_norm_w_to_z": hinf,
        "hinf_peak_frequency": peak_w,
        "gamma": gamma,
        "n_vertices": int(len(V)),
    }
