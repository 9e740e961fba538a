"""The search's journal: every attempt it read, in order, so that a search can be
resumed with a larger attempt budget and give the answer of a search given that
budget from the start.

The search is deterministic without a clock (``max_attempts``, see
``docs/search.md``): its path depends only on what its attempts returned.  The
journal stores, per attempt read, a digest of the attempt's inputs (the state
it starts from, the merges, the least squares' settings), its records, the
sets a failed batch found violated, and for a kept attempt a digest of the
state it made.  A resumed search runs its loop again from the orbits; each
attempt it asks for whose digest is the journal's next one is answered from
the journal when it failed (no optimization), and optimized again when it was
kept (the states are not stored: the vertices of every kept state would make
the file grow with the shell times k), the new state's digest checked against
the journal's.  The first attempt that differs (another code version, other
parameters) ends the replay; from there the search optimizes as usual.  So a
resumed run costs the kept attempts again, not the failed ones (most of a
search), and its answer is the one-run answer to the bit.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .state import SearchRecord, SearchState

JOURNAL_FORMAT = 1


def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            a = np.ascontiguousarray(p)
            h.update(str((a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b"|")
    return h.hexdigest()[:32]


def state_digest(st: SearchState) -> str:
    """A digest of a search state: its sets, correspondences, vertices and bevels, to the bit."""
    return _digest(st.orbit_label, st.orbit_perm, st.x, st.slot_bevels)


def attempt_key(
    st: SearchState, pairs, give_up: bool, mu0, guarded: bool, whole: bool = False
) -> str:
    """A digest of an attempt's inputs: the state it starts from, its merges
    (``pairs``, :class:`~fabshell.search.state.Candidate` tuples) and the settings
    that change its result (the least squares', the whole shell's problem)."""
    merges = [tuple(map(repr, c)) for c in pairs]
    return _digest(
        state_digest(st), merges, bool(give_up), mu0, bool(guarded and give_up), bool(whole)
    )


def _record_to_json(rec: SearchRecord) -> dict:
    return {
        "k": rec.k,
        "feasible": rec.feasible,
        "metrics": rec.metrics,
        "seconds": rec.seconds,
        "merges": rec.merges,
        "note": rec.note,
        "optimizer_worst": rec.optimizer_worst,
        "at_s": rec.at_s,
        "missed_most": rec.missed_most,
    }


@dataclass(frozen=True)
class JournalEntry:
    """One attempt read: ``key`` (:func:`attempt_key`), ``kept`` the digest of the
    state it made (None: it failed), its ``records`` and, for a failed batch,
    the indices of its merges that :meth:`~fabshell.search.attempts.Attempts.implicated`
    found violated."""

    key: str
    kept: str | None
    records: tuple[SearchRecord, ...]
    implicated: tuple[int, ...] | None = None

    def to_json(self) -> dict:
        return {
            "key": self.key,
            "kept": self.kept,
            "records": [_record_to_json(r) for r in self.records],
            "implicated": None if self.implicated is None else list(self.implicated),
        }

    @staticmethod
    def from_json(d: dict) -> JournalEntry:
        recs = tuple(SearchRecord(**r) for r in d["records"])
        imp = d.get("implicated")
        return JournalEntry(d["key"], d["kept"], recs, None if imp is None else tuple(imp))


class Journal:
    """The attempts of one search in the order it read them, and, when resuming,
    those of an earlier search being replayed (:meth:`take`).

    ``fingerprint``: a digest of what the search's path depends on besides its
    attempts (:func:`search_fingerprint`); a journal is replayed only by a search
    with the same one."""

    def __init__(
        self, fingerprint: str, replay: list[JournalEntry] | None = None, source: str = ""
    ):
        self.fingerprint = fingerprint
        self.source = source
        self.entries: list[JournalEntry] = []
        self._replay = list(replay or [])
        self.replayed = 0  # entries answered from the journal (failed attempts)
        self.recomputed = 0  # kept entries optimized again and found the same
        self.departed_at: int | None = None  # entry where the replay stopped early

    def check(self, fingerprint: str) -> None:
        """:class:`InputError` unless this journal is of a search with ``fingerprint``."""
        if fingerprint != self.fingerprint:
            raise InputError(
                f"--resume: {self.source or 'the journal'} is the search of another shell, other "
                "search parameters or another fabshell (only max_attempts, max_seconds and the "
                "workers may change when resuming); run without --resume"
            )

    @property
    def replaying(self) -> bool:
        return len(self.entries) < len(self._replay) and self.departed_at is None

    def take(self, key: str) -> JournalEntry | None:
        """The journal's next entry if it is the attempt of ``key`` (and the replay
        goes on), else None (and the replay ends here)."""
        if not self.replaying:
            return None
        entry = self._replay[len(self.entries)]
        if entry.key != key:
            self.departed_at = len(self.entries)
            return None
        return entry

    def add(self, entry: JournalEntry) -> None:
        self.entries.append(entry)

    def confirm_kept(self, entry: JournalEntry, new: SearchState | None) -> bool:
        """Whether the kept attempt optimized again made the journal's state; when
        not, the replay ends."""
        same = new is not None and state_digest(new) == entry.kept
        if same:
            self.recomputed += 1
        else:
            self.departed_at = len(self.entries)
        return same

    def summary(self) -> dict:
        """What a resumed search took from its journal (for the manifest)."""
        return {
            "journal_attempts": len(self._replay),
            "replayed_failed": self.replayed,
            "recomputed_kept": self.recomputed,
            "departed_at": self.departed_at,
        }

    # ------------------------------------------------------------ files
    def to_json(self) -> dict:
        return {
            "format": JOURNAL_FORMAT,
            "fingerprint": self.fingerprint,
            "entries": [e.to_json() for e in self.entries],
        }

    @staticmethod
    def from_json(doc: dict, source: str = "") -> Journal:
        """The journal of :meth:`to_json` (``ValueError``/``KeyError`` when it is not one)."""
        if doc.get("format") != JOURNAL_FORMAT:
            raise ValueError(f"journal format {doc.get('format')!r}, this fabshell reads 1")
        journal = Journal(str(doc["fingerprint"]), source=source)
        journal.entries = [JournalEntry.from_json(e) for e in doc["entries"]]
        return journal


def _code_digest() -> str:
    root = Path(__file__).resolve().parents[1]
    return _digest(
        *[(str(f.relative_to(root)), f.read_bytes()) for f in sorted(root.rglob("*.py"))]
    )


# parameters that do not change the search's path when no clock cuts it
_BUDGET_KEYS = ("max_seconds", "max_attempts", "workers", "scheduler")


def search_fingerprint(mesh, params, start=None) -> str:
    """A digest of what a search's path depends on besides its attempts: the
    planarized shell, every run parameter but the budget and the workers, the
    warm start, and fabshell's code (every module's source: a journal of other
    code would replay failures that code may not have)."""
    p = {k: v for k, v in params.to_dict().items() if k not in _BUDGET_KEYS}
    parts = [_code_digest(), mesh.vertices, mesh.faces, mesh.tags, json.dumps(p, sort_keys=True)]
    if start is not None:
        parts += [start.labels, start.perm, start.vertices, start.slot_bevels]
    return _digest(*parts)
