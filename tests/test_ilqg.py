"""ILQG: Riccati exactness on LQR, agreement with DMS, bounds, regularisation, failures."""

import shutil

import casadi as ca
import numpy as np
import pytest

from models import maccepa, point_mass, wrist
from models.plant import Plant
from ocp import OCP, CostBasis, hitting_basis, quadratic_basis, solve_dms, solve_ilqg

STARTS = np.deg2rad([-20.0, -10.0, 0.0, 10.0, 20.0])
W_HIT = [0.6, 0.02, 0.38]


def _riccati(problem):
    """Finite-horizon discrete Riccati gains and value matrices, V_t(x) = x' P_t x."""
    step = problem.step
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    jac = ca.Function("linearise", [x, u], [ca.jacobian(step(x, u), x), ca.jacobian(step(x, u), u)])
    A, B = (np.asarray(m) for m in jac(np.zeros(2), np.zeros(1)))
    w_state, w_control = problem.weights
    P, R = w_state * np.eye(2), w_control * problem.dt * np.eye(1)
    gains = []
    for _ in range(problem.horizon):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = A.T @ P @ A + A.T @ P @ B @ K
        gains.append(K)
    return np.array(gains[::-1]), P, A, B


@pytest.mark.parametrize("horizon,integrator", [(2, "rk4"), (2, "euler"), (60, "rk4")])
def test_one_iteration_is_the_riccati_solution(horizon, integrator):
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, -0.5], 0.02, horizon,
                  integrator=integrator)
    result = solve_ilqg(problem)
    K, P0, A, B = _riccati(problem)
    assert result.success and result.iterations == 1
    assert result.log[0]["alpha"] == 1.0 and result.log[0]["mu"] == 0.0
    np.testing.assert_allclose(result.K, K, rtol=1e-10, atol=1e-10)
    x = problem.x0.copy()
    for t in range(horizon):  # the optimal closed loop u = K x, rolled out exactly
        u = K[t] @ x
        np.testing.assert_allclose(result.u[t], u, rtol=1e-10, atol=1e-10)
        x = A @ x + B @ u
    assert result.cost == pytest.approx(problem.x0 @ P0 @ problem.x0, rel=1e-10)
    np.testing.assert_allclose(result.k, 0.0, atol=1e-10)  # nothing left to improve


def test_point_mass_matches_dms():
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.3, 0.7], [-2.0, 1.0], 0.02, 40)
    ilqg, dms = solve_ilqg(problem), solve_dms(problem)
    assert ilqg.success and dms.success
    assert ilqg.cost == pytest.approx(dms.cost, rel=1e-8)
    np.testing.assert_allclose(ilqg.u, dms.u, rtol=0, atol=1e-8)  # measured 2e-16
    x, _, xi = problem.evaluate(ilqg.u)  # the reported trajectory is the true rollout
    np.testing.assert_allclose(ilqg.x, x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ilqg.features, xi, rtol=1e-10)


def _hitting(plant, q0):
    x0 = [q0, 0.0] if plant.nx == 2 else [q0, 0.0, q0, 0.0, 0.0, 0.0]
    return OCP(plant, hitting_basis(), W_HIT, x0, 0.02, 25)


# MACCEPA's servo dynamics need second-order dynamics terms (the cheap one-Euler-step 'rhs'
# estimate suffices and converges in fewer iterations than full DDP); the five-start
# checks are slow on 2 cores (IPOPT dominates), the fast suite runs the extreme starts of
# the wrist and the middle start of MACCEPA
@pytest.mark.parametrize("make_plant,options,starts", [
    (wrist, {}, STARTS[[0, 4]]),
    (maccepa, {"second_order": "rhs"}, STARTS[[2]]),
    pytest.param(wrist, {}, STARTS, marks=pytest.mark.slow),
    pytest.param(maccepa, {"second_order": "rhs"}, STARTS, marks=pytest.mark.slow),
], ids=["wrist", "maccepa", "wrist-all-starts", "maccepa-all-starts"])
def test_hitting_reaches_dms_cost_within_bounds(make_plant, options, starts):
    plant = make_plant()
    lo, hi = plant.control_bounds
    for q0 in starts:
        problem = _hitting(plant, q0)
        ilqg, dms = solve_ilqg(problem, **options), solve_dms(problem)
        assert ilqg.success, (np.rad2deg(q0), ilqg.message)
        # the same optimum: costs within 4e-10 and joint angles within 2e-5 rad measured, the
        # bounds below with margin for other CPUs (MACCEPA's motor velocity differs by up to
        # 0.017 along a direction the cost barely sees)
        assert abs(ilqg.cost - dms.cost) <= 1e-8 * abs(dms.cost), (np.rad2deg(q0), ilqg.cost,
                                                                    dms.cost)
        assert np.abs(ilqg.x[:, 0] - dms.x[:, 0]).max() < 1e-4
        assert np.all(ilqg.u >= lo) and np.all(ilqg.u <= hi)
        assert ilqg.K.shape == (25, plant.nu, plant.nx) and ilqg.k.shape == (25, plant.nu)
        cost = problem.evaluate(ilqg.u)[1]
        assert cost == pytest.approx(ilqg.cost, rel=1e-12)


