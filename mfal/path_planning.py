"""Planning on LSTD's predicted paths: the controls optimal for ``w`` under the data's model.

Beyond the paper.  Algorithm 3 acts greedily on LSPIf's action values (step 5, eq. 10)
and values that policy by LSTDf (step 6, eq. 11).  Where the basis cannot hold the
action values' fine structure (the wrist's narrow accuracy valley), the greedy policy
falls short of the optimum, and MWAL then shifts the weights to cover the shortfall
(``docs/evidence.md``).  Here the same regression that :mod:`mfal.path_values` uses to
predict a policy's path,

    r_0 = phi(x_0, u_0),  xhat_{t+1} = r_t P Xbar,
    r_{t+1} = sum_m (r_t P)_m phi(xbar_m, u_{t+1}),

serves as a model: for each start state the open-loop controls ``u_0..u_{N-1}`` in the
control box minimise ``w . xi`` of the predicted path, the cost basis evaluated on it as
on a rollout.  With :class:`mfal.product_basis.QuadraticInControls`,
``phi(x, u) = (psi(x), psi_u(x) (x) m(u))``, so the recursion only needs
``P Psi(Xbar)`` and ``P Psi_u(Xbar)``: a polynomial in the controls with constant
matrices, built once per data set as a CasADi Function, with its gradient by CasADi's
algorithmic differentiation, minimised by scipy's L-BFGS-B from the greedy policy's
predicted controls.  Nothing but the transitions, the cost basis and the start states
enters; the prediction is exact where ``E[x' | x, u]`` lies in the features' span (LQR
with linear terms in ``psi``).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg
import scipy.optimize
from numpy.typing import ArrayLike

from ocp.features import CostBasis

from .demonstrations import check_real
from .lspi import LSPIf
from .product_basis import QuadraticInControls

__all__ = ["PathPlanner", "PlannedPaths"]


@dataclass
class PlannedPaths:
    """The planned open-loop controls from each of K start states and their predicted path.

    Attributes
    ----------
    states : array (K, N + 1, nx)
        The predicted path ``xhat_t`` under ``controls``.
    controls : array (K, N, nu)
    features : array (K, N, size)
        ``r_t``, whose regression predicts ``xhat_{t+1}`` (for leverages).
    values : array (K, size)
        The cost basis on each predicted path, terminal features first.
    success : array (K,) of bool
        Whether L-BFGS-B converged for that start: its own test, or a line search that
        could not lower the cost at a point whose projected gradient is below
        ``1e-6 max(1, |cost|)`` (rounding, where the warm start is already optimal).
    iterations : array (K,) of int
    messages : list of str
    status : array (K,) of int
        L-BFGS-B's status (``scipy.optimize.OptimizeResult.status``): 0 converged, 1 stopped
        at the iteration (or function-evaluation) limit, 2 stopped otherwise (e.g. an
        abnormal line search).
    """

    states: np.ndarray
    controls: np.ndarray
    features: np.ndarray
    values: np.ndarray
    success: np.ndarray
    iterations: np.ndarray
    messages: list
    status: np.ndarray


def _monomials(basis: QuadraticInControls, u) -> ca.MX:
    """``m(s(u))`` as :meth:`QuadraticInControls._monomials` of ``_unit_controls(u)``."""
    if basis.control_map is None:
        lo, hi = basis.lower[basis.nx:], basis.upper[basis.nx:]
        s = (u - ca.DM(lo)) / ca.DM(hi - lo)
    else:
        A, center = basis.control_map
        s = ca.DM(A) @ (u - ca.DM(center))
    m = ca.vertcat(*[1 if not c else s[c[0]] if len(c) == 1 else s[c[0]] * s[c[1]]
                     for c in basis.monomials])
    return m if basis._weight is None else m * ca.DM(basis._weight)


def _features(basis: QuadraticInControls, psi, psi_u, u) -> ca.MX:
    """``phi = psi (x) m(u)``, or ``(psi, psi_u (x) m(u)[1:])`` (the basis' column order)."""
    m = _monomials(basis, u)
    return ca.kron(psi, m) if psi_u is None else ca.vertcat(psi, ca.kron(psi_u, m[1:]))


def is_positive_integer(value: object) -> bool:
    """An int (not a bool, not a float) >= 1: an L-BFGS-B iteration limit."""
    return (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
            and value >= 1)


def _check_iterations(value) -> int:
    if not is_positive_integer(value):
        raise ValueError(f"max_iterations: must be a positive integer, got {value!r}")
    return int(value)


def _stationary(res, bounds: scipy.optimize.Bounds) -> bool:
    """Whether L-BFGS-B's point is first-order optimal in the box to ``1e-6`` of the cost."""
    g = np.asarray(res.jac, dtype=float)
    # the gradient's part that a feasible move can follow: none outward at an active bound
    g = np.where((res.x <= bounds.lb) & (g > 0) | (res.x >= bounds.ub) & (g < 0), 0.0, g)
    return bool(np.isfinite(res.fun) and np.max(np.abs(g)) <= 1e-6 * max(1.0, abs(res.fun)))


class PathPlanner:
    """Open-loop controls per start state minimising ``w . xi`` on LSTD's predicted path.

    Parameters
    ----------
    lspi : LSPIf
        With a :class:`mfal.product_basis.QuadraticInControls` basis and one fold (not
        ``cross_fit``); its evaluation projection (``evaluation_ridge``) is the model.
    cost_basis : CostBasis
    dt : float
        The transitions' control period.
    max_iterations : int
        L-BFGS-B's iterations per start state.
    tol : float
        L-BFGS-B's ``ftol`` (relative decrease of the objective); ``gtol`` is ``tol / 10``.
    leverage_weight : float
        Adds ``leverage_weight`` times the mean leverage ``r_t^T (A + ridge)^-1 r_t`` of
        the path's features to the planned cost (not to the values): a plan that leaves
        the data, where the prediction extrapolates, then costs more.  Default 0.
    """

    def __init__(self, lspi: LSPIf, cost_basis: CostBasis, dt: float, *,
                 max_iterations: int = 1000, tol: float = 1e-10, leverage_weight: float = 0.0):
        if not isinstance(lspi, LSPIf):
            raise TypeError(f"lspi: expected LSPIf, got {type(lspi).__name__}")
        if not isinstance(cost_basis, CostBasis):
            raise TypeError(f"cost_basis: expected CostBasis, got {type(cost_basis).__name__}")
        basis = lspi.basis
        if not isinstance(basis, QuadraticInControls):
            raise ValueError(f"value_basis: planning needs a QuadraticInControls basis (its "
                             f"controls enter as a polynomial), got {type(basis).__name__}")
        if len(lspi.fold_rows) != 1:
            raise ValueError("cross_fit: planning uses one fit of all samples; give "
                             "cross_fit=False")
        if not (np.all(np.isfinite(lspi.lower)) and np.all(np.isfinite(lspi.upper))):
            # the predicted path is quadratic in each u_t: without a box its cost can be
            # unbounded below (controls of 1e14 and a value of -1e71 in a reviewer's case)
            raise ValueError(f"control_bounds: planning needs a finite box, got "
                             f"({lspi.lower.tolist()}, {lspi.upper.tolist()})")
        max_iterations = _check_iterations(max_iterations)
        tol = check_real("tol", tol, positive=True)
        dt = check_real("dt", dt, positive=True)
        self.leverage_weight = check_real("leverage_weight", leverage_weight, minimum=0.0,
                                          need="must be non-negative and finite")
        self.lspi, self.cost_basis, self.dt = lspi, cost_basis, float(dt)
        self.max_iterations, self.tol = max_iterations, tol
        self._path, self._objective, self._cost = self._build()
        # per start state, the path's constant inputs: x_0, psi(x_0), psi_u(x_0)
        form = lspi.greedy_start.form
        psi_u = np.zeros((len(form.psi), 0)) if form.psi_u is None else form.psi_u
        self._starts = list(zip(lspi.start_states, form.psi, psi_u))

    def _build(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        lspi, basis = self.lspi, self.lspi.basis
        N, nx, nu = lspi.horizon, lspi.x.shape[1], lspi.lower.size
        P = lspi.evaluation_projections[0]                        # (size, M)
        nxt = lspi.greedy_next.form                               # psi, psi_u at Xbar
        Q0 = ca.DM((P @ nxt.psi).T)                               # r -> sum_m (rP)_m psi_m
        Qu = None if nxt.psi_u is None else ca.DM((P @ nxt.psi_u).T)
        readout = ca.DM((P @ lspi.x_next).T)                      # r -> xhat_next
        S0, Su = nxt.psi.shape[1], 0 if nxt.psi_u is None else nxt.psi_u.shape[1]
        U = ca.MX.sym("U", nu, N)
        x0, psi0, psiu0 = ca.MX.sym("x0", nx), ca.MX.sym("psi0", S0), ca.MX.sym("psiu0", Su)
        r = _features(basis, psi0, psiu0 if Su else None, U[:, 0])
        xs, rs = [x0], []
        for t in range(1, N + 1):
            rs.append(r)
            xs.append(readout @ r)
            if t < N:
                r = _features(basis, Q0 @ r, None if Qu is None else Qu @ r, U[:, t])
        hf, lf = self.cost_basis.functions(nx, nu)
        run = sum(lf(xs[t], U[:, t], (xs[t + 1] - xs[t]) / self.dt) * self.dt
                  for t in range(N))
        xi = ca.vertcat(hf(xs[N]), run) if self.cost_basis.n_running else hf(xs[N])
        X, R = ca.horzcat(*xs), ca.horzcat(*rs)
        path = ca.Function("predicted_path", [U, x0, psi0, psiu0], [xi, X, R],
                           ["U", "x0", "psi0", "psiu0"], ["xi", "X", "R"])
        w = ca.MX.sym("w", self.cost_basis.size)
        f = ca.dot(w, xi)
        if self.leverage_weight > 0:  # r^T (A + ridge)^-1 r = |C^-T r|^2, A + ridge = C^T C
            factor, lower = lspi._value_factors[0]
            C = np.triu(factor) if not lower else np.tril(factor).T
            Ci = ca.DM(scipy.linalg.solve_triangular(C, np.eye(basis.size), trans="T"))
            f = f + self.leverage_weight * sum(ca.sumsqr(Ci @ r) for r in rs) / N
        objective = ca.Function("planned_cost", [ca.vec(U), w, x0, psi0, psiu0],
                                [f, ca.gradient(f, ca.vec(U))])
        # the cost alone, to pick among guesses: about half the objective's time
        cost = ca.Function("planned_cost_only", [ca.vec(U), w, x0, psi0, psiu0], [f])
        return path, objective, cost

    def predict(self, controls: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The predicted paths of given open-loop controls.

        Parameters
        ----------
        controls : array (K, N, nu)
            One control sequence per start state.

        Returns
        -------
        values : array (K, size)
            The cost basis on each predicted path.
        states : array (K, N + 1, nx)
        features : array (K, N, size)
            ``r_t``.

        Raises
        ------
        ValueError
            For controls of another shape or not finite, or when the prediction leaves the
            finite numbers.
        """
        lspi = self.lspi
        K, N, nu = len(lspi.start_states), lspi.horizon, lspi.lower.size
        controls = np.asarray(controls, dtype=float)
        if controls.shape != (K, N, nu) or not np.all(np.isfinite(controls)):
            raise ValueError(f"controls: expected {(K, N, nu)} finite numbers, got shape "
                             f"{controls.shape}")
        out = [self._path(controls[k].T, x0, p, q) for k, (x0, p, q) in
               enumerate(self._starts)]
        values, states, features = (np.stack([np.asarray(o[0]).ravel() for o in out]),
                                    np.stack([np.asarray(o[1]).T for o in out]),
                                    np.stack([np.asarray(o[2]).T for o in out]))
        if not (np.all(np.isfinite(values)) and np.all(np.isfinite(states))):
            raise ValueError("predicted path: not finite (the regression extrapolates without "
                             "bound; add samples or ridge)")
        return values, states, features

    def __call__(self, weights: ArrayLike, initial_controls: ArrayLike,
                 max_iterations: int | None = None
                 ) -> PlannedPaths:
        """Plan from each start state.

        Parameters
        ----------
        weights : array (size,)
            Non-negative cost weights, not all zero.
        initial_controls : array (K, N, nu) or (G, K, N, nu)
            L-BFGS-B's starting point per start state (e.g. the greedy policy's predicted
            controls), clipped to the control box; given G guesses, each start state
            begins from the one whose predicted path costs least.
        max_iterations : int, optional
            L-BFGS-B's iterations per start for this call; default the planner's.

        Returns
        -------
        PlannedPaths
            ``success`` False for a start whose L-BFGS-B did not converge (its controls are
            the last iterate).

        Raises
        ------
        ValueError
            For bad weights or initial controls, or a prediction that is not finite.
        """
        lspi = self.lspi
        K, N, nu = len(lspi.start_states), lspi.horizon, lspi.lower.size
        w = self.cost_basis.check_weights(weights)
        if np.any(w < 0) or not np.any(w > 0):
            raise ValueError(f"weights: must be non-negative and not all zero, got {w.tolist()}")
        u0 = np.asarray(initial_controls, dtype=float)
        if u0.shape == (K, N, nu):
            u0 = u0[None]
        if u0.ndim != 4 or u0.shape[1:] != (K, N, nu) or len(u0) < 1:
            raise ValueError(f"initial_controls: expected shape {(K, N, nu)} or (G >= 1, {K}, "
                             f"{N}, {nu}), got {u0.shape}")
        if not np.all(np.isfinite(u0)):
            raise ValueError("initial_controls: contains NaN or inf")
        u0 = np.clip(u0, lspi.lower, lspi.upper)
        limit = _check_iterations(self.max_iterations if max_iterations is None
                                  else max_iterations)
        bounds = scipy.optimize.Bounds(np.tile(lspi.lower, N), np.tile(lspi.upper, N))
        options = {"maxiter": limit, "ftol": self.tol, "gtol": self.tol / 10}
        controls, success, iterations, messages, status = np.empty_like(u0[0]), [], [], [], []
        for k, (x0, p, q) in enumerate(self._starts):
            def fun(z, x0=x0, p=p, q=q):
                f, g = self._objective(z, w, x0, p, q)
                return float(f), np.asarray(g, dtype=float).ravel()
            guesses = u0[:, k].reshape(len(u0), -1)  # vec(U) of U (nu, N) per guess
            costs = (np.array([float(self._cost(z, w, x0, p, q)) for z in guesses])
                     if len(u0) > 1 else np.zeros(1))
            z0 = guesses[np.argmin(np.where(np.isfinite(costs), costs, np.inf))]
            res = scipy.optimize.minimize(fun, z0, jac=True, method="L-BFGS-B",
                                          bounds=bounds, options=options)
            controls[k] = res.x.reshape(N, nu)
            success.append(bool(res.success or res.status == 2 and _stationary(res, bounds)))
            status.append(int(res.status))
            iterations.append(int(res.nit))
            messages.append(str(res.message))
        values, states, features = self.predict(controls)
        return PlannedPaths(states, controls, features, values, np.array(success),
                            np.array(iterations), messages, np.array(status))
