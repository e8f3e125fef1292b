"""ILQG from several threads at once (a Dask worker with ``nthreads > 1``) gives the serial results.

The compiled passes are shared; each thread has its own workspace of bound buffers
(``ocp.ilqg_loop``), because a CasADi ``FunctionBuffer`` is not re-entrant.
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from models import maccepa, wrist
from ocp import OCP, hitting_basis, solve_ilqg


def _problems():
    basis = hitting_basis(np.deg2rad(30.0), 0.01, 0.15)
    out = []
    for plant, options in ((wrist(), {}), (maccepa(), {"second_order": "rhs"})):
        for q0 in np.deg2rad([-20.0, 0.0, 20.0]):
            x0 = [q0, 0.0] if plant.nx == 2 else [q0, 0.0, q0, 0.0, 0.0, 0.0]
            out.append((OCP(plant, basis, [0.5, 0.03, 0.47], x0, 0.02, 25), options))
    return out


def _solve(item):
    problem, options = item
    r = solve_ilqg(problem, **options)
    return r.success, r.iterations, r.cost, r.u.copy(), r.K.copy()


@pytest.mark.parametrize("native", [True, False])  # the C loop, or Python's through ctypes
def test_ilqg_from_four_threads_matches_serial_bit_for_bit(native):
    items = [(problem, {**options, "native": native}) for problem, options in _problems()]
    serial = [_solve(item) for item in items]
    assert all(s[0] for s in serial) and min(s[1] for s in serial) > 5  # real solves
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(_solve, items * 4))
    for i, got in enumerate(threaded):
        want = serial[i % len(items)]
        assert got[:3] == want[:3], (i, got[:3], want[:3])
        assert np.array_equal(got[3], want[3]) and np.array_equal(got[4], want[4])
