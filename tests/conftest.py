"""Shared fixtures: form-found and planarized cases, computed once per test run."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from fabshell.inputs import load_case
from fabshell.pipeline import run_formfind


@functools.cache
def formfound(name: str):
    """FormFindStage of a built-in case (cached across tests)."""
    return run_formfind(load_case(name))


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
