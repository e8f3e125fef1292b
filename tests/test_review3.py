"""Regression tests of review 3 (findings 1-8 of the review of the numerical core), one
section per finding: each test failed on the code before its fix."""

import ast
import os
import shutil
import subprocess
import sys
import textwrap
import threading

import casadi as ca
import numpy as np
import pytest
from lqr_reference import DT, HORIZON, MASS, START_STATES, riccati_values, rollout_features
from test_model_free_lqr import STATE_BOX, U_BOX, Z_BOX, laplacian_oracle

import ocp.ilqg_build as build
import ocp.ilqg_gcc as ilqg_gcc
from mfal.bases import Polynomial
from mfal.greedy import GreedyStep
from mfal.lspi import LSPIf
from mfal.model_based import ModelBasedOracle, expert_demonstrations, policy_rollouts
from mfal.model_free import ModelFreeOracle
from models import Plant, point_mass, wrist
from ocp import OCP, hitting_basis, quadratic_basis, solve_dms, solve_ilqg
from studies.auxiliary import auxiliary_transitions

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
W_LQR = np.array([0.8, 0.2])

# ---------------------------------------------------------------- 1. DMS from two threads

THREADED_DMS = textwrap.dedent("""
    import threading
    import numpy as np
    from models import wrist
    from ocp import OCP, hitting_basis, solve_dms
    plant, basis = wrist(), hitting_basis(Z=0.01, eps=0.15)
    problems = [OCP(plant, basis, [0.5, 0.03, 0.47], [np.deg2rad(q), 0], 0.02, 25)
                for q in (-20, 0, 20)]
    sequential = [solve_dms(p).cost for p in problems]
    costs = {0: [], 1: []}
    def work(i):
        for _ in range(4):
            costs[i].append([solve_dms(p).cost for p in problems])
    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    print(repr(sequential))
    print(repr(costs[0] + costs[1]))
""")


def test_dms_from_two_threads_gives_the_sequential_costs():
    # one shared IPOPT instance killed the interpreter (SIGSEGV/SIGABRT, 5 of 5 runs): run the
    # threads in a child process so that a crash fails this test instead of the whole session
    env = {**os.environ, "PYTHONPATH": ROOT}
    run = subprocess.run([sys.executable, "-c", THREADED_DMS], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.strip().splitlines()
    sequential, threaded = ast.literal_eval(lines[-2]), ast.literal_eval(lines[-1])
    assert len(threaded) == 8 and all(np.isfinite(sequential))
    assert sequential[1] < -0.4  # the hit from 0 deg is a real solution (cost -0.49)
    for costs in threaded:
        assert costs == sequential


def test_each_thread_has_its_own_dms_solver():
    import ocp.dms

    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 4)
    ipopt = dict(ocp.dms._DEFAULT_IPOPT)
    mine = ocp.dms._solver(problem, ipopt)
    assert ocp.dms._solver(problem, ipopt) is mine  # cached within the thread
    other = []
    thread = threading.Thread(target=lambda: other.append(ocp.dms._solver(problem, ipopt)))
    thread.start()
    thread.join()
    assert other[0] is not mine


def test_unknown_ipopt_option_names_the_field():
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 3)
    with pytest.raises(ValueError, match="ipopt_options: No such IPOPT option: foo"):
        solve_dms(problem, foo=1)


# ---------------------------------------------------------------- 2. rank-deficient data

def lqr_transitions(samples, seed=0):
    return auxiliary_transitions(point_mass(mass=MASS), DT, samples, np.random.default_rng(seed),
                                 state_box=STATE_BOX, control_box=U_BOX)


def poly_oracle_on(data):
    return ModelFreeOracle(data, quadratic_basis(), Polynomial.paper_lqr(scale=Z_BOX),
                           START_STATES, HORIZON, (-np.inf, np.inf))


def test_six_general_samples_stay_exact():
    oracle = poly_oracle_on(lqr_transitions(6))
    np.testing.assert_allclose(oracle(W_LQR), riccati_values(W_LQR), rtol=1e-10)  # 3.9e-13
    assert oracle.condition_number < 1e6


def test_duplicated_sample_is_refused_not_valued():
    # 6 samples, 5 distinct: A factorised with a pivot at rounding level and the oracle gave
    # v = (-2.89, 0.90), a negative value of x^T x, with a fit residual of 4e-16
    data = lqr_transitions(6).subset([0, 1, 2, 3, 4, 0])
    with pytest.raises(ValueError, match=r"singular .*6 samples, 6 features, features of "
                                         r"rank 5 on the samples, ridge 0.0"):
        poly_oracle_on(data)


