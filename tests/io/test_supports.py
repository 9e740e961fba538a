import json

import numpy as np
import pytest

from fabshell.errors import InputError
from fabshell.io.cases import plan_mesh, rect_grid
from fabshell.io.supports import support_mask


@pytest.fixture
def rect():
    P, F = rect_grid(4, 2, 4.0, 2.0)
    return plan_mesh(P, F)


def test_rules(rect, tmp_path):
    b = rect.boundary_vertex_mask
    assert np.array_equal(support_mask(rect, "boundary"), b)
    corners = support_mask(rect, "corners")
    assert corners.sum() == 4
    assert np.array_equal(support_mask(rect, "boundary-except-corners"), b & ~corners)
    left = support_mask(rect, "sides:xmin")
    assert left.sum() == 3 and np.allclose(rect.vertices[left, 0], -2.0)
    both = support_mask(rect, ["sides:xmin", "sides:xmax"])
    assert both.sum() == 6
    assert support_mask(rect, "ids:0,3").sum() == 2
    f = tmp_path / "s.json"
    f.write_text(json.dumps({"support": [1, 2]}))
    assert np.flatnonzero(support_mask(rect, str(f))).tolist() == [1, 2]


@pytest.mark.parametrize(
    "rule, words",
    [
        ("sides:left", "unknown side 'left'"),
        ("ids:1,x", "integers"),
        ("ids:99", "vertex ids 99 do not exist"),
        ("nothing", "unknown support rule"),
        ("missing.json", "does not exist"),
    ],
)
def test_bad_rules(rect, rule, words):
    with pytest.raises(InputError, match=words):
        support_mask(rect, rule)
