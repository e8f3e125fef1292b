"""Regression tests of review 3 (findings 1-8 of the review of the numerical core), one
section per finding: each test failed on the code before its fix."""

import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from models import point_mass
from ocp import OCP, quadratic_basis, solve_dms

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
W_LQR = np.array([0.8, 0.2])

# ---------------------------------------------------------------- 1. DMS from two threads

THREADED_DMS = textwrap.dedent("""
    import threading
    import numpy as np
    from models import wrist
    from ocp import OCP, hitting_basis, solve_dms
    plant, basis = wrist(), hitting_basis(Z=0.01, eps=0.15)
    problems = [OCP(plant, basis, [0.5, 0.03, 0.47], [np.deg2rad(q), 0], 0.02, 25)
                for q in (-20, 0, 20)]
    sequential = [solve_dms(p).cost for p in problems]
    costs = {0: [], 1: []}
    def work(i):
        for _ in range(4):
            costs[i].append([solve_dms(p).cost for p in problems])
    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    print(repr(sequential))
    print(repr(costs[0] + costs[1]))
""")


def test_dms_from_two_threads_gives_the_sequential_costs():
    # one shared IPOPT instance killed the interpreter (SIGSEGV/SIGABRT, 5 of 5 runs): run the
    # threads in a child process so that a crash fails this test instead of the whole session
    env = {**os.environ, "PYTHONPATH": ROOT}
    run = subprocess.run([sys.executable, "-c", THREADED_DMS], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.strip().splitlines()
    sequential, threaded = eval(lines[-2]), eval(lines[-1])  # reprs of float lists
    assert len(threaded) == 8 and all(np.isfinite(sequential))
    assert sequential[1] < -0.4  # the hit from 0 deg is a real solution (cost -0.49)
    for costs in threaded:
        assert costs == sequential


def test_each_thread_has_its_own_dms_solver():
    import ocp.dms

    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 4)
    ipopt = dict(ocp.dms._DEFAULT_IPOPT)
    mine = ocp.dms._solver(problem, ipopt)
    assert ocp.dms._solver(problem, ipopt) is mine  # cached within the thread
    other = []
    thread = threading.Thread(target=lambda: other.append(ocp.dms._solver(problem, ipopt)))
    thread.start()
    thread.join()
    assert other[0] is not mine


def test_unknown_ipopt_option_names_the_field():
    problem = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 3)
    with pytest.raises(ValueError, match="ipopt_options: No such IPOPT option: foo"):
        solve_dms(problem, foo=1)
