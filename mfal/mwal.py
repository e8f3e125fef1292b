"""Multiplicative Weights Apprenticeship Learning, the loop of Algorithms 1 and 3.

One loop serves both learners: it takes the expert's value vector ``ve``
(eq. 5) and a *value oracle* ``w -> v(w)``: the feature values of the policy
that is optimal for ``w``, estimated by Monte Carlo on a model (Algorithm 1)
or by LSPIf/LSTDf on data (Algorithm 3).

Update rule (erratum 1 of the notes: the sign that converges).  With the
range-normalised gradient ``g = d / max(1, |d|_inf)``, ``d_i = (v_i - ve_i) / range_i``, of
``J_MWAL = w . (v - ve)`` (eq. 6; by the envelope theorem ``v - ve`` is its
gradient in ``w``),

    ``w_i <- w_i exp(eta_i g_i)``, then ``w <- w / |w|_1``,

so weight grows on features where the learner's cost exceeds the expert's.

``step_rule="adaptive"`` (default) gives each feature its own step ``eta_i``,
grown by ``grow`` while the sign of ``g_i - w . g`` (the part of ``g`` tangent to
the simplex) persists and cut by ``shrink`` when it flips (Rprop in log-weight
space).  Why: a constant step either crawls or
overshoots to a simplex vertex (notes.md, pitfalls); ``J_MWAL`` is concave in
``w`` with curvature ``dv/dw`` that differs by orders between directions, and
sign flips are the cheapest reliable curvature signal an oracle gives.  Near
the solution the steps shrink geometrically, so the iterate converges instead
of cycling, and ``tol`` on the weight change is a meaningful stop.

``step_rule="mwal"`` is the printed rule, ``w_i <- w_i beta^(alpha g_i)`` with
``g = d / max(1, |d|_inf)``, ``d_i = (v_i - ve_i) / range_i`` (the sign of notes.md's
erratum, and the paper's ``[-1, 1]`` bound on the scaled gap) and
``beta = 1 / (1 + sqrt(2 ln n / L))`` (Syed & Schapire 2008); its output
is the average of the iterates (MWAL's mixed policy) when ``average=True``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike

from .demonstrations import check_flag, check_numbers, check_real, check_whole

__all__ = ["mwal", "MWALResult", "simplex_weights", "BOUNDARY"]

Oracle = Callable[[np.ndarray], np.ndarray]


@dataclass
class MWALResult:
    """Outcome of :func:`mwal`.

    Attributes
    ----------
    weights : array (n,)
        The estimate (last iterate, or the average for ``average=True``).
    values : array (n,)
        The oracle's ``v`` at the last weights it evaluated (the iterate before
        the final update).
    expert_values : array (n,)
    history : dict of arrays
        Per iteration ``k`` (before the update): ``weights`` (L, n), ``values``
        (L, n), ``J_MWAL`` (L,), and ``weight_error`` (L,) when the truth is known.
    iterations : int
    converged : bool
        ``status == "converged"``: the weight change fell below ``tol``, or (with
        ``cycle_tol``) the weights circled within ``cycle_tol``; ``message`` says which.
    on_boundary : bool
        Some weight of the estimate is below ``BOUNDARY`` (1e-3): MWAL pushed it to the
        simplex's edge, as it does when the learner's policies stay worse than the
        expert's in some feature at every weight it tries.  A diagnostic, not a
        failure (a true weight may be 0); ``message`` then names the weights (``w1`` is
        the first).  With ``average=True`` it judges the average, which keeps the early
        iterates' share of every weight.
    status : {"converged", "max_iterations", "oracle_failed"}
        ``"oracle_failed"``: the oracle returned non-finite values; ``weights`` is
        then the last iterate it could evaluate.
    message : str
    wall_time : float
    """

    weights: np.ndarray
    values: np.ndarray
    expert_values: np.ndarray
    history: dict = field(default_factory=dict)
    iterations: int = 0
    status: str = "max_iterations"
    message: str = ""
    wall_time: float = 0.0

    converged = property(lambda self: self.status == "converged")
    on_boundary = property(lambda self: bool(np.min(self.weights) < BOUNDARY))


# a weight this small no longer shapes the cost: the estimate is on the simplex's edge
BOUNDARY = 1e-3


def simplex_weights(weights: ArrayLike, n: int, *, name: str = "weights",
                    positive: bool = False) -> np.ndarray:
    """``weights`` checked (``n`` finite entries, non-negative or with ``positive``
    strictly positive, not all zero) and scaled to sum 1.

    MWAL learns weights on the simplex, so ``(1, 0.06, 0.94)`` and
    ``(0.5, 0.03, 0.47)`` are the same cost and must give the same weight error.
    """
    w = check_numbers(name, weights).ravel()
    if w.size != n:
        raise ValueError(f"{name}: expected {n} weights, got {w.size}")
    if not np.all(np.isfinite(w)) or (w <= 0 if positive else w < 0).any() or w.sum() <= 0:
        kind = "positive" if positive else "non-negative, not all zero"
        raise ValueError(f"{name}: need finite {kind} weights, got {w.tolist()}")
    return w / w.sum()


def mwal(oracle: Oracle, expert_values: ArrayLike, *, ranges: ArrayLike | None = None,
         max_iterations: int = 200,
         tol: float = 1e-6, step_rule: str = "adaptive", eta: float = 0.5,
         grow: float = 1.5, shrink: float = 0.5, eta_max: float = 30.0,
         alpha: float = 1.0, average: bool = False, initial_weights: ArrayLike | None = None,
         true_weights: ArrayLike | None = None, callback: Callable | None = None,
         cycle_tol: float | None = None, cycle_window: int = 10,
         max_log_step: float | None = None) -> MWALResult:
    """Learn cost weights whose optimal policy matches the expert's feature values.

    Parameters
    ----------
    oracle : callable ``w -> v``
        Value vector of the policy optimal for ``w`` (same feature order).
    expert_values : array (n,)
        ``ve`` from the demonstrations (eq. 5).
    ranges : array (n,), optional
        Per-feature scale normalising ``v - ve`` (``CostBasis.scales``).  Never
        ``|ve|``: the expert's accuracy feature is nearly 0.  Default: ones.
    max_iterations : int
        ``L``; also sets ``beta`` of the ``"mwal"`` rule.
    tol : float
        Stop when ``max |w_{k+1} - w_k| < tol``.
    cycle_tol : float, optional
        Also stop (``"converged"``) once the weights circle: every weight stayed within
        ``cycle_tol`` over the last ``cycle_window`` iterates *and* came back, the net
        move from the window's first iterate to its last being at most half that
        spread (a slow one-way drift keeps going).  Where ``v(w)`` jumps at the fixed
        point (a greedy policy switching actions), the adaptive rule circles the jump
        at an amplitude that ``tol`` never accepts.  The estimate is then the last
        iterate of the cycle.  Default: off.
    cycle_window : int
        Iterates (the new one included) that ``cycle_tol`` looks back over.
    step_rule : {"adaptive", "mwal"}
    eta, grow, shrink, eta_max : float
        Initial per-feature step and its adaptation (``"adaptive"``).
    max_log_step : float, optional
        Clip each weight's exponent to ``±max_log_step`` per iteration (``"adaptive"``
        only), so that no log-ratio of two weights, and no weight's log after the
        normalisation, moves by more than ``2 max_log_step``: a trust region that lets a
        large ``eta_max`` grow the steps along directions where ``v`` barely moves with
        ``w`` without overshooting elsewhere.  Default: off.  On the README's
        pendulum with the true model, ``eta_max=1e4, max_log_step=1.0`` needs 382 / 80 /
        44 / 26 iterations where the default needs 1353 / 385 / 48 / 54 (run with
        ``max_iterations`` 2000 rather than the default cap of 200; true weights
        (0.6, 0.02, 0.38), (0.5, 0.03, 0.47), (0.3, 0.1, 0.6), (0.2, 0.05, 0.75)), while
        ``eta_max=3000`` alone jumps to the vertex ``(1, 0, 0)`` at the first two.  In the
        wrist study's model-free runs the clip does not bind (``eta_max=1e4`` alone gives
        the same errors, 0.063 / 0.059 / 0.055 over 50 trials at three true weights); the
        sensor study's pairs move both ways by 0.010-0.017, about one paired standard error
        (``benchmarks/results/mwal_trust_region.md``).
    alpha : float
        Learning rate of the ``"mwal"`` rule.
    average : bool
        Return the mean of the iterates instead of the last one.
    initial_weights : array (n,), optional
        Default: uniform ``1/n`` (step 2 of the algorithms).
    true_weights : array (n,), optional
        Records the weight error (L2) per iteration.
    callback : callable ``(k, w, v)``, optional

    Returns
    -------
    MWALResult
    """
    if not callable(oracle):
        raise ValueError(f"oracle: expected a callable w -> v, got {type(oracle).__name__}")
    if callback is not None and not callable(callback):
        raise ValueError(f"callback: expected a callable (k, w, v) or None, got "
                         f"{type(callback).__name__}")
    ve = check_numbers("expert_values", expert_values).ravel()
    n = ve.size
    if n == 0:
        raise ValueError("expert_values: empty (need one value per cost feature)")
    if not np.all(np.isfinite(ve)):
        raise ValueError("expert_values: contains NaN or inf")
    ranges = np.ones(n) if ranges is None else check_numbers("ranges", ranges).ravel()
    basis = getattr(oracle, "cost_basis", None)  # both oracles know their features
    size = getattr(basis, "size", None)
    if isinstance(size, (int, np.integer)) and not isinstance(size, bool) and size != n:
        raise ValueError(f"expert_values: {n} values, but the oracle's cost basis has "
                         f"{size} features")
    if ranges.size != n:
        raise ValueError(f"expert_values and ranges: {n} expert values but {ranges.size} "
                         f"ranges; both need one entry per cost feature")
    if not np.all(np.isfinite(ranges) & (ranges > 0)):
        raise ValueError(f"ranges: need {n} positive finite scales, got {ranges}")
    eta = check_real("eta", eta, positive=True)
    eta_max = check_real("eta_max", eta_max, positive=True)
    alpha = check_real("alpha", alpha)  # negative alpha is the printed (diverging) sign
    tol = check_real("tol", tol, minimum=0)
    if cycle_tol is not None:
        cycle_tol = check_real("cycle_tol", cycle_tol, positive=True)
    if max_log_step is not None:
        max_log_step = check_real("max_log_step", max_log_step, positive=True)
    cycle_window = check_whole("cycle_window", cycle_window, 2)
    grow = check_real("grow", grow, minimum=1)
    shrink = check_real("shrink", shrink, positive=True)
    if shrink > 1:
        raise ValueError(f"shrink: must be in (0, 1], got {shrink}")
    average = check_flag("average", average)
    if not isinstance(step_rule, str) or step_rule not in ("adaptive", "mwal"):
        raise ValueError(f"step_rule: expected 'adaptive' or 'mwal', got {step_rule!r}")
    if max_log_step is not None and step_rule != "adaptive":
        raise ValueError(f"max_log_step: bounds the adaptive rule's steps; step_rule "
                         f"{step_rule!r} takes alpha instead")
    max_iterations = check_whole("max_iterations", max_iterations, 1)
    w = np.full(n, 1.0 / n) if initial_weights is None else \
        simplex_weights(initial_weights, n, name="initial_weights", positive=True)
    truth = None if true_weights is None else \
        simplex_weights(true_weights, n, name="true_weights")
    log_beta = -np.log1p(np.sqrt(2 * np.log(max(n, 2)) / max_iterations))
    steps = np.full(n, float(eta))
    previous_sign = np.zeros(n)
    hist = {"weights": [], "values": [], "J_MWAL": [], "weight_error": []}
    start = time.perf_counter()
    status, message, v = "max_iterations", "reached max_iterations", np.full(n, np.nan)
    k = 0
    for k in range(1, max_iterations + 1):
        v = np.asarray(oracle(w), dtype=float).ravel()
        if v.size != n:
            raise ValueError(f"oracle: returned {v.size} values for {n} features")
        if not np.all(np.isfinite(v)):
            status, message = "oracle_failed", f"oracle returned non-finite values at iteration {k}"
            break
        hist["weights"].append(w.copy())
        hist["values"].append(v)
        hist["J_MWAL"].append(float(w @ (v - ve)))
        if truth is not None:
            hist["weight_error"].append(float(np.linalg.norm(w - truth)))
        if callback is not None:
            callback(k, w.copy(), v.copy())
        # Scale the whole vector, not each entry: clipping entries to +-1 makes
        # them equal when all are large, and the simplex-tangent part vanishes.
        g = (v - ve) / ranges
        g = g / max(1.0, float(np.max(np.abs(g))))
        if step_rule == "adaptive":
            # Normalisation makes the update blind to a common shift of the
            # exponents, so test signs of the simplex-tangent part of g: with a
            # wrong model the fixed point has g_i equal but non-zero.
            g = g - w @ g
            sign = np.sign(g)
            agree = sign * previous_sign
            steps = np.where(agree > 0, np.minimum(steps * grow, eta_max),
                             np.where(agree < 0, steps * shrink, steps))
            previous_sign = sign
            exponent = steps * g
            if max_log_step is not None:  # a trust region in log-weight space
                exponent = np.clip(exponent, -max_log_step, max_log_step)
        else:
            exponent = -alpha * log_beta * g      # beta^(alpha (ve - v)/range)
        exponent -= exponent.max()                # scale-free; avoids overflow
        w_new = w * np.exp(exponent)
        w_new /= w_new.sum()
        change = float(np.max(np.abs(w_new - w)))
        w = w_new
        if change < tol:
            status, message = "converged", f"weights changed by {change:.2e} < tol"
            break
        if cycle_tol is not None and len(hist["weights"]) >= cycle_window - 1:
            recent = np.vstack(hist["weights"][-(cycle_window - 1):] + [w])
            spread = float(np.max(recent.max(axis=0) - recent.min(axis=0)))
            net = float(np.max(np.abs(recent[-1] - recent[0])))
            if spread < cycle_tol and net <= 0.5 * spread:
                status = "converged"
                message = (f"weights circled within {spread:.2e} < cycle_tol over the last "
                           f"{cycle_window} iterates")
                break
    W = np.array(hist["weights"]) if hist["weights"] else w[None]
    # a failed call's weights were never valued: the estimate is the last iterate that was
    last = W[-1] if status == "oracle_failed" else w
    estimate = W.mean(axis=0) if average else last
    edge = np.flatnonzero(estimate < BOUNDARY)
    if edge.size:
        message += (f"; on the simplex's edge: {', '.join(f'w{i + 1}' for i in edge)} "
                    f"below {BOUNDARY:g}")
    # every key always present (empty when the first oracle call failed)
    history = {key: np.asarray(val, dtype=float).reshape(
                   (len(val), n) if key in ("weights", "values") else (len(val),))
               for key, val in hist.items() if key != "weight_error" or truth is not None}
    return MWALResult(weights=estimate, values=v, expert_values=ve, history=history,
                      iterations=k, status=status, message=message,
                      wall_time=time.perf_counter() - start)
