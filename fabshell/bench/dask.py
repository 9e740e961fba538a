"""``fabshell bench dask``: attempts per second through the forked pool and a local
Dask cluster against the number of worker processes, and the data each attempt
sends (issue 29), the table in ``docs/benchmarks.md``.

From the state a search of the case reaches with a fixed attempt budget (one
worker), the first candidates of its 2-nearest final pass are each tried alone,
all of them (none stops the others), through each pool; the attempts per
second are over the whole stream, the pool's start and the search's scatter
counted apart.  The sizes are of the pickles Dask sends: the search once per
worker, then per attempt its task (state and merges) and its result.
"""

from __future__ import annotations

import json
import pickle
import sys
import time
from pathlib import Path

from .common import child, machine, publish

# case -> (attempts to the state, attempts streamed)
DASK_CASES = {"c2-768": (300, 60), "c2-3072": (400, 24)}


def _stream(pool, st, groups, lsq: bool) -> float:
    """Seconds to run every group's attempt through ``pool``, at most 3 per worker
    in flight (as the final pass runs them)."""
    from collections import deque

    from ..search.workers import _attempt_in_worker

    ahead = 3 * max(1, getattr(pool, "n_workers", None) or pool._max_workers)
    todo, pending = iter(groups), deque()
    t = time.perf_counter()
    while True:
        while len(pending) < ahead:
            grp = next(todo, None)
            if grp is None:
                break
            pending.append(pool.submit(_attempt_in_worker, st, grp, "bench", None, lsq))
        if not pending:
            break
        pending.popleft().result()
    return time.perf_counter() - t


def dask_one(name: str) -> dict:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from ..search import workers
    from ..search.dask_pool import DaskPool
    from .local import _search

    to_state, n = DASK_CASES[name]
    s = _search(name, max_attempts=to_state)
    st = s.run().state
    groups = [s.with_mirror(st, c) for c in s.candidates(st, set(), 2)[:n]]
    task = len(pickle.dumps((st, groups[0], "bench", None, s.guarded)))
    result_bytes = None
    rows = []
    for w in (1, 2):
        workers.WORKER_SEARCH = s
        pool = ProcessPoolExecutor(w, mp_context=mp.get_context("fork"))
        secs = _stream(pool, st, groups, s.guarded)
        pool.shutdown()
        rows.append({"pool": "forked processes", "workers": w, "seconds": secs})
        t = time.perf_counter()
        dp = DaskPool("local", w)
        started = time.perf_counter() - t
        t = time.perf_counter()
        dp.send(s)
        sent = time.perf_counter() - t
        secs = _stream(dp, st, groups, s.guarded)
        if result_bytes is None:  # what one attempt sends back
            from ..search.workers import _attempt_in_worker

            out = dp.submit(_attempt_in_worker, st, groups[0], "bench", None, s.guarded).result()
            result_bytes = len(pickle.dumps(out))
        dp.close()
        rows.append(
            {
                "pool": "Dask, local cluster",
                "workers": w,
                "seconds": secs,
                "start_s": started,
                "scatter_s": sent,
            }
        )
    return {
        "case": name,
        "N": int(s.mesh.n_faces),
        "k_state": int(st.k),
        "attempts": n,
        "rows": rows,
        "search_bytes": len(pickle.dumps(s)),
        "task_bytes": task,
        "result_bytes": result_bytes,
    }


def bench_dask(cases=None, md: str | None = None, quiet: bool = False) -> int:
    results = []
    for name in cases or list(DASK_CASES):
        if not quiet:
            print(f"bench dask {name} ...", file=sys.stderr, flush=True)
        results.append(child("dask-one", name))
        Path("bench/out").mkdir(parents=True, exist_ok=True)
        Path("bench/out/dask.json").write_text(json.dumps(results, indent=1))
    lines = [
        f"Measured by `fabshell bench dask` on {time.strftime('%Y-%m-%d')}; machine: {machine()}.",
        "",
        "Single merges of a search's 2-nearest final pass, each tried alone, streamed through "
        "the pool three per worker ahead; the Dask cluster is `LocalCluster` on loopback, one "
        "thread per worker process.",
        "",
        "| case, state | pool | workers | attempts | attempts / s | cluster start s | "
        "search scattered s |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        for row in r["rows"]:
            extra = (
                f"{row['start_s']:.1f} | {row['scatter_s']:.2f}" if "start_s" in row else "- | -"
            )
            lines.append(
                f"| {r['case']} (N = {r['N']}), k = {r['k_state']} | {row['pool']} | "
                f"{row['workers']} | {r['attempts']} | {r['attempts'] / row['seconds']:.2f} | "
                f"{extra} |"
            )
    lines += ["", "| case | search sent once per worker | per attempt: task | result |"]
    lines += ["|---|---:|---:|---:|"]
    for r in results:
        lines.append(
            f"| {r['case']} | {r['search_bytes'] / 1e6:.1f} MB | {r['task_bytes'] / 1e3:.0f} kB | "
            f"{r['result_bytes'] / 1e3:.0f} kB |"
        )
    return publish(lines, md, "docs/benchmarks.md", "dask")
