"""Finite-horizon LSPI and LSTD (paper Algorithm 2, eqs. 7-11).

``Q_t(x, u) ~ phi(x, u)^T theta_t`` with a stationary basis and time-indexed
``theta_t``.  Backwards from ``V_T = h``, each step solves the normal equations
(8)/(11) ``A theta_t = sum_m phi_m (j_m + V_{t+1}(xbar_m))`` with
``A = sum_m phi_m phi_m^T``, which depends on nothing but the data: it is
Cholesky-factorised once (with a ridge) and reused for every step, every call
and every right-hand-side column.

- LSPIf (:meth:`LSPIf.optimise`): the greedy step (10)
  ``pi_t(x) = argmin_u phi(x, u)^T theta_t`` over the control box, closed-form for
  bases quadratic in ``u`` (box-constrained QP solved exactly by enumerating
  faces), otherwise a search over a candidate grid with local pattern refinement.
- LSTDf (:meth:`LSPIf.evaluate`): the same recursion with the policy fixed, for
  many cost features at once (a matrix right-hand side, one column per feature).

The greedy step is evaluated only at the samples' next states and the start
states, so their candidate features are computed once in the constructor.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from .bases import ValueBasis, _check_rows
from .demonstrations import check_array, check_flag, check_real
from .greedy import GreedyStep, _check_box, box_qp_argmin, candidate_grid
from .policy import GreedyPolicy, check_policy

__all__ = ["GreedyPolicy", "GreedyStep", "LSPIf", "box_qp_argmin", "candidate_grid"]

# Largest accepted condition number of A: beyond it theta has lost 12 of 16 digits
_MAX_CONDITION = 1e12
# Below this relative ridge, features of lower rank than the basis size on the samples are
# refused: such a ridge only decides the fit along the missing directions by rounding
_MIN_RANK_RIDGE = 1e-6


class _ValueBounds:
    """Range of a value with ``steps`` running costs to go, from the samples' costs
    (per column); the extremes are taken once per backward pass, not per step."""

    def __init__(self, running, terminal):
        self.lo = (running.min(axis=0), terminal.min(axis=0))
        self.hi = (running.max(axis=0), terminal.max(axis=0))

    def __call__(self, steps: int):
        return (steps * self.lo[0] + self.lo[1], steps * self.hi[0] + self.hi[1])


class LSPIf:
    """Finite-horizon LSPI/LSTD on a fixed sample set (Algorithm 2).

    Parameters
    ----------
    basis : ValueBasis
    x, u, x_next : arrays (M, nx), (M, nu), (M, nx)
        Transitions; ``xbar_m = x_next[m]``.
    start_states : array (K, nx)
        Where ``V_0`` is wanted.
    horizon : int
        Number of steps ``N``.
    control_bounds : (lo, hi)
    ridge : float, optional
        Added to ``A``'s diagonal, relative to its mean diagonal entry
        (``ridge * trace(A) / size``), except on the basis's ``unpenalised``
        columns (a low-order trend that the ridge should not shrink towards
        zero).  Default: ``basis.default_ridge``.
    evaluation_ridge : float, optional
        The ridge of LSTDf (:meth:`evaluate`) when it should differ from the
        policy step's; default ``ridge``.  The greedy backup and the policy's
        evaluation trade bias against variance differently.  Measured on the wrist
        at ``eps = 0.1`` (5e-2 against the policy's 2e-2): value error at ``w*`` 0.081 to 0.064 and
        MF-MWAL weight error 0.145 to 0.105 (benchmark seeds 0-9), but 0.273 to
        0.328 over the first 20 trials of ``mfal study wrist``; so not a default.
    candidates, refine, support_radius : see :class:`GreedyStep` (the candidate search;
        an explicit candidate array also restricts the closed form to those actions, and
        the radius applies to them; the support is the samples' ``(x, u)``).
    cross_fit : bool
        Double estimation (van Hasselt 2010) against the optimism of the greedy
        backup: the samples are split in two folds (a random half, the same for the
        same number of samples; even and odd rows would split a Halton design by its
        first coordinate), each with its own ``theta^f_t``;
        a fold's backup takes the action its own fit selects but values it with the
        other fold's fit, so selection and evaluation errors are independent.
        The policy is greedy in the folds' mean ``theta_t``: after the backups its
        actions at the next states are recomputed from that mean, so LSTDf values
        the policy that :meth:`act` and the start actions follow (one more greedy
        step per ``t``).
    clip_values : bool, optional
        Default ``basis.default_clip_values`` (on for the graph Laplacian).
        Clip each bootstrapped value ``V_{t+1}(xbar_m)`` to what ``n`` remaining
        steps can cost on the data: ``[n min j + min h, n max j + max h]`` (per cost
        column in LSTDf).  A least-squares backup is not a contraction: without
        the clip, values can grow geometrically over the backups.
    """

    def __init__(self, basis: ValueBasis, x: ArrayLike, u: ArrayLike, x_next: ArrayLike,
                 start_states: ArrayLike, horizon: int,
                 control_bounds: tuple[ArrayLike, ArrayLike], *, ridge: float | None = None,
                 candidates: int | ArrayLike = 11, refine: int = 2,
                 support_radius: float | None = None, cross_fit: bool = False,
                 clip_values: bool | None = None, evaluation_ridge: float | None = None):
        x, u = _check_rows("x", x), _check_rows("u", u)
        x_next = _check_rows("x_next", x_next, x.shape[1])
        if not (x.shape[0] == u.shape[0] == x_next.shape[0]):
            raise ValueError(f"transitions: x, u, x_next need equal rows, got {x.shape[0]}, "
                             f"{u.shape[0]}, {x_next.shape[0]}")
        start_states = _check_rows("start_states", start_states, x.shape[1])
        for name, arr in (("x", x), ("start_states", start_states)):
            if arr.shape[0] == 0:
                raise ValueError(f"{name}: no rows; LSPIf needs transitions and start states")
        try:
            integral = int(horizon) == horizon and not isinstance(horizon, bool)
        except (TypeError, ValueError, OverflowError):
            integral = False
        if not integral or horizon < 1:
            raise ValueError(f"horizon: must be a positive integer, got {horizon!r}")
        try:
            lo, hi = (np.broadcast_to(np.asarray(b, float), (u.shape[1],)).copy()
                      for b in control_bounds)
        except (TypeError, ValueError):
            raise ValueError(f"control_bounds: expected a pair (lo, hi), each a scalar or "
                             f"{u.shape[1]} values, got {control_bounds!r}") from None
        lo, hi = _check_box(lo, hi, u.shape[1])
        ridge = check_real("ridge", basis.default_ridge if ridge is None else ridge, minimum=0)
        if evaluation_ridge is not None:
            evaluation_ridge = check_real("evaluation_ridge", evaluation_ridge, minimum=0)
        if support_radius is not None:
            support_radius = check_real("support_radius", support_radius, positive=True)
            if basis.quadratic_in_u and np.ndim(candidates) == 0:  # a box QP: no candidates
                raise ValueError("support_radius: needs a candidate search, and this basis's "
                                 "greedy step is closed form; to keep the policy on the data, "
                                 "pass recorded actions as candidates")
        self.basis, self.horizon = basis, int(horizon)
        self.x, self.u, self.x_next, self.start_states = x, u, x_next, start_states
        self.lower, self.upper = lo, hi
        self.greedy_options = {"candidates": candidates, "refine": refine}
        if support_radius is not None:  # a box QP was refused above
            self.greedy_options.update(support=np.hstack([x, u]), support_radius=support_radius)
        self.Phi = basis(x, u)
        if self.Phi.shape != (x.shape[0], basis.size):
            raise ValueError(f"basis: returned shape {self.Phi.shape}, expected "
                             f"({x.shape[0]}, {basis.size})")
        if not np.all(np.isfinite(self.Phi)):
            raise ValueError(f"basis: {int(np.sum(~np.isfinite(self.Phi)))} non-finite "
                             f"feature value(s) on the samples")
        M = x.shape[0]
        cross_fit = check_flag("cross_fit", cross_fit)
        # a fixed random half, not even and odd rows: a scrambled Halton design alternates
        # between halves of its first coordinate, which put all q > 0 in one fold
        self.fold = (np.random.default_rng(M).permutation(M) % 2 if cross_fit
                     else np.zeros(M, int))
        folds = int(self.fold.max()) + 1
        # one fold: a slice, so that Phi[rows] is a view, not a copy per backup
        self.fold_rows = [np.flatnonzero(self.fold == f) if folds > 1 else slice(None)
                          for f in range(folds)]
        self.projections, conds, factors = self._factorise(float(ridge))
        self.evaluation_projections, self._value_factors = (
            (self.projections, factors) if evaluation_ridge is None
            else self._factorise(float(evaluation_ridge))[::2])
        self._value_inverses = None  # (A + ridge)^-1 per fold, for leverage
        self._other_ridges: dict = {}  # ridge -> (projections, inverses), _at_ridge
        self.cross_fit = cross_fit
        self.clip_values = check_flag("clip_values", basis.default_clip_values
                                      if clip_values is None else clip_values)
        self.ridge = ridge
        self.condition_number = float(max(conds))
        self.greedy_next = GreedyStep(basis, x_next, lo, hi, **self.greedy_options)
        self.greedy_start = GreedyStep(basis, start_states, lo, hi, **self.greedy_options)
        self._holdout: dict = {}

    def _factorise(self, ridge: float) -> tuple[list, list, list]:
        """Per fold: the projection ``(A + ridge)^-1 Phi^T`` (by Cholesky), the condition
        number of ``A + ridge`` and its Cholesky factor.

        The projection (size x M) turns every later backup into one matrix product: 50
        ``cho_solve`` calls per oracle call cost 12 ms on the wrist, mostly in call overhead.
        """
        penalty = np.full(self.basis.size, ridge)
        penalty[list(getattr(self.basis, "unpenalised", ()))] = 0.0
        projections, conds, factors = [], [], []
        for rows in self.fold_rows:
            Pf = self.Phi[rows]
            A = Pf.T @ Pf
            A[np.diag_indices_from(A)] += penalty * np.trace(A) / self.basis.size
            conds.append(np.linalg.cond(A))
            try:
                # a numerically singular A often factorises anyway, with a pivot at rounding
                # level, and gives garbage that fits the data (duplicated samples); a ridge at
                # rounding level hides that from the condition number, not from the fit
                if not conds[-1] <= _MAX_CONDITION or (
                        ridge < _MIN_RANK_RIDGE
                        and np.linalg.matrix_rank(Pf) < self.basis.size):
                    raise np.linalg.LinAlgError
                factor = scipy.linalg.cho_factor(A)
            except np.linalg.LinAlgError:
                raise ValueError(
                    f"A = sum phi phi^T is singular (condition number {conds[-1]:.3g}; "
                    f"{len(Pf)} samples, {self.basis.size} features, features of rank "
                    f"{np.linalg.matrix_rank(Pf)} on the samples, ridge {ridge}): the data or "
                    f"the basis is degenerate; add distinct samples or increase ridge") from None
            projections.append(scipy.linalg.cho_solve(factor, Pf.T))
            factors.append(factor)
        return projections, conds, factors

    def _at_ridge(self, ridge) -> tuple[list, list]:
        """Per fold, the projection and ``(A + ridge)^-1`` at another relative ridge,
        factorised once per ridge (a check asks for both)."""
        ridge = float(check_real("ridge", ridge, minimum=0))
        if ridge not in self._other_ridges:
            projections, _, factors = self._factorise(ridge)
            self._other_ridges[ridge] = (projections, [
                scipy.linalg.cho_solve(f, np.eye(self.basis.size)) for f in factors])
        return self._other_ridges[ridge]

    def projection(self, ridge: float) -> np.ndarray:
        """``(A + ridge)^-1 Phi^T`` (size, M) of all samples at another relative ridge."""
        if len(self.fold_rows) != 1:
            raise ValueError("cross_fit: a projection of all samples needs one fold")
        return self._at_ridge(ridge)[0][0]

    def leverage(self, features: ArrayLike, ridge: float | None = None) -> np.ndarray:
        """``phi^T (A + ridge)^-1 phi`` per row of ``features`` (P, size), for LSTDf's ridge
        or the given relative ``ridge`` (the largest over the folds): about ``size / M``
        where the samples are, above 1 where a value is extrapolated (it then moves more
        than one sample's target)."""
        phi = np.atleast_2d(np.asarray(features, float))
        if ridge is not None:
            inverses = self._at_ridge(ridge)[1]
            return np.max([np.einsum("pi,pi->p", phi @ inv, phi) for inv in inverses], axis=0)
        if self._value_inverses is None:  # once: scipy's BLAS called inside the oracle's
            # numpy loop made the two libraries' threads contend (the sensor study 1.8x slower)
            self._value_inverses = [scipy.linalg.cho_solve(f, np.eye(self.basis.size))
                                    for f in self._value_factors]
        return np.max([np.einsum("pi,pi->p", phi @ inv, phi) for inv in self._value_inverses],
                      axis=0)

    def solve(self, targets: ArrayLike, fold: int = 0,
              projections: list | None = None) -> np.ndarray:
        """``theta = A^-1 Phi^T targets`` (eq. 11) for a vector or a matrix of targets.

        ``targets`` has one row per sample of ``fold`` (all samples without cross-fitting);
        ``projections`` default to the policy step's (``self.projections``).
        """
        return (projections or self.projections)[fold] @ targets

    def optimise(self, running_cost: ArrayLike, terminal_cost: ArrayLike) -> GreedyPolicy:
        """LSPIf: the greedy policy for costs ``j_m`` (M,) and ``h(xbar_m)`` (M,)."""
        j = np.asarray(running_cost, float).ravel()
        h = np.asarray(terminal_cost, float).ravel()
        M, N = self.Phi.shape[0], self.horizon
        if j.shape != (M,) or h.shape != (M,):
            raise ValueError(f"costs: expected ({M},) running and terminal costs, got {j.shape}, "
                             f"{h.shape}")
        check_array("running_cost", j, 1)
        check_array("terminal_cost", h, 1)
        F = len(self.fold_rows)
        other = [F - 1 - f for f in range(F)]  # with one fold, its own fit
        th = np.empty((F, N, self.basis.size))
        acts = np.empty((N - 1, M, self.lower.size))
        # the closed form values actions without their features (GreedyStep.values)
        closed = self.greedy_next.closed_form
        feats = None if closed else np.empty((N - 1, M, self.basis.size))
        sq_res = sq_tgt = 0.0

        def fit(t, target):
            nonlocal sq_res, sq_tgt
            for f, rows in enumerate(self.fold_rows):
                th[f, t] = self.solve(target[rows], f)
                sq_res += np.sum((self.Phi[rows] @ th[f, t] - target[rows]) ** 2)
            sq_tgt += np.sum(target**2)

        bounds = _ValueBounds(j, h)
        fit(N - 1, j + h)
        for t in range(N - 2, -1, -1):
            v_next = np.empty(M)
            for f, rows in enumerate(self.fold_rows):
                a, phi, q = self.greedy_next(th[f, t + 1], features=not closed)
                acts[t][rows] = a[rows]
                if not closed:
                    feats[t][rows] = phi[rows]
                # one fold values its own greedy action: that is q, no product needed
                if F == 1:
                    v_next[rows] = q[rows]
                elif closed:
                    v_next[rows] = self.greedy_next.values(a[rows], th[other[f], t + 1],
                                                           rows=rows)
                else:
                    v_next[rows] = phi[rows] @ th[other[f], t + 1]
            if self.clip_values:
                v_next = np.clip(v_next, *bounds(N - t - 1))
            fit(t, j + v_next)
        theta = th.mean(axis=0)
        if F > 1:  # the fold's own selections made the backups; the policy is the mean's
            for t in range(N - 1):
                acts[t], phi, _ = self.greedy_next(theta[t + 1], features=not closed)
                if not closed:
                    feats[t] = phi
        u0, phi0, v0 = self.greedy_start(theta[0])
        fit_res = float(np.sqrt(sq_res / max(sq_tgt, 1e-300)))
        return GreedyPolicy(theta, acts, feats, u0, phi0, v0,
                            {"fit_residual": fit_res, "fold_theta": th,
                             "next_states": self.greedy_next,
                             "start_states": self.start_states})

    def evaluate(self, policy: GreedyPolicy, running_costs: ArrayLike,
                 terminal_costs: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """LSTDf of a fixed policy for every column of the costs (M, F).

        Returns
        -------
        values : array (K, F)
            ``V_0`` at the start states, per cost column.
        theta : array (N, size, F)
        """
        R = np.asarray(running_costs, float)
        Hc = np.asarray(terminal_costs, float)
        M, N = self.Phi.shape[0], self.horizon
        if R.ndim != 2 or R.shape[0] != M or Hc.shape != R.shape:
            raise ValueError(f"costs: expected matching (M={M}, F) running and terminal arrays, "
                             f"got {R.shape}, {Hc.shape}")
        check_array("running_cost", R, 2)
        check_array("terminal_cost", Hc, 2)
        check_policy(self, policy)
        F = len(self.fold_rows)
        theta = np.empty((F, N, self.basis.size, R.shape[1]))
        projections = self.evaluation_projections
        bounds = _ValueBounds(R, Hc)
        for f, rows in enumerate(self.fold_rows):
            theta[f, N - 1] = self.solve(R[rows] + Hc[rows], f, projections)
        for t in range(N - 2, -1, -1):
            for f, rows in enumerate(self.fold_rows):
                v_next = self._next_values(policy, t, theta[F - 1 - f, t + 1], rows)
                if self.clip_values:
                    v_next = np.clip(v_next, *bounds(N - t - 1))
                theta[f, t] = self.solve(R[rows] + v_next, f, projections)
        theta = theta.mean(axis=0)
        return policy.start_features @ theta[0], theta

    def _next_values(self, policy: GreedyPolicy, t: int, theta, rows) -> np.ndarray:
        """``phi(xbar_m, pi(xbar_m))^T theta`` for the samples ``rows``, from the policy's
        stored features or, without them, from the greedy step's factored form."""
        if policy.next_features is not None:
            return policy.next_features[t][rows] @ theta
        step = policy.info["next_states"]  # the greedy step that made the policy
        return step.values(policy.next_actions[t][rows], theta, rows=rows)

    def fixed_policy(self, policy_fn: Callable[[int, np.ndarray], ArrayLike]) -> GreedyPolicy:
        """Any policy ``policy_fn(t, states (P, nx)) -> actions (P, nu)`` as LSTDf input.

        Evaluates the policy at the samples' next states (``t = 1..N-1``) and at the
        start states; ``theta`` is left empty (NaN).
        """
        N, M, nu = self.horizon, self.x.shape[0], self.lower.size
        acts = np.empty((N - 1, M, nu))
        for t in range(1, N):
            acts[t - 1] = _check_rows("policy actions", policy_fn(t, self.x_next), nu)
        feats = np.stack([self.basis(self.x_next, a) for a in acts]) if N > 1 else \
            np.empty((0, M, self.basis.size))
        u0 = _check_rows("policy actions", policy_fn(0, self.start_states), nu)
        if len(u0) != len(self.start_states):
            raise ValueError(f"policy actions: expected {len(self.start_states)} rows at the "
                             f"start states, got {len(u0)}")
        return GreedyPolicy(np.full((N, self.basis.size), np.nan), acts, feats, u0,
                            self.basis(self.start_states, u0), np.full(len(u0), np.nan),
                            {"next_states": self.greedy_next, "start_states": self.start_states})

    def act(self, policy: GreedyPolicy, t: int, states: ArrayLike) -> np.ndarray:
        """``pi_t(x)`` at arbitrary states (K, nx) -> (K, nu), e.g. for rollouts."""
        N = self.horizon
        if not (isinstance(t, (int, np.integer)) and not isinstance(t, bool) and 0 <= t < N):
            raise ValueError(f"t: must be an integer step in 0..{N - 1}, got {t!r}")
        step = GreedyStep(self.basis, _check_rows("states", states, self.x.shape[1]),
                          self.lower, self.upper, **self.greedy_options)
        return step(policy.theta[t])[0]
