"""The sweep engine: a local Dask cluster gives exactly the local pool's results."""
import operator

import numpy as np
import pytest

from kw_walker.basin import compute_basin
from kw_walker.model import SimConfig
from kw_walker.params import PRESETS
from kw_walker.sweep import SweepError, run_tasks
from kw_walker.terrain_mc import rough_terrain

P = PRESETS["default"]
GRID = dict(dq1=(-1.5, -0.7), dq2=(-1.0, 2.0), n=(6, 7), max_steps=25, chunk=5)


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=40) as c:
        yield c


def test_results_in_task_order_and_callback_per_task():
    seen = []
    out = run_tasks(operator.neg, list(range(7)), workers=2, on_result=lambda i, r: seen.append((i, r)))
    assert out == [-i for i in range(7)]
    assert sorted(seen) == [(i, -i) for i in range(7)]
    with pytest.raises(SweepError, match="workers"):
        run_tasks(operator.neg, [1], workers=0)


def test_basin_on_local_dask_cluster_equals_local_pool(cluster):
    pool = compute_basin(P, SimConfig(), workers=2, **GRID)
    dask = compute_basin(P, SimConfig(), scheduler=cluster.scheduler_address, **GRID)
    assert pool.walks("fall").any()
    np.testing.assert_array_equal(dask.outcome, pool.outcome)
    np.testing.assert_array_equal(dask.steps, pool.steps)


def test_rough_terrain_on_local_dask_cluster_equals_local_pool(cluster):
    kw = dict(trials=6, cap=20, seed=4, chunk=4)
    pool = rough_terrain(P, SimConfig(), [0.002, 0.006], workers=2, **kw)
    dask = rough_terrain(P, SimConfig(), [0.002, 0.006], scheduler=cluster.scheduler_address, **kw)
    np.testing.assert_array_equal(dask.steps, pool.steps)
    assert dask.stats == pool.stats


def test_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(SweepError, match="tcp://127.0.0.1:9"):
        run_tasks(operator.neg, [1, 2], scheduler="tcp://127.0.0.1:9", connect_timeout=1.0)
