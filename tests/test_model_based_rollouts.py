"""Algorithm 1's model-based oracle under process noise, against exact covariance propagation.

On a linear plant the ILQG plan is the Riccati policy ``u_t = u_bar_t + K_t (x_t - x_bar_t)``
and :func:`mfal.model_based.policy_rollouts` adds ``sigma * N(0, I)`` to the state after each
step (per state, not scaled by ``dt``; the start state is exact).  The deviation
``e_t = x_t - x_bar_t`` then obeys ``e_{t+1} = (A + B K_t) e_t + w_t``, so ``x_t`` is Gaussian
with mean ``x_bar_t`` and covariance ``Sigma_{t+1} = (A + B K_t) Sigma_t (A + B K_t)^T + S``,
``S = diag(sigma^2)``, ``Sigma_0 = 0``; the features of :func:`ocp.quadratic_basis` have the
expectations ``x_bar_N' x_bar_N + tr Sigma_N`` and ``sum_t (u_bar_t^2 + K_t Sigma_t K_t^T) dt``.
Their Monte Carlo standard errors come from the exact variance of a Gaussian quadratic form,
``Var(|m + L z|^2) = 2 tr((L D L^T)^2) + 4 m^T L D L^T m`` for ``z ~ N(0, D)``.  Nothing in the
reference is taken from the code under test but the plan's gains, and those are checked
against an independent Riccati recursion first.
"""

import casadi as ca
import numpy as np
import pytest

import ocp
from mfal.model_based import ModelBasedOracle, policy_rollouts
from models import Plant

MASS, DT, N = 0.02, 0.02, 10
# exact discrete step of the double integrator (RK4 is exact: x(t) is quadratic in t)
A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([[DT**2 / (2 * MASS)], [DT / MASS]])
SIGMA = np.array([0.02, 0.5])            # process noise std per state (q, qdot), per step
STARTS = np.array([[1.0, 0.0], [-2.0, 3.0]])
W = np.array([0.8, 0.2])
U_MAX = 100.0                            # finite, and never reached (asserted below)
ROLLOUTS = 20000


def point_mass_plant():
    q, qdot, u = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("u")
    return Plant("test_point_mass", ca.vertcat(q, qdot), u, ca.vertcat(qdot, u / MASS),
                 (-U_MAX, U_MAX))


def riccati_gains(w):
    """``K_t`` of ``u_t = K_t x_t`` minimising ``w1 |x_N|^2 + w2 sum u^2 dt`` (note the sign)."""
    P, gains = w[0] * np.eye(2), [None] * N
    for t in reversed(range(N)):
        gains[t] = -np.linalg.solve(w[1] * DT + B.T @ P @ B, B.T @ P @ A)
        P = A.T @ P @ A + A.T @ P @ B @ gains[t]
    return np.array(gains)


def reference(x0, K, feedback=1.0):
    """Mean trajectory, state covariances and exact feature means / variances (one rollout).

    ``feedback`` scales the gains in the closed loop (1: the plan's policy, 0: open loop,
    -1: the feedback sign flipped); the mean trajectory is the plan's either way.
    """
    nx, S = 2, np.diag(SIGMA**2)
    x_bar, u_bar = [np.array(x0, float)], []
    Sig = [np.zeros((nx, nx))]
    M = [np.zeros((nx, N * nx))]         # e_t = M_t z, z = (w_0, ..., w_{N-1})
    for t in range(N):
        u_bar.append(K[t] @ x_bar[t])    # the optimal plan from x0 is the Riccati policy
        x_bar.append(A @ x_bar[t] + B @ u_bar[t])
        Acl = A + feedback * B @ K[t]
        Sig.append(Acl @ Sig[t] @ Acl.T + S)
        M_next = Acl @ M[t]
        M_next[:, t * nx:(t + 1) * nx] += np.eye(nx)
        M.append(M_next)
    x_bar, u_bar, Sig = np.array(x_bar), np.array(u_bar), np.array(Sig)
    mean = np.array([x_bar[-1] @ x_bar[-1] + np.trace(Sig[-1]),
                     sum((u_bar[t] @ u_bar[t] + feedback**2 * np.trace(K[t] @ Sig[t] @ K[t].T))
                         * DT for t in range(N))])
    D = np.diag(np.tile(SIGMA**2, N))

    def quad_form(m, L, scale):          # mean and variance of scale * |m + L z|^2
        C = L @ D @ L.T
        return scale * (m @ m + np.trace(C)), scale**2 * (2 * np.trace(C @ C) + 4 * m @ C @ m)

    G = np.vstack([feedback * K[t] @ M[t] for t in range(N)])
    stacked = [quad_form(x_bar[-1], M[-1], 1.0), quad_form(u_bar.ravel(), G, DT)]
    np.testing.assert_allclose([s[0] for s in stacked], mean, rtol=1e-12)  # two routes agree
    return x_bar, u_bar, Sig, mean, np.array([s[1] for s in stacked])


