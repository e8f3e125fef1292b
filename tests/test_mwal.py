"""MWAL on problems with known answers, and the model-based oracle."""

import casadi as ca
import numpy as np
import pytest
from lqr_reference import wrong_model_fixed_point

import models
import ocp
from mfal import feature_expectations
from mfal.model_based import ModelBasedOracle, expert_demonstrations, policy_rollouts
from mfal.mwal import mwal


def ellipse_oracle(center, M):
    """v(w) = argmin over an ellipse of w.v: a smooth, strictly convex feature set."""
    def oracle(w):
        return center - M @ w / np.sqrt(w @ M @ w)
    return oracle


@pytest.mark.parametrize("w_true", [[0.5, 0.3, 0.2], [0.1, 0.1, 0.8], [0.7, 0.25, 0.05]])
def test_mwal_recovers_known_weights(w_true):
    M = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.2], [0.0, 0.2, 0.5]])
    oracle = ellipse_oracle(np.array([1.0, 2.0, 3.0]), M)
    ve = oracle(np.array(w_true))
    res = mwal(oracle, ve, max_iterations=500, tol=1e-10, true_weights=w_true)
    assert res.converged
    assert np.linalg.norm(res.weights - w_true) < 1e-6
    # history is recorded per iteration, weight error falls
    assert res.history["weights"].shape == (res.iterations, 3)
    assert res.history["weight_error"][-1] < res.history["weight_error"][0]
    assert abs(res.history["J_MWAL"][-1]) < 1e-8
    assert not res.on_boundary and "boundary" not in res.message


def test_an_expert_no_policy_matches_ends_on_the_boundary_and_says_so():
    """An expert better in feature 0 than any policy: MWAL puts all weight there."""
    M = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.2], [0.0, 0.2, 0.5]])
    oracle = ellipse_oracle(np.array([1.0, 2.0, 3.0]), M)
    best_v0 = oracle(np.array([1.0, 1e-12, 1e-12]))[0]  # the least v0 any policy reaches
    ve = oracle(np.array([0.5, 0.3, 0.2])) - np.array([0.5, 0.0, 0.0])
    assert ve[0] < best_v0
    res = mwal(oracle, ve, max_iterations=500, tol=1e-8)
    assert res.converged and res.on_boundary
    assert res.weights[0] > 0.999
    assert "on the simplex's edge: w2, w3 below 0.001" in res.message
    # the average keeps the early iterates' share of every weight
    avg = mwal(oracle, ve, max_iterations=500, tol=1e-8, average=True)
    assert not avg.on_boundary and avg.weights[0] < 0.999


def test_a_failed_oracle_call_returns_the_last_weights_it_valued():
    calls = []

    def oracle(w):
        calls.append(w.copy())
        return np.array([1.0, 0.0]) if len(calls) < 3 else np.array([np.nan, 0.0])
    res = mwal(oracle, [0.0, 0.0])
    assert res.status == "oracle_failed" and len(calls) == 3
    np.testing.assert_array_equal(res.weights, calls[1])
    np.testing.assert_array_equal(res.weights, res.history["weights"][-1])


def test_printed_sign_diverges_and_corrected_converges():
    """Erratum 1: the printed sign moves weight away from the expert."""
    M = np.diag([1.0, 1.0])
    oracle = ellipse_oracle(np.zeros(2), M)
    w_true = np.array([0.7, 0.3])
    ve = oracle(w_true)
    good = mwal(oracle, ve, step_rule="mwal", alpha=5.0, max_iterations=400, tol=0)
    bad = mwal(oracle, ve, step_rule="mwal", alpha=-5.0, max_iterations=400, tol=0)
    assert np.linalg.norm(good.weights - w_true) < 0.05
    assert np.linalg.norm(bad.weights - w_true) > 0.3


def test_mwal_errors():
    oracle = ellipse_oracle(np.zeros(2), np.eye(2))
    with pytest.raises(ValueError, match="expert_values"):
        mwal(oracle, [np.nan, 1.0])
    with pytest.raises(ValueError, match="ranges"):
        mwal(oracle, [1.0, 1.0], ranges=[1.0, -1.0])
    with pytest.raises(ValueError, match="step_rule"):
        mwal(oracle, [1.0, 1.0], step_rule="sgd")
    with pytest.raises(ValueError, match="oracle"):
        mwal(lambda w: np.ones(3), [1.0, 1.0])
    res = mwal(lambda w: np.array([np.nan, 0.0]), [1.0, 1.0])
    assert not res.converged and "non-finite" in res.message