def test_too_few_samples_blame_the_data_not_the_control_bounds():
    with pytest.raises(ValueError, match=r"A = sum phi phi\^T is singular .*5 samples, "
                                         r"6 features, features of rank 5"):
        poly_oracle_on(lqr_transitions(6).subset(np.arange(5)))


def test_a_duplicate_among_enough_distinct_samples_is_fine():
    # the check is on the rank, not on duplicates: 6 samples in general position plus a
    # repeat of one still determine the exact Q
    oracle = poly_oracle_on(lqr_transitions(6).subset([0, 1, 2, 3, 4, 5, 0]))
    np.testing.assert_allclose(oracle(W_LQR), riccati_values(W_LQR), rtol=1e-10)  # 8.1e-13
    assert oracle.condition_number < 1e6


# ---------------------------------------------------------------- 3. LSTDf of a foreign policy

@pytest.fixture(scope="module")
def two_laplacian_oracles():
    first, second = laplacian_oracle(seed=0, samples=300), laplacian_oracle(seed=1, samples=300)
    first(W_LQR)
    return first, second


def test_lstdf_refuses_a_policy_of_other_samples(two_laplacian_oracles):
    first, second = two_laplacian_oracles
    own, _ = first.lspi.evaluate(first.last.policy, first.running_costs, first.terminal_costs)
    np.testing.assert_allclose(own.mean(axis=0), first.last.values, rtol=1e-14)
    # was silently [11.90, 0.59] against its own [1.01, 0.37]
    with pytest.raises(ValueError, match="policy: its actions belong to other next states"):
        second.lspi.evaluate(first.last.policy, second.running_costs, second.terminal_costs)
    smaller = laplacian_oracle(seed=1, samples=200)
    with pytest.raises(ValueError, match=r"policy: made for horizon 2, next actions of shape "
                                         r"\(1, 300\).*200 samples"):
        smaller.lspi.evaluate(first.last.policy, smaller.running_costs, smaller.terminal_costs)


def test_lstdf_refuses_a_policy_of_another_horizon(two_laplacian_oracles):
    first, _ = two_laplacian_oracles
    lspi = first.lspi
    longer = LSPIf(lspi.basis, lspi.x, lspi.u, lspi.x_next, lspi.start_states, 3, U_BOX,
                   candidates=41, refine=1, clip_values=False)  # unclipped: LSTDf is linear
    policy3 = longer.optimise(first.running_costs @ W_LQR, first.terminal_costs @ W_LQR)
    # a 3-step policy was truncated silently on the 2-step LSPIf, the reverse an IndexError
    with pytest.raises(ValueError, match="policy: made for horizon 3.*this LSPIf has horizon 2"):
        lspi.evaluate(policy3, first.running_costs, first.terminal_costs)
    with pytest.raises(ValueError, match="policy: made for horizon 2.*this LSPIf has horizon 3"):
        longer.evaluate(first.last.policy, first.running_costs, first.terminal_costs)
    values, _ = longer.evaluate(policy3, first.running_costs, first.terminal_costs)
    assert np.mean(policy3.start_values) == pytest.approx(W_LQR @ values.mean(axis=0),
                                                          rel=1e-10)


# ---------------------------------------------------------------- 4. cross-fitted policy

def test_cross_fit_values_the_policy_greedy_in_the_mean_theta():
    oracle = laplacian_oracle(seed=0, samples=600, cross_fit=True)
    v = oracle(W_LQR)
    policy, lspi = oracle.last.policy, oracle.lspi
    greedy_in_mean = np.stack([lspi.act(policy, t, lspi.x_next) for t in range(1, lspi.horizon)])
    # the stored actions were each fold's own: 47 % of them differed by up to 6.75
    np.testing.assert_array_equal(policy.next_actions, greedy_in_mean)
    same_policy = lspi.fixed_policy(lambda t, states: lspi.act(policy, t, states))
    reference, _ = lspi.evaluate(same_policy, oracle.running_costs, oracle.terminal_costs)
    np.testing.assert_allclose(v, reference.mean(axis=0), rtol=1e-12)  # was 3.6 % apart
    # against the plant: rolling the policy out costs w.mc = 3.506 (1.103 times the Riccati
    # optimum 3.178) and LSTDf predicts w.v = 1.483 (0.423 of it; seeds 0-19: 0.106 to 0.50,
    # the policy 1.08-1.23 times the optimum, cross-fitting or not): optimistic still.
    # Bounds beyond the worst seed seen, not fitted to this one.
    mc = rollout_features(START_STATES, lambda t, x: oracle.action(t, x)).mean(axis=0)
    optimum = W_LQR @ riccati_values(W_LQR)
    assert 0.05 * (W_LQR @ mc) < W_LQR @ v < W_LQR @ mc
    assert optimum <= W_LQR @ mc < 1.35 * optimum


