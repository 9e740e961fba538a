"""fabshell in a CadQuery 2.8 environment (OCP 7.9): a package written and inspected
there, and the package as a ``cq.Assembly``.  Runs only in .ci/run's CadQuery
environment (``pytest -m cadquery``); the main environment has OCP 8.0, which
CadQuery 2.8 cannot share."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.cadquery


@pytest.fixture(scope="module")
def cq_package(tmp_path_factory):
    from fabshell.cli import main

    out = tmp_path_factory.mktemp("cq") / "c2-48"
    assert main(["run", "c2-48", "--out", str(out), "--quiet"]) == 0
    return out, json.loads((out / "manifest.json").read_text())


def test_this_environment_is_cadquerys_ocp_7_9():
    import cadquery  # noqa: F401
    import OCP

    from fabshell.cad.ocp import OCP_VERSION

    assert OCP_VERSION == 7 and OCP.__version__.startswith("7.9")


def test_a_package_written_on_ocp_7_9_passes_inspect(cq_package):
    from fabshell.io.inspection import inspect_package

    out, m = cq_package
    ins = inspect_package(out)
    assert ins.passed, ins.table()
    assert m["feasible"]


def test_the_package_as_a_cadquery_assembly(cq_package, tmp_path):
    import cadquery as cq

    from fabshell.api import cadquery_assembly
    from fabshell.cad.xcaf import read_tree
    from fabshell.core.colours import cluster_colours
    from fabshell.elements.trims import element_volume_m3

    out, m = cq_package
    assy = cadquery_assembly(out)
    assert isinstance(assy, cq.Assembly) and assy.name == m["case"]
    assert [ch.name for ch in assy.children] == [c["id"] for c in m["clusters"]]
    els = {e["id"]: e for e in m["elements"]}
    colours = cluster_colours(len(m["clusters"]))
    for sub, c, rgb in zip(assy.children, m["clusters"], colours, strict=True):
        assert sub.color.toTuple()[:3] == pytest.approx(tuple(rgb), abs=1e-6)
        assert [p.name for p in sub.children] == c["members"]
        for p in sub.children:
            (solid,) = p.shapes
            assert solid.isValid()
            ref = element_volume_m3(els[p.name])
            assert solid.Volume() == pytest.approx(ref * 1e9, rel=1e-9)
    # CadQuery writes it; OCCT reads back the names, the molds and the colours
    path = tmp_path / "assy.step"
    assy.export(str(path))
    back = read_tree(path)
    assert sorted(n for n, *_ in back) == sorted(els)
    mold_of = {e["id"]: e["cluster"] for e in m["elements"]}
    assert all(g == mold_of[n] for n, _, _, g in back)