def test_cycle_tol_stops_the_circling_of_a_jump_in_v():
    """A greedy policy that switches actions makes ``v(w)`` jump: with the fixed point at
    the jump the adaptive rule circles it and ``tol`` never holds; ``cycle_tol`` stops it."""
    M = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.2], [0.0, 0.2, 0.5]])
    center, w_true = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.3, 0.2])
    smooth = ellipse_oracle(center, M)
    ve = smooth(w_true)

    def oracle(w):  # more accuracy cost below w1 = 0.5 (w1 grows), less above (it falls)
        return smooth(w) + (-0.02 if w[0] >= 0.5 else 0.004) * np.array([1.0, -1.0, 0.0])

    stuck = mwal(oracle, ve, max_iterations=300, tol=1e-8)
    assert stuck.status == "max_iterations"
    tail = stuck.history["weights"][-50:]
    assert np.ptp(tail, axis=0).max() < 1e-2  # circling close to the jump, not diverging
    done = mwal(oracle, ve, max_iterations=300, tol=1e-8, cycle_tol=1e-3)
    assert done.converged and "cycle_tol" in done.message
    assert done.iterations < 100
    assert np.linalg.norm(done.weights - w_true) < 2e-3
    last = np.vstack([done.history["weights"][-9:], done.weights])
    assert np.ptp(last, axis=0).max() < 1e-3
    for bad in (0.0, -1e-3, np.nan):
        with pytest.raises(ValueError, match="cycle_tol"):
            mwal(smooth, ve, cycle_tol=bad)
    for bad in (1, 2.5, True, None, np.nan, "a"):
        with pytest.raises(ValueError, match="cycle_window"):
            mwal(smooth, ve, cycle_tol=1e-3, cycle_window=bad)


@pytest.mark.parametrize("step_rule", ["adaptive", "mwal"])
def test_cycle_tol_lets_smooth_runs_and_slow_drift_finish(step_rule):
    """The cycle stop needs the weights to come back: a one-way drift inside cycle_tol
    (the printed rule's small constant steps) runs on to tol, and where the adaptive
    rule's damped oscillation stops early it is within cycle_tol of the full run."""
    rng = np.random.default_rng(0)
    for _ in range(10):
        A = rng.normal(size=(3, 3))
        oracle = ellipse_oracle(rng.normal(size=3), A @ A.T + 0.2 * np.eye(3))
        ve = oracle(rng.dirichlet(np.ones(3)))
        kw = dict(max_iterations=400, tol=1e-10, step_rule=step_rule, alpha=5.0)
        full, stopped = mwal(oracle, ve, **kw), mwal(oracle, ve, cycle_tol=1e-3, **kw)
        gap = np.abs(full.weights - stopped.weights).max()
        if step_rule == "mwal":
            assert "cycle_tol" not in stopped.message and gap == 0.0
        else:
            assert gap < 1e-3 and stopped.iterations <= full.iterations


LQR = dict(dt=0.02, horizon=2, starts=[[q, 0.0] for q in range(-3, 4)])


@pytest.mark.parametrize("w_true", [[0.8, 0.2], [0.4, 0.6]])
def test_model_based_lqr_correct_and_incorrect(w_true):
    basis = ocp.quadratic_basis()
    demos = expert_demonstrations(models.point_mass(), basis, w_true, LQR["starts"],
                                  LQR["dt"], LQR["horizon"], solver="dms")
    ve = feature_expectations(demos, basis)
    right = ModelBasedOracle(models.point_mass(), basis, demos.start_states, 0.02, 2,
                             solver="dms")
    res = mwal(right, ve, ranges=[3.0, 2.0], max_iterations=300, tol=1e-9)
    # measured 5.7e-10 and 6.5e-10; MWAL stops on round-off, which varies by CPU
    assert np.linalg.norm(res.weights - w_true) < 1e-8
    wrong = ModelBasedOracle(models.point_mass(input_scale=0.8), basis, demos.start_states,
                             0.02, 2, solver="dms")
    res_wrong = mwal(wrong, ve, ranges=[3.0, 2.0], max_iterations=300, tol=1e-9)
    # a model whose force is 20 % too weak over-weights accuracy: the Riccati fixed point is
    # w1 = 0.83632 and 0.47983 (weight errors 0.051365 and 0.112895); MWAL's weights are
    # within 2.2e-10 and 3.5e-11 of it (measured), its stop at tol 1e-9 bounds them
    reference = wrong_model_fixed_point(w_true)
    assert np.abs(res_wrong.weights - reference).max() < 1e-8
    assert abs(np.linalg.norm(res_wrong.weights - w_true)
               - np.linalg.norm(reference - w_true)) < 1e-8
    assert res_wrong.weights[0] > w_true[0]
    assert right.failures == 0 and right.calls == res.iterations