def test_python_loop_and_fused_chunks_agree():
    problem = _hitting(wrist(), STARTS[0])
    fused, loop = solve_ilqg(problem, fused=True), solve_ilqg(problem)
    assert fused.success and loop.success
    assert fused.iterations == loop.iterations
    assert fused.cost == pytest.approx(loop.cost, rel=1e-12)
    np.testing.assert_allclose(fused.K, loop.K, rtol=1e-8, atol=1e-10)
    accepted = [entry["alpha"] for entry in fused.log if entry["accepted"]]
    assert accepted == [entry["alpha"] for entry in loop.log if entry["accepted"]]


def _same_log(a, b):
    assert len(a) == len(b)
    for ea, eb in zip(a, b):
        assert ea.keys() == eb.keys()
        for key in ea:
            assert ea[key] == eb[key] or (ea[key] != ea[key] and eb[key] != eb[key]), (key, ea, eb)


def _double_well():
    basis = CostBasis(terminal={"miss": lambda x: (x[0] - 1.0) ** 2},
                      running={"well": lambda x, u, xd: (u[0] ** 2 - 1.0) ** 2})
    return OCP(point_mass(1.0), basis, [5.0, 1.0], [0.0, 0.0], 0.05, 20)


@pytest.mark.parametrize("case", ["wrist", "maccepa", "failed passes", "max iterations",
                                  "pick first", "mu_max", "long log", "custom steps"])
def test_c_loop_reproduces_the_python_loop_exactly(case, monkeypatch):
    # the C driver (ilqg_driver.c) runs run_loop's logic: the same iterates, bit for bit
    options, problem = {}, None
    if case == "wrist":
        problem = _hitting(wrist(), STARTS[1])
    elif case == "maccepa":
        problem, options = _hitting(maccepa(), STARTS[3]), {"second_order": "rhs"}
    elif case == "failed passes":
        problem, options = _double_well(), {"node_shift": False}
    elif case == "max iterations":
        problem, options = _hitting(wrist(), STARTS[0]), {"max_iterations": 3}
    elif case == "pick first":
        problem, options = _hitting(wrist(), STARTS[2]), {"pick": "first"}
    elif case == "mu_max":  # failed passes until mu exceeds mu_max: a failed status
        problem, options = _double_well(), {"node_shift": False, "mu_max": 1.0}
    elif case == "long log":  # failed passes recur in every iteration: more log rows than sized
        problem = _double_well().replace(weights=[0.2, 1.0])
        options = {"node_shift": False, "mu_factor": 30, "max_iterations": 50}
    else:  # a first step length whose square pow() and a * a round differently
        problem, options = _hitting(wrist(), STARTS[1]), {
            "line_search": (0.42672114373024106, 0.1, 0.01)}
    import ocp.ilqg as ilqg_module

    python_loop = ilqg_module.run_loop

    def not_here(*args, **kwargs):
        raise AssertionError("the Python loop ran where the C loop should")

    monkeypatch.setattr(ilqg_module, "run_loop", not_here)
    try:
        c_loop = solve_ilqg(problem, native=True, **options)
    except AssertionError:
        if shutil.which("gcc") is None:
            pytest.skip("no gcc: the passes are not compiled, only the Python loop runs")
        raise
    monkeypatch.setattr(ilqg_module, "run_loop", python_loop)
    py_loop = solve_ilqg(problem, native=False, **options)
    assert (c_loop.success, c_loop.message, c_loop.iterations) == \
        (py_loop.success, py_loop.message, py_loop.iterations)
    assert c_loop.cost == py_loop.cost or (np.isnan(c_loop.cost) and np.isnan(py_loop.cost))
    np.testing.assert_array_equal(c_loop.u, py_loop.u)
    if py_loop.K is not None:
        np.testing.assert_array_equal(c_loop.K, py_loop.K)
    _same_log(c_loop.log, py_loop.log)
    if case == "failed passes":
        assert any("not PD" in e.get("note", "") for e in c_loop.log)
    if case == "max iterations":
        assert c_loop.message == "maximum iterations reached" and c_loop.iterations == 3
    if case == "mu_max":
        assert not c_loop.success and "mu_max=1" in c_loop.message
    if case == "long log":
        assert len(c_loop.log) > 100 and not c_loop.success


