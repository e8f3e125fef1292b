"""Auxiliary transitions for simulation studies and the oracle's input checks."""

import numpy as np
import pytest

from mfal.bases import GraphLaplacian, Polynomial
from mfal.demonstrations import Transitions
from mfal.model_free import ModelFreeOracle
from models import point_mass, wrist
from ocp import hitting_basis, quadratic_basis
from studies.auxiliary import auxiliary_transitions


def test_auxiliary_data_is_seeded_and_follows_the_plant():
    plant = wrist()
    a = auxiliary_transitions(plant, 0.02, 40, np.random.default_rng(5),
                              state_box=([-0.5, -10], [1.0, 30]))
    b = auxiliary_transitions(plant, 0.02, 40, np.random.default_rng(5),
                              state_box=([-0.5, -10], [1.0, 30]))
    np.testing.assert_array_equal(a.x_next, b.x_next)
    assert np.all((a.u >= 0) & (a.u <= 1)) and np.all(a.x[:, 1] >= -10) and a.dt == 0.02
    step = plant.discretize(0.02)
    np.testing.assert_allclose(np.asarray(step(a.x[3], a.u[3])).ravel(), a.x_next[3], rtol=1e-12)


def test_auxiliary_bad_input():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="^control_box:"):
        auxiliary_transitions(point_mass(), 0.02, 5, rng, state_box=([0, 0], [1, 1]))
    with pytest.raises(ValueError, match="^state_box:"):
        auxiliary_transitions(wrist(), 0.02, 5, rng, state_box=([0, 0, 0], [1, 1]))
    with pytest.raises(ValueError, match="^samples:"):
        auxiliary_transitions(wrist(), 0.02, 0, rng, state_box=([0, 0], [1, 1]))


def test_oracle_bad_input():
    rng = np.random.default_rng(0)
    data = auxiliary_transitions(wrist(), 0.02, 60, rng, state_box=([-0.5, -10], [1.0, 30]))
    lap = GraphLaplacian(10, k=5, reference=40, rng=rng, scale=([-0.5, -10, 0, 0], [1, 30, 1, 1]))
    starts = np.zeros((2, 2))
    with pytest.raises(ValueError, match="^value_basis: takes 3 inputs"):
        ModelFreeOracle(data, hitting_basis(), Polynomial.paper_lqr(), starts, 5, ([0, 0], [1, 1]))
    with pytest.raises(ValueError, match="^start_states: expected 2 columns"):
        ModelFreeOracle(data, hitting_basis(), lap, np.zeros((2, 3)), 5, ([0, 0], [1, 1]))
    with pytest.raises(ValueError, match=r"^transitions\.x_next: contains 2 non\-finite"):
        Transitions(data.x, data.u, np.where(np.arange(60)[:, None] == 3, np.nan, data.x_next),
                    0.02)
    oracle = ModelFreeOracle(data, hitting_basis(), lap, starts, 5, ([0, 0], [1, 1]))
    with pytest.raises(ValueError, match="^weights: basis 'hitting' has 3 features"):
        oracle([0.5, 0.5])
    with pytest.raises(ValueError, match="^action: the oracle has not been called"):
        oracle.action(0, starts)
    w = np.array([0.6, 0.02, 0.38])
    v = oracle(w)
    assert v.shape == (3,) and np.all(np.isfinite(v)) and oracle.calls == 1
    # unclipped, LSTDf of the greedy policy is linear in the cost: w.v is LSPIf's own V_0
    # (measured 4.9e-15 relative; the Laplacian's default clip breaks it: -0.0026 vs -0.020)
    plain = ModelFreeOracle(data, hitting_basis(), lap, starts, 5, ([0, 0], [1, 1]),
                            clip_values=False)
    v_plain = plain(w)
    assert np.mean(plain.last.policy.start_values) == pytest.approx(w @ v_plain, rel=1e-12)
    assert oracle.action(4, starts).shape == (2, 2)
    with pytest.raises(ValueError, match="^t: must be in"):
        oracle.action(1.7, starts)  # not truncated to pi_1
    with pytest.raises(TypeError, match="^value_basis: expected a ValueBasis"):
        ModelFreeOracle(data, hitting_basis(), None, starts, 5, ([0, 0], [1, 1]))
    with pytest.raises(ValueError, match="^control_bounds: a candidate search needs finite"):
        ModelFreeOracle(data, quadratic_basis(), lap, starts, 5, (-np.inf, np.inf))


def test_halton_design_is_seeded_inside_the_box_and_covers_it_more_evenly():
    from scipy.stats import qmc

    plant, box = wrist(), ([-1.6, -10.0], [1.0, 35.0])
    a = auxiliary_transitions(plant, 0.02, 256, np.random.default_rng(3), state_box=box,
                              design="halton")
    b = auxiliary_transitions(plant, 0.02, 256, np.random.default_rng(3), state_box=box,
                              design="halton")
    np.testing.assert_array_equal(a.x, b.x)
    lo, hi = np.r_[box[0], 0.0, 0.0], np.r_[box[1], 1.0, 1.0]
    z = (np.hstack([a.x, a.u]) - lo) / (hi - lo)
    assert z.min() >= 0 and z.max() <= 1
    iid = auxiliary_transitions(plant, 0.02, 256, np.random.default_rng(3), state_box=box)
    z_iid = (np.hstack([iid.x, iid.u]) - lo) / (hi - lo)
    assert qmc.discrepancy(z) < 0.5 * qmc.discrepancy(z_iid)
    with pytest.raises(ValueError, match="^design:"):
        auxiliary_transitions(plant, 0.02, 8, np.random.default_rng(0), state_box=box,
                              design="sobol")
