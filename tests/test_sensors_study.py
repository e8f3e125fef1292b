"""The sensor-placement study end to end: simulated files -> loader -> preprocessing ->
cross-validated subsample -> model-free MWAL -> MACCEPA plans, through the runner."""

import numpy as np

from studies.runner import run_study


def test_sensor_study_runs_from_files_and_records_table_two(tmp_path):
    summary = run_study("sensors", methods=["u1+u2"], trials=1, seed=3, out=tmp_path,
                        jobs=1, progress=False,
                        settings={"mwal": {"max_iterations": 3, "tol": 1e-6},
                                  "cross_validation": {"threshold": 1.0, "max_retries": 1}})
    entry = summary["methods"]["u1+u2"]
    w = np.array(entry["weights"]["mean"])
    assert w.shape == (3,) and np.all(w > 0) and abs(w.sum() - 1) < 1e-9
    assert entry["cv_retries"]["mean"] in (0, 1)
    assert np.isfinite(entry["td_error"]["mean"])
    assert entry["hit_error_maccepa"]["mean"] < 90
    assert "(u1, u2)" in (tmp_path / "table.md").read_text()