@pytest.mark.skipif(shutil.which("gcc") is None, reason="the sweep is in the compiled library")
@pytest.mark.parametrize("case", ["maccepa", "failed passes"])
def test_the_librarys_sweep_is_the_backward_pass_as_defined_in_casadi(case):
    """ilqg_sweep (the node function in place over the horizon) gives the MX backward's outputs
    about a nominal trajectory mid-solve, failed nodes included."""
    from ocp.ilqg_build import build_ilqg
    from ocp.ilqg_loop import Workspace

    if case == "maccepa":
        problem, options, mu = _hitting(maccepa(), STARTS[3]), {"second_order": "rhs"}, 1e-3
    else:
        problem, options, mu = _double_well(), {"node_shift": False}, 0.0
    start = solve_ilqg(problem, max_iterations=4, **options)
    fns = build_ilqg(problem, **options)
    assert fns.library
    ws = Workspace(fns, problem.basis.size)
    N, nu = problem.horizon, problem.plant.nu
    ws.X[:], ws.U[:], ws.w[:], ws.mu[0] = start.x.ravel(), start.u.ravel(), problem.weights, mu
    ws.k_prev[:] = np.linspace(-0.1, 0.1, nu * N)
    ws.backward()
    K, k, status = fns.backward(ca.DM(start.x.T), ca.DM(start.u.T),
                                ca.DM(ws.k_prev.reshape(N, nu).T), ca.DM(problem.weights), mu)
    np.testing.assert_allclose(ws.K, np.asarray(K).ravel(order="F"), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ws.k, np.asarray(k).ravel(order="F"), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ws.status, np.asarray(status).ravel(), rtol=1e-12, atol=1e-14)
    if case == "failed passes":
        assert ws.status[2] > 0  # nodes where Q_uu is not positive definite, counted alike


def test_warm_start_cuts_iterations_and_stays_in_bounds():
    plant = wrist()
    base = solve_ilqg(_hitting(plant, STARTS[1]))
    nearby = _hitting(plant, STARTS[1]).replace(weights=[0.58, 0.021, 0.399],
                                                x0=[STARTS[1] + 0.01, 0.0])
    cold = solve_ilqg(nearby)
    warm = solve_ilqg(nearby, initial_guess=base)  # closed loop on base's gains from new x0
    assert cold.success and warm.success
    assert warm.iterations * 2 <= cold.iterations, (warm.iterations, cold.iterations)
    # the same optimum: measured cost gaps 1.3e-14 (warm) and 1.4e-16 (from u), controls
    # within 3.6e-8; DMS's cost within 3.7e-10 (its IPOPT tolerance).  The bounds are ILQG's
    # stopping rule (cost change < 1e-10 relative), not this machine's rounding
    assert warm.cost == pytest.approx(cold.cost, rel=1e-10)
    np.testing.assert_allclose(warm.u, cold.u, rtol=0, atol=1e-5)
    assert np.all((warm.u >= 0.0) & (warm.u <= 1.0))
    from_array = solve_ilqg(nearby, initial_guess=base.u)
    assert from_array.success and from_array.cost == pytest.approx(cold.cost, rel=1e-10)
    dms = solve_dms(nearby)
    assert dms.success and cold.cost == pytest.approx(dms.cost, rel=1e-8)


