"""Mirror-image molds found among many (the drawings' ``mirror_of``)."""

import numpy as np

from fabshell.elements.mold_dimensions import mirror_pairs


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q * np.sign(np.linalg.det(q))


def test_planted_mirror_images_are_found_among_a_crowd_of_nearly_equal_molds():
    """200 irregular molds, the mirror images of 40 of them (moved rigidly, their
    vertices read in the reversed order) and 3,000 boxes within 0.4 mm of each
    other, shuffled: the 40 planted pairs are found, with errors of round-off, and
    every other pair found is two of the boxes (each nearly its own mirror image).
    Listing every pair of the crowd whose edge lengths agree took 24 GB for a
    49,152-face vault's molds; this takes seconds."""
    rng = np.random.default_rng(7)
    tol = 1e-3
    base = np.array([[0, 0, 0], [1.2, 0, 0], [1.1, 0.9, 0], [0.1, 1.0, 0]], float)
    irregular = []
    for _ in range(200):
        b = base + rng.uniform(-0.3, 0.3, size=(4, 3)) * [1, 1, 0]
        irregular.append(np.vstack([b, b + [0.02, -0.01, 0.12]]))
    irregular = np.array(irregular)
    # a mirror image: reflected, read from another vertex in the reversed order, moved
    order = np.r_[np.roll(np.arange(4)[::-1], 1), 4 + np.roll(np.arange(4)[::-1], 1)]
    mirrors = []
    for m in irregular[:40]:
        mirrors.append((m * [1, -1, 1])[order] @ _rotation(rng).T + rng.normal(size=3))
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    box = np.vstack([square, square + [0, 0, 0.1]])
    crowd = box[None] + rng.normal(scale=4e-4, size=(3000, 8, 3))
    M = np.concatenate([irregular, np.array(mirrors), crowd])
    shuffle = rng.permutation(len(M))
    where = np.argsort(shuffle)  # where each original mold went
    pairs = mirror_pairs(M[shuffle], tol)
    found = {(a, b) for a, b, _ in pairs}
    planted = {tuple(sorted((where[i], where[200 + i]))) for i in range(40)}
    assert planted <= found
    assert all(e <= 1e-9 for a, b, e in pairs if (a, b) in planted)
    is_box = shuffle >= 240
    others = [(a, b) for a, b in found - planted]
    assert all(is_box[a] and is_box[b] for a, b in others)