def test_monte_carlo_rollouts_match_plan_without_noise_and_spread_with_noise():
    basis = ocp.quadratic_basis()
    problem = ocp.OCP(models.point_mass(), basis, [0.8, 0.2], [2.0, 0.0], 0.02, 2)
    plan = ocp.solve_dms(problem)
    X, U = policy_rollouts(problem, plan, 4, 0.0, np.random.default_rng(0))
    np.testing.assert_allclose(X, np.broadcast_to(plan.x, X.shape), atol=1e-12)
    Xn, _ = policy_rollouts(problem, plan, 2000, 0.01, np.random.default_rng(0))
    # open loop (DMS has no gains), noise sigma = 0.01 per state after each step:
    # q_2 = ... + (w_0q + dt w_0qdot) + w_1q, qdot_2 = ... + w_0qdot + w_1qdot.
    # 2000 rollouts: a 1.6 % standard error; measured +0.9 % and -0.2 % (seed 0), at most
    # 3.1 % over seeds 0-19
    assert Xn[:, -1, 0].std() == pytest.approx(0.01 * np.sqrt(2 + 0.02**2), rel=0.05)
    assert Xn[:, -1, 1].std() == pytest.approx(0.01 * np.sqrt(2), rel=0.05)
    Xm, _ = policy_rollouts(problem, plan, 2000, 0.01, np.random.default_rng(0))
    np.testing.assert_array_equal(Xn, Xm)          # seeded


def test_expert_demonstrations_noise_is_seeded_and_has_the_documented_law():
    """``sensor_noise`` adds i.i.d. N(0, sigma^2) to every recorded state (the start state
    too) and control, and not to the dynamics: the noise-free plan plus white noise."""
    basis, sigma = ocp.quadratic_basis(), 0.01
    args = (models.point_mass(), basis, [0.8, 0.2], LQR["starts"], 0.02, 20)

    def demos(seed, noise=sigma):
        return expert_demonstrations(*args, solver="dms", sensor_noise=noise,
                                     rng=np.random.default_rng(seed))
    a, b, c, clean = demos(3), demos(3), demos(4), demos(3, 0.0)
    np.testing.assert_array_equal(a.x, b.x)                      # seeded
    np.testing.assert_array_equal(a.u, b.u)
    assert np.all(a.x != c.x) and np.all(a.u != c.u)              # another seed, other noise
    plan = ocp.solve_dms(ocp.OCP(*args[:3], LQR["starts"][1], *args[4:]))
    np.testing.assert_allclose(clean.x[1], plan.x, rtol=0, atol=1e-12)  # no noise: the plan
    np.testing.assert_allclose(clean.u[1], plan.u, rtol=0, atol=1e-12)
    dx, du = a.x - clean.x, a.u - clean.u                         # 294 and 140 draws
    assert np.all(dx[:, 0] != 0)                                  # start states are noisy too
    # measured over seeds 0-7: std of dx 0.0092-0.0102, of du 0.0090-0.0103 (seed 3:
    # 0.01006, 0.01004); the relative standard errors are 4 % and 6 %
    assert np.std(dx) == pytest.approx(sigma, rel=0.2)
    assert np.std(du) == pytest.approx(sigma, rel=0.2)
    assert abs(dx.mean()) < 4 * sigma / np.sqrt(dx.size)          # measured < 2.4 SE
    # white, not fed through the dynamics (which would integrate it): successive errors are
    # uncorrelated (measured |r| <= 0.15 over seeds 0-7, standard error 0.06)
    r = np.corrcoef(dx[:, 1:].ravel(), dx[:, :-1].ravel())[0, 1]
    assert abs(r) < 0.3


