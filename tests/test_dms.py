"""Tests of ocp/dms.py: direct multiple shooting checked against independent solutions.

(1) a user-written pendulum against a single-shooting IPOPT transcription written here
with casadi.Opti and a hand-written RK4; (2) the point-mass LQR (eqs. 12-13) against the
finite-horizon discrete Riccati recursion; (3) the hitting task (eq. 17) on the wrist
and on MACCEPA; (4) the solver cache; (5) the result type, failures and bounds.
"""

import shutil

import casadi as ca
import numpy as np
import pytest

import ocp.dms
from models import Plant, maccepa, point_mass, wrist
from ocp import OCP, CostBasis, OCPResult, hitting_basis, quadratic_basis, solve_dms

# ---------------------------------------------------------------- (1) a user's plant

MASS, LENGTH, GRAVITY, FRICTION = 1.0, 0.5, 9.81, 0.1
TARGET = 1.0
PENDULUM_WEIGHTS = np.array([10.0, 1.0, 0.05, 1e-4])


def damped_pendulum(max_torque: float = 5.0) -> Plant:
    """A README-style user plant: theta'' = -g/l sin(theta) - c theta' + tau / (m l^2)."""
    theta, omega, torque = ca.SX.sym("theta"), ca.SX.sym("omega"), ca.SX.sym("torque")
    rhs = ca.vertcat(omega, -GRAVITY / LENGTH * ca.sin(theta) - FRICTION * omega
                     + torque / (MASS * LENGTH**2))
    return Plant("pendulum", ca.vertcat(theta, omega), torque, rhs, (-max_torque, max_torque))


def pendulum_basis() -> CostBasis:
    return CostBasis(terminal={"angle_error": lambda x: (x[0] - TARGET) ** 2,
                               "speed": lambda x: x[1] ** 2},
                     running={"torque": lambda x, u, xd: u[0] ** 2,
                              "acceleration": lambda x, u, xd: xd[1] ** 2},
                     name="pendulum")


def single_shooting_reference(x0, dt, N, weights, max_torque):
    """The same RK4 problem, transcribed independently (Opti, controls only)."""
    def f(x, tau):
        return ca.vertcat(x[1], -GRAVITY / LENGTH * ca.sin(x[0]) - FRICTION * x[1]
                          + tau / (MASS * LENGTH**2))

    opti = ca.Opti()
    U = opti.variable(N)
    x, running = ca.MX(ca.DM(x0)), 0
    for t in range(N):
        k1 = f(x, U[t])
        k2 = f(x + dt / 2 * k1, U[t])
        k3 = f(x + dt / 2 * k2, U[t])
        k4 = f(x + dt * k3, U[t])
        x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        accel = (x_next[1] - x[1]) / dt
        running += dt * (weights[2] * U[t] ** 2 + weights[3] * accel**2)
        x = x_next
    opti.minimize(weights[0] * (x[0] - TARGET) ** 2 + weights[1] * x[1] ** 2 + running)
    opti.subject_to(opti.bounded(-max_torque, U, max_torque))
    opti.set_initial(U, 0.0)
    opti.solver("ipopt", {"print_time": False}, {"tol": 1e-12, "print_level": 0, "sb": "yes"})
    sol = opti.solve()
    return float(sol.value(opti.f)), np.asarray(sol.value(U)).ravel()


@pytest.mark.parametrize("max_torque", [5.0, 3.0])  # 3 N m cannot hold 1 rad: bound active
def test_user_pendulum_matches_independent_single_shooting(max_torque):
    plant, dt, N, x0 = damped_pendulum(max_torque), 0.05, 20, np.array([0.0, 0.0])
    result = solve_dms(OCP(plant, pendulum_basis(), PENDULUM_WEIGHTS, x0, dt, N))
    assert result.success, result.message
    cost, controls = single_shooting_reference(x0, dt, N, PENDULUM_WEIGHTS, max_torque)
    # measured: costs within 4e-16 relative, controls within 1.1e-9 N m
    assert result.cost == pytest.approx(cost, rel=1e-10)
    np.testing.assert_allclose(result.u.ravel(), controls, rtol=0, atol=1e-7)
    assert np.all(np.abs(result.u) <= max_torque)
    assert abs(result.x[-1, 0] - TARGET) < 0.2


