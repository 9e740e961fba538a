"""Child entry of the benchmarks: ``python -m fabshell.bench KIND ARGS`` prints one JSON row."""

import json
import sys

from .dask import dask_one
from .export import export_one
from .fea import fea_one
from .files import files_one
from .formfind import formfind_one
from .joints import joints_one
from .local import local_one
from .optimizer import optimizer_one
from .polish import polish_one
from .runs import run_one

if __name__ == "__main__":
    kind, *rest = sys.argv[1:]
    if kind == "formfind-one":
        print(json.dumps(formfind_one(*rest)))
    elif kind == "optimizer-one":
        print(json.dumps(optimizer_one(*rest), default=float))
    elif kind == "export-one":
        print(json.dumps(export_one(*rest), default=float))
    elif kind == "joints-one":
        print(json.dumps(joints_one(*rest), default=float))
    elif kind == "polish-one":
        print(json.dumps({"rows": polish_one(*rest)}, default=float))
    elif kind == "fea-one":
        print(json.dumps(fea_one(*rest), default=float))
    elif kind == "files-one":
        print(json.dumps(files_one(*rest), default=float))
    elif kind == "dask-one":
        print(json.dumps(dask_one(*rest), default=float))
    elif kind == "local-one":
        print(json.dumps(local_one(*rest), default=float))
    elif kind == "run-one":
        print(json.dumps(run_one(*rest), default=float))
    else:
        raise SystemExit(f"unknown benchmark {kind}")
