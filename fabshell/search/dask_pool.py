"""The k search's attempts on a Dask cluster (``distributed``), when one machine
is not enough: ``scheduler = "local"`` starts a cluster of ``workers`` processes
on this machine, ``scheduler = "tcp://HOST:PORT"`` uses a running one.

:class:`DaskPool` stands where the forked process pool stands
(:meth:`MergeSearch._worker_pool`): ``submit(fn, *args)`` returns a future
with ``result()`` and ``cancel()``, and the search reads the results in order of
the candidates, so the answer is the one of the local pool, to the bit
(``tests/search/test_dask.py``).  The search itself (the shell, the design
surface, their caches: :meth:`MergeSearch.__getstate__`) goes to the workers
once, scattered when the pool is made; each task sends only its state and
merges.  A worker needs fabshell installed, the same version as the client.
"""

from __future__ import annotations

from ..errors import InputError
from . import workers


def _in_worker(search, fn, *args):
    """Run ``fn`` (a function of :mod:`fabshell.search.workers`) in a Dask worker,
    with the search it was scattered with as the worker's search."""
    workers.WORKER_SEARCH = search
    return fn(*args)


class DaskPool:
    """The search's attempts on a Dask cluster (see the module docstring).

    ``address``: ``"local"`` or a scheduler's address; ``n_workers``: the processes of
    a local cluster.  Raises :class:`InputError` when ``distributed`` is missing or
    the scheduler cannot be reached."""

    def __init__(self, address: str, n_workers: int):
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise InputError(
                f"scheduler = {address!r} needs Dask's distributed ({exc}): "
                "pip install 'fabshell[dask]'"
            ) from None
        self.cluster = None
        try:
            if address == "local":
                self.cluster = LocalCluster(
                    n_workers=max(1, n_workers),
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                )
                self.client = Client(self.cluster)
            else:
                self.client = Client(address, timeout=30)
        except (OSError, TimeoutError) as exc:
            self.close()
            raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.search = None

    @property
    def n_workers(self) -> int:
        """The threads of every worker of the cluster (attempts that run at once)."""
        return max(1, sum(self.client.nthreads().values()))

    def send(self, search) -> None:
        """The search to every worker, once (its state: :meth:`MergeSearch.__getstate__`)."""
        self.search = self.client.scatter(search, broadcast=True, hash=False)

    def submit(self, fn, *args):
        return self.client.submit(_in_worker, self.search, fn, *args, pure=False)

    def shutdown(self, cancel_futures: bool = True) -> None:
        self.close()

    def close(self) -> None:
        for part in (getattr(self, "client", None), self.cluster):
            if part is not None:
                part.close()
        self.cluster = None
