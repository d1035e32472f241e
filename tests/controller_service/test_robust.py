"""Monte Carlo eta bounds and the LMI robust designs of the arm (docs/models/arm.md#uncertainty
and the designs after it, with the corrections of docs/models/index.md#corrections)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controller_service.robust import DesignInfeasible, design, eta_bounds, eta_matrix
from controller_service.robust.lmi import closed_loop, error_dynamics, hinf_norm
from controller_service.robust.uncertainty import SEED_M_HAT, polytope_vertices
from io_bridge.cli import main

N = 20_000


@pytest.fixture(scope="module")
def bounds():
    return eta_bounds(N, seed=1)


@pytest.fixture(scope="module")
def designs(bounds):
    return {m: design(m, bounds.vertices)
            for m in ("polytopic", "hinf-polytopic", "hinf-decay")}


def test_monte_carlo_reproducible_with_seed():
    a, b, c = eta_bounds(5000, seed=7), eta_bounds(5000, seed=7), eta_bounds(5000, seed=8)
    np.testing.assert_array_equal(a.lower, b.lower)
    np.testing.assert_array_equal(a.upper, b.upper)
    assert not np.array_equal(a.lower, c.lower)


def test_bounds_contain_nominal_and_structure(bounds):
    th2 = np.linspace(-np.pi, np.pi, 401)
    nominal = eta_matrix(SEED_M_HAT, [0.25, 0.25], th2)  # M_hat at m_hat, plant at the truth
    assert np.all(nominal >= bounds.lower - 1e-12) and np.all(nominal <= bounds.upper + 1e-12)
    # eta12 is identically zero for this M: degenerate, so 2^3 vertices
    assert abs(bounds.lower[0, 1]) < 1e-12 and abs(bounds.upper[0, 1]) < 1e-12
    assert bounds.vertices.shape == (8, 2, 2)
    assert np.all(bounds.vertices[:, 0, 1] == 0)
    # every Monte Carlo bound within a fraction of a percent of I, the table's order
    assert np.all(np.abs(bounds.lower - np.eye(2)) < 0.02)
    assert np.all(np.abs(bounds.upper - np.eye(2)) < 0.02)


def test_plant_sampling_is_centred_on_identity():
    b = eta_bounds(N, seed=1, sample="plant")
    assert np.all(b.lower <= np.eye(2) + 1e-12) and np.all(b.upper >= np.eye(2) - 1e-12)


def test_bounds_grow_with_sigma():
    widths = [eta_bounds(N, seed=3, sample="plant", n_sigma=k) for k in (0.0, 1.0, 3.0)]
    w = [b.upper - b.lower for b in widths]
    assert np.allclose(w[0], 0.0, atol=1e-12)  # no mass uncertainty: eta = I everywhere
    for i in ((0, 0), (1, 0), (1, 1)):
        assert 0 < w[1][i] < w[2][i]
        assert w[2][i] == pytest.approx(3 * w[1][i], rel=0.1)  # linear at this size
    half = eta_bounds(N, seed=3, sample="plant", sigma_percent=(0.0325, 0.0145))
    assert np.all(half.upper - half.lower <= w[2] + 1e-12)


def test_polytope_vertices():
    v = polytope_vertices([[1, 0], [-1, 2]], [[2, 0], [0, 3]])
    assert v.shape == (8, 2, 2)
    assert {tuple(x.ravel()) for x in v} >= {(1, 0, -1, 2), (2, 0, 0, 3)}


def _independent_checks(r, alpha_bound=0.0):
    """Re-check without the certificate code: eigenvalues of A - B2 K at every vertex."""
    assert r.K.shape == (2, 4)
    assert np.linalg.eigvalsh(r.X).min() > 0
    for eta in r.vertices:
        A, B2, _ = error_dynamics(eta)
        assert np.linalg.eigvals(A - B2 @ r.K).real.max() <= alpha_bound + 1e-9
    # also at random interior points of the polytope (convex combinations)
    rng = np.random.default_rng(0)
    for lam in rng.dirichlet(np.ones(len(r.vertices)), size=20):
        eta = np.tensordot(lam, r.vertices, axes=1)
        A, B2, _ = error_dynamics(eta)
        assert np.linalg.eigvals(A - B2 @ r.K).real.max() <= alpha_bound + 1e-9


def test_polytopic_certificate(designs):
    r = designs["polytopic"]
    assert r.certificate["ok"], r.certificate
    assert r.gamma is None
    _independent_checks(r, alpha_bound=-1e-3)


@pytest.mark.parametrize("method", ["hinf-polytopic", "hinf-decay"])
def test_hinf_certificates(designs, method):
    r = designs[method]
    c = r.certificate
    assert c["ok"], c
    assert set(c["checks"]) >= {"X_positive_definite", "vertex_lmis_negative_definite",
                                "spectral_abscissa_ok", "hinf_within_gamma"}
    assert r.weights["rho"] == 1.0 and r.weights["eps"] == 0.05
    assert r.weights["gamma_factor"] == 1.2
    assert r.gamma == pytest.approx(1.2 * r.gamma_star)
    # rho = 1 and w entering where u does: gamma* -> rho from above (docs/models/arm.md#hinf-recipe)
    assert 1.0 <= r.gamma_star < 1.05
    alpha = r.weights.get("alpha", 0.0)
    _independent_checks(r, alpha_bound=-alpha if alpha else -1e-3)
    # H-infinity norm by an independent dense sweep, at every vertex
    w = np.logspace(-3, 3, 4000)
    for eta in r.vertices:
        Acl, B1, Cz = closed_loop(r.K, eta, r.weights["rho"])
        T = Cz @ np.linalg.solve(1j * w[:, None, None] * np.eye(4) - Acl, np.broadcast_to(B1, (len(w), 4, 2)))
        peak = np.linalg.svd(T, compute_uv=False)[:, 0].max()
        assert peak <= r.gamma * (1 + 1e-6)
        assert hinf_norm(Acl, B1, Cz)[0] >= peak * (1 - 1e-9)  # refinement never loses the peak
    # gains bounded (step 2 of the recipe): no 1e4..1e6 gains as with Costa (2016), eqs. (99), (100) as printed
    assert np.abs(r.K).max() < 100


def test_hinf_decay_is_decoupled_and_meets_alpha(designs):
    r = designs["hinf-decay"]
    assert max(r.certificate["spectral_abscissa"]) <= -0.4
    K = r.K
    # qualitatively like Costa (2016), eq. (105), corrected: nearly decoupled, equal diagonal gains per joint
    diag = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 3]])
    off = np.array([K[0, 1], K[1, 0], K[0, 3], K[1, 2]])
    assert np.abs(off).max() < 0.05 * np.abs(diag).min()
    assert K[0, 0] == pytest.approx(K[1, 1], rel=0.02) and K[0, 2] == pytest.approx(K[1, 3], rel=0.02)
    assert np.all(diag > 0)


def test_certificate_rejects_a_bad_gain(designs):
    from controller_service.robust import certify

    r = designs["hinf-decay"]
    c = certify("hinf-decay", -r.K, r.X, r.vertices, gamma=r.gamma, rho=1.0, alpha=0.4)
    assert not c["ok"] and not c["checks"]["spectral_abscissa_ok"]
    c = certify("hinf-decay", r.K, r.X, r.vertices, gamma=0.5 * r.gamma, rho=1.0, alpha=0.4)
    assert not c["ok"] and not c["checks"]["hinf_within_gamma"]


def test_impossible_decay_rate_is_refused(bounds):
    with pytest.raises(DesignInfeasible, match="infeasible"):
        design("hinf-decay", bounds.vertices, alpha=50.0)


def test_cli_writes_json(tmp_path, capsys):
    out = tmp_path / "d.json"
    assert main(["design", "arm", "--method", "hinf-decay", "--samples", "2000", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert {"K", "gamma", "certificate", "weights"} <= set(d)
    assert np.array(d["K"]).shape == (2, 4) and d["certificate"]["ok"] is True
    assert d["weights"]["alpha"] == 0.4
    assert len(d["solver_status"]) == 2  # step 1 (gamma*) and step 2
    printed = capsys.readouterr().out
    assert "K =" in printed and "certificate ok = True" in printed
    assert f"(CLARABEL: {', '.join(d['solver_status'])};" in printed


def test_cli_infeasible_exit_code(capsys):
    assert main(["design", "arm", "--method", "hinf-decay", "--alpha", "50", "--samples", "2000"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hil design arm:") and "infeasible" in err and err.count("\n") == 1


def test_table_a5_reproduced_at_one_sigma():
    """Costa (2016), Table 5 is reproduced by M at the true masses, M_hat drawn from m_hat +- 1
    sigma (not 3 sigma as the text says): eta11 [1.0000, 1.0022], eta21 [-0.0065, 0], eta22
    [0.9989, 0.9995]."""
    b = eta_bounds(N, seed=0, n_sigma=1.0)
    table_lo = np.array([[1.0000, 0.0], [-0.0065, 0.9989]])
    table_hi = np.array([[1.0022, 0.0], [0.0, 0.9995]])
    np.testing.assert_allclose(b.lower, table_lo, atol=2.5e-4)
    np.testing.assert_allclose(b.upper, table_hi, atol=2.5e-4)
    b3 = eta_bounds(N, seed=0, n_sigma=3.0)  # the default, 3 sigma: wider than the table
    assert np.all(b3.lower <= table_lo + 1e-12) and np.all(b3.upper >= table_hi - 1e-12)


def test_the_decay_rate_is_limited_by_eps_not_by_the_method(bounds):
    """alpha = 5 needs a condition number of X near 25, beyond the 1/eps = 20 that X >= eps I
    with eps = 0.05 allows: refused there, certified with eps = 1e-4."""
    with pytest.raises(DesignInfeasible, match="a smaller eps may help"):
        design("hinf-decay", bounds.vertices, alpha=5.0)
    r = design("hinf-decay", bounds.vertices, alpha=5.0, eps=1e-4)
    assert r.certificate["ok"] and max(r.certificate["spectral_abscissa"]) <= -5.0
