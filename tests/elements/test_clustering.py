import numpy as np
from conftest import random_rotation

from fabshell.elements.clustering import cluster
from fabshell.elements.similarity import distances_to_centroids


def prototypes(rng, m):
    out = []
    for _ in range(m):
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        r = rng.uniform(0.5, 1.5, 4)
        out.append(np.column_stack([r * np.cos(ang), r * np.sin(ang), np.zeros(4)]))
    return out


def test_recovers_congruent_groups(rng):
    protos = prototypes(rng, 3)
    faces, truth = [], []
    for i, p in enumerate(protos):
        for _ in range(7):
            q = np.roll(p @ random_rotation(rng).T + rng.normal(size=3), rng.integers(4), axis=0)
            faces.append(q)
            truth.append(i)
    faces, truth = np.array(faces), np.array(truth)
    perm = rng.permutation(len(faces))
    faces, truth = faces[perm], truth[perm]
    c = cluster(faces, 3, seed=4)
    # the partition equals the truth up to renaming, and every face is congruent to its centroid
    for lab in range(3):
        assert len(set(truth[c.labels == lab])) == 1
    assert c.distance.max() < 1e-9
    assert c.centroids.shape == (3, 4, 3)


def test_deterministic_for_a_seed(rng):
    faces = np.array([p + rng.normal(scale=0.05, size=(4, 3)) for p in prototypes(rng, 40)])
    a = cluster(faces, 6, seed=3)
    b = cluster(faces, 6, seed=3)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.order, b.order)
    assert set(a.labels.tolist()) == set(range(6))  # no empty set


def test_distances_are_n_by_k(rng):
    P = np.array(prototypes(rng, 50))
    d, o = distances_to_centroids(P, P[:5])
    assert d.shape == (50, 5) and o.shape == (50, 5)
    assert np.allclose(np.diag(d[:5]), 0.0, atol=1e-9)
