"""Output folders written whole or not at all (SPEC section 9).

Everything goes into a hidden staging folder next to the target; only when
all of it is written is the staging folder renamed into place (a rename
within one file system is atomic).  A run that fails or is killed leaves
the target as it was; stale staging folders of dead processes are removed
the next time.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..errors import ExportError

_STAGING = ".{name}.partial-{pid}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _clean_stale(final: Path) -> None:
    prefix = f".{final.name}.partial-"
    if not final.parent.is_dir():
        return
    for p in final.parent.iterdir():
        if p.name.startswith(prefix):
            try:
                pid = int(p.name[len(prefix) :])
            except ValueError:
                continue
            if not _pid_alive(pid):
                shutil.rmtree(p, ignore_errors=True)


def check_writable(final: str | os.PathLike, force: bool) -> Path:
    """Raise :class:`ExportError` now if ``final`` exists and ``force`` is not set."""
    final = Path(final)
    if final.exists() and not force:
        raise ExportError(f"{final} already exists; pass --force to replace it")
    if final.exists() and not final.is_dir():
        raise ExportError(f"{final} exists and is not a folder")
    return final


@contextmanager
def staged_directory(final: str | os.PathLike, force: bool = False) -> Iterator[Path]:
    """Yield an empty staging folder; on success it replaces ``final``.

    ``final`` must not exist unless ``force``.  On an exception the staging
    folder is deleted and ``final`` is untouched.
    """
    final = check_writable(final, force)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot create {final.parent}: {exc.strerror or exc}") from exc
    _clean_stale(final)
    stage = final.parent / _STAGING.format(name=final.name, pid=os.getpid())
    if stage.exists():
        shutil.rmtree(stage)
    try:
        stage.mkdir()
    except OSError as exc:
        raise ExportError(f"cannot write in {final.parent}: {exc.strerror or exc}") from exc
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    old = None
    if final.exists():
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        os.replace(final, old)
    os.replace(stage, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