def test_mwal_rejects_non_integer_iterations_and_empty_values():
    def oracle(w):
        return np.array([1.0, 2.0])
    for bad in (2.5, float("nan"), 0):
        with pytest.raises(ValueError, match="max_iterations"):
            mwal(oracle, [1.0, 2.0], max_iterations=bad)
    assert mwal(oracle, [1.0, 2.0], max_iterations=3.0).iterations == 1  # a whole float is fine
    with pytest.raises(ValueError, match="expert_values: empty"):
        mwal(oracle, [])


def test_max_log_step_bounds_every_step_and_still_converges_where_v_is_flat():
    """A flat ellipse (dv/dw small along one direction): the default's cap of 30 on the
    step crawls there, a large eta_max does not.  Clipping each exponent to ±max_log_step
    bounds every weight's log-change by 2 max_log_step (the clip, then the normalisation's
    shift), which the unclipped steps exceed, and MWAL still converges."""
    M = np.diag([2.0, 1.0, 0.01])
    oracle = ellipse_oracle(np.array([1.0, 2.0, 3.0]), M)
    w_true = np.array([0.5, 0.3, 0.2])
    ve = oracle(w_true)

    def largest_log_step(result):
        return np.max(np.abs(np.diff(np.log(result.history["weights"]), axis=0)))

    slow = mwal(oracle, ve, max_iterations=5000, tol=1e-10)
    free = mwal(oracle, ve, max_iterations=5000, tol=1e-10, eta_max=1e4)
    bounded = mwal(oracle, ve, max_iterations=5000, tol=1e-10, eta_max=1e4, max_log_step=0.1)
    assert slow.converged and free.converged and bounded.converged
    assert slow.iterations > 200 and free.iterations < 50  # measured: 236 and 38
    assert largest_log_step(free) > 0.5  # measured: 1.51
    assert largest_log_step(bounded) <= 0.2 + 1e-12  # measured: 0.113 (32 iterations)
    assert np.linalg.norm(bounded.weights - w_true) < 1e-9
    with pytest.raises(ValueError, match="^max_log_step: must be positive"):
        mwal(oracle, ve, max_log_step=0.0)
    with pytest.raises(ValueError, match="^max_log_step: bounds the adaptive rule's steps"):
        mwal(oracle, ve, max_log_step=1.0, step_rule="mwal")


def test_max_log_step_keeps_a_large_eta_max_off_the_vertex_on_the_pendulum():
    """The README's pendulum, true model, w* = (0.6, 0.02, 0.38): eta_max = 3000 alone jumps
    to the vertex (1, 0, 0); inside the trust region it converges, 3.5x sooner than the
    default (measured: 382 iterations against 1353).  Against the default of the same run,
    not a fixed count: hundreds of iterations on a flat v(w) amplify rounding (at
    max_iterations = 600 the count was below 450 in CI until 2026-12-24, 509 on the next
    day's machine)."""
    q, qdot, tau = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("tau")
    g, l, m, d = 9.81, 0.3, 0.5, 0.02              # as in the README
    rhs = ca.vertcat(qdot, (tau - d * qdot - m * g * l * ca.sin(q)) / (m * l**2))
    pendulum = models.Plant("pendulum", ca.vertcat(q, qdot), tau, rhs, (-2.0, 2.0))
    basis = ocp.hitting_basis(target=np.deg2rad(60), Z=0.01, eps=0.15)
    w_true, starts = [0.6, 0.02, 0.38], [[np.deg2rad(a), 0.0] for a in (-20, -10, 0, 10, 20)]
    ve = feature_expectations(expert_demonstrations(pendulum, basis, w_true, starts, 0.02, 25),
                              basis)
    oracle = ModelBasedOracle(pendulum, basis, starts, 0.02, 25)
    jump = mwal(oracle, ve, ranges=basis.scales, max_iterations=300, eta_max=3000.0)
    assert jump.on_boundary and jump.weights[0] > 0.99
    slow = mwal(oracle, ve, ranges=basis.scales, max_iterations=2000)
    fast = mwal(oracle, ve, ranges=basis.scales, max_iterations=2000, eta_max=1e4,
                max_log_step=1.0)
    assert slow.converged and fast.converged
    assert fast.iterations < slow.iterations / 2
    assert np.linalg.norm(fast.weights - w_true) < 1e-3
