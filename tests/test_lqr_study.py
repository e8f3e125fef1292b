"""The LQR study (Table I) end to end through the runner: exact methods agree, the
wrong model is visibly wrong, and the graph-Laplacian method comes within a few 1e-2."""

import numpy as np
import pytest
from lqr_reference import wrong_model_fixed_point

from studies.runner import run_study

W_STAR = np.array([0.8, 0.2])


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    # DMS solves the same OCPs as ILQG (the study default); it keeps this test independent.
    return run_study("lqr", methods=["mb_correct", "mb_incorrect", "mf_poly", "mf_laplacian_300",
                                         "mf_plan_300"],
                     trials=2, seed=1, out=tmp_path_factory.mktemp("lqr"), jobs=1,
                     settings={"solver": "dms"}, progress=False)


def _weights(summary, method):
    return np.array(summary["methods"][method]["weights"]["values"])


def test_polynomial_model_free_equals_model_based_correct(summary):
    mb, mf = _weights(summary, "mb_correct"), _weights(summary, "mf_poly")
    assert len(mb) == 1, "mb_correct is seed-independent: one run stands for all trials"
    np.testing.assert_allclose(mf, np.broadcast_to(mb, mf.shape), atol=1e-4)
    np.testing.assert_allclose(mb, np.broadcast_to(W_STAR, mb.shape), atol=1e-6)


def test_incorrect_model_is_identifiably_wrong(summary):
    # with m = 0.02 the weights stay identifiable: the 0.8 x b model errs by 0.047, MWAL's
    # fixed point under the study's ranges, from Riccati (the study's DMS run: within 1e-6)
    from studies import lqr
    s = lqr.SETTINGS
    reference = wrong_model_fixed_point(s["true_weights"], s["mwal"]["ranges"], s["mass"],
                                        s["incorrect_input_scale"])
    err = np.array(summary["methods"]["mb_incorrect"]["weight_error"]["values"])
    np.testing.assert_allclose(err, np.linalg.norm(reference - W_STAR), atol=1e-6)


def test_laplacian_weight_error_level(summary):
    # Measured (seed 1, trials 0-1, L = 300 nodes): 0.042, 0.011; over 50 trials (seed 0)
    # 0.016 +- 0.012 (paper 0.010 +- 0.013).  The sparse k = 30 graph with 20 eigenvectors erred by
    # 0.68 and 0.28 here (the vertex w = (1, 0)): this guards the full graph's accuracy.
    err = np.array(summary["methods"]["mf_laplacian_300"]["weight_error"]["values"])
    assert np.all(np.isfinite(err))
    assert err.max() < 0.08
    assert err.mean() < 0.05


def test_planning_on_the_grid_basis_recovers_the_weights_at_300_samples(summary):
    # Issue 6's LQR goal: M = 300 as good as the paper's M = 900 (0.0036 +- 0.0039).  The plan
    # needs the point mass's linear step in the features' span, which the grid's linear terms
    # give; measured here 7.1e-6 and 5.7e-6 (seed 1), 7e-6 +- 4e-6 over 20 trials (seed 0)
    entry = summary["methods"]["mf_plan_300"]
    err = np.array(entry["weight_error"]["values"])
    assert err.shape == (2,) and np.all(err < 5e-5)
    # the value error is left where the iterates' Riccati controls leave the data's box
    # (measured 2.63e-3 here; 2.64e-3 over 50 trials)
    assert np.all(np.array(entry["value_error"]["values"]) < 4e-3)
    assert entry["plan_failures"]["mean"] == 0


def test_the_table_counts_runs_at_the_iteration_cap(summary):
    from studies import lqr
    text = lqr.table(summary)
    assert "| iterations | runs at the iteration cap |" in text
    converged = summary["methods"]["mb_correct"]["converged"]["values"]
    row = next(line for line in text.splitlines() if line.startswith("| mb_correct |"))
    assert row.endswith(f"| {sum(not c for c in converged)} / {len(converged)} |")


def test_the_error_plot_draws_the_laplacian_against_m_and_the_plan_at_300(summary, tmp_path):
    import matplotlib.pyplot as plt

    from studies import figures
    drawn = []
    real = plt.Axes.plot

    def spy(ax, *args, **kw):
        drawn.append(kw.get("label", ""))
        return real(ax, *args, **kw)

    plt.Axes.plot = spy
    try:
        path = figures.plot_lqr_error_vs_samples(summary, tmp_path)
    finally:
        plt.Axes.plot = real
    assert path.exists() and path.stat().st_size > 10_000
    # one star per panel for the plan, at its own error
    plan = [label for label in drawn if label.startswith("planning on the predicted paths")]
    err = summary["methods"]["mf_plan_300"]["weight_error"]["mean"]
    assert len(plan) == 2 and plan[1].endswith(f"{1e3 * err:.1e}")
