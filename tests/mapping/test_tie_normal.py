"""Issue 15, terrain memory: the tie's normal equations summed per block of equations (never the
Jacobian) against the dense Jacobian's ``J^T W J`` and the dense robust solve."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from heteronav.mapping import terrain_build as tb


def _problem(rng, K, M, nu):
    """Random tie equations between K pairs: (ka, kb, va, vb, rhs, w)."""
    ka = rng.integers(0, K, M)
    kb = (ka + rng.integers(1, K, M)) % K  # never the same pair
    va, vb = rng.normal(size=(M, nu)), rng.normal(size=(M, nu))
    rhs = rng.normal(0, 0.05, M)
    w = (rng.uniform(size=M) > 0.2).astype(float)
    return ka, kb, va, vb, rhs, w


def _dense_jacobian(ka, kb, va, vb, K, nu):
    J = np.zeros((len(ka), nu * K))
    for i in range(len(ka)):
        J[i, nu * ka[i]:nu * ka[i] + nu] += va[i]
        J[i, nu * kb[i]:nu * kb[i] + nu] += vb[i]
    return J


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10_000), st.integers(2, 9), st.integers(1, 300), st.sampled_from([3, 5]),
       st.sampled_from([1, 7, 65536]))
def test_normal_equations_equal_the_dense_jacobians(seed, K, M, nu, block):
    rng = np.random.default_rng(seed)
    ka, kb, va, vb, rhs, w = _problem(rng, K, M, nu)
    rows = lambda sl: (va[sl], vb[sl])  # noqa: E731
    old = tb.TIE_BLOCK_EQUATIONS
    try:
        tb.TIE_BLOCK_EQUATIONS = block  # blocks of one equation, a few, or all at once: the same sums
        N, g = tb._tie_normal(ka, kb, lambda sl: rows(sl), w, rhs, K, nu)
        r = tb._tie_residual(ka, kb, rows, rhs, np.arange(nu * K, dtype=float) / 10, nu)
    finally:
        tb.TIE_BLOCK_EQUATIONS = old
    J = _dense_jacobian(ka, kb, va, vb, K, nu)
    assert np.allclose(N.toarray(), J.T @ (w[:, None] * J), rtol=1e-12, atol=1e-12)
    assert np.allclose(g, J.T @ (w * rhs), rtol=1e-12, atol=1e-12)
    assert np.allclose(r, rhs - J @ (np.arange(nu * K) / 10), rtol=1e-12, atol=1e-12)


def _dense_robust_solve(J, rhs, prior, prior_mean, rounds):
    """The robust loop of the tie (3 robust sigmas, noise re-estimated) on the dense Jacobian."""
    w = np.ones(len(rhs))
    noise = 1e-4
    x = np.zeros(J.shape[1])
    for _ in range(rounds):
        x = np.linalg.solve(J.T @ (w[:, None] * J) + np.diag(prior * noise), J.T @ (w * rhs) + noise * prior * prior_mean)
        r = rhs - J @ x
        rr = r[w > 0]
        new_noise = max(float((1.4826 * np.median(np.abs(rr))) ** 2), 1e-6) if len(rr) else 1e-6
        new_w = (np.abs(r) <= 3 * max(np.sqrt(new_noise), 1e-4)).astype(float)
        if np.array_equal(new_w, w) and abs(new_noise - noise) <= 0.1 * noise:
            break
        w, noise = new_w, new_noise
    return x, w


def test_robust_tie_solve_equals_the_dense_solve_with_outliers():
    """A chain of 6 pairs with known offsets and slopes, 2 % gross outliers: the block-assembled
    solve gives the dense solve's unknowns (to 1e-9) and the same inliers, and finds the truth."""
    rng = np.random.default_rng(4)
    K, nu, M = 6, 3, 3000
    truth = rng.normal(0, [0.1, 0.005, 0.005], (K, nu))
    ka = rng.integers(0, K - 1, M)
    kb = ka + 1
    d = rng.uniform(-10, 10, (M, 2))
    va = np.c_[np.ones(M), d]
    vb = -np.c_[np.ones(M), d + rng.uniform(-1, 1, (M, 2))]
    rhs = np.einsum("ij,ij->i", va, truth[ka]) + np.einsum("ij,ij->i", vb, truth[kb]) + rng.normal(0, 0.003, M)
    bad = rng.uniform(size=M) < 0.02
    rhs[bad] += rng.choice([-1, 1], bad.sum()) * rng.uniform(0.2, 0.5, bad.sum())
    prior = np.tile([1 / 0.1 ** 2, 1 / 0.005 ** 2, 1 / 0.005 ** 2], K)
    mean = np.zeros(nu * K)
    x, w, r = tb._robust_tie_solve(ka, kb, lambda sl: (va[sl], vb[sl]), rhs, K, nu, prior, mean, 6)
    xd, wd = _dense_robust_solve(_dense_jacobian(ka, kb, va, vb, K, nu), rhs, prior, mean, 6)
    assert np.array_equal(w, wd)
    assert np.abs(x - xd).max() < 1e-9
    assert not np.any(w[bad])  # every gross outlier dropped
    # the overlaps fix the differences between neighbours, the priors the gauge
    X = x.reshape(K, nu)
    assert np.abs(np.diff(X[:, 0] - truth[:, 0])).max() < 0.01