@pytest.fixture(scope="module")
def oracle():
    orc = ModelBasedOracle(point_mass_plant(), ocp.quadratic_basis(), STARTS, DT, N,
                           solver="ilqg", rollouts=ROLLOUTS, process_noise=SIGMA, seed=7)
    return orc, orc(W)


def test_the_ilqg_plan_is_the_riccati_policy(oracle):
    orc, _ = oracle
    K = riccati_gains(W)
    for plan, x0 in zip(orc.plans, STARTS):
        x_bar, u_bar, *_ = reference(x0, K)
        assert plan.success and plan.K is not None
        np.testing.assert_allclose(plan.K, K, rtol=1e-9, atol=1e-12)   # measured 6e-15
        np.testing.assert_allclose(plan.u, u_bar, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(plan.x, x_bar, rtol=1e-9, atol=1e-10)


def test_oracle_monte_carlo_matches_covariance_propagation(oracle):
    """The oracle's value (mean over starts of the Monte Carlo means) against the exact one,
    to 4 standard errors; the open-loop and sign-flipped policies are far outside that."""
    _, v = oracle
    K = riccati_gains(W)
    refs = [reference(x0, K) for x0 in STARTS]
    expected = np.mean([r[3] for r in refs], axis=0)
    se = np.sqrt(sum(r[4] for r in refs) / ROLLOUTS) / len(STARTS)
    z = (v - expected) / se
    # measured z = (-0.73, -0.67) at seed 7, |z| <= 1.79 over seeds 0-19; the exact variances
    # agree with 200000 rollouts' to 1.7 % and 0.4 %
    assert np.all(np.abs(z) < 4.0), f"z = {z}, v = {v}, exact = {expected}, se = {se}"
    for feedback in (0.0, -1.0):         # the test can tell these apart from the policy
        other = np.mean([reference(x0, K, feedback)[3] for x0 in STARTS], axis=0)
        assert abs(other[0] - expected[0]) > 50 * se[0]


def test_rollouts_have_the_propagated_mean_and_covariance():
    """Per step: x_0 exact, E x_t = x_bar_t, Cov x_t = Sigma_t, and the controls' mean and
    variance, to 4.5 standard errors over all 10 steps; the box is never reached."""
    plant, K = point_mass_plant(), riccati_gains(W)
    x0 = STARTS[1]
    problem = ocp.OCP(plant, ocp.quadratic_basis(), W, x0, DT, N)
    plan = ocp.solve_ilqg(problem)
    X, U = policy_rollouts(problem, plan, ROLLOUTS, SIGMA, np.random.default_rng(11))
    x_bar, u_bar, Sig, *_ = reference(x0, K)
    assert X.shape == (ROLLOUTS, N + 1, 2) and U.shape == (ROLLOUTS, N, 1)
    np.testing.assert_array_equal(X[:, 0], np.broadcast_to(x0, (ROLLOUTS, 2)))
    assert np.abs(U).max() < 0.5 * U_MAX                      # no clipping: the law is linear
    z = []
    for t in range(1, N + 1):
        d = X[:, t] - x_bar[t]
        s = Sig[t]
        z += list(d.mean(0) / np.sqrt(np.diag(s) / ROLLOUTS))
        C = d.T @ d / ROLLOUTS                                # about the known mean
        for i, j in ((0, 0), (1, 1), (0, 1)):
            z.append((C[i, j] - s[i, j]) / np.sqrt((s[i, i] * s[j, j] + s[i, j]**2) / ROLLOUTS))
    for t in range(N):
        du = U[:, t, 0] - u_bar[t, 0]
        var = (K[t] @ Sig[t] @ K[t].T).item()
        if t == 0:                                            # x_0 exact: u_0 = u_bar_0
            np.testing.assert_array_equal(U[:, 0], np.broadcast_to(plan.u[0], (ROLLOUTS, 1)))
            continue
        z += [du.mean() / np.sqrt(var / ROLLOUTS), (du @ du / ROLLOUTS - var) / (var *
              np.sqrt(2 / ROLLOUTS))]
    z = np.array(z)                    # 78 statistics: worst |z| 2.49 at seed 11, 2.99 over 0-19
    assert np.abs(z).max() < 4.5, f"worst z = {z[np.argmax(np.abs(z))]:.2f}"
