"""The k_min search: the fewest sets of congruent elements that meet every tolerance
(SPEC section 6).

Strategy -- merge from the symmetry orbits, with warm starts:

1. One set per orbit of the shell's proper symmetries (k = N/g) is exactly
   congruent; with bisector bevels at every slot it meets every tolerance
   without moving a vertex.  That is the first feasible k.
2. Rounds of merges: every set is paired with the sets nearest to it in
   shape (a k-d tree on edge-length and diagonal descriptors over the four
   cyclic correspondences); a batch of disjoint pairs, nearest first, is
   merged at once and the geometry re-optimized from the last feasible one
   (:func:`fabshell.optim.solve.optimize`).  If every tolerance then holds --
   measured on the solids by :mod:`fabshell.elements.metrics` -- the batch is kept and
   the next one is twice as large; if not, the merged sets where the
   violations are (or half the batch) are split again and the rest retried.
   A pair that fails alone is not tried again in this pass.
3. When no pair is left, every set is paired with its two nearest sets and
   each pair not yet failed on the final geometry is tried once more, alone;
   while time is left the pass widens (4, 8, ... nearest, up to every pair of
   sets).  If none succeeds, k_min is established as "k_min feasible; each of
   the P merges to k_min - 1 (each set with its R nearest, or every pair)
   tried and infeasible".  A success continues the pass from the new
   geometry (every candidate untried there).  The near misses
   of a complete pass (measured, not given up) are tried once more with a
   heavier damping; when that is what found the last merge, the next pass
   begins with a few more of the earlier near misses, with that damping.
   Once every pair has been tried and time is left, the 2-nearest merges are
   tried once more with the other least squares (the guarded one for a
   default search; ``guarded_merges`` makes it the search's own for single
   merges).
4. With ``search_paths`` > 1 each path stops at its first final pass, and
   steps 2-3 run again from the orbits, path after path while the budget
   lasts: path 2 in the order of shape with the other least squares, the
   later ones with the candidate orders perturbed and the two least squares
   in turn; the path with the smallest k is the answer, and with time left
   its final passes widen as in step 3.

Every attempt is recorded (k, feasible, every metric, seconds): the
convergence curves of the paper's Figs. 10-12.  k never rises above N/g,
because step 1 is feasible by construction.
"""

from .evaluator import ShellEvaluator
from .merge import MergeSearch
from .state import Candidate, SearchRecord, SearchResult, SearchState, Stop, WarmStart
from .targets import give_up_limits, internal_tolerances
from .tuning import SearchTuning

__all__ = [
    "MergeSearch",
    "SearchTuning",
    "ShellEvaluator",
    "SearchRecord",
    "SearchResult",
    "SearchState",
    "Stop",
    "Candidate",
    "WarmStart",
    "give_up_limits",
    "internal_tolerances",
]