def test_non_convex_cost_converges_with_regularisation():
    # a double well in u: Q_uu < 0 at the start u = 0, so LM regularisation must act
    basis = CostBasis(terminal={"miss": lambda x: (x[0] - 1.0) ** 2},
                      running={"well": lambda x, u, xd: (u[0] ** 2 - 1.0) ** 2})
    problem = OCP(point_mass(1.0), basis, [5.0, 1.0], [0.0, 0.0], 0.05, 20)
    result = solve_ilqg(problem)
    assert result.success, result.message
    assert max(entry["mu"] for entry in result.log) > 0.0
    u, h = result.u.copy(), 1e-6
    grad = np.empty(u.size)
    for i in range(u.size):  # stationarity of the true cost by central differences
        up, dn = u.copy().ravel(), u.copy().ravel()
        up[i] += h
        dn[i] -= h
        grad[i] = (problem.evaluate(up.reshape(u.shape))[1]
                   - problem.evaluate(dn.reshape(u.shape))[1]) / (2 * h)
    assert np.abs(grad).max() < 1e-5
    assert result.cost < problem.evaluate(np.zeros_like(u))[1] - 0.1


def test_node_shift_avoids_failed_passes_on_the_double_well():
    basis = CostBasis(terminal={"miss": lambda x: (x[0] - 1.0) ** 2},
                      running={"well": lambda x, u, xd: (u[0] ** 2 - 1.0) ** 2})
    problem = OCP(point_mass(1.0), basis, [5.0, 1.0], [0.0, 0.0], 0.05, 20)
    shifted, failing = solve_ilqg(problem), solve_ilqg(problem, node_shift=False)
    assert shifted.success and failing.success
    assert not any("note" in entry for entry in shifted.log)  # no pass rejected
    assert any("not PD" in entry.get("note", "") for entry in failing.log)
    assert shifted.cost < problem.evaluate(np.zeros((20, 1)))[1] - 0.1


def test_results_do_not_alias_the_reused_buffers():
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.3, 0.7], [-2.0, 1.0], 0.02, 40)
    first = solve_ilqg(problem)
    x, u, K, xi = first.x.copy(), first.u.copy(), first.K.copy(), first.features.copy()
    second = solve_ilqg(problem.replace(weights=[0.9, 0.1], x0=[1.0, 0.0]))
    assert np.abs(second.u - u).max() > 1e-3  # a different solution came out of the buffers
    for before, after in ((x, first.x), (u, first.u), (K, first.K), (xi, first.features)):
        np.testing.assert_array_equal(before, after)


def _blow_up_plant():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return Plant("blow_up", x, u, x**3 + u, (-1.0, 1.0))


def test_diverging_rollout_fails_with_message():
    basis = CostBasis(terminal={"x2": lambda x: x[0] ** 2},
                      running={"u2": lambda x, u, xd: u[0] ** 2})
    problem = OCP(_blow_up_plant(), basis, [1.0, 1.0], [5.0], 0.1, 30)
    result = solve_ilqg(problem)
    assert not result.success
    assert "not finite" in result.message


def test_nan_cost_fails_with_message():
    basis = CostBasis(terminal={"root": lambda x: ca.sqrt(x[0])},
                      running={"u2": lambda x, u, xd: u[0] ** 2})
    problem = OCP(point_mass(1.0), basis, [1.0, 1.0], [-1.0, 0.0], 0.05, 10)
    result = solve_ilqg(problem)
    assert not result.success and "not finite" in result.message


def test_bad_options_are_rejected():
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 2)
    with pytest.raises(ValueError, match="unknown ILQG option"):
        solve_ilqg(problem, max_iter=3)
    with pytest.raises(ValueError, match="hessian"):
        solve_ilqg(problem, hessian="newton")
    with pytest.raises(ValueError, match="line_search"):
        solve_ilqg(problem, line_search=[1.0, 2.0])
    with pytest.raises(ValueError, match="initial_guess"):
        solve_ilqg(problem, initial_guess=np.zeros((3, 1)))


def test_warm_start_on_lq_problem_lands_on_the_optimum():
    """A warm start whose expected decrease is already below tol still takes the exact step.

    Before the fix the solver stopped |du| ~ sqrt(tol) short, which MWAL saw as a 1e-5
    weight error on the LQR case.
    """
    first = OCP(point_mass(0.02), quadratic_basis(), [0.8, 0.2], [3.0, 0.0], 0.02, 2)
    warm = solve_ilqg(first)
    nearby = first.replace(weights=[0.8 + 1e-6, 0.2 - 1e-6])
    result = solve_ilqg(nearby, initial_guess=warm)
    exact = solve_dms(nearby)
    assert result.success
    np.testing.assert_allclose(result.u, exact.u, rtol=0, atol=1e-9)