# ---------------------------------------------------------------- 5, 6. the compile cache

def _passes(problem):
    opts = {"hessian": "gauss-newton", "second_order": False, "box_iterations": 4,
            "box_line_search": 6, "expand": False, "node_shift": True, "compile": True}
    parts = build._backward_parts(problem, opts)  # the library's sweep calls them
    return [build._build_backward(problem, opts, parts), build._build_forward(problem, opts),
            *parts]


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_two_threads_compiling_one_library_do_not_collide(tmp_path, monkeypatch):
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, -0.5], 0.02, 3)
    fns = _passes(problem)
    ilqg_gcc.native_target()
    real_run = subprocess.run
    start, done = threading.Barrier(2, timeout=60), threading.Barrier(2, timeout=60)

    def lockstep_gcc(args, **kwargs):  # both gccs run at once, then both rename
        if "-shared" not in args:
            return real_run(args, **kwargs)
        start.wait()
        try:
            return real_run(args, **kwargs)
        finally:
            done.wait()

    monkeypatch.setattr(build.subprocess, "run", lockstep_gcc)
    libraries, errors = [], []

    def compile_once():
        try:
            libraries.append(ilqg_gcc.compile_library(fns, str(tmp_path))[1])
        except Exception as error:  # the old per-pid names: FileNotFoundError in one thread
            errors.append(error)

    threads = [threading.Thread(target=compile_once) for _ in range(2)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert errors == []
    assert len(libraries) == 2 and libraries[0] == libraries[1]
    assert sorted(os.listdir(tmp_path)) == [os.path.basename(libraries[0])]  # no leftovers
    external = ca.external("ilqg_forward", libraries[0])
    assert external.n_in() == fns[1].n_in()


def test_failed_automatic_compile_is_not_served_to_compile_true(monkeypatch):
    def full_disk(fns, cache_dir):
        raise subprocess.CalledProcessError(
            1, ["gcc", "-O2"], stderr=b"cc1: fatal error: ilqg_passes.c: No space left on device\n")

    monkeypatch.setattr(build, "_compile", full_disk)
    monkeypatch.setattr(build.shutil, "which", lambda name: "/usr/bin/gcc")
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, -0.5], 0.02, 13)
    with pytest.warns(UserWarning, match="gcc failed.*No space left on device"):
        fallback = build.build_ilqg(problem, box_iterations=2)
    assert fallback.library is None and fallback.backward.class_name() == "SXFunction"
    assert build.build_ilqg(problem, box_iterations=2) is fallback  # automatic: built once
    # compile=True was served the cached SX fallback (library None) without an error
    with pytest.raises(RuntimeError, match="compile: gcc failed.*No space left on device"):
        build.build_ilqg(problem, box_iterations=2, compile=True)


# ---------------------------------------------------------------- 7. shape of the guess

def test_transposed_initial_guess_is_refused():
    problem = OCP(wrist(), hitting_basis(), [0.5, 0.03, 0.47], [0.0, 0.0], 0.02, 5)
    optimum = solve_dms(problem)
    for guess in (optimum.u.T, optimum.u.ravel(), optimum.u.reshape(10, 1)):
        for solve in (solve_dms, solve_ilqg):
            with pytest.raises(ValueError, match=r"initial_guess: expected shape \(5, 2\)"):
                solve(problem, initial_guess=guess)
    again = solve_dms(problem, initial_guess=optimum.u)
    assert again.cost == pytest.approx(optimum.cost, rel=1e-9)


def test_one_control_guess_may_be_a_vector():
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 6)
    optimum = solve_dms(problem)
    from_vector = solve_ilqg(problem, initial_guess=optimum.u[:, 0])
    assert from_vector.cost == pytest.approx(optimum.cost, rel=1e-9)
    assert from_vector.iterations <= 1


# ---------------------------------------------------------------- 8. validation

@pytest.mark.parametrize("option, value", [
    ("mu_init", np.nan), ("mu_init", -1e6), ("mu_power", np.nan), ("mu_power", np.inf),
    ("full_step_ratio", np.nan), ("full_step_ratio", -0.5)])
