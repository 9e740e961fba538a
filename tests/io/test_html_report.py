"""The report's page and its GLB: the GLB read back with pygltflib against the
solids of assembly.step (OCCT), the page opened from disk in Debian's headless
Chromium (no network, no script error, a 3D view that is drawn)."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pygltflib
import pytest
from PIL import Image

from fabshell.cad.read import read_step_solids


def _glb_meshes(path):
    """``{node name: (positions (24, 3) plan m, triangles (12, 3), mold)}`` read back."""
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()

    def array(i, dtype, width):
        a = g.accessors[i]
        v = g.bufferViews[a.bufferView]
        start = (v.byteOffset or 0) + (a.byteOffset or 0)
        n = a.count * width
        return (
            np.frombuffer(blob, dtype, n, start).reshape(a.count, width)
            if width > 1
            else (np.frombuffer(blob, dtype, n, start))
        )

    out = {}
    for node in g.nodes:
        if node.mesh is None:
            continue
        prim = g.meshes[node.mesh].primitives[0]
        P = array(prim.attributes.POSITION, np.float32, 3).astype(float)
        T = array(prim.indices, np.uint16, 1).reshape(-1, 3)
        # glTF is y up: (x, z, -y) back to the plan's (x, y, z)
        out[node.name] = (np.c_[P[:, 0], -P[:, 2], P[:, 1]], T, node.extras["mold"])
    return g, out


def test_the_glb_holds_every_element_as_the_closed_solid_step_has(c2_48_package):
    _, out, m = c2_48_package
    g, meshes = _glb_meshes(out / "report" / "assembly.glb")
    assert sorted(meshes) == sorted(e["id"] for e in m["elements"])
    molds = {n.name: n for n in g.nodes if n.mesh is None and n.name.startswith("M")}
    assert sorted(molds) == sorted(c["id"] for c in m["clusters"])
    for c in m["clusters"]:
        kids = {g.nodes[i].name for i in molds[c["id"]].children}
        assert kids == set(c["members"])
        rgba = g.materials[
            g.meshes[g.nodes[molds[c["id"]].children[0]].mesh].primitives[0].material
        ]
        assert rgba.name == c["id"]
    solids = {s.name: s for s in read_step_solids(out / "assembly.step", faces=False)}
    for e in m["elements"]:
        P, T, mold = meshes[e["id"]]
        assert mold == e["cluster"]
        tri = P[T]
        # closed: every edge of the triangles (by position) is used twice, once each way
        edges = {}
        for t in np.round(tri * 1e5).astype(np.int64):
            for a, b in ((0, 1), (1, 2), (2, 0)):
                key = (tuple(t[a]), tuple(t[b]))
                edges[key] = edges.get(key, 0) + 1
        assert all(edges.get((b, a), 0) == n for (a, b), n in edges.items())
        # outward and enclosing the solid's volume (divergence theorem), to float32
        vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
        s = solids[e["id"]]
        assert vol == pytest.approx(s.volume_mm3 * 1e-9, rel=1e-5)
        # its corners are the solid's vertices
        gap = np.linalg.norm(np.unique(P, axis=0)[:, None] * 1e3 - s.vertices_mm[None], axis=-1)
        assert gap.min(axis=1).max() < 0.01  # mm (float32 at a few metres)


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    assert exe, "Debian's Chromium is needed (apt-get install chromium; .ci/run installs it)"
    return exe


def _headless(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            _chromium(),
            "--headless",
            "--no-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--virtual-time-budget=20000",
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )


def test_the_report_page_opens_from_disk_and_draws_the_3d_view(c2_48_package, tmp_path):
    _, out, m = c2_48_package
    page = out / "report" / "index.html"
    text = page.read_text(encoding="utf-8")
    # self-contained: every picture and script inlined, nothing fetched
    assert not re.findall(r"""src=["'](?!data:)""", text)
    assert "http://" not in text.split("<script>", 1)[0] and "<link" not in text
    url = page.resolve().as_uri()
    dom = _headless("--dump-dom", url)
    assert dom.returncode == 0, dom.stderr[-2000:]
    # the viewer resolved: it says how many elements it drew, and when
    assert re.search(
        rf'id="viewer-status" data-drawn-ms="\d+">3D view: {m["N"]} elements<', dom.stdout
    )
    assert 'data-errors="0"' in dom.stdout
    shot = tmp_path / "shot.png"
    r = _headless("--window-size=1200,1000", f"--screenshot={shot}", url)
    assert r.returncode == 0 and shot.is_file(), r.stderr[-2000:]
    rgb = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    # the elements are drawn in their molds' colours: saturated pixels, which the
    # page has nowhere else but in the small legend swatches
    saturated = (rgb.max(axis=2) - rgb.min(axis=2)) > 40
    assert saturated.sum() > 50_000, saturated.sum()
    colours = {tuple(c) for c in (rgb[saturated] // 32)}
    assert len(colours) >= 5  # many molds' colours, not one smear
