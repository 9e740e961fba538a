"""The final pass's bookkeeping (a mixin of :class:`~fabshell.search.merge.MergeSearch`).

Its order (near misses carried from an earlier pass first), its last stage
(every candidate once more with the other least squares), how far a failed
merge missed, and which pairs failed.
"""

from __future__ import annotations

from ..optim import (
    excess,
)
from .state import (
    SearchRecord,
    SearchState,
)


class FinalPass:
    """Order and bookkeeping of the final pass of single merges."""

    @property
    def _other_lsq(self) -> str:
        """The name of the least squares the path's single merges do not use."""
        return "default" if self.guarded else "guarded"

    def nearest_failed(self, st: SearchState, failed: dict) -> tuple[list, list[bool]]:
        """The candidates of the 2-nearest pass on ``st``, in its order of shape, and
        for each whether ``failed`` (a pair key -> geometry version book) holds it
        as failed on this geometry."""
        cands = self.candidates(st, {}, self.tuning.verify_neighbors)
        return cands, [failed.get(self.pair_key(st, c), -1) == self.version for c in cands]

    def _not_failed(self, st: SearchState, failed: dict) -> list:
        """The 2-nearest pass's candidates on ``st`` that ``failed`` does not hold as
        failed on this geometry: the final pass's last stage with the path's other
        least squares (``other_failed``), once every pair of sets has been tried,
        or with ``local_merges`` its whole-shell stage (``whole_failed``), once
        every local attempt of the pass failed."""
        cands, gone = self.nearest_failed(st, failed)
        return [c for c, g in zip(cands, gone, strict=True) if not g]

    def carried_near_misses(self, st: SearchState, cands: list) -> list:
        """The final pass's first tries on a new geometry after the heavier damping found
        the last merge: the next few candidates (in order) that were near misses on an
        earlier geometry (measured and failed with the default damping) and have
        not failed the heavier damping since, nor been tried on this geometry."""
        out = []
        for c in cands:
            key = self.pair_key(st, c)
            miss = self.near_miss.get(key, -1)
            if (
                0 <= miss != self.version
                and self.heavy_failed.get(key, -1) < miss
                and self.failed.get(key, -1) != self.version
            ):
                out.append(c)
                if len(out) == self.tuning.carried_per_pass * max(1, self.workers):
                    break
        return out

    def final_pass_order(self, st: SearchState, cands: list) -> list:
        """The final pass's order of its candidate merges: those never tried alone
        first, in their order of shape, then the others by how far their last
        attempt missed, nearest first (a stable sort; ``missed_by``).

        Only the order: the pass still tries every candidate before it widens.
        Measured on c2-768 (one process, 150 s): of four final-pass sweeps that
        ended in a success, three succeeded with a merge never tried alone,
        after 23, 48 and 70 failures in order of shape (6, 40 and 67 of them
        already tried), and one with a merge that had missed by 1.2 times on an
        earlier geometry, after 42 failures: third by this order.  On whole
        120 s searches no clear effect either way (docs/experiments.md).
        """
        return sorted(cands, key=lambda c: self.missed_by.get(self.pair_key(st, c), -1.0))

    def _missed(self, new: SearchState | None, rec: SearchRecord) -> float:
        """How far an attempt missed (``missed_by``): 0 kept, else its largest optimizer
        violation in units of the reported tolerances; degenerate elements last."""
        if new is not None:
            return 0.0
        if not rec.optimizer_worst:
            return float("inf")
        return excess(rec.optimizer_worst, dict(self.opt.give_up_limits))

    def _fail(self, st: SearchState, c) -> None:
        key = self.pair_key(st, c)
        self.failed[key] = self.version
        self.tries[key] = self.tries.get(key, 0) + 1
