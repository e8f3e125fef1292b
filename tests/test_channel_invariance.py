"""Channel-independent subsampling and the greedy step over recorded actions.

The sensor study (Table II) compares channel combinations of one recording; these
pieces let every combination learn from the same transitions and keep the greedy
action on actions the data contains.
"""

import numpy as np
import pytest

from mfal.babbling import action_candidates, scaled_points, split_train_test, subsample_uniform
from mfal.demonstrations import Transitions
from mfal.greedy import GreedyStep
from mfal.product_basis import GaussianGrid, QuadraticInControls


def mixed_channels(M=3000, seed=0):
    """States, two activations and two different invertible channel mixings of them."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (M, 2))
    a = rng.uniform(0, 1, (M, 2))
    x_next = x + 0.02 * np.column_stack([x[:, 1], a[:, 0] - a[:, 1]])
    pair_a = a @ np.array([[1.0, 0.05], [0.05, 1.0]]).T
    pair_b = a @ np.array([[1.0, 0.05], [0.55, 0.45]]).T * [1.0, 1.3]
    return (Transitions(x, pair_a, x_next, 0.02), Transitions(x, pair_b, x_next, 0.02),
            Transitions(x, a[:, :1], x_next, 0.02))


def test_state_change_subsample_does_not_depend_on_the_channels():
    one, other, single = mixed_channels()
    picks = [subsample_uniform(tr, 400, np.random.default_rng(3), space="state-change")
             for tr in (one, other, single)]
    np.testing.assert_array_equal(picks[0], picks[1])
    np.testing.assert_array_equal(picks[0], picks[2])
    # the state-action space gives each channel set its own subsample
    a, b = (subsample_uniform(tr, 400, np.random.default_rng(3)) for tr in (one, other))
    assert len(set(a) & set(b)) < 300
    z = scaled_points(one, space="state-change")
    xd = (one.x_next - one.x) / one.dt
    np.testing.assert_allclose(z[:, 2:], (xd - xd.min(0)) / (xd.max(0) - xd.min(0)))
    train, test = split_train_test(other, 300, 50, np.random.default_rng(1), space="state-change")
    assert (train.M, test.M) == (300, 50)
    with pytest.raises(ValueError, match="space: must be one of state-action, state-change"):
        subsample_uniform(one, 10, np.random.default_rng(0), space="channels")


def test_action_candidates_are_recorded_actions_spread_over_the_record():
    _, mixed, _ = mixed_channels()
    cands = action_candidates(mixed, 64, np.random.default_rng(0))
    assert cands.shape == (64, 2)
    rows = {tuple(r) for r in mixed.u}
    assert all(tuple(c) in rows for c in cands)
    # spread: every quarter of the recorded parallelogram (in activation terms) is present
    a = np.linalg.solve(np.array([[1.0, 0.05], [0.55 * 1.3, 0.45 * 1.3]]), cands.T).T
    quarters = {(int(p > 0.5), int(q > 0.5)) for p, q in a}
    assert quarters == {(0, 0), (0, 1), (1, 0), (1, 1)}
    np.testing.assert_array_equal(cands, action_candidates(mixed, 64, np.random.default_rng(0)))
    with pytest.raises(ValueError, match=r"n: must be an integer in \[1, 3000\]"):
        action_candidates(mixed, 0, np.random.default_rng(0))


def test_closed_form_greedy_over_a_finite_action_set_is_its_exact_minimum():
    rng = np.random.default_rng(4)
    basis = QuadraticInControls(GaussianGrid(([-1, -1], [1, 1]), 3, 1.0), 2)
    states = rng.uniform(-1, 1, (50, 2))
    actions = rng.uniform(0, 1, (30, 2))
    theta = rng.standard_normal(basis.size)
    step = GreedyStep(basis, states, [0, 0], [1, 1], candidates=actions)
    u, phi, q = step(theta)
    brute = np.stack([basis(states, np.tile(a, (50, 1))) @ theta for a in actions], 1)
    np.testing.assert_allclose(q, brute.min(axis=1), rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(u, actions[brute.argmin(axis=1)])
    np.testing.assert_allclose(phi @ theta, q, rtol=1e-10, atol=1e-12)
    # the box QP can pick actions outside the set, and is never worse
    _, _, q_box = GreedyStep(basis, states, [0, 0], [1, 1])(theta)
    assert np.all(q_box <= q + 1e-12)
    with pytest.raises(ValueError, match="candidates: every candidate action must lie in the "
                                         "control box"):
        GreedyStep(basis, states, [0, 0], [1, 1], candidates=actions + 2.0)


def test_study_oracle_with_action_candidates_acts_only_on_recorded_actions():
    from ocp import hitting_basis
    from studies.mf_setup import model_free_oracle

    _, mixed, _ = mixed_channels(600)
    basis = hitting_basis(0.3, 0.01, 0.1)
    orc = model_free_oracle(mixed, basis, mixed.x[:3], 5,
                            {"basis": "quadratic_grid", "points": 3, "action_candidates": 25},
                            np.random.default_rng(0))
    v = orc([0.5, 0.03, 0.47])
    assert v.shape == (3,) and np.all(np.isfinite(v))
    recorded = {tuple(r) for r in mixed.u}
    acts = np.vstack([orc.last.policy.next_actions.reshape(-1, 2),
                      orc.last.policy.start_actions])
    assert all(tuple(a) in recorded for a in acts)
    assert len({tuple(a) for a in acts}) <= 25


def test_state_change_candidates_are_the_same_transitions_for_every_channel_set():
    one, other, single = mixed_channels()
    rows = []
    for tr in (one, other, single):
        cands = action_candidates(tr, 40, np.random.default_rng(7), space="state-change")
        index = {tuple(r): i for i, r in enumerate(tr.u)}
        rows.append(sorted(index[tuple(c)] for c in cands))
    assert rows[0] == rows[1] == rows[2] and len(set(rows[0])) == 40
    with pytest.raises(ValueError, match="space: must be one of action, state-change"):
        action_candidates(one, 5, np.random.default_rng(0), space="state-action")


def test_finite_action_set_reports_non_finite_coefficients_and_refuses_an_empty_set():
    basis = QuadraticInControls(GaussianGrid(([-1, -1], [1, 1]), 3, 1.0), 2)
    states = np.zeros((3, 2))
    step = GreedyStep(basis, states, [0, 0], [1, 1], candidates=np.array([[0.2, 0.3], [1, 0]]))
    theta = np.ones(basis.size)
    theta[0] = np.nan
    u, _, q = step(theta, features=False)
    assert np.all(np.isnan(u)) and np.all(np.isnan(q))
    with pytest.raises(ValueError, match="candidates: the action set is empty"):
        GreedyStep(basis, states, [0, 0], [1, 1], candidates=np.empty((0, 2)))


def test_action_candidates_option_stays_on_recorded_actions_and_excludes_candidates():
    from ocp import hitting_basis
    from studies.mf_setup import model_free_oracle

    _, mixed, _ = mixed_channels(600)
    basis, rng = hitting_basis(0.3, 0.01, 0.1), np.random.default_rng(0)
    lap = {"n_eigenvectors": 10, "k": 10, "kernel_width": 0.6, "reference": 60,
           "constant": True, "action_candidates": 16}   # refine would default to 2
    orc = model_free_oracle(mixed, basis, mixed.x[:3], 3, lap, rng)
    orc([0.5, 0.03, 0.47])
    recorded = {tuple(r) for r in mixed.u}
    acts = orc.last.policy.next_actions.reshape(-1, 2)
    assert all(tuple(a) in recorded for a in acts)
    with pytest.raises(ValueError,
                       match="^model_free: give candidates or action_candidates, not both"):
        model_free_oracle(mixed, basis, mixed.x[:3], 3, {**lap, "candidates": 5}, rng)


def test_whitening_keeps_the_signal_components_at_unit_variance():
    from mfal.channels import control_whitening
    rng = np.random.default_rng(4)
    a = rng.uniform(0, 1, (4000, 2))
    mixing = np.array([[1.0, 0.05], [0.05, 0.8], [0.7, 0.6]])
    u = a @ mixing.T + rng.normal(0, 1e-3, (4000, 3))  # three sensors of two muscles
    wh = control_whitening(u)
    assert wh.kept == 2 and wh.A.shape == (2, 3)
    assert wh.variances[2] / wh.variances[0] < 1e-4 < wh.variances[1] / wh.variances[0]
    s = wh(u)
    np.testing.assert_allclose(np.cov(s, rowvar=False), np.eye(2), atol=1e-10)
    np.testing.assert_allclose(s.mean(axis=0), 0.0, atol=1e-12)
    assert control_whitening(u, min_variance_ratio=1e-8).kept == 3
    np.testing.assert_array_equal(control_whitening(u).A, wh.A)  # deterministic signs
    bad = u[:5].copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="u: contains 1 non-finite"):
        control_whitening(bad)
    with pytest.raises(ValueError, match="at least 2"):
        control_whitening(u[:1])
    with pytest.raises(ValueError, match="min_variance_ratio"):
        control_whitening(u, min_variance_ratio=0.0)
    with pytest.raises(ValueError, match="do not vary"):
        control_whitening(np.ones((10, 2)))
    with pytest.raises(ValueError, match="u: expected 3 columns"):
        wh(u[:, :2])
    assert wh != control_whitening(u)  # identity, not an ambiguous array comparison


def test_mapped_monomials_of_fewer_components_than_channels_stay_exact():
    """k < nu: three channels of two activations, the whitening keeps two components."""
    from mfal.channels import control_whitening
    rng = np.random.default_rng(6)
    u = rng.uniform(0, 1, (500, 2)) @ np.array([[1.0, 0.05, 0.7], [0.05, 0.8, 0.6]])
    wh = control_whitening(u)
    assert wh.kept == 2
    grid = GaussianGrid(([-1.0, -2.0], [1.0, 2.0]), 3)
    basis = QuadraticInControls(grid, 3, control_scale=(u.min(0), u.max(0)),
                                control_map=wh.control_map,
                                control_state_basis=GaussianGrid(([-1.0, -2.0], [1.0, 2.0]), 2))
    assert basis.size == grid.size + (1 + 2 + 4) * 5 and "control_map=(A (2, 3)" in repr(basis)
    _assert_closed_form_matches(basis, rng.uniform([-1.0, -2.0], [1.0, 2.0], (30, 2)), u[:30],
                                rng)


def _assert_closed_form_matches(basis, x, u, rng):
    """``u' H u + g' u + c`` of the basis' quadratic form equals ``phi(x, u) . theta``."""
    theta = rng.normal(size=basis.size)
    H, g, c = basis.u_quadratic_form(x).coefficients(theta)
    q = np.einsum("pi,pij,pj->p", u, H, u) + np.einsum("pi,pi->p", g, u) + c
    np.testing.assert_allclose(q, basis(x, u) @ theta, rtol=1e-10, atol=1e-10)


