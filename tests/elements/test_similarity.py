import numpy as np
from conftest import random_rotation
from hypothesis import given, settings
from hypothesis import strategies as st

from fabshell.elements.similarity import best_alignment, similarity


def planar_quad(rng):
    """A random convex planar quad in 3D, counter-clockwise about its normal."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
    r = rng.uniform(0.5, 1.5, 4)
    P = np.column_stack([r * np.cos(ang), r * np.sin(ang), np.zeros(4)])
    return P @ random_rotation(rng).T + rng.normal(size=3)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 3))
def test_rigid_copy_relabelled_is_congruent(seed, shift):
    rng = np.random.default_rng(seed)
    P = planar_quad(rng) + rng.normal(scale=0.05, size=(4, 3))  # not even planar
    Q = P @ random_rotation(rng).T + rng.normal(size=3)
    Q = np.roll(Q, shift, axis=0)
    assert similarity(P, Q) < 1e-9
    assert similarity(Q, P) < 1e-9


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_mirror_image(seed):
    rng = np.random.default_rng(seed)
    P = planar_quad(rng)
    # a generic quad is not mirror-symmetric: make sure by skewing it
    P[0] += 0.3 * (P[1] - P[0])
    # The mirror image as a face of the mirrored shell: reflected, and its
    # vertex order reversed so that it runs counter-clockwise about the
    # (mirrored) outward normal again.  (With the order kept, a planar face and
    # its reflection are properly congruent with the normal turned over.)
    M = (P * np.array([-1.0, 1.0, 1.0]))[::-1]
    assert similarity(P, M, allow_flip=False) > 1e-3
    assert similarity(P, M, allow_flip=True) < 1e-9


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_symmetric_and_invariant(seed):
    rng = np.random.default_rng(seed)
    P = planar_quad(rng) + rng.normal(scale=0.1, size=(4, 3))
    Q = planar_quad(rng) + rng.normal(scale=0.1, size=(4, 3))
    d = similarity(P, Q)
    assert np.isclose(d, similarity(Q, P), rtol=1e-9, atol=1e-12)
    R1, R2 = random_rotation(rng), random_rotation(rng)
    d2 = similarity(P @ R1.T + rng.normal(size=3), Q @ R2.T + rng.normal(size=3))
    assert np.isclose(d, d2, rtol=1e-9, atol=1e-12)


def test_batched_and_no_reflection(rng):
    P = np.stack([planar_quad(rng) for _ in range(10)])
    Q = np.stack([planar_quad(rng) for _ in range(10)])
    d, order, R, t = best_alignment(P, Q)
    assert d.shape == (10,) and order.shape == (10,)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(d, [similarity(p, q) for p, q in zip(P, Q, strict=True)])
