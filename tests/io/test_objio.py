import numpy as np
import pytest

from fabshell.errors import InputError
from fabshell.io.obj import read_obj, read_vertex_ids, tags_path, write_obj, write_tags

RHINO = """# Rhino
mtllib shell.mtl
o Mesh
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 2 0 0
v 2 1 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
usemtl default
f 1/1/1 2/2/1 3/3/1 4/4/1
f 2/1/1 5/2/1 6/3/1 3/4/1
"""

BLENDER = """# Blender v4
o Plane
v 0.0 0.0 0.0
v 1.0 0.0 0.0
v 1.0 1.0 0.0
v 0.0 1.0 0.0
s off
f 1//1 2//1 3//1 4//1
g second
v 2.0 0.0 0.0
v 2.0 1.0 0.0
f -5 -2 -1 -4
"""


def test_rhino_style(tmp_path):
    p = tmp_path / "r.obj"
    p.write_text(RHINO)
    m = read_obj(p)
    assert m.vertices.shape == (6, 3)
    assert m.faces.tolist() == [[0, 1, 2, 3], [1, 4, 5, 2]]


def test_blender_style_negative_indices_and_groups(tmp_path):
    p = tmp_path / "b.obj"
    p.write_text(BLENDER)
    m = read_obj(p)
    assert m.faces.tolist() == [[0, 1, 2, 3], [1, 4, 5, 2]]
    assert [m.group_names[g] for g in m.face_groups] == ["Plane", "second"]


def test_compas_style_continuation_and_w(tmp_path):
    p = tmp_path / "c.obj"
    p.write_text("v 0 0 0 1\nv 2 0 0 2\nv 1 1 0\nv 0 1 0\nf 1 2 \\\n 3 4\n")
    m = read_obj(p)
    assert np.allclose(m.vertices[1], [1, 0, 0])
    assert m.faces.tolist() == [[0, 1, 2, 3]]


@pytest.mark.parametrize("face, count", [("f 1 2 3", 3), ("f 1 2 3 4 5", 5)])
def test_non_quads_are_rejected_by_face_number(tmp_path, face, count):
    p = tmp_path / "t.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 2 0\nf 1 2 3 4\n" + face + "\n")
    with pytest.raises(InputError, match=rf"face 2 \(line 7, {count} vertices\)"):
        read_obj(p)


def test_bad_index_and_missing_file(tmp_path):
    p = tmp_path / "t.obj"
    p.write_text("v 0 0 0\nf 1 2 3 4\n")
    with pytest.raises(InputError, match="line 2"):
        read_obj(p)
    with pytest.raises(InputError, match="cannot read"):
        read_obj(tmp_path / "none.obj")


def test_round_trip_exact(tmp_path, rng):
    v = rng.normal(size=(6, 3))
    f = np.array([[0, 1, 2, 3], [1, 4, 5, 2]])
    p = tmp_path / "x.obj"
    write_obj(p, v, f, groups=np.array([0, 1]), group_names=["M01", "M02"], header="test")
    m = read_obj(p)
    assert np.array_equal(m.vertices, v)
    assert np.array_equal(m.faces, f)
    assert [m.group_names[g] for g in m.face_groups] == ["M01", "M02"]


def test_tags_sidecar(tmp_path):
    tags = np.array([2, 1, 0, 2, 1])
    p = tags_path(tmp_path / "planar.obj")
    assert p.name == "planar.tags.json"
    write_tags(p, tags)
    assert read_vertex_ids(p, "support").tolist() == [0, 3]
    assert read_vertex_ids(p, "boundary").tolist() == [1, 4]
    q = tmp_path / "one.json"
    q.write_text('{"index_base": 1, "support": [1, 4]}')
    assert read_vertex_ids(q).tolist() == [0, 3]
    q.write_text('[1, 2, "x"]')
    with pytest.raises(InputError, match="integer vertex ids"):
        read_vertex_ids(q)
