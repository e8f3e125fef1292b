"""The paper's LQR case (Section III-C) solved exactly, for tests: finite-horizon discrete
Riccati."""

import numpy as np
from scipy.optimize import brentq

MASS, DT, HORIZON = 0.05, 0.02, 2
START_STATES = np.stack([np.arange(-3.0, 4.0), np.zeros(7)], axis=1)
A = np.array([[1.0, DT], [0.0, 1.0]])


def input_matrix(mass=MASS, scale=1.0):
    """``b`` of the exact ZOH (and RK4) step of the double integrator, times ``scale``."""
    return scale * np.array([[DT**2 / (2 * mass)], [DT / mass]])


B = input_matrix()


def riccati_gains(w, b=B):
    """Gains ``K_t`` of ``u_t = -K_t x_t`` for ``J = w1 x_N^T x_N + w2 sum u^2 dt``."""
    P, gains = w[0] * np.eye(2), []
    for _ in range(HORIZON):
        K = np.linalg.solve(w[1] * DT + b.T @ P @ b, b.T @ P @ A)
        P = A.T @ P @ A - A.T @ P @ b @ K
        gains.append(K)
    return gains[::-1]


def rollout_features(x0, policy, b=B):
    """Features (state, control) of rollouts ``u_t = policy(t, x_t)``: per start (K, 2)."""
    x, control = np.array(x0, float), np.zeros(len(x0))
    for t in range(HORIZON):
        u = policy(t, x)
        control += np.sum(u**2, axis=1) * DT
        x = x @ A.T + u @ b.T
    return np.stack([np.sum(x**2, axis=1), control], axis=1)


def riccati_values(w, b=B):
    """Mean over the 7 starts of the optimal policy's features (deterministic: MC = 1 rollout)."""
    gains = riccati_gains(w, b)
    return rollout_features(START_STATES, lambda t, x: -x @ gains[t].T, b).mean(axis=0)


def wrong_model_fixed_point(w_true, ranges=(3.0, 2.0), mass=0.02, scale=0.8):
    """MWAL's interior fixed point with the B x ``scale`` model, from Riccati: the w on the simplex
    where (v1 - ve1) / r1 = (v2 - ve2) / r2, v of that model and ve of the true one."""
    b_true, b_wrong = input_matrix(mass=mass), input_matrix(mass=mass, scale=scale)
    ve, r = riccati_values(np.array(w_true), b_true), np.asarray(ranges)

    def gap(w1):
        d = (riccati_values(np.array([w1, 1 - w1]), b_wrong) - ve) / r
        return d[0] - d[1]
    w1 = brentq(gap, 1e-9, 1 - 1e-9, xtol=1e-15, rtol=1e-15)
    return np.array([w1, 1 - w1])
