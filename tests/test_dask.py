"""Trials on a Dask cluster give the same summary as local processes for the same seed."""

import json

import pytest

from studies.runner import run_study

distributed = pytest.importorskip("distributed")

METHODS = ["mb_correct", "mf_poly"]
SETTINGS = {"solver": "dms", "mwal": {"max_iterations": 40, "tol": 1e-9, "ranges": [3.0, 2.0]}}


def _strip(summary):
    s = json.loads(json.dumps(summary))
    for m in s["methods"].values():
        m.pop("wall_time_s")
    return s


def test_dask_local_cluster_matches_local_run(tmp_path):
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        on_dask = run_study("lqr", methods=METHODS, trials=2, seed=7, out=tmp_path / "dask",
                            scheduler=cluster.scheduler_address, settings=SETTINGS,
                            progress=False)
        # half the trials done locally, the rest resumed on the cluster
        run_study("lqr", methods=METHODS, trials=1, seed=7, out=tmp_path / "mixed", jobs=1,
                  settings=SETTINGS, progress=False)
        mixed = run_study("lqr", methods=METHODS, trials=2, seed=7, out=tmp_path / "mixed",
                          scheduler=cluster.scheduler_address, settings=SETTINGS,
                          progress=False)
        # a trial that raises on the cluster: the others are saved, the failure is named
        import numpy as np
        from test_runner import FLAKY
        from studies.runner import TrialsFailed, trial_seed

        bad = round(np.random.default_rng(trial_seed(0, 1)).random(), 12)
        with pytest.raises(TrialsFailed, match="1 of 3 trials failed.*a trial 1: ValueError"):
            run_study(FLAKY, trials=3, out=tmp_path / "flaky", settings={"fail_draws": [bad]},
                      scheduler=cluster.scheduler_address, progress=False)
        assert sorted(p.name for p in (tmp_path / "flaky" / "trials" / "a").glob("*.json")) \
            == ["0000.json", "0002.json"]
    local = run_study("lqr", methods=METHODS, trials=2, seed=7, out=tmp_path / "local", jobs=1,
                      settings=SETTINGS, progress=False)
    assert _strip(on_dask) == _strip(local) == _strip(mixed)
    # mb_correct is seed-independent (one run), mf_poly runs per trial
    assert len(list((tmp_path / "dask" / "trials").glob("*/*.json"))) == 1 + 2


def test_the_planning_learner_learns_the_same_weights_on_dask_as_locally(tmp_path):
    """mf_plan amplifies the last bits of BLAS's sums (L-BFGS-B, then MWAL): with the
    machine's thread count locally and one on Dask's workers its weights differed by 1e-4,
    until every trial ran with one BLAS thread (studies.executors.single_threaded)."""
    settings = {"mwal": {"max_iterations": 30, "tol": 1e-6}}
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        on_dask = run_study("wrist", methods=["mf_plan"], trials=1, seed=3,
                            out=tmp_path / "dask", scheduler=cluster.scheduler_address,
                            settings=settings, progress=False)
    local = run_study("wrist", methods=["mf_plan"], trials=1, seed=3, out=tmp_path / "local",
                      jobs=1, settings=settings, progress=False)
    assert on_dask["methods"]["mf_plan"]["weights"] == local["methods"]["mf_plan"]["weights"]
