"""The search's journal on disk: ``search-journal.json.gz`` in a package, what
``fabshell run --resume`` reads (:mod:`fabshell.search.journal`)."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

from ..errors import InputError
from ..search.journal import Journal

JOURNAL_FILE = "search-journal.json.gz"


def write_journal(path: str | Path, journal: Journal) -> None:
    """Write ``journal`` to ``path`` (gzip'd JSON, floats to the bit)."""
    with gzip.open(path, "wt", encoding="utf-8") as fh:
        json.dump(journal.to_json(), fh, separators=(",", ":"))


def read_journal(folder: str | Path) -> Journal:
    """The journal of the package in ``folder``, to resume its search from (the
    search checks it is its own: :meth:`Journal.check`).  :class:`InputError`
    naming the file when it is missing or unreadable."""
    path = Path(folder) / JOURNAL_FILE
    if not path.is_file():
        raise InputError(
            f"--resume {folder}: no {JOURNAL_FILE} there (every package fabshell run writes "
            "keeps the journal of its search)"
        )
    try:
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            return Journal.from_json(json.load(fh), str(path))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"--resume: {path} cannot be read: {exc}") from exc
