"""Options of mfal's bases, MWAL, data containers and greedy step are checked by name.

A string must not read as True, a bool or a numeric string must not pass for a
number, and an error names the field and the problem (not numpy's or Python's words).
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mfal.bases import GraphLaplacian, Polynomial
from mfal.demonstrations import Demonstrations, Transitions, check_whole, feature_expectations
from mfal.greedy import GreedyStep, candidate_grid
from mfal.mwal import MWALResult, mwal, simplex_weights
from ocp.features import quadratic_basis

VE = np.array([0.3, 0.7])
SCALE = ([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])


def linear_oracle(w):
    return -np.array([[2.0, 0.3], [0.3, 1.0]]) @ w


@pytest.fixture(scope="module")
def transitions():
    from models.point_mass import point_mass
    from studies.auxiliary import auxiliary_transitions
    return auxiliary_transitions(point_mass(0.02), 0.02, 300, np.random.default_rng(0),
                                 state_box=[[-3.5, -6.7], [3.5, 6.7]], control_box=[[-6.7], [6.7]],
                                 design="halton")


# --- mwal ---------------------------------------------------------------------------------

@pytest.mark.parametrize("option, value, match", [
    ("average", "no", r"^average: expected True or False, got 'no'"),
    ("average", 1, r"^average: expected True or False"),
    ("tol", True, r"^tol: must be a number, got True"),
    ("tol", "1e-3", r"^tol: must be a number, got '1e-3'"),
    ("tol", -1.0, r"^tol: must be finite and >= 0"),
    ("eta", "x", r"^eta: must be a number, got 'x'"),
    ("eta", True, r"^eta: must be a number"),
    ("eta", 0.0, r"^eta: must be positive"),
    ("eta_max", "30", r"^eta_max: must be a number"),
    ("grow", True, r"^grow: must be a number"),
    ("grow", 0.5, r"^grow: must be finite and >= 1"),
    ("shrink", "0.5", r"^shrink: must be a number"),
    ("shrink", 2.0, r"^shrink: must be in \(0, 1\]"),
    ("alpha", None, r"^alpha: must be a number"),
    ("cycle_tol", True, r"^cycle_tol: must be a number"),
    ("cycle_tol", "1e-3", r"^cycle_tol: must be a number"),
    ("max_iterations", True, r"^max_iterations: must be an integer >= 1"),
    ("max_iterations", "10", r"^max_iterations: must be an integer >= 1"),
    ("cycle_window", np.True_, r"^cycle_window: must be an integer >= 2"),
    ("ranges", ["a", "b"], r"^ranges: expected numbers, got \['a', 'b'\]"),
    ("ranges", [True, True], r"^ranges: expected numbers"),
    ("ranges", [1.0, 0.0], r"^ranges: need 2 positive finite scales"),
    ("ranges", [1.0, 1.0, 1.0], r"^expert_values and ranges: 2 expert values but 3 ranges"),
    ("initial_weights", ["0.5", "0.5"], r"^initial_weights: expected numbers"),
    ("true_weights", ["a", 1.0], r"^true_weights: expected numbers"),
    ("step_rule", ["mwal"], r"^step_rule: expected 'adaptive' or 'mwal'"),
    ("callback", "print", r"^callback: expected a callable"),
])
def test_mwal_options_are_checked_by_name(option, value, match):
    with pytest.raises(ValueError, match=match):
        mwal(linear_oracle, VE, **{option: value})


def test_mwal_oracle_and_expert_values_are_checked_by_name():
    with pytest.raises(ValueError, match=r"^oracle: expected a callable"):
        mwal("oracle", VE)
    with pytest.raises(ValueError, match=r"^expert_values: expected numbers"):
        mwal(linear_oracle, ["a", "b"])
    with pytest.raises(ValueError, match=r"^weights: expected numbers"):
        simplex_weights(["a", "b"], 2)


def test_mwal_valid_options_still_run():
    """Numpy scalars and ints stay numbers; average=True still averages the iterates."""
    kw = dict(tol=np.float64(1e-6), eta=np.float32(0.5), max_iterations=40, grow=2, shrink=1)
    last = mwal(linear_oracle, VE, average=False, **kw)
    mean = mwal(linear_oracle, VE, average=np.True_, **kw)
    assert mean.iterations == last.iterations
    np.testing.assert_array_equal(mean.history["weights"], last.history["weights"])
    np.testing.assert_allclose(mean.weights, mean.history["weights"].mean(axis=0))
    assert not np.allclose(mean.weights, last.weights)


def test_converged_docstring_names_both_stops():
    assert "cycle_tol" in MWALResult.__doc__.split("converged : bool")[1].split("on_boundary")[0]


# --- GraphLaplacian -----------------------------------------------------------------------

@pytest.mark.parametrize("options, match", [
    ({"constant": "no"}, r"^constant: expected True or False, got 'no'"),
    ({"dense": "yes"}, r"^dense: expected True or False"),
    ({"n_eigenvectors": True}, r"^n_eigenvectors: must be an integer >= 1, got True"),
    ({"n_eigenvectors": "5"}, r"^n_eigenvectors: must be an integer >= 1"),
    ({"k": True}, r"^k: must be an integer >= 1, got True"),
    ({"k": 2.5}, r"^k: must be an integer >= 1"),
    ({"kernel_width": True}, r"^kernel_width: must be a number, got True"),
    ({"kernel_width": "0.5"}, r"^kernel_width: must be a number, got '0.5'"),
    ({"kernel_width": np.inf}, r"^kernel_width: must be positive and finite"),
    ({"reference": True}, r"^reference: a sample count must be an integer >= 2"),
    ({"reference": "50"}, r"^reference: a sample count must be an integer >= 2"),
    ({"reference": [["a", "b", "c"]] * 5}, r"^reference: expected numbers"),
    ({"scale": (["a"] * 3, [1] * 3)}, r"^scale: expected numbers"),
    ({"rng": 0}, r"^rng: must be a numpy.random.Generator, e.g. np.random.default_rng\(0\)"),
])
def test_graph_laplacian_options_are_checked_by_name(options, match):
    kw = dict(n_eigenvectors=5, reference=50, scale=SCALE, rng=np.random.default_rng(0))
    kw.update(options)
    with pytest.raises(ValueError, match=match):
        GraphLaplacian(kw.pop("n_eigenvectors"), **kw)


def test_duplicate_reference_nodes_are_named_not_the_kernel_width():
    with pytest.raises(ValueError, match=r"^reference: 50 node\(s\) have zero degree.*"
                                         r"49 duplicate point\(s\)") as info:
        GraphLaplacian(5, reference=np.zeros((50, 3)), scale=SCALE)
    assert "increase kernel_width" not in str(info.value)
    ref = np.random.default_rng(1).uniform(-1, 1, (11, 3))
    ref[1] = ref[0]  # a repeated node leaves a zero eigenvalue: the hint names the repeat
    with pytest.raises(ValueError, match=r"^n_eigenvectors: .*1 duplicate point\(s\)"):
        GraphLaplacian(11, reference=ref, scale=SCALE)


def test_zero_degree_without_duplicates_asks_for_a_smaller_kernel_width():
    # the self-loop weight is 1 - exp(-r^2 / 2 s^2): it rounds to 0 only for a very wide kernel
    with pytest.raises(ValueError, match=r"^kernel_width: 50 node\(s\) have zero degree.*"
                                         r"use a smaller kernel_width$"):
        GraphLaplacian(5, kernel_width=1e9, reference=50, scale=SCALE,
                       rng=np.random.default_rng(0))


def test_graph_laplacian_valid_options_unchanged():
    ref = np.random.default_rng(1).uniform(-1, 1, (50, 3))
    ref[1] = ref[0]  # one repeated point among many distinct ones still builds
    a = GraphLaplacian(np.int64(5), k=np.int64(10), kernel_width=1, reference=ref, scale=SCALE,
                       constant=np.True_, dense=False)
    b = GraphLaplacian(5, k=10.0, kernel_width=1.0, reference=ref, scale=SCALE, constant=True,
                       dense=True)
    assert a.size == b.size == 6 and a.constant is True
    z = np.random.default_rng(2).uniform(-1, 1, (7, 3))
    np.testing.assert_allclose(a(z[:, :2], z[:, 2:]), b(z[:, :2], z[:, 2:]), atol=1e-12)
    legacy = GraphLaplacian(5, reference=20, scale=SCALE, rng=np.random.RandomState(0))
    assert legacy.size == 5


# --- Polynomial ---------------------------------------------------------------------------

@pytest.mark.parametrize("options, match", [
    ({"degree": True}, r"^degree: must be a positive integer, got True"),
    ({"degree": "2"}, r"^degree: must be a positive integer, got '2'"),
    ({"degree": 0}, r"^degree: must be a positive integer, got 0"),
    ({"degree": 2, "max_u_degree": True}, r"^max_u_degree: must be a non-negative integer"),
    ({"degree": 2, "scale": (["a"] * 3, [1] * 3)}, r"^scale: expected numbers"),
    ({"degree": 2, "scale": ([True] * 3, [2] * 3)}, r"^scale: expected numbers"),
    ({"monomials": [(1, 0, 0), (1, 0)]}, r"^monomials: expected tuples of 3 exponents"),
])
def test_polynomial_options_are_checked_by_name(options, match):
    with pytest.raises(ValueError, match=match):
        Polynomial(2, 1, **options)


def test_polynomial_valid_degree_unchanged():
    assert Polynomial(2, 1, degree=2.0).size == Polynomial(2, 1, degree=np.int64(2)).size == 10


# --- Transitions and Demonstrations -------------------------------------------------------

@pytest.mark.parametrize("dt", [True, "0.02", None, "abc", 0.0, -1.0, np.nan, [0.02]])
def test_dt_is_a_positive_number_by_name(transitions, dt):
    d = transitions
    with pytest.raises(ValueError, match=r"^dt: must be a positive finite number"):
        Transitions(d.x, d.u, d.x_next, dt)
    with pytest.raises(ValueError, match=r"^dt: must be a positive finite number"):
        Demonstrations(np.zeros((2, 4, 2)), np.zeros((2, 3, 1)), dt)


def test_valid_dt_unchanged(transitions):
    d = transitions
    for dt in (0.02, np.float32(0.5), 1, np.array(0.02)):
        assert Transitions(d.x, d.u, d.x_next, dt).dt == float(dt)
        assert isinstance(Demonstrations(np.zeros((1, 2, 2)), np.zeros((1, 1, 1)), dt).dt, float)
    assert d.subset(slice(0, 10)).dt == 0.02


def test_zero_trajectories_are_refused_by_name():
    with pytest.raises(ValueError, match=r"^demonstrations: K = 0 trajectories"):
        Demonstrations(np.zeros((0, 3, 2)), np.zeros((0, 2, 1)), 0.1)


def test_feature_expectations_checks_its_arguments_by_name():
    demos = Demonstrations(np.zeros((2, 3, 2)), np.zeros((2, 2, 1)), 0.1)
    with pytest.raises(TypeError, match=r"^basis: expected an ocp.features.CostBasis.*str"):
        feature_expectations(demos, "quadratic")
    with pytest.raises(TypeError, match=r"^demonstrations: expected mfal Demonstrations"):
        feature_expectations(np.zeros((2, 3, 2)), quadratic_basis())
    # x^T x at the end and dt sum u^2 of all-zero trajectories
    np.testing.assert_array_equal(feature_expectations(demos, quadratic_basis()), [0.0, 0.0])


def test_check_whole_refuses_numpy_bools_and_strings():
    for bad in (np.True_, True, "3"):
        with pytest.raises(ValueError, match=r"^n: must be an integer >= 0"):
            check_whole("n", bad, 0)
    assert check_whole("n", 3.0, 0) == 3


# --- GreedyStep ---------------------------------------------------------------------------

QUADRATIC = Polynomial(2, 1, degree=2, max_u_degree=2)   # closed-form greedy step
CUBIC = Polynomial(2, 1, degree=3)                      # candidate search


@pytest.mark.parametrize("basis", [QUADRATIC, CUBIC], ids=["closed_form", "search"])
@pytest.mark.parametrize("options, match", [
    ({"candidates": "abc"}, r"^candidates: must be an integer >= 2 \(grid points per control\) "
                            r"or an array \(C, nu\) of actions, got 'abc'"),
    ({"candidates": 1}, r"^candidates: must be an integer >= 2.*got 1$"),
    ({"candidates": True}, r"^candidates: must be an integer >= 2"),
    ({"candidates": [["a"], ["b"]]}, r"^candidates: expected numbers"),
    ({"candidates": np.zeros((0, 1))}, r"^candidates: the action set is empty"),
    ({"candidates": [[0.0], [7.0]]}, r"^candidates: every candidate action must lie in the "),
    ({"refine": -3}, r"^refine: must be a non-negative integer, got -3"),
    ({"refine": "2"}, r"^refine: must be a non-negative integer"),
    ({"support_radius": -5}, r"^support_radius: must be positive and finite, got -5"),
    ({"support_radius": "0.1"}, r"^support_radius: must be a number"),
    ({"closed_form": "no"}, r"^closed_form: expected True or False"),
])
def test_greedy_options_are_checked_whatever_the_form(transitions, basis, options, match):
    d = transitions
    kw = {"support": np.hstack([d.x, d.u])} if "support_radius" in options else {}
    with pytest.raises(ValueError, match=match):
        GreedyStep(basis, d.x[:20], [-6.7], [6.7], **options, **kw)


def test_support_radius_with_the_closed_form_is_an_error_not_ignored(transitions):
    d = transitions
    with pytest.raises(ValueError, match=r"^support_radius: needs candidates to hold near the "
                                         r"data; the greedy step of this basis is a box QP "
                                         r"\(pass candidates="):
        GreedyStep(QUADRATIC, d.x[:20], [-6.7], [6.7], support=np.hstack([d.x, d.u]),
                   support_radius=0.1)
    # the remedies work: recorded actions as candidates, or an explicit candidate search
    on_data = GreedyStep(QUADRATIC, d.x[:20], [-6.7], [6.7], candidates=d.u)
    searched = GreedyStep(QUADRATIC, d.x[:20], [-6.7], [6.7], closed_form=False, refine=0,
                          support=np.hstack([d.x, d.u]), support_radius=0.1)
    theta = np.random.default_rng(0).normal(size=QUADRATIC.size)
    assert np.all(np.isin(on_data(theta)[0], d.u))
    # the search keeps to the data: each action within support_radius of a sample, or, where
    # no candidate is (all 20 states here), the candidate nearest the data; unrestricted, the
    # search goes up to 1.56 from it (measured)
    tree = cKDTree(QUADRATIC.scaled(np.hstack([d.x, d.u])))

    def distance(u):
        return tree.query(QUADRATIC.scaled(np.hstack([d.x[:20], u])))[0]
    nearest = np.min([distance(np.full((20, 1), c)) for c in searched.candidates[:, 0]], axis=0)
    u = searched(theta)[0]
    assert u.shape == (20, 1)
    np.testing.assert_array_less(distance(u), np.maximum(0.1, nearest) + 1e-12)
    free = GreedyStep(QUADRATIC, d.x[:20], [-6.7], [6.7], closed_form=False, refine=0)
    assert distance(free(theta)[0]).max() > 1.0
    # the closed form over recorded actions keeps to the data the same way
    actions = d.u[::5]
    held = GreedyStep(QUADRATIC, d.x[:20], [-6.7], [6.7], candidates=actions,
                      support=np.hstack([d.x, d.u]), support_radius=0.1)
    nearest = np.min([distance(np.full((20, 1), a)) for a in actions[:, 0]], axis=0)
    np.testing.assert_array_less(distance(held(theta)[0]), np.maximum(0.1, nearest) + 1e-12)
    # unrestricted, the recorded actions it picks lie 1.54 from the data at most, held 0.93
    assert distance(on_data(theta)[0]).max() > distance(held(theta)[0]).max() + 0.5


def test_closed_form_needs_a_quadratic_form(transitions):
    lap = GraphLaplacian(5, reference=50, scale=([-3.5, -6.7, -6.7], [3.5, 6.7, 6.7]),
                         rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"^closed_form: GraphLaplacian has no quadratic form"):
        GreedyStep(lap, transitions.x[:5], [-6.7], [6.7], closed_form=True)


def test_greedy_features_flag_and_grid_by_name(transitions):
    step = GreedyStep(QUADRATIC, transitions.x[:5], [-6.7], [6.7])
    theta = np.abs(np.random.default_rng(1).normal(size=QUADRATIC.size))
    with pytest.raises(ValueError, match=r"^features: expected True or False"):
        step(theta, features="no")
    assert step(theta, features=False)[1] is None
    with pytest.raises(ValueError, match=r"^candidates: points per dimension must be an integer"):
        candidate_grid([-1.0], [1.0], "abc")
    assert candidate_grid([-1.0], [1.0], 3.0).shape == (3, 1)


def test_the_oracle_holds_recorded_actions_near_the_data(transitions):
    """ModelFreeOracle with recorded actions as candidates (the sensor study's greedy step)
    and a support radius: LSPIf's policy at the samples' next states takes only actions
    within the radius of a sample, or a state's nearest one; without it, farther ones."""
    from mfal.model_free import ModelFreeOracle
    from ocp import quadratic_basis

    d, actions = transitions, transitions.u[::5]
    kw = {"candidates": actions, "refine": 0, "ridge": 1e-6}
    held = ModelFreeOracle(d, quadratic_basis(), QUADRATIC, d.x[:3], 3, (-6.7, 6.7),
                           support_radius=0.1, **kw)
    free = ModelFreeOracle(d, quadratic_basis(), QUADRATIC, d.x[:3], 3, (-6.7, 6.7), **kw)
    tree = cKDTree(QUADRATIC.scaled(np.hstack([d.x, d.u])))

    def distance(u):
        return tree.query(QUADRATIC.scaled(np.hstack([d.x_next, u])))[0]
    nearest = np.min([distance(np.full((d.M, 1), a)) for a in actions[:, 0]], axis=0)
    bound = np.maximum(0.1, nearest) + 1e-12
    chosen = []
    for oracle in (held, free):
        oracle((0.5, 0.5))
        chosen.append(distance(oracle.last.policy.next_actions[0]))
    np.testing.assert_array_less(chosen[0], bound)
    assert np.any(chosen[1] > bound)


def test_expert_values_of_another_size_than_the_oracles_basis_are_named():
    """A reviewer's case: two expert values with three ranges blamed the ranges."""
    class Oracle:
        cost_basis = type("Basis", (), {"size": 3})()

        def __call__(self, w):
            return np.zeros(3)
    with pytest.raises(ValueError, match=r"^expert_values: 2 values, but the oracle's cost "
                                         r"basis has 3 features"):
        mwal(Oracle(), [0.1, 0.2], ranges=[1.0, 1.0, 1.0])


def test_start_states_are_rows_for_both_oracles_and_the_expert():
    """A reviewer's case: a flat [0.1, 0.3] was one start for the model-based side and
    refused by the model-free one; both now want (K, nx), named in the message."""
    from models.wrist import wrist
    from mfal.model_based import ModelBasedOracle, expert_demonstrations
    from ocp.features import hitting_basis

    plant, basis = wrist(), hitting_basis()
    for make in (lambda s: ModelBasedOracle(plant, basis, s, 0.02, 25),
                 lambda s: expert_demonstrations(plant, basis, [0.6, 0.02, 0.38], s, 0.02, 25)):
        with pytest.raises(ValueError, match=r"^start_states: expected a 2-D array \(M, dim\), "
                                             r"got shape \(2,\)"):
            make([0.1, 0.3])
        with pytest.raises(ValueError, match=r"^start_states: expected 2 columns, got shape "
                                             r"\(2, 1\)"):
            make([[0.1], [0.3]])
    assert ModelBasedOracle(plant, basis, [[0.1, 0.0]], 0.02, 25).problems[0].x0.tolist() \
        == [0.1, 0.0]


def test_control_scale_given_as_one_pair_per_control_says_how_to_write_it():
    """A new user's slip: [(lo0, hi0), (lo1, hi1)] read as lo = (lo0, hi0), hi = (lo1, hi1)."""
    from mfal.product_basis import GaussianGrid, QuadraticInControls

    grid = GaussianGrid(([-1, -1], [1, 1]), 3)
    with pytest.raises(ValueError, match=r"^control_scale: need finite lo < hi in every "
                                         r"dimension, .* \(the pair is \(lo, hi\) of arrays, "
                                         r"e.g. \(\[0.0, 0.0\], \[1.0, 1.0\]\)"):
        QuadraticInControls(grid, 2, control_scale=[(0, 1), (0, 1)])
    assert QuadraticInControls(grid, 2, control_scale=([0, 0], [1, 1])).size > 0
