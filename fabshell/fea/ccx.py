"""Running CalculiX (``ccx``) on a model and reading what it printed.  I/O only.

:func:`run_ccx` runs ``ccx -i model`` in the model's folder (a clear
:class:`~fabshell.errors.SolverError` when ccx is not installed or fails);
:func:`read_dat` reads the blocks of ``model.dat`` (``*NODE PRINT`` /
``*EL PRINT``) into arrays.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

from ..errors import SolverError

_HEADER = re.compile(r"^\s*(?P<what>.+?) for set (?P<set>\S+) and time\s+(?P<time>\S+)")


def ccx_path() -> str:
    """The ``ccx`` executable, or a :class:`SolverError` saying how to install it."""
    exe = shutil.which("ccx") or shutil.which("ccx_2.20") or shutil.which("calculix")
    if exe is None:
        raise SolverError(
            "CalculiX is not installed (no ccx on PATH): on Debian or Ubuntu "
            "`sudo apt-get install calculix-ccx`, elsewhere see calculix.de"
        )
    return exe


def run_ccx(folder: Path, job: str = "model", threads: int | None = None) -> dict:
    """Run ``ccx -i job`` in ``folder``; returns ``{"seconds", "max_rss_mb", "log"}``.

    The log goes to ``folder/ccx.log``.  ccx exits 0 even on some errors, so its
    log is searched for ``*ERROR`` too."""
    exe = ccx_path()
    env = None
    if threads:
        import os

        env = dict(os.environ, OMP_NUM_THREADS=str(threads), CCX_NPROC_EQUATION_SOLVER=str(threads))
    t0 = time.perf_counter()
    with open(folder / "ccx.log", "w", encoding="utf-8") as log:
        proc = subprocess.Popen(
            [exe, "-i", job], cwd=folder, stdout=log, stderr=subprocess.STDOUT, env=env
        )
        try:
            _, status, usage = _wait(proc)
        except BaseException:  # interrupted: CalculiX must not run on in a deleted folder
            proc.kill()
            proc.wait()
            raise
    seconds = time.perf_counter() - t0
    text = (folder / "ccx.log").read_text(encoding="utf-8", errors="replace")
    errors = [line.strip() for line in text.splitlines() if "*ERROR" in line]
    if status != 0 or errors or not (folder / f"{job}.dat").is_file():
        detail = "; ".join(errors[:3]) or f"exit status {status}"
        raise SolverError(
            f"CalculiX failed on {folder / (job + '.inp')}: {detail} (see {folder / 'ccx.log'})"
        )
    return {"seconds": seconds, "max_rss_mb": usage.ru_maxrss / 1024.0, "log": text}


def _wait(proc):
    import os

    pid, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return pid, proc.returncode, usage


def read_dat(path: Path) -> dict[tuple[str, str], list[list[str]]]:
    """``{(what, set): rows}`` of a ``.dat`` file: ``what`` the block's title (e.g.
    ``"forces (fx,fy,fz)"``, ``"total force (fx,fy,fz)"``, ``"displacements
    (vx,vy,vz)"``, ``"stresses (elem, integ.pnt.,sxx,syy,szz,sxy,sxz,syz)"``),
    rows its lines split into words.  The last step's blocks win."""
    blocks: dict[tuple[str, str], list[list[str]]] = {}
    rows = None
    for line in Path(path).read_text(encoding="utf-8", errors="replace").splitlines():
        m = _HEADER.match(line)
        if m:
            rows = blocks.setdefault((m["what"].strip(), m["set"]), [])
            rows.clear()
            continue
        if rows is not None and line.strip():
            rows.append(line.split())
    return blocks


def node_vectors(blocks: dict, what_prefix: str, nset: str, n_nodes: int) -> np.ndarray:
    """A per-node block (``forces``, ``displacements``) as ``(n_nodes, 3)``, zero where
    the block has no row."""
    for (what, s), rows in blocks.items():
        if s == nset and what.startswith(what_prefix):
            out = np.zeros((n_nodes, 3))
            if rows:
                a = np.array(rows, float)
                out[a[:, 0].astype(int) - 1] = a[:, 1:4]
            return out
    raise SolverError(f"model.dat has no {what_prefix} block for set {nset}")


def stresses(blocks: dict, elset: str = "EALL") -> tuple[np.ndarray, np.ndarray]:
    """``(cells (points,) 0-based, tensors (points, 6) Pa)`` (sxx, syy, szz, sxy, sxz,
    syz) at every integration point printed for ``elset``."""
    for (what, s), rows in blocks.items():
        if s == elset and what.startswith("stresses"):
            a = np.array(rows, float).reshape(-1, 8)
            return a[:, 0].astype(np.int64) - 1, a[:, 2:8]
    raise SolverError(f"model.dat has no stress block for set {elset}")