def test_ilqg_schedule_options_are_checked(option, value):
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 3)
    with pytest.raises(ValueError, match=f"{option}: must be finite and non-negative"):
        solve_ilqg(problem, **{option: value})


@pytest.mark.parametrize("changes, message", [
    ({"horizon": np.nan}, "horizon: must be a positive integer"),
    ({"horizon": np.inf}, "horizon: must be a positive integer"),
    ({"dt": "abc"}, "dt: must be a positive finite number"),
    ({"dt": None}, "dt: must be a positive finite number")])
def test_ocp_grid_errors_name_the_field(changes, message):
    fields = {"horizon": 3, "dt": 0.02, **changes}
    with pytest.raises(ValueError, match=message):
        OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], **fields)


@pytest.mark.parametrize("bounds", [(np.inf, np.inf), (-np.inf, -np.inf),
                                    ([0, np.inf], [1, np.inf])])
def test_plant_refuses_a_box_without_finite_controls(bounds):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2 if np.ndim(bounds[0]) else 1)
    rhs = ca.vertcat(x[1], ca.sum1(u))
    with pytest.raises(ValueError, match="control_bounds: control .* has no finite value"):
        Plant("pm", x, u, rhs, bounds)


def test_plant_keeps_one_sided_infinite_bounds():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    plant = Plant("pm", x, u, ca.vertcat(x[1], u), (-np.inf, 2.0))
    assert plant.control_bounds[0][0] == -np.inf and plant.control_bounds[1][0] == 2.0


@pytest.mark.parametrize("options, message", [
    ({"process_noise": np.nan, "rollouts": 3}, "process_noise: expected a non-negative"),
    ({"process_noise": [0.1, 0.1, 0.1], "rollouts": 3}, "process_noise: .* or 2 values"),
    ({"process_noise": -1.0, "rollouts": 3}, "process_noise: expected a non-negative"),
    ({"rollouts": 2.5}, r"rollouts: must be an integer >= 1, got 2.5"),
    ({"rollouts": 0}, r"rollouts: must be an integer >= 1"),
    ({"seed": -1}, r"seed: must be an integer >= 0, got -1"),
    ({"seed": 1.5}, r"seed: must be an integer >= 0")])
def test_model_based_oracle_options_are_checked(options, message):
    with pytest.raises(ValueError, match=message):
        ModelBasedOracle(point_mass(0.05), quadratic_basis(), START_STATES, DT, 2, **options)


def test_model_based_noise_checks_keep_valid_values():
    oracle = ModelBasedOracle(point_mass(0.05), quadratic_basis(), START_STATES, DT, 2,
                              rollouts=4, process_noise=[0.0, 0.1], seed=3)
    np.testing.assert_array_equal(oracle.process_noise, [0.0, 0.1])
    plan = oracle.plan(W_LQR)[0]
    problem = oracle.problems[0].replace(weights=W_LQR)
    X, _ = policy_rollouts(problem, plan, 4, [0.0, 0.1], np.random.default_rng(0))
    assert X.shape == (4, 3, 2) and np.std(X[:, 1, 1]) > 0 and np.ptp(X[:, 1, 0]) == 0
    with pytest.raises(ValueError, match="process_noise"):
        policy_rollouts(problem, plan, 4, [0.1, 0.1, 0.1], np.random.default_rng(0))


@pytest.mark.parametrize("noise", [-1.0, np.nan, "abc"])
def test_expert_sensor_noise_is_checked(noise):
    with pytest.raises(ValueError, match="sensor_noise: must be a non-negative finite std"):
        expert_demonstrations(point_mass(0.05), quadratic_basis(), W_LQR, START_STATES, DT, 2,
                              sensor_noise=noise)


def test_candidate_search_refuses_infinite_bounds_with_explicit_candidates():
    basis = Polynomial(2, 1, degree=3, scale=Z_BOX)  # cubic in u: no closed form
    assert not basis.quadratic_in_u
    states = np.zeros((3, 2))
    candidates = np.linspace(-6.0, 6.0, 41)[:, None]
    # was accepted; the refinement step (hi - lo) / 40 = inf gave non-finite basis inputs
    with pytest.raises(ValueError, match="control_bounds: a candidate search needs finite"):
        GreedyStep(basis, states, [-np.inf], [np.inf], candidates=candidates)
    step = GreedyStep(basis, states, [-6.0], [6.0], candidates=candidates)
    u, _, q = step(np.r_[np.zeros(basis.size - 1), 1.0])
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(q))