def test_mapped_control_monomials_keep_the_closed_form_exact():
    from mfal.channels import control_whitening
    rng = np.random.default_rng(5)
    u = rng.uniform(0, 1, (300, 3)) @ rng.normal(size=(3, 3))
    wh = control_whitening(u)
    box = (u.min(axis=0), u.max(axis=0))
    grid = GaussianGrid(([-1.0, -2.0], [1.0, 2.0]), 3)
    basis = QuadraticInControls(grid, 3, control_scale=box, control_map=wh.control_map)
    x = rng.uniform([-1.0, -2.0], [1.0, 2.0], (40, 2))
    uu = u[:40]
    _assert_closed_form_matches(basis, x, uu, rng)
    # the monomials are those of the whitened controls, cross terms times sqrt(2)
    s = wh(uu)
    psi = grid(x, np.zeros((40, 0)))
    m = np.stack([np.ones(40), s[:, 0], s[:, 1], s[:, 2], s[:, 0] ** 2,
                  np.sqrt(2) * s[:, 0] * s[:, 1], np.sqrt(2) * s[:, 0] * s[:, 2], s[:, 1] ** 2,
                  np.sqrt(2) * s[:, 1] * s[:, 2], s[:, 2] ** 2], axis=1)
    np.testing.assert_allclose(basis(x, uu), np.einsum("ps,pc->psc", psi, m).reshape(40, -1),
                               rtol=1e-12, atol=1e-12)
    for bad, match in (((np.eye(2), np.zeros(3)), r"A must be \(k, 3\)"),
                       ((np.zeros((2, 3)), np.zeros(3)), "full row rank"),
                       ((np.full((1, 3), np.nan), np.zeros(3)), "NaN"),
                       (np.eye(3), "pair")):
        with pytest.raises(ValueError, match=match):
            QuadraticInControls(grid, 3, control_scale=box, control_map=bad)