# ---------------------------------------------------------------- (2) LQR vs Riccati

def discrete_linearisation(plant, dt):
    step = plant.discretize(dt)
    x, u = ca.SX.sym("x", plant.nx), ca.SX.sym("u", plant.nu)
    jac = ca.Function("step_jacobian", [x, u],
                      [ca.jacobian(step(x, u), x), ca.jacobian(step(x, u), u)])
    A, B = (np.asarray(m) for m in jac(np.zeros(plant.nx), np.zeros(plant.nu)))
    return A, B


def riccati_lqr(A, B, w, dt, N, x0):
    """Finite-horizon LQR of w1 x_N'x_N + w2 dt sum u'u: optimal cost and controls."""
    P, R = w[0] * np.eye(A.shape[0]), w[1] * dt * np.eye(B.shape[1])
    gains = []
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = A.T @ P @ (A - B @ K)
        gains.append(K)
    x, controls = x0, []
    for K in reversed(gains):
        controls.append(-K @ x)
        x = A @ x + B @ controls[-1]
    return float(x0 @ P @ x0), np.array(controls)


@pytest.mark.parametrize("horizon", [2, 10])
@pytest.mark.parametrize("x0", [[1.0, 0.0], [-3.0, 0.5]])
def test_point_mass_lqr_matches_discrete_riccati(horizon, x0):
    plant, dt, w = point_mass(0.05), 0.02, np.array([0.8, 0.2])
    x0 = np.array(x0)
    A, B = discrete_linearisation(plant, dt)
    # the RK4 step of a linear system is linear: x_next = A x + B u everywhere
    step = plant.discretize(dt)
    np.testing.assert_allclose(np.asarray(step([0.3, -2.0], 1.7)).ravel(),
                               A @ [0.3, -2.0] + B.ravel() * 1.7, rtol=1e-14)
    np.testing.assert_allclose(A, [[1.0, dt], [0.0, 1.0]], rtol=1e-14)
    np.testing.assert_allclose(B.ravel(), [dt**2 / 2 / 0.05, dt / 0.05], rtol=1e-14)
    cost, controls = riccati_lqr(A, B, w, dt, horizon, x0)
    result = solve_dms(OCP(plant, quadratic_basis(), w, x0, dt, horizon))
    assert result.success, result.message
    assert result.cost == pytest.approx(cost, rel=1e-8)
    np.testing.assert_allclose(result.u, controls, rtol=1e-8, atol=1e-8 * np.abs(controls).max())


# ---------------------------------------------------------------- (3) the hitting task

HIT_WEIGHTS = np.array([0.6, 0.02, 0.38])
STARTS_DEG = (-20, -10, 0, 10, 20)


@pytest.mark.parametrize("plant, start", [
    (wrist(), lambda q: [q, 0.0]),
    (maccepa(), lambda q: [q, 0.0, q, 0.0, 0.0, 0.0]),
], ids=["wrist", "maccepa"])
def test_hitting_task_hits_30_degrees_from_all_starts(plant, start):
    basis = hitting_basis()
    problem = OCP(plant, basis, HIT_WEIGHTS, start(0.0), 0.02, 25)
    for q0 in STARTS_DEG:
        result = solve_dms(problem.replace(x0=start(np.deg2rad(q0))))
        assert result.success, (q0, result.message)
        assert np.rad2deg(result.x[-1, 0]) == pytest.approx(30.0, abs=0.5), q0
        assert result.x[-1, 1] > 15.0, q0
        assert result.cost < -0.2
        lo, hi = plant.control_bounds
        assert np.all(result.u >= lo) and np.all(result.u <= hi)


# ---------------------------------------------------------------- (4) the solver cache

