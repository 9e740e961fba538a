"""Which set (mold) each face belongs to, and how its vertices map onto the mold's slots.

The one piece of state every stage after clustering shares: the search
changes it, the optimizer and the metrics read it, the package writes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Assignment:
    """Which cluster each face belongs to, and how its vertices map onto the cluster's slots.

    ``labels (N,)`` in 0..k-1; ``perm (N, 4)``: slot j of a face's cluster (the
    mold's vertex j) is the face's vertex ``perm[f, j]``; a cyclic shift, or
    (``flip[f]``, prism elements with ``allow_flip`` only) a reversed one: the
    element is its mold turned over.
    """

    labels: np.ndarray
    perm: np.ndarray
    k: int
    flip: np.ndarray | None = None

    @classmethod
    def from_shifts(cls, labels, shift, k, flip=None) -> Assignment:
        """Slot j <-> face vertex ``(j + shift) % 4``, or ``(shift - j) % 4`` where ``flip``."""
        j = np.arange(4)[None, :]
        shift = np.asarray(shift)[:, None]
        perm = (j + shift) % 4
        if flip is not None and np.any(flip):
            perm = np.where(np.asarray(flip)[:, None], (shift - j) % 4, perm)
        return cls(
            np.asarray(labels), perm, int(k), None if flip is None else np.asarray(flip, bool)
        )

    @property
    def flipped(self) -> np.ndarray:
        return np.zeros(len(self.labels), bool) if self.flip is None else self.flip

    def slot_vertices(self, faces: np.ndarray) -> np.ndarray:
        """``(N, 4)``: vertex ids of each face in slot order."""
        return np.take_along_axis(faces, self.perm, axis=1)

    def corner_slot(self) -> np.ndarray:
        """``(N, 4)``: the mold vertex slot that face vertex j is (its vertical edge is the
        mold's vertical edge of that slot, flipped or not)."""
        return np.argsort(self.perm, axis=1)

    def side_slot(self) -> np.ndarray:
        """``(N, 4)``: the mold edge (slot a -> a + 1) that face side j (vertex j -> j+1) is."""
        inv = np.argsort(self.perm, axis=1)  # face vertex -> slot
        nxt = np.roll(inv, -1, axis=1)
        return np.where(self.flipped[:, None], nxt, inv)

    def to_mold_order(self, V: np.ndarray) -> np.ndarray:
        """Element vertices ``(N, 8, 3)`` in their mold's order.

        Mold vertex j (bottom) and 4 + j (top) correspond to the element's
        bottom and top vertex ``perm[f, j]``; a flipped element (prism,
        ``allow_flip``) is its mold turned over, so its bottom and top swap.
        """
        bottom = np.take_along_axis(V[:, :4], self.perm[..., None], axis=1)
        top = np.take_along_axis(V[:, 4:], self.perm[..., None], axis=1)
        fl = self.flipped[:, None, None]
        return np.concatenate([np.where(fl, top, bottom), np.where(fl, bottom, top)], axis=1)