def test_compiled_by_default_when_gcc_exists_else_sx(monkeypatch):
    import shutil

    import ocp.ilqg_build as build

    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, -0.5], 0.02, 7)
    compiled = solve_ilqg(problem)
    sx = solve_ilqg(problem, compile=False)
    if shutil.which("gcc"):
        assert build.build_ilqg(problem).backward.class_name() == "External"
    assert build.build_ilqg(problem, compile=False).backward.class_name() == "SXFunction"
    np.testing.assert_allclose(compiled.u, sx.u, rtol=1e-10, atol=1e-12)

    def broken_gcc(fn, cache_dir):
        raise OSError("no gcc here")

    # an automatic compile that fails falls back to the SX passes with a warning;
    # an explicit compile=True reports the failure
    monkeypatch.setattr(build, "_compile", broken_gcc)
    monkeypatch.setattr(build.shutil, "which", lambda name: "/usr/bin/gcc")
    other = problem.replace(horizon=9)
    with pytest.warns(UserWarning, match="gcc failed"):
        fns = build.build_ilqg(other)
    assert fns.backward.class_name() == "SXFunction"
    with pytest.raises(RuntimeError, match="compile: gcc failed.*no gcc"):
        build.build_ilqg(other, box_iterations=3, compile=True)
    result = solve_ilqg(other)
    assert result.success and result.iterations == 1


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc: nothing is compiled")
def test_compiled_passes_keep_subnormals_in_the_process(tmp_path):
    """The passes reassociate, but a library linked with -ffast-math would switch the
    whole process (numpy, scipy) to flush-to-zero when loaded."""
    from ocp.ilqg_gcc import FLAGS
    assert not {"-ffast-math", "-Ofast", "-funsafe-math-optimizations"} & set(FLAGS)
    problem = OCP(point_mass(), quadratic_basis(), [1.0, 0.1], [1.0, 0.0], 0.05, 7)
    result = solve_ilqg(problem, compile=True, cache_dir=str(tmp_path))
    assert result.success and any(tmp_path.glob("*.so"))
    assert np.array([5e-324])[0] * 1.0 > 0.0  # the smallest subnormal survives


def test_the_c_loops_log_reads_as_the_python_loops_list():
    from ocp.ilqg_native import IterationLog
    rows = np.array([[1, 2.0, 0.5, 0.4, 0.0, 1.0, 1, 0],
                     [2, 1.6, np.nan, np.nan, 1e-4, 0.0, 0, 3]])
    log = IterationLog(rows)
    first = {"iteration": 1, "cost": 2.0, "expected": 0.5, "actual": 0.4, "mu": 0.0,
             "alpha": 1.0, "accepted": True}
    assert len(log) == 2 and log[0] == first and log[-1]["note"] == "Q_uu not PD at 3 nodes"
    _same_log(log[1:], [log[1]])  # NaN entries: equal as the loops' logs are compared
    _same_log(log, [first, log[1]])
    assert list(log)[0] == first and "note" not in log[0]
    assert type(log[0]["iteration"]) is int and type(log[0]["accepted"]) is bool
    with pytest.raises(IndexError):
        log[2]


@pytest.mark.parametrize("nu", [5, 6])
def test_many_bounded_controls_reach_dms_through_projected_newton(nu):
    """More than 4 bounded controls take the projected-Newton box-QP, which can stall on one
    node from a cold start; warm-started from the last k, the solve still lands on DMS's
    optimum, with most controls saturated (measured: within 1.1e-15)."""
    q, qdot, u = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("u", nu)
    plant = Plant(f"chain{nu}", ca.vertcat(q, qdot), u,
                  ca.vertcat(qdot, ca.sum1(u) - 0.1 * ca.sin(q)), ([-1.0] * nu, [1.0] * nu))
    saturated = []
    for weights, x0 in (([0.99, 0.01], [3.0, 2.0]), ([0.5, 0.5], [-2.0, 4.0])):
        problem = OCP(plant, quadratic_basis(), weights, x0, 0.05, 30)
        dms, ilqg = solve_dms(problem), solve_ilqg(problem)
        assert ilqg.success and abs(ilqg.cost - dms.cost) <= 1e-9 * abs(dms.cost)
        assert np.all(np.abs(ilqg.u) <= 1.0)
        saturated.append(np.mean(np.isclose(np.abs(ilqg.u), 1.0)))
    assert saturated[0] > 0.9 and saturated[1] < 0.1  # the bounds bind in one case only