def test_solver_is_built_once_per_structure(monkeypatch):
    builds = []
    original = ocp.dms._build

    def counting_build(problem, ipopt, compile=False):
        builds.append(problem.structure)
        return original(problem, ipopt, compile)

    monkeypatch.setattr(ocp.dms, "_build", counting_build)
    plant, dt = point_mass(0.07), 0.02
    problem = OCP(plant, quadratic_basis(), [0.8, 0.2], [1.0, 0.0], dt, 5)
    A, B = discrete_linearisation(plant, dt)
    for w, x0 in (([0.8, 0.2], [1.0, 0.0]), ([0.3, 0.7], [-2.0, 1.0]), ([0.5, 0.5], [0.5, 0.5])):
        changed = problem.replace(weights=w, x0=x0)
        assert changed.structure == problem.structure
        result = solve_dms(changed)
        cost, _ = riccati_lqr(A, B, np.array(w), dt, 5, np.array(x0))
        assert result.cost == pytest.approx(cost, rel=1e-8)
    assert len(builds) == 1
    # different ipopt options or a different horizon are a different solver
    solve_dms(problem, acceptable_tol=1e-6)
    solve_dms(problem.replace(horizon=6))
    assert len(builds) == 3
    solve_dms(problem.replace(weights=[0.1, 0.9]), acceptable_tol=1e-6)
    assert len(builds) == 3


def test_cache_never_serves_a_different_plant():
    # plants are freed and new ones made; a stale solver would give the wrong mass's answer
    basis, dt = quadratic_basis(), 0.02
    for mass in (0.05, 1.0, 0.05, 1.0, 0.05, 1.0):
        plant = point_mass(mass)
        A, B = discrete_linearisation(plant, dt)
        cost, _ = riccati_lqr(A, B, np.array([0.8, 0.2]), dt, 2, np.array([1.0, 0.0]))
        result = solve_dms(OCP(plant, basis, [0.8, 0.2], [1.0, 0.0], dt, 2))
        assert result.cost == pytest.approx(cost, rel=1e-8), mass
        del plant, result


# ---------------------------------------------------------------- (5) result, failure, bounds

def test_result_fields_shapes_and_types():
    plant = wrist()
    problem = OCP(plant, hitting_basis(), HIT_WEIGHTS, [0.0, 0.0], 0.02, 25)
    result = solve_dms(problem)
    assert isinstance(result, OCPResult)
    assert result.x.shape == (26, 2) and result.u.shape == (25, 2)
    assert result.features.shape == (3,)
    assert isinstance(result.cost, float) and isinstance(result.success, bool)
    assert isinstance(result.message, str) and result.message == "Solve_Succeeded"
    assert isinstance(result.iterations, int) and result.iterations > 0
    assert isinstance(result.solve_time, float) and result.solve_time > 0
    assert result.solver == "dms" and result.K is None and result.log == []
    assert result.cost == pytest.approx(float(HIT_WEIGHTS @ result.features), rel=1e-14)
    np.testing.assert_allclose(result.x, problem.rollout(result.u), rtol=1e-14)
    np.testing.assert_allclose(result.features, problem.basis.evaluate(result.x, result.u, 0.02))
    assert "Solve_Succeeded" in repr(result)
    # a start from the solution returns to the same answer (IPOPT re-enters the barrier path,
    # so it does not save iterations without multipliers)
    again = solve_dms(problem, initial_guess=result)
    assert again.success
    assert again.cost == pytest.approx(result.cost, rel=1e-8)


def test_iteration_limit_is_reported_not_raised():
    problem = OCP(wrist(), hitting_basis(), HIT_WEIGHTS, [0.0, 0.0], 0.02, 25)
    result = solve_dms(problem, max_iter=1)
    assert result.success is False
    assert result.message == "Maximum_Iterations_Exceeded"
    assert result.iterations == 1
    assert np.isfinite(result.cost)


def test_nan_dynamics_are_reported_not_raised():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    plant = Plant("sqrt_decay", x, u, -ca.sqrt(x) + u, (-1.0, 1.0))
    basis = CostBasis(terminal={"x2": lambda x: x[0] ** 2},
                      running={"u2": lambda x, u, xd: u[0] ** 2})
    result = solve_dms(OCP(plant, basis, [1.0, 1.0], [-1.0], 0.1, 5))  # sqrt(-1): NaN
    assert result.success is False
    assert result.message.startswith("Invalid_Number_Detected")
    assert "not finite" in result.message


