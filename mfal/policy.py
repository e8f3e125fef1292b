"""The greedy policy of LSPIf (Algorithm 2, eq. 10) as data, and the check that LSTDf
(eq. 11) values a policy of its own samples, start states and basis."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["GreedyPolicy", "check_policy"]


@dataclass
class GreedyPolicy:
    """Result of LSPIf: time-indexed ``theta_t`` and the greedy actions it takes on the data.

    ``next_actions[t - 1]``, ``next_features[t - 1]`` are ``pi_t`` and
    ``phi(xbar_m, pi_t(xbar_m))`` at the samples' next states for ``t = 1..N-1``.
    ``next_features`` is ``None`` when the greedy step is in closed form: LSTDf then
    values the actions through the basis's factored form (no (N-1, M, size) array).
    ``info["next_states"]`` (the greedy step at the samples' next states) and
    ``info["start_states"]`` record which data the policy belongs to: LSTDf refuses a
    policy of other samples or start states.
    """

    theta: np.ndarray            # (N, size)
    next_actions: np.ndarray     # (N - 1, M, nu)
    next_features: np.ndarray | None  # (N - 1, M, size)
    start_actions: np.ndarray    # (K, nu)
    start_features: np.ndarray   # (K, size)
    start_values: np.ndarray     # (K,) V_0 at the start states
    info: dict = field(default_factory=dict)


def check_policy(lspi: object, policy: GreedyPolicy) -> None:
    """Refuse a policy made for another horizon, other samples or other start states."""
    if not isinstance(policy, GreedyPolicy):
        raise ValueError(f"policy: expected a GreedyPolicy, got {type(policy).__name__}")
    N, M, K = lspi.horizon, lspi.x.shape[0], lspi.start_states.shape[0]
    made = (np.shape(policy.theta)[0], np.shape(policy.next_actions)[:2],
            np.shape(policy.start_features)[0])
    if made != (N, (N - 1, M), K):
        raise ValueError(f"policy: made for horizon {made[0]}, next actions of shape "
                         f"{made[1]} and {made[2]} start states; this LSPIf has horizon {N}, "
                         f"{M} samples and {K} start states")
    step, starts = policy.info.get("next_states"), policy.info.get("start_states")
    if step is None or (step is not lspi.greedy_next
                        and not np.array_equal(step.states, lspi.x_next)):
        raise ValueError("policy: its actions belong to other next states than this LSPIf's "
                         "samples (a policy of another LSPIf?); make it with this LSPIf's "
                         "optimise or fixed_policy")
    if starts is None or (starts is not lspi.start_states
                          and not np.array_equal(starts, lspi.start_states)):
        raise ValueError("policy: its start actions belong to other start states than this "
                         "LSPIf's")
    if step is not None and step is not lspi.greedy_next and step.basis is not lspi.basis:
        # an equal basis (built alike) is fine: compared on some of the samples
        rows = slice(0, 16)
        mine, theirs = lspi.Phi[rows], step.basis(lspi.x[rows], lspi.u[rows])
        if mine.shape != theirs.shape or not np.allclose(mine, theirs, rtol=1e-12,
                                                         atol=1e-12):
            raise ValueError("policy: made with another basis than this LSPIf's (its "
                             "features and factored form would be read with this theta); "
                             "make it with this LSPIf's optimise, or pass its actions to "
                             "fixed_policy")
