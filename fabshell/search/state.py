"""The search's plain data: its records, states, warm starts, results and stops."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..core.assignment import Assignment
from ..elements.metrics import Metrics
from ..elements.molds import MoldSet


class Candidate(NamedTuple):
    """A candidate merge of two sets: set b into set a.

    The sets are named by one orbit of each (``orbit_a``, ``orbit_b``: orbits keep
    their identity as sets merge); ``distance`` is their shape descriptors'
    distance (candidates sort nearest first); set b's slot ``(j + order) % 4``
    (``(order - j) % 4`` when ``flip``) matches set a's slot j."""

    distance: float
    orbit_a: int
    orbit_b: int
    order: int
    flip: bool


@dataclass(frozen=True)
class SearchRecord:
    """One attempt of the search."""

    k: int
    feasible: bool
    metrics: dict
    seconds: float
    merges: int
    note: str
    optimizer_worst: dict = field(default_factory=dict)
    at_s: float = float("nan")  # wall clock since the search began, when the attempt ended
    # the reported tolerance missed by the most: measured, or, for an attempt
    # given up and not measured, by the optimizer's last point in units of the
    # reported tolerances
    missed_most: str | None = None

    @property
    def binding(self) -> str | None:
        """What failed an infeasible attempt: the reported tolerance it missed by the
        most (``missed_most``), else — every one met — the internal target the
        optimizer missed by the most (the collapse guard, say); None for a kept
        attempt."""
        if self.feasible:
            return None
        if self.missed_most is not None:
            return self.missed_most
        bad = {k: v for k, v in self.optimizer_worst.items() if v > 1.0}
        return max(bad, key=bad.get) if bad else None

    def to_dict(self) -> dict:
        return {
            "k": self.k,
            "feasible": self.feasible,
            "metrics": self.metrics,
            "seconds": self.seconds,
            "merges_tried": self.merges,
            "note": self.note,
            "optimizer_worst": self.optimizer_worst,
            "binding": self.binding,
            "at_s": self.at_s,
        }


@dataclass(frozen=True)
class SearchState:
    """A partition of the orbits into sets with the geometry that makes it congruent."""

    orbit_label: np.ndarray  # (n_orbits,) set of each orbit, 0..k-1
    orbit_perm: np.ndarray  # (n_orbits, 4): slot j of the set is the rep face's vertex perm[j]
    x: np.ndarray  # (n, 3) vertices
    slot_bevels: np.ndarray  # (k, 4)

    @property
    def k(self) -> int:
        return int(self.orbit_label.max()) + 1


@dataclass(frozen=True)
class WarmStart:
    """A earlier answer to start the search from (e.g. the package of a stricter run).

    Face level, as a package stores it: ``labels (N,)`` set of each face,
    ``perm (N, 4)`` face vertex of each mold slot, ``vertices (n, 3)``,
    ``slot_bevels (k, 4)`` (rad), ``source`` what it came from (for the record).
    """

    labels: np.ndarray
    perm: np.ndarray
    vertices: np.ndarray
    slot_bevels: np.ndarray
    source: str
    faces: np.ndarray | None = None  # (N, 4) the mesh it was made on, checked when given
    faired: bool | None = None  # whether its shell was faired (None: not recorded)


@dataclass(frozen=True)
class SearchResult:
    state: SearchState
    assignment: Assignment
    molds: MoldSet
    metrics: Metrics
    records: list
    established: str
    feasible: bool
    seconds: float
    n_orbits: int
    rounds: int
    extra: dict = field(default_factory=dict)
    # earlier states the search kept, newest (smallest k) first, not the answer:
    # what the pipeline steps back to when the answer's package misses a tolerance
    # measured on its final solids (after the joints' setbacks, which the search
    # estimates from its unset-back solids)
    earlier: tuple[SearchState, ...] = ()
    # the attempts the search read, in order (fabshell.search.journal.Journal): what
    # a later run resumes from
    journal: object = None

    @property
    def k(self) -> int:
        return self.state.k


@dataclass(frozen=True)
class Stop:
    """When a stage of the search stops: at a time of the monotonic clock
    (``time.perf_counter()``) or once it has read ``attempts`` optimized
    attempts (None: no such limit), whichever comes first.  The attempt count
    does not depend on the machine's speed: a search cut only by it gives the
    same answer anywhere (``max_attempts``)."""

    clock_s: float
    attempts: int | None = None

    def reached(self, attempts_read: int) -> bool:
        return self.attempts_reached(attempts_read) or time.perf_counter() > self.clock_s

    def attempts_reached(self, attempts_read: int) -> bool:
        return self.attempts is not None and attempts_read >= self.attempts

    def earlier(self, other: Stop) -> Stop:
        """Whichever of the two comes first, in each of its limits."""
        limits = [a for a in (self.attempts, other.attempts) if a is not None]
        return Stop(min(self.clock_s, other.clock_s), min(limits) if limits else None)


@dataclass
class PathBook:
    """One search path's bookkeeping of its rounds and final passes (mutable: the
    search updates it as it goes; a path that ends keeps its own, and the best
    path's is what the answer reports).

    Pair keys map to the ``version`` (kept merges so far on this path) of the
    geometry an event happened on: ``failed`` (and ``tries``, how often),
    ``near_miss`` (measured, not given up), ``heavy_failed`` (the heavier
    damping failed too), ``other_failed`` (the other least squares failed too),
    ``whole_failed`` (with ``local_merges``: the whole shell's problem failed too);
    ``missed_by``: how far the pair's last single attempt missed, in units of the
    reported tolerances (0 kept).  ``reach``: nearest sets per set in the final
    pass; ``pass_complete``: reach -> seconds at which the pass at
    ``pass_complete_k`` was complete.  ``carried_version`` / ``heavy_found_last``:
    the earlier near misses carried into the next pass after the heavier damping
    found a merge.  ``guarded``: the path's least squares for single merges."""

    guarded: bool
    reach: int
    failed: dict = field(default_factory=dict)
    tries: dict = field(default_factory=dict)
    missed_by: dict = field(default_factory=dict)
    near_miss: dict = field(default_factory=dict)
    heavy_failed: dict = field(default_factory=dict)
    other_failed: dict = field(default_factory=dict)
    whole_failed: dict = field(default_factory=dict)
    version: int = 0
    carried_version: int = -1
    heavy_found_last: bool = False
    pass_complete: dict = field(default_factory=dict)
    pass_complete_k: int = -1


class InBook:
    """An attribute of :class:`MergeSearch` that reads and writes its current
    :class:`PathBook`'s field ``name`` (the search's code reads ``self.failed``;
    the path's bookkeeping is one object that a path keeps)."""

    def __init__(self, name: str):
        self.name = name

    def __get__(self, obj, owner=None):
        return self if obj is None else getattr(obj.book, self.name)

    def __set__(self, obj, value) -> None:
        setattr(obj.book, self.name, value)
