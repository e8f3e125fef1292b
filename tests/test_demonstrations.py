"""Demonstration and transition containers, files, and feature expectations (eq. 5)."""

import numpy as np
import pytest

import ocp
from mfal import Demonstrations, Transitions, feature_expectations, load_demonstrations


def test_feature_expectations_by_hand():
    # two 2-step trajectories of a 1-D state, control u; dt = 0.5
    x = np.array([[[1.0], [2.0], [3.0]], [[0.0], [0.0], [-1.0]]])
    u = np.array([[[1.0], [2.0]], [[0.0], [3.0]]])
    basis = ocp.quadratic_basis()
    ve = feature_expectations(Demonstrations(x, u, 0.5), basis)
    # terminal x^2: (9 + 1)/2; running sum u^2 dt: ((1 + 4) + (0 + 9)) * 0.5 / 2
    np.testing.assert_allclose(ve, [5.0, 3.5])


def test_hitting_features_by_hand():
    basis = ocp.hitting_basis(target=0.5, Z=0.1, eps=0.01)
    x = np.array([[[0.0, 0.0], [0.1, 10.0], [0.52, 20.0]]])
    u = np.zeros((1, 2, 2))
    ve = feature_expectations(Demonstrations(x, u, 0.1), basis)
    eff = (abs(0.1 * 100.0) - 3 * 0.01 / 8) * 0.1 * 2        # |Z qddot|_eps, qddot = 100
    np.testing.assert_allclose(ve, [0.02 - 3 * 0.01 / 8, -20.0, eff])


@pytest.mark.parametrize("x,u,dt,match", [
    (np.full((2, 3, 2), np.nan), np.zeros((2, 2, 1)), 0.1, "non-finite"),
    (np.zeros((2, 3, 2)), np.zeros((2, 3, 1)), 0.1, r"\(K, N\+1, nx\)"),
    (np.zeros((2, 3, 2)), np.zeros((2, 2, 1)), 0.0, "dt"),
    (np.zeros((2, 3, 2)), np.zeros((2, 2, 1)), np.nan, "dt"),
    (np.zeros((3, 2)), np.zeros((2, 1)), 0.1, "3-D"),
    ([np.zeros((3, 2)), np.zeros((4, 2))], np.zeros((2, 2, 1)), 0.1, "ragged"),
])
def test_bad_demonstrations(x, u, dt, match):
    with pytest.raises(ValueError, match=match):
        Demonstrations(x, u, dt)


def test_bad_transitions():
    with pytest.raises(ValueError, match="transitions.x_next"):
        Transitions(np.zeros((3, 2)), np.zeros((3, 1)), np.full((3, 2), np.inf), 0.1)
    with pytest.raises(ValueError, match="must agree"):
        Transitions(np.zeros((3, 2)), np.zeros((4, 1)), np.zeros((3, 2)), 0.1)


def test_transition_costs_match_trajectory_features():
    basis = ocp.hitting_basis()
    rng = np.random.default_rng(0)
    x = rng.normal(size=(1, 6, 2))
    u = rng.uniform(size=(1, 5, 2))
    tr = Transitions(x[0, :-1], u[0], x[0, 1:], 0.02)
    xi = basis.evaluate(x, u, 0.02)[0]
    np.testing.assert_allclose(tr.running_costs(basis).sum(axis=0), xi[2:])
    np.testing.assert_allclose(tr.terminal_costs(basis)[-1], xi[:2])


def test_npz_and_csv_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    d = Demonstrations(rng.normal(size=(3, 5, 2)), rng.normal(size=(3, 4, 2)), 0.02)
    d.save(tmp_path / "d.npz")
    e = load_demonstrations(tmp_path / "d.npz")
    np.testing.assert_array_equal(d.x, e.x)
    saved = d.save(tmp_path / "plain")          # numpy appends .npz; save says where
    assert saved == tmp_path / "plain.npz"
    np.testing.assert_array_equal(load_demonstrations(saved).u, d.u)
    lines = ["# dt=0.02", "trajectory,step,x0,x1,u0,u1"]
    for k in range(3):
        for t in range(5):
            us = ",".join(repr(float(v)) for v in d.u[k, t]) if t < 4 else ","
            lines.append(f"{k},{t},{float(d.x[k, t, 0])!r},{float(d.x[k, t, 1])!r},{us}")
    (tmp_path / "d.csv").write_text("\n".join(lines) + "\n")
    f = load_demonstrations(tmp_path / "d.csv")
    np.testing.assert_array_equal(d.u, f.u)
    assert f.dt == 0.02
    (tmp_path / "bad.csv").write_text("trajectory,step\n")
    with pytest.raises(ValueError, match="dt="):
        load_demonstrations(tmp_path / "bad.csv")
    np.savez(tmp_path / "miss.npz", x=d.x)
    with pytest.raises(ValueError, match="missing"):
        load_demonstrations(tmp_path / "miss.npz")


@pytest.mark.parametrize("steps", [[0, 1, 1, 2], [0, 2, 3], [1, 2, 3]])
def test_csv_steps_must_run_from_zero_without_gaps_or_repeats(tmp_path, steps):
    lines = ["# dt=0.02", "trajectory,step,x0,u0"]
    lines += [f"0,{t},{0.1 * t},{'' if i == len(steps) - 1 else 1.0}" for i, t in enumerate(steps)]
    (tmp_path / "d.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="steps must run 0..N"):
        load_demonstrations(tmp_path / "d.csv")
