"""Shared fixtures: form-found and planarized cases, computed once per test run."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from fabshell.io.inputs import load_case
from fabshell.pipeline import run_formfind


@functools.cache
def formfound(name: str):
    """FormFindStage of a built-in case (cached across tests)."""
    return run_formfind(load_case(name))


def merge_search(case: str, **params):
    """A :class:`~fabshell.search.MergeSearch` of ``case``'s symmetrized planar shell on
    its design surface, with ``RunParameters(**params)``."""
    from fabshell.params import RunParameters
    from fabshell.search import MergeSearch
    from fabshell.shape.surface import build_design_surface
    from fabshell.shape.symmetry import detect_symmetry, symmetrize

    planar = formfound(case).planar.mesh
    sym = detect_symmetry(planar)
    planar = symmetrize(planar, sym)
    return MergeSearch(planar, build_design_surface(planar), sym, RunParameters(**params))


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.fixture(scope="session")
def c2_48_package(tmp_path_factory):
    """A full package of c2-48 written by `fabshell run` (with its B-rep files), once per session."""
    import json

    from fabshell.cli import main

    out = tmp_path_factory.mktemp("pkg") / "c2-48"
    code = main(["run", "c2-48", "--out", str(out), "--quiet"])
    return code, out, json.loads((out / "manifest.json").read_text())


def same_answer(a, b) -> None:
    """Two search results are the same: k, attempts read, sets, correspondences,
    vertices and bevels, to the bit."""
    assert a.k == b.k and a.extra["final_pass"]["attempts"] == b.extra["final_pass"]["attempts"]
    for x, y in (
        (a.state.orbit_label, b.state.orbit_label),
        (a.state.orbit_perm, b.state.orbit_perm),
        (a.state.x, b.state.x),
        (a.state.slot_bevels, b.state.slot_bevels),
    ):
        np.testing.assert_array_equal(x, y)
