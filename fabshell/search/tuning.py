"""The merge search's tuning constants: one home, each named and documented.

These are not user parameters (those are in :mod:`fabshell.params`): they
fix how the search spends its attempts, and each was chosen by measurement
(the rows of ``docs/experiments.md`` named after the field).  Changing one
changes the answers ``tests/guard_search.py`` records.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SearchTuning:
    """How the merge search orders and spends its attempts (counts, ratios, weights)."""

    # Each set's candidate merges: with its ``candidates_per_set`` nearest sets in
    # shape (the rounds of batches and the final pass's first stage).
    candidates_per_set: int = 3
    # A later path's order: each pair's shape distance x (1 + order_noise * u),
    # u in [0, 1) drawn from the pair and the path (search_paths > 1).
    order_noise: float = 1.0
    # A pair is not offered again after failing this many times (as the rounds
    # never retry a failed pair, it does not bind today: see docs/search.md).
    max_tries: int = 3
    # Failed batches in a row after which the rounds end and the final pass begins.
    max_streak: int = 12
    # The least squares' first damping (x the diagonal of J^T J; the options' is
    # 1e-3) in the final pass's second try of its near misses.
    near_miss_mu0: float = 1.0
    # The guarded least squares' weight of the steep rows beyond the surface,
    # planarity and facing targets (OptimizeOptions.lsq_wall).
    guard_wall: float = 10.0
    # The final pass's last stage: every candidate once more with the path's
    # other least squares.
    other_stage: bool = True
    # A final-pass merge kept continues the pass from its geometry (every
    # 2-nearest merge untried there) instead of resuming the rounds of batches.
    chain_final_pass: bool = True
    # The final pass tries each set with its ``verify_neighbors`` nearest sets.
    verify_neighbors: int = 2
    # A single merge's attempt gives up when, after ``steps`` least-squares
    # steps, every point so far missed some reported tolerance more than
    # ``times`` times: ``((steps, times), ...)``.
    give_up_schedule: tuple[tuple[int, float], ...] = ((2, 3.5), (3, 4.0), (6, 2.0), (9, 1.6))
    # After the heavier damping found a merge, the next pass begins with this
    # many (per worker) earlier near misses, with that damping.
    carried_per_pass: int = 3
    # With a warm start that meets the tolerances, the share of the budget (time and
    # attempts) the search from the orbits gets before it goes on from the smaller.
    warm_start_share: float = 0.5
    # The last states kept (any path) that the pipeline may step back to when the
    # final state's package misses a tolerance on its set-back solids
    # (SearchResult.earlier); each is the shell's vertices, (n, 3) floats.
    kept_states: int = 8