def test_bounds_are_respected_when_active():
    plant = damped_pendulum(max_torque=1.0)
    result = solve_dms(OCP(plant, pendulum_basis(), PENDULUM_WEIGHTS, [0.0, 0.0], 0.05, 20))
    assert result.success, result.message
    assert np.all(np.abs(result.u) <= 1.0)
    assert np.isclose(np.abs(result.u), 1.0, atol=1e-6).sum() >= 5  # saturated steps


def test_initial_guess_errors_name_the_field():
    problem = OCP(wrist(), hitting_basis(), HIT_WEIGHTS, [0.0, 0.0], 0.02, 5)
    with pytest.raises(ValueError, match=r"initial_guess: expected shape \(5, 2\)"):
        solve_dms(problem, initial_guess=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="initial_guess: contains 1 non-finite"):
        solve_dms(problem, initial_guess=np.r_[np.zeros(9), np.nan].reshape(5, 2))


@pytest.mark.parametrize("changes, error, message", [
    ({"horizon": 0}, ValueError, "horizon: must be a positive integer"),
    ({"horizon": 2.5}, ValueError, "horizon: must be a positive integer"),
    ({"dt": -0.02}, ValueError, "dt: must be a positive finite number"),
    ({"integrator": "rk45"}, ValueError,
     r"method \(an OCP's integrator\): expected 'rk4' or 'euler'"),
    ({"x0": [0.0, np.inf]}, ValueError, "x0: contains 1 non-finite"),
    ({"x0": [0.0]}, ValueError, r"x0: expected shape \(2,\)"),
    ({"plant": "wrist"}, TypeError, "plant: expected a Plant"),
    ({"basis": None}, TypeError, "basis: expected a CostBasis"),
])
def test_ocp_bad_arguments(changes, error, message):
    args = {"plant": wrist(), "basis": hitting_basis(), "weights": HIT_WEIGHTS,
            "x0": [0.0, 0.0], "dt": 0.02, "horizon": 5}
    args.update(changes)
    with pytest.raises(error, match=message):
        OCP(**args)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="the JIT needs gcc")
def test_compiled_nlp_gives_the_same_solution():
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.3, 0.7], [-2.0, 1.0], 0.02, 40)
    vm, jit = solve_dms(problem), solve_dms(problem, compile=True)
    assert jit.success and jit.iterations == vm.iterations
    np.testing.assert_allclose(jit.u, vm.u, rtol=0, atol=1e-12)
    assert jit.cost == pytest.approx(vm.cost, rel=1e-12)
    with pytest.raises(ValueError, match="^compile: expected True or False"):
        solve_dms(problem, compile="yes")


@pytest.mark.skipif(shutil.which("gcc") is None, reason="compiling needs gcc")
def test_compiled_nlp_reaches_the_same_wrist_optimum_and_writes_nothing_here(tmp_path,
                                                                           monkeypatch):
    monkeypatch.chdir(tmp_path)  # the library goes to the disk cache, nothing to the cwd
    problem = OCP(wrist(), hitting_basis(), [0.6, 0.02, 0.38], [0.0, 0.0], 0.02, 25)
    vm, compiled = solve_dms(problem), solve_dms(problem, compile=True)
    assert compiled.success  # its iterations may differ from the VM's (rounding)
    assert compiled.cost == pytest.approx(vm.cost, rel=1e-10)
    np.testing.assert_allclose(compiled.u, vm.u, rtol=0, atol=1e-6)
    assert list(tmp_path.iterdir()) == []


def test_compile_without_gcc_is_a_named_error(monkeypatch):
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.3, 0.7], [-2.0, 1.0], 0.02, 40)
    monkeypatch.setattr(ocp.dms.shutil, "which", lambda name: None)
    monkeypatch.setattr(ocp.dms._LOCAL, "solvers", {})  # not a solver built earlier
    with pytest.raises(RuntimeError, match="^compile: solve_dms\\(compile=True\\) needs gcc"):
        solve_dms(problem, compile=True)