def test_whitened_controls_make_the_oracle_independent_of_the_channel_mixing():
    """Table II's premise: sensor sets that see the same muscles must teach the same cost.
    Two invertible mixings of two activations and a third, redundant channel give one
    v(w) with whitened controls (to rounding), and different ones without."""
    from ocp import hitting_basis
    from studies.mf_setup import model_free_oracle
    one, other, _ = mixed_channels(M=1500)
    a = one.u @ np.linalg.inv(np.array([[1.0, 0.05], [0.05, 1.0]]).T)
    three = Transitions(one.x, np.column_stack([one.u, a @ np.array([0.3, 0.9]) * 1.7 + 0.1]),
                        one.x_next, one.dt)
    starts = np.array([[-0.3, 0.0], [0.0, 0.0], [0.3, 0.0]])
    w = np.array([0.5, 0.03, 0.47])
    values = {}
    for whiten in (False, True):
        opts = {"basis": "quadratic_grid", "points": 5, "ridge": 2e-2, "action_candidates": 32,
                "action_candidates_space": "state-change", "whiten_controls": whiten}
        values[whiten] = np.array([
            model_free_oracle(tr, hitting_basis(), starts, 10, opts, np.random.default_rng(0))(w)
            for tr in (one, other, three)])
    assert np.abs(values[True] - values[True][0]).max() < 1e-10
    assert np.abs(values[False] - values[False][0]).max() > 1e-3
    with pytest.raises(ValueError, match="whiten_controls must be true or false"):
        model_free_oracle(one, hitting_basis(), starts, 10,
                          {"basis": "quadratic_grid", "whiten_controls": "yes"},
                          np.random.default_rng(0))
    with pytest.raises(ValueError, match="whiten_min_variance needs whiten_controls"):
        model_free_oracle(one, hitting_basis(), starts, 10,
                          {"basis": "quadratic_grid", "whiten_min_variance": 1e-2},
                          np.random.default_rng(0))
    with pytest.raises(ValueError, match="whiten_min_variance must be in"):
        model_free_oracle(one, hitting_basis(), starts, 10,
                          {"basis": "quadratic_grid", "whiten_controls": True,
                           "whiten_min_variance": "x", "action_candidates": 8},
                          np.random.default_rng(0))
    # the box of raw channel ranges is not invariant (and mostly off the whitened plane)
    with pytest.raises(ValueError, match="whiten_controls needs action_candidates"):
        model_free_oracle(one, hitting_basis(), starts, 10,
                          {"basis": "quadratic_grid", "whiten_controls": True},
                          np.random.default_rng(0))
