"""The package as build123d objects (this environment: OCP 8.0)."""

from __future__ import annotations

import numpy as np
import pytest

from fabshell.api import build123d_compound
from fabshell.core.colours import cluster_colours
from fabshell.elements.trims import element_trims_m, element_volume_m3, trimmed_points


def test_the_package_as_a_build123d_compound_tree(c2_48_package):
    from build123d import Compound, Solid

    _, out, m = c2_48_package
    comp = build123d_compound(out)
    assert isinstance(comp, Compound) and comp.label == m["case"]
    assert [g.label for g in comp.children] == [c["id"] for c in m["clusters"]]
    els = {e["id"]: e for e in m["elements"]}
    colours = cluster_colours(len(m["clusters"]))
    for g, c, rgb in zip(comp.children, m["clusters"], colours, strict=True):
        assert tuple(g.color)[:3] == pytest.approx(tuple(rgb), abs=1e-6)
        assert [s.label for s in g.children] == c["members"]
        for s in g.children:
            assert isinstance(s, Solid) and s.is_valid
            assert tuple(s.color)[:3] == pytest.approx(tuple(rgb), abs=1e-6)
            e = els[s.label]
            t = element_trims_m(e)  # the solid: its corners, trimmed at nodes
            V = trimmed_points(
                np.vstack([e["bottom"], e["top"]])[None], np.zeros((1, 4)) if t is None else t[None]
            )[0]
            assert s.volume == pytest.approx(element_volume_m3(e) * 1e9, rel=1e-9)  # mm^3
            box = s.bounding_box()
            np.testing.assert_allclose(
                [box.min.X, box.min.Y, box.min.Z], V.min(axis=0) * 1e3, atol=1e-6
            )
