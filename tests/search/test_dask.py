"""The k search on a real Dask cluster (``distributed``): a local scheduler with two
worker processes on loopback gives the answer of this machine's process pool, to
the bit; so does a scheduler reached by its tcp:// address."""

from __future__ import annotations

import pytest
from search.test_search import _search, same_answer

from fabshell.errors import InputError
from fabshell.params import RunParameters

BUDGET = 25  # attempts: c2-48's search is cut in its final pass


@pytest.fixture(scope="module")
def pool_answer():
    return _search(2, max_attempts=BUDGET).run()


def test_a_local_dask_cluster_gives_the_process_pools_answer(pool_answer):
    s = _search(2, max_attempts=BUDGET, scheduler="local")
    said = []
    s.progress = said.append
    r = s.run()
    assert any("attempts on the Dask cluster at local" in line for line in said)
    same_answer(r, pool_answer)
    assert s._pool is None  # the cluster is closed with the search
    assert any("side by side" in rec.note for rec in r.records)


def test_a_scheduler_by_its_address_gives_the_same_answer(pool_answer):
    from distributed import Client, LocalCluster, get_task_stream

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        with Client(address) as client, get_task_stream(client) as stream:
            r = _search(2, max_attempts=BUDGET, scheduler=address).run()
        ran = [t for t in stream.data if str(t.get("key", "")).startswith("_in_worker")]
        assert len({t["worker"] for t in ran}) == 2  # both workers ran attempts
    same_answer(r, pool_answer)


def test_a_bad_scheduler_is_named():
    with pytest.raises(InputError, match="scheduler = 'cluster7'"):
        RunParameters(scheduler="cluster7")
    s = _search(2, max_attempts=BUDGET, scheduler="tcp://127.0.0.1:9")
    with pytest.raises(InputError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        s.run()
