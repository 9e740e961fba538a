"""The redesign's guard (issue 25): the k search gives the same answer, to the bit.

Runs fixed searches under attempt budgets (``max_attempts``, so the clock never
cuts them: ``max_seconds`` is set far above what they take) and compares each
answer's k, sets (orbit labels and correspondences), vertices and bevels, as
SHA-256 digests of their bytes, with those recorded in
``tests/data/search_guard.json``::

    .venv/bin/python tests/guard_search.py record   # before a redesign
    .venv/bin/python tests/guard_search.py check    # after each of its commits

Not part of the test suite: the digests are of one machine's floating point
(another CPU's BLAS kernels may round differently), and the six runs take
about six minutes.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

GUARD = Path(__file__).parent / "data" / "search_guard.json"
# c2-768 is the one of these the 120 s budget cuts today: about as many attempts
# as it reads in 120 s on this machine (measured, docs/benchmarks.md)
ATTEMPTS_C2_768 = 5500  # it read 5,531 in 120 s on 2026-12-18 (k = 100)

# (label, case, parameters): attempt budgets chosen so that each search runs
# about as far as it does today within the default 120 s on this machine
RUNS = [
    ("c2-48", "c2-48", {"max_attempts": 1000}),
    ("c2-192", "c2-192", {"max_attempts": 2000}),
    ("c2-768", "c2-768", {"max_attempts": ATTEMPTS_C2_768}),
    ("c1-384", "c1-384", {"max_attempts": 2000}),
    ("c2-192 --paths 4", "c2-192", {"max_attempts": 2000, "search_paths": 4}),
    ("c2-192 --guarded", "c2-192", {"max_attempts": 2000, "guarded_merges": True}),
]


def digest(a) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def fingerprint(case: str, params: dict) -> dict:
    from fabshell.io.inputs import load_case
    from fabshell.params import RunParameters
    from fabshell.pipeline import run_shell

    t = time.perf_counter()
    r = run_shell(load_case(case), RunParameters(max_seconds=1e5, workers=2, **params))
    st = r.search.state
    return {
        "k": int(st.k),
        "attempts": r.search.extra["final_pass"]["attempts"],
        "orbit_label": digest(np.asarray(st.orbit_label, np.int64)),
        "orbit_perm": digest(np.asarray(st.orbit_perm, np.int64)),
        "search_vertices": digest(np.asarray(st.x, np.float64)),
        "bevels": digest(np.asarray(st.slot_bevels, np.float64)),
        "final_vertices": digest(np.asarray(r.optimized.vertices, np.float64)),
        "final_molds": digest(np.asarray(r.molds.molds, np.float64)),
        "feasible": bool(r.metrics.feasible),
        "seconds": round(time.perf_counter() - t, 1),
        "established": r.search.established,
    }


def main(argv: list[str]) -> int:
    mode = argv[0] if argv else "check"
    recorded = json.loads(GUARD.read_text()) if GUARD.is_file() else {}
    out, bad = {}, []
    for label, case, params in RUNS:
        fp = fingerprint(case, params)
        out[label] = {"params": params, **fp}
        if mode == "check":
            ref = recorded[label]
            keys = [k for k in fp if k not in ("seconds", "established")]
            diff = [k for k in keys if fp[k] != ref[k]]
            print(
                f"{label}: k = {fp['k']} ({fp['seconds']} s) "
                + (f"DIFFERS in {diff}" if diff else "same")
            )
            if diff:
                bad.append(label)
        else:
            print(
                f"{label}: k = {fp['k']}, {fp['attempts']} attempts, {fp['seconds']} s", flush=True
            )
    if mode == "record":
        GUARD.parent.mkdir(exist_ok=True)
        GUARD.write_text(json.dumps(out, indent=1) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
