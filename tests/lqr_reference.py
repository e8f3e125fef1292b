"""The paper's LQR case (Section III-C) solved exactly, for tests: finite-horizon discrete
Riccati."""

import numpy as np

MASS, DT, HORIZON = 0.05, 0.02, 2
START_STATES = np.stack([np.arange(-3.0, 4.0), np.zeros(7)], axis=1)
A = np.array([[1.0, DT], [0.0, 1.0]])
# exact ZOH (and RK4) step of the double integrator
B = np.array([[DT**2 / (2 * MASS)], [DT / MASS]])


def riccati_gains(w):
    """Gains ``K_t`` of ``u_t = -K_t x_t`` for ``J = w1 x_N^T x_N + w2 sum u^2 dt``."""
    P, gains = w[0] * np.eye(2), []
    for _ in range(HORIZON):
        K = np.linalg.solve(w[1] * DT + B.T @ P @ B, B.T @ P @ A)
        P = A.T @ P @ A - A.T @ P @ B @ K
        gains.append(K)
    return gains[::-1]


def rollout_features(x0, policy):
    """Features (state, control) of rollouts ``u_t = policy(t, x_t)``: per start (K, 2)."""
    x, control = np.array(x0, float), np.zeros(len(x0))
    for t in range(HORIZON):
        u = policy(t, x)
        control += np.sum(u**2, axis=1) * DT
        x = x @ A.T + u @ B.T
    return np.stack([np.sum(x**2, axis=1), control], axis=1)


def riccati_values(w):
    """Mean over the 7 starts of the optimal policy's features (deterministic: MC = 1 rollout)."""
    gains = riccati_gains(w)
    return rollout_features(START_STATES, lambda t, x: -x @ gains[t].T).mean(axis=0)
